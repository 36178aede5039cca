"""What the SB3 examples share: their options and a small PointLift dataset when none is given."""

import argparse
import tempfile
from pathlib import Path

from phirl_gym import Trainer, TrainerConfig
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.expert import Demonstrations, load_demonstrations

SCRATCH = Path(tempfile.gettempdir())  # where the examples keep what they make for themselves
ENV_ID = "phirl_gym/PointLift-v0"


def options() -> argparse.Namespace:
    """``--dataset``, ``--annotations`` and ``--timesteps``."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset")
    parser.add_argument("--annotations")
    parser.add_argument("--timesteps", type=int, default=20_000)
    return parser.parse_args()


def demonstrations_and_trainer(args: argparse.Namespace) -> tuple[Demonstrations, Trainer]:
    """The demonstrations (collected and 10% annotated first without --dataset) and a PHIRL trainer."""
    if args.dataset is None:
        args.dataset = str(SCRATCH / "phirl_example_pl.hdf5")
        args.annotations = str(SCRATCH / "phirl_example_pl.json")
        collect("pointlift", "ph", args.dataset, n_demos=20, progress=False)
        annotate(args.dataset, args.annotations, fraction=0.1, progress=False)
    demos = load_demonstrations(ENV_ID, args.dataset, args.annotations)
    trainer = Trainer(demos.obs_dim, TrainerConfig(hidden=(64, 64)), obs_keys=demos.obs_keys)
    trainer.add_annotated_demos(demos.annotated)
    return demos, trainer
