"""Controls: SAC on PointLift with a constant reward (which says nothing about the task) or the env's own.

Shows what ending training episodes at success does by itself: with a constant negative reward, every
step costs, and the only way to stop paying is to reach success; the env's hand-made dense reward shows
how fast SAC can learn the task with a good reward. The same SAC settings, the same
evaluation protocol (the current policy every 1000 steps on 20 episodes of seed + 10000; the final policy
on 50 episodes of seed 0) as a ``phirl sweep`` cell on PointLift.

    python experiments/constant_reward.py --reward -1 --seeds 0,1,2 --out results/pointlift_control
    python experiments/constant_reward.py --reward env --seeds 0,1,2 --out results/pointlift_control
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

from phirl_gym.data import write_atomic
from phirl_gym.envs import ENV_IDS
from phirl_gym.evaluate import evaluate_policy
from phirl_gym.periodic import EVAL_SEED_OFFSET
from phirl_gym.settings import DEFAULT_ALGO
from phirl_gym.wrappers import EndAtSuccess

ENV_ID = ENV_IDS["pointlift"]


class ConstantReward(gym.Wrapper):
    """Replaces every reward with ``value``."""

    def __init__(self, env: gym.Env, value: float) -> None:
        super().__init__(env)
        self.value = value

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The env's step with the constant reward."""
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, self.value, terminated, truncated, info


def run(value: float | None, seed: int, timesteps: int, terminate: bool) -> dict[str, Any]:
    """One SAC run (``value`` None: the env's reward); its learning curve and final-policy success."""
    torch.set_num_threads(1)

    def wrap(env: gym.Env) -> gym.Env:
        env = EndAtSuccess(env) if terminate else env
        return env if value is None else ConstantReward(env, value)

    env = make_vec_env(ENV_ID, n_envs=1, seed=seed, wrapper_class=wrap)
    model = SAC("MlpPolicy", env, seed=seed, **DEFAULT_ALGO[("pointlift", "sac")])
    curve = []
    for _ in range(timesteps // 1000):
        model.learn(1000, reset_num_timesteps=False)
        envs = [gym.make(ENV_ID) for _ in range(20)]
        evaluation = evaluate_policy(model, envs, 20, seed + EVAL_SEED_OFFSET)
        curve.append(evaluation["success_rate"])
    final = evaluate_policy(model, gym.make(ENV_ID), episodes=50, seed=0)
    first = next((1000 * (i + 1) for i, s in enumerate(curve) if s >= 0.8), None)
    return {"seed": seed, "final_successes": final["success_count"], "curve": curve, "steps_to_80": first}


def main() -> None:
    """Run the seeds and write ``constant_reward.json`` or ``env_reward.json`` (``_no_termination``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reward", default="-1", help="a constant, or 'env' for the env's dense reward")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--timesteps", type=int, default=30_000)
    parser.add_argument("--no-terminate", action="store_true", help="episodes run the whole horizon")
    parser.add_argument("--out", type=Path, default=Path("results/pointlift_control"))
    args = parser.parse_args()
    terminate = not args.no_terminate
    value = None if args.reward == "env" else float(args.reward)
    runs = []
    for seed in (int(s) for s in args.seeds.split(",")):
        runs.append(run(value, seed, args.timesteps, terminate))
        print(json.dumps(runs[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"reward": args.reward, "terminate_on_success": terminate, "timesteps": args.timesteps}
    result["runs"] = runs
    name = ("env_reward" if value is None else "constant_reward") + ("" if terminate else "_no_termination")
    write_atomic(args.out / f"{name}.json", json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
