"""Shaping alone, without a discriminator: how well progress labels align a fresh reward with progress.

Fits a fresh trainer to a dataset's annotated demos with ``Trainer.warm_up`` (shaping steps only) and
scores it with ``phirl alignment``'s measures on the held-out set, for a few shaping variants. Reads the
data folder of a ``phirl sweep`` (``<name>.hdf5``, ``<name>_annotations.json``, ``<name>_heldout...``).

    python experiments/shaping_offline.py --data runs/shape/data --name mh \
        --out results/pointlift_shaping/offline.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from phirl_gym import Trainer, TrainerConfig
from phirl_gym.alignment import alignment
from phirl_gym.data import load_annotations, read_robomimic, write_atomic
from phirl_gym.envs import ENV_IDS
from phirl_gym.expert import load_demonstrations
from phirl_gym.settings import DEFAULT_TRAINER

VARIANTS: dict[str, dict[str, Any]] = {
    "defaults (eq. 7 + 8)": {},
    "eq. 7 across demos": {"phi_pairs": "all"},
    "eq. 5 on f + 7 across demos + 8": {"phi_pairs": "all", "shape_target": "f", "w_r": 1.0},
    "corr: eq. 5 on f + 7 + 8": {"shape_form": "corr", "shape_target": "f", "w_r": 1.0},
    "corr: eq. 7 + 8": {"shape_form": "corr", "shape_target": "f"},
}


def main() -> None:
    """Fit each variant for each step count; print and write the alignment."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a sweep's data folder")
    parser.add_argument("--name", default="mh")
    parser.add_argument("--env", default="pointlift")
    parser.add_argument("--steps", default="500,2000,8000")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    base = args.data / args.name
    demos = load_demonstrations(
        ENV_IDS[args.env], f"{base}.hdf5", f"{base}_annotations.json", terminal_at_success=True
    )
    heldout = read_robomimic(f"{base}_heldout.hdf5", obs_keys=demos.obs_keys)
    heldout_annotations = load_annotations(f"{base}_heldout_annotations.json")
    results: dict[str, list[dict[str, Any]]] = {}
    for name, overrides in VARIANTS.items():
        config = TrainerConfig.from_dict({**DEFAULT_TRAINER[args.env], **overrides})
        trainer = Trainer(demos.obs_dim, config, demos.obs_keys)
        trainer.add_annotated_demos(demos.annotated)
        done, rows = 0, []
        for steps in (int(s) for s in args.steps.split(",")):
            trainer.warm_up(steps - done)
            done = steps
            scores = alignment(trainer.reward_net(), heldout, heldout_annotations, kind="f")
            rows.append({"steps": steps, **scores})
            print(
                f"{name}, {steps} steps: segment rho {scores['segment_rho']:.2f}, potential rho "
                f"{scores['potential_rho']:.2f}, S>F {scores['success_over_failure']}",
                flush=True,
            )
        results[name] = rows
    if args.out is not None:
        write_atomic(args.out, json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
