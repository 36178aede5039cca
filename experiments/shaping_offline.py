"""Shaping alone, without a discriminator: how well progress labels align a fresh reward with progress.

Fits a fresh trainer to a dataset's annotated demos with ``Trainer.warm_up`` (shaping steps only) and
scores it with ``phirl alignment``'s measures on the held-out set, for a few shaping variants, seeds and
step counts. Besides the reward's own measures (against the labels and the oracle) it reports the
potential part alone: Spearman's ρ of ``h(end) − h(start)`` per held-out segment with the oracle's
progress gained, and the span of ``h`` over the held-out boundaries. Reads the data folder of a ``phirl
sweep`` (``<name>.hdf5``, ``<name>_annotations.json``, ``<name>_heldout...``).

    python experiments/shaping_offline.py --data runs/shape/data --name mh \
        --out results/pointlift_shaping/offline.json
    python experiments/shaping_offline.py --data DATA --name mh --seeds 0,1,2 --steps 1000,5000 \
        --variants '{"decayed": {"potential_decay": 0.01}}'
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from phirl_gym import RewardNet, Trainer, TrainerConfig
from phirl_gym.alignment import alignment
from phirl_gym.data import load_annotations, read_robomimic, write_atomic
from phirl_gym.data.annotate import oracle_at_boundaries
from phirl_gym.envs import ENV_IDS
from phirl_gym.expert import load_demonstrations
from phirl_gym.presets import preset

VARIANTS: dict[str, dict[str, Any]] = {
    "defaults (eq. 7 + 8)": {},
    "eq. 7 across demos": {"phi_pairs": "all"},
    "eq. 5 on f + 7 across demos + 8": {"phi_pairs": "all", "shape_target": "f", "w_r": 1.0},
    "corr: eq. 5 on f + 7 + 8": {"shape_form": "corr", "shape_target": "f", "w_r": 1.0},
    "corr: eq. 7 + 8": {"shape_form": "corr", "shape_target": "f"},
}


def potential_part(
    net: RewardNet, heldout: Any, labels: Any, oracle: dict[str, np.ndarray]
) -> dict[str, float]:
    """ρ of the potential's rise per segment with the oracle's gain, and the span of ``h``."""
    rises, gains, levels = [], [], []
    for name, demo in labels.demos.items():
        h = net.potential(heldout.demo_states(name, net.obs_keys)[np.asarray(demo.boundaries())])
        rises.extend(np.diff(h))
        gains.extend(np.diff(oracle[name]))
        levels.extend(h)
    rho = float(stats.spearmanr(rises, gains).statistic)
    return {"potential_part_rho_oracle": rho, "h_span": float(np.ptp(levels))}


def main() -> None:
    """Fit each variant for each seed and step count; print and write the alignment."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a sweep's data folder")
    parser.add_argument("--name", default="mh")
    parser.add_argument("--env", default="pointlift")
    parser.add_argument("--steps", default="500,2000,8000")
    parser.add_argument("--seeds", default="0", help="trainer seeds, comma-separated")
    parser.add_argument("--variants", help="JSON object: name -> TrainerConfig overrides (default: built in)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    variants = json.loads(args.variants) if args.variants else VARIANTS
    base = args.data / args.name
    demos = load_demonstrations(
        ENV_IDS[args.env], f"{base}.hdf5", f"{base}_annotations.json", terminal_at_success=True
    )
    heldout = read_robomimic(f"{base}_heldout.hdf5", obs_keys=demos.obs_keys)
    labels = load_annotations(f"{base}_heldout_annotations.json")
    oracle = oracle_at_boundaries(f"{base}_heldout.hdf5", heldout, {a.demo: a.boundaries() for a in labels})
    results: dict[str, list[dict[str, Any]]] = {}
    for name, overrides in variants.items():
        rows = []
        for seed in (int(s) for s in args.seeds.split(",")):
            config = TrainerConfig.from_dict({**preset(args.env).trainer, **overrides, "seed": seed})
            trainer = Trainer(demos.obs_dim, config, demos.obs_keys)
            trainer.add_annotated_demos(demos.annotated)
            done = 0
            for steps in (int(s) for s in args.steps.split(",")):
                trainer.warm_up(steps - done)
                done = steps
                net = trainer.reward_net()
                scores = alignment(net, heldout, labels, kind="f", oracle=oracle)
                scores.update(potential_part(net, heldout, labels, oracle))
                rows.append({"seed": seed, "steps": steps, **scores})
                shown = {k: f"{v:.2f}" for k, v in scores.items() if isinstance(v, float)}
                print(
                    f"{name}, seed {seed}, {steps} steps: segment rho {shown['segment_rho']}, potential rho "
                    f"{shown['potential_rho']} / oracle {shown['potential_rho_oracle']}, potential part "
                    f"{shown['potential_part_rho_oracle']}, h span {scores['h_span']:.0f}",
                    flush=True,
                )
        results[name] = rows
    if args.out is not None:
        write_atomic(args.out, json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
