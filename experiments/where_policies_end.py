"""Where a PointLift run's final deterministic policy ends its episodes: progress, gripper and block.

For each run folder (holding ``policy.zip``, SAC), plays whole 50-step episodes from fixed seeds and prints
the success rate, the medians of the oracle progress at steps 10 and 25 and at the end, and the end state
of every failed episode (its highest and last progress, the gripper's height and closed fraction).

    python experiments/where_policies_end.py runs/S/mh/phirl/seed2 runs/S/mh/airl/seed2 --episodes 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC

from phirl_gym.envs import ENV_IDS

#: Columns of one episode's row.
COLUMNS = (
    "success",
    "max_progress",
    "progress_10",
    "progress_25",
    "end_progress",
    "gripper_z",
    "block_z",
    "closed",
)


def episode_row(model: SAC, env: gym.Env, seed: int) -> tuple[float, ...]:
    """One whole episode of the deterministic policy, summarised as :data:`COLUMNS`."""
    obs, _ = env.reset(seed=seed)
    progress, success, done = [], False, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        progress.append(env.unwrapped.progress())
        success |= bool(info["is_success"])
        done = terminated or truncated
    state = env.unwrapped.get_state()  # gripper xyz, block xyz, closed fraction, grasped flag
    return (
        float(success),
        max(progress),
        progress[9],
        progress[24],
        progress[-1],
        state[2],
        state[5],
        state[6],
    )


def main() -> None:
    """Print one summary line per run and the end of its failed episodes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run folders holding policy.zip")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per run")
    parser.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    args = parser.parse_args()
    env = gym.make(ENV_IDS["pointlift"])
    for run in args.runs:
        model = SAC.load(run / "policy.zip", device="cpu")
        rows = np.array([episode_row(model, env, args.seed + i) for i in range(args.episodes)])
        median = dict(zip(COLUMNS, np.median(rows, axis=0), strict=True))
        print(
            f"{run}: success {rows[:, 0].mean():.2f}, median progress {median['progress_10']:.0f} at step "
            f"10, {median['progress_25']:.0f} at 25, {median['end_progress']:.0f} at the end; block at "
            f"{median['block_z']:.2f}"
        )
        for row in rows[rows[:, 0] == 0]:
            print(
                f"  failed: progress max {row[1]:.0f}, end {row[4]:.0f}; gripper at z {row[5]:.2f}, "
                f"closed {row[7]:.2f}"
            )


if __name__ == "__main__":
    main()
