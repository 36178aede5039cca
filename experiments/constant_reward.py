"""Controls: SAC on PointLift with a constant, the env's own or a learned reward held fixed.

A constant reward says nothing about the task. It shows what ending training episodes at success does
by itself: with a constant negative reward, every step costs, and the only way to stop paying is to
reach success. The env's hand-made dense reward shows how fast SAC can learn the task with a good
reward. A learned reward held fixed (a run's final ``reward.safetensors`` used as the run used it: its
reward kind, its terminal potential and its demos in the replay buffer, but no discriminator or shaping
updates) shows whether the reward teaches a fresh policy by itself. The same SAC settings, the same
evaluation protocol (the current policy every ``--eval-every`` steps on 20 episodes of seed + 10000; the
final policy on 50 episodes of seed 0) as a ``phirl sweep`` cell on PointLift.

    python experiments/constant_reward.py --reward -1 --seeds 0,1,2 --out results/pointlift_control
    python experiments/constant_reward.py --reward env --seeds 0,1,2 --out results/pointlift_control
    python experiments/constant_reward.py --reward RUN_DIR --seeds 2,3 --eval-every 500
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

from phirl_gym import RewardNet
from phirl_gym.data import write_atomic
from phirl_gym.envs import ENV_IDS
from phirl_gym.evaluate import evaluate_policy
from phirl_gym.expert import load_demonstrations
from phirl_gym.periodic import EVAL_SEED_OFFSET
from phirl_gym.presets import preset
from phirl_gym.replay import PHIRLReplayBuffer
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


def use_fixed_reward(model: SAC, run_dir: Path, dataset: Path | None) -> None:
    """Make the replay buffer reward every sample with the run's final reward, as the run did.

    ``dataset``: the run's demos, when its ``config.json`` names a file that is gone.
    """
    config = json.loads((run_dir / "config.json").read_text())
    buffer = model.replay_buffer
    assert isinstance(buffer, PHIRLReplayBuffer)
    buffer.reward_source = RewardNet.load(run_dir / "reward.safetensors")
    buffer.reward_kind, buffer.keep_terminal_potential = config["reward"], config["keep_terminal_potential"]
    if config["expert_in_replay"]:
        terminal = config["terminate_on_success"] and not config["keep_terminal_potential"]
        demos = load_demonstrations(ENV_ID, dataset or config["dataset"], terminal_at_success=terminal)
        buffer.add_expert(demos.expert)


def run(
    reward: str, seed: int, timesteps: int, terminate: bool, every: int, dataset: Path | None = None
) -> dict[str, Any]:
    """One SAC run on ``reward``; its learning curve and final-policy success.

    ``reward``: a constant, ``env``, or a run directory whose learned reward stays fixed.
    """
    torch.set_num_threads(1)
    fixed = Path(reward).is_dir()

    def wrap(env: gym.Env) -> gym.Env:
        env = EndAtSuccess(env) if terminate else env
        return env if reward == "env" or fixed else ConstantReward(env, float(reward))

    env = make_vec_env(ENV_ID, n_envs=1, seed=seed, wrapper_class=wrap)
    buffer = {"replay_buffer_class": PHIRLReplayBuffer} if fixed else {}
    model = SAC("MlpPolicy", env, seed=seed, **preset("pointlift").algo_kwargs("sac"), **buffer)
    if fixed:
        use_fixed_reward(model, Path(reward), dataset)
    curve = []
    for _ in range(timesteps // every):
        model.learn(every, reset_num_timesteps=False)
        envs = [gym.make(ENV_ID) for _ in range(20)]
        evaluation = evaluate_policy(model, envs, 20, seed + EVAL_SEED_OFFSET)
        curve.append(evaluation["success_rate"])
    final = evaluate_policy(model, gym.make(ENV_ID), episodes=50, seed=0)
    first = next((every * (i + 1) for i, s in enumerate(curve) if s >= 0.8), None)
    return {"seed": seed, "final_successes": final["success_count"], "curve": curve, "steps_to_80": first}


def main() -> None:
    """Run the seeds; write ``constant_reward``, ``env_reward`` or ``fixed_reward`` (``_no_termination``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--reward", default="-1", help="a constant, 'env' for the env's dense reward, or a run directory"
    )
    parser.add_argument("--eval-every", type=int, default=1000, help="env steps between evaluations")
    parser.add_argument("--dataset", type=Path, help="the run's demos, if its config names a file now gone")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--timesteps", type=int, default=30_000)
    parser.add_argument("--no-terminate", action="store_true", help="episodes run the whole horizon")
    parser.add_argument("--out", type=Path, default=Path("results/pointlift_control"))
    args = parser.parse_args()
    fixed = Path(args.reward).is_dir()
    if args.reward != "env" and not fixed:
        try:
            float(args.reward)
        except ValueError:
            parser.error(f"--reward: {args.reward!r} is not a number, 'env' or a run directory")
    terminate = not args.no_terminate
    runs = []
    for seed in (int(s) for s in args.seeds.split(",")):
        runs.append(run(args.reward, seed, args.timesteps, terminate, args.eval_every, args.dataset))
        print(json.dumps(runs[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"reward": args.reward, "terminate_on_success": terminate, "timesteps": args.timesteps}
    result["eval_every"] = args.eval_every
    result["sac"] = preset("pointlift").algo_kwargs("sac")
    result["runs"] = runs
    name = "fixed_reward" if fixed else "env_reward" if args.reward == "env" else "constant_reward"
    name += "" if terminate else "_no_termination"
    write_atomic(args.out / f"{name}.json", json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
