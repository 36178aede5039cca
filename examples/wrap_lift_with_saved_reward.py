"""Serve a saved PHIRL reward inside robosuite Lift through the gymnasium wrapper.

    python examples/wrap_lift_with_saved_reward.py --model runs/demo/ph_phirl/reward.safetensors

Without --model it saves a freshly initialised net first (the wrapper works the same way).
"""

import argparse
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym import RewardNet
from phirl_gym.wrappers import PHIRLReward

SCRATCH = Path(tempfile.gettempdir())  # where the example keeps what it makes for itself


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", help="a reward.safetensors written by `phirl train`")
    parser.add_argument("--env", default="phirl_gym/Lift-v0")
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()

    env = gym.make(args.env)
    if args.model is None:
        args.model = str(SCRATCH / "phirl_example_reward.safetensors")
        keys = env.unwrapped.obs_keys
        RewardNet(env.observation_space.shape[0], obs_keys=keys).save(args.model)
    env = PHIRLReward(env, args.model)  # the reward kind its run trained on; reward="g": the state reward

    env.reset(seed=0)
    learned, original = [], []
    for _ in range(args.steps):
        _, reward, _, _, info = env.step(env.action_space.sample())
        learned.append(reward)
        original.append(info["env_reward"])
    print(f"{args.steps} steps: learned reward {np.mean(learned):+.3f} per step, ", end="")
    print(f"env reward {np.mean(original):.3f}")
    env.close()


if __name__ == "__main__":
    main()
