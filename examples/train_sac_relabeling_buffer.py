"""Train SAC with a replay buffer whose rewards are recomputed by the current PHIRL net at sample time.

    python examples/train_sac_relabeling_buffer.py --dataset data.hdf5 --annotations ann.json

Without --dataset it collects a small PointLift dataset and annotates 10% of it first.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym import Trainer, TrainerConfig
from phirl_gym.callbacks import ExpertData, PHIRLCallback, PHIRLReplayBuffer
from phirl_gym.data import load_annotations, read_robomimic, to_annotated_demos
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.wrappers import PHIRLVecReward

SCRATCH = Path(tempfile.gettempdir())  # where the example keeps what it makes for itself


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset")
    parser.add_argument("--annotations")
    parser.add_argument("--timesteps", type=int, default=20_000)
    args = parser.parse_args()
    if args.dataset is None:
        args.dataset = str(SCRATCH / "phirl_example_pl.hdf5")
        args.annotations = str(SCRATCH / "phirl_example_pl.json")
        collect("pointlift", "ph", args.dataset, n_demos=20, progress=False)
        annotate(args.dataset, args.annotations, fraction=0.1, progress=False)

    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=1, seed=0)
    obs_keys = venv.get_attr("obs_keys", indices=[0])[0]
    data = read_robomimic(args.dataset, obs_keys=obs_keys)
    expert = ExpertData.from_dataset(data)  # every demonstration transition
    trainer = Trainer(expert.obs.shape[1], TrainerConfig(hidden=(64, 64)), obs_keys=obs_keys)
    trainer.add_annotated_demos(to_annotated_demos(load_annotations(args.annotations), data))

    model = SAC(
        "MlpPolicy",
        PHIRLVecReward(venv, trainer),
        replay_buffer_class=PHIRLReplayBuffer,
        learning_starts=500,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
    )
    callback = PHIRLCallback(trainer, expert, update_every=500)  # connects the buffer to the trainer
    model.learn(args.timesteps, callback=callback)

    batch = model.replay_buffer.sample(4)
    fresh = trainer.shaped(
        batch.observations.numpy(), batch.next_observations.numpy(), batch.dones.numpy().ravel()
    )
    print("sampled rewards equal the current net's:", np.allclose(batch.rewards.numpy().ravel(), fresh))


if __name__ == "__main__":
    main()
