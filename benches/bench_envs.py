"""Steps per second of phirl_gym/PointLift-v0 and phirl_gym/Lift-v0, random actions, one process.

Each env is measured bare (``env.unwrapped``) and through ``gymnasium.make`` (with gymnasium's passive
checker and order-enforcing wrappers), resets included at each truncation; median of ``--repeats`` runs.
robosuite Lift is measured for far fewer steps (it runs at ~100 steps/s per core).

Usage: python benches/bench_envs.py [--json] [--repeats N] [--pointlift-steps N] [--lift-steps N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym
import numpy as np

import phirl_gym  # noqa: F401  (registers the environments)


def steps_per_second(env: gym.Env, n_steps: int, seed: int) -> float:
    actions = (
        np.random.default_rng(seed).uniform(-1, 1, (n_steps, *env.action_space.shape)).astype(np.float32)
    )
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def measure(env_id: str, n_steps: int, repeats: int, **kwargs: object) -> dict[str, float]:
    env = gym.make(env_id, **kwargs)
    result = {}
    for label, target in (("bare", env.unwrapped), ("gymnasium.make", env)):
        steps_per_second(target, min(n_steps, 200), seed=0)  # warm-up (numba, caches)
        runs = [steps_per_second(target, n_steps, seed=r) for r in range(repeats)]
        result[label] = statistics.median(runs)
    env.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pointlift-steps", type=int, default=100_000)
    parser.add_argument("--lift-steps", type=int, default=600)
    args = parser.parse_args()
    results = {
        "phirl_gym/PointLift-v0": measure("phirl_gym/PointLift-v0", args.pointlift_steps, args.repeats),
        "phirl_gym/Lift-v0": measure("phirl_gym/Lift-v0", args.lift_steps, args.repeats, horizon=300),
    }
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"{'env':<26}{'bare steps/s':>16}{'gymnasium.make steps/s':>26}")
    for env_id, result in results.items():
        print(f"{env_id:<26}{result['bare']:>16,.0f}{result['gymnasium.make']:>26,.0f}")


if __name__ == "__main__":
    main()
