"""Train PPO on a PHIRL reward that is learned while the policy trains.

    python examples/train_ppo_with_callback.py --dataset data.hdf5 --annotations ann.json

Without --dataset it collects a small PointLift dataset and annotates 10% of it first.
"""

import argparse
import tempfile
from pathlib import Path

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym import Trainer, TrainerConfig
from phirl_gym.callbacks import ExpertData, PHIRLCallback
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

    venv = make_vec_env("phirl_gym/PointLift-v0", n_envs=4, seed=0)
    obs_keys = venv.get_attr("obs_keys", indices=[0])[0]
    data = read_robomimic(args.dataset, obs_keys=obs_keys)
    expert = ExpertData.from_dataset(data)  # every demonstration transition

    trainer = Trainer(expert.obs.shape[1], TrainerConfig(hidden=(64, 64)), obs_keys=obs_keys)
    trainer.add_annotated_demos(to_annotated_demos(load_annotations(args.annotations), data))

    env = PHIRLVecReward(venv, trainer)  # rewards of all envs in one Rust call per step
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=256, seed=0)
    callback = PHIRLCallback(trainer, expert)  # one PHIRL round per rollout, then relabel the rollout
    model.learn(args.timesteps, callback=callback)
    last = callback.history[-1]
    print(f"{len(callback.history)} PHIRL rounds; last discriminator loss {last['disc_loss']:.3f}")
    trainer.reward_net().save(str(SCRATCH / "phirl_example_ppo_reward.safetensors"))


if __name__ == "__main__":
    main()
