"""Load a real robomimic dataset and progress annotations in the paper authors' per-demo JSON format.

    python examples/load_robomimic_and_authors_annotations.py --dataset lift_ph.hdf5 --annotations ann_dir/

``ann_dir/`` holds ``demo_N.json`` files, each a JSON list of segments
``{"start_step", "end_step", "start_progress", "end_progress"}``. Without arguments the script writes a
tiny PointLift dataset and such a folder first, so it runs anywhere.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from phirl_gym import Trainer, TrainerConfig
from phirl_gym.data import load_annotations, read_robomimic, to_annotated_demos
from phirl_gym.data.collect import collect

OBS_KEYS = ["object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]

SCRATCH = Path(tempfile.gettempdir())  # where the example keeps what it makes for itself


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset")
    parser.add_argument("--annotations")
    args = parser.parse_args()
    obs_keys = OBS_KEYS
    if args.dataset is None:
        args.dataset = str(SCRATCH / "phirl_example_real.hdf5")
        args.annotations = str(SCRATCH / "phirl_example_authors")
        collect("pointlift", "ph", args.dataset, n_demos=4, progress=False)
        folder = Path(args.annotations)
        folder.mkdir(exist_ok=True)
        demo = read_robomimic(args.dataset).demos[0]
        bounds = np.linspace(0, demo.num_samples, 5).round().astype(int)
        progress = [0, 30, 55, 80, 100]
        segments = [
            {"start_step": int(a), "end_step": int(b), "start_progress": p0, "end_progress": p1}
            for a, b, p0, p1 in zip(bounds[:-1], bounds[1:], progress[:-1], progress[1:], strict=True)
        ]
        (folder / f"{demo.name}.json").write_text(json.dumps(segments))
        obs_keys = None  # PointLift has its own keys

    dataset = read_robomimic(args.dataset, obs_keys=obs_keys)
    annotations = load_annotations(args.annotations)  # a folder of demo_N.json, or our JSON format
    demos = to_annotated_demos(annotations, dataset)
    print(f"{len(dataset.demos)} demos, obs keys {dataset.obs_keys}; {len(demos)} annotated")

    obs_dim = dataset.flat_obs(dataset.demos[0]).shape[1]
    trainer = Trainer(obs_dim, TrainerConfig(hidden=(64, 64)), obs_keys=dataset.obs_keys)
    trainer.add_annotated_demos(demos)
    for _ in range(20):
        losses = trainer.shaping_step()
    print("shaping losses after 20 steps:", {k: round(v, 3) for k, v in losses.items()})


if __name__ == "__main__":
    main()
