"""Split a run's held-out segment returns into the ``g`` part and the potential part.

A segment's return under ``f_neg`` is ``Σ log σ(g)`` plus ``Σ γh' − h``; under ``f`` it is ``Σ g`` plus
the same potential part. For each part this prints its spread over the segments (standard deviation) and
its Spearman ρ with the progress gained, by the labels and by the env's oracle (when the demos replay),
so one can see which part the segment ρ of ``phirl alignment`` follows.

    python experiments/segment_parts.py RUN --dataset HELDOUT.hdf5 --annotations HELDOUT_ANN.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats

from phirl_gym import RewardNet
from phirl_gym.alignment import demo_terms
from phirl_gym.data import load_annotations, read_robomimic
from phirl_gym.data.annotate import oracle_at_boundaries
from phirl_gym.errors import DatasetError


def segment_parts(run: Path, dataset: Path, annotations: Path) -> dict[str, dict[str, float | None]]:
    """Spread and ρ with progress gained (labels; oracle) of the ``g`` part, the potential part, their sum."""
    net = RewardNet.load(run / "reward.safetensors")
    kind = json.loads((run / "config.json").read_text())["reward"]
    data, ann = read_robomimic(dataset, obs_keys=net.obs_keys), load_annotations(annotations)
    parts: dict[str, list[float]] = {"total": [], "f": [], "g": []}
    gains: list[float] = []
    for name, demo in ann.demos.items():
        states, boundaries = data.demo_states(name, net.obs_keys), np.asarray(demo.boundaries())
        for key in parts:
            parts[key].extend(demo_terms(net, kind if key == "total" else key, states, boundaries)[0])
        gains.extend(np.diff(np.asarray(demo.progress(), np.float64)))
    try:
        oracle = oracle_at_boundaries(dataset, data, {a.demo: a.boundaries() for a in ann})
        true_gains = [g for name in ann.demos for g in np.diff(oracle[name])]
    except DatasetError:
        true_gains = None
    total, potential = np.asarray(parts["total"]), np.asarray(parts["f"]) - np.asarray(parts["g"])
    split = {"g part": total - potential, "potential part": potential, "segment return": total}
    return {
        name: {
            "spread": float(np.std(v)),
            "rho": float(stats.spearmanr(v, gains).statistic),
            "rho_oracle": None if true_gains is None else float(stats.spearmanr(v, true_gains).statistic),
        }
        for name, v in split.items()
    }


def main() -> None:
    """Print the split as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--annotations", type=Path, required=True)
    args = parser.parse_args()
    print(json.dumps(segment_parts(args.run, args.dataset, args.annotations), indent=2))


if __name__ == "__main__":
    main()
