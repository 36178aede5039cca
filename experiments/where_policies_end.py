"""Where a PointLift run's final deterministic policy ends its episodes: progress, gripper and block.

For each run folder (holding ``policy.zip``, SAC), plays whole 50-step episodes from fixed seeds and prints
the success rate, the medians of the oracle progress at steps 10 and 25 and at the end, and the end state
of every failed episode (its highest and last progress, the gripper's height and closed fraction). With the
run's ``reward.safetensors`` it adds the potential ``h`` at the last state (and ``h`` clipped to the
demonstrations' range, where the net has one); with ``--dataset`` also the highest ``h`` on any state of
those demonstrations (successful ones held to the horizon, as in training).

    python experiments/where_policies_end.py runs/S/mh/phirl/seed2 runs/S/mh/airl/seed2 --episodes 20 \
        --dataset runs/S/data/mh.hdf5
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC

from phirl_gym import RewardNet
from phirl_gym.envs import ENV_IDS
from phirl_gym.expert import load_demonstrations
from phirl_gym.run_files import REWARD_FILE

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
    "h_end",
    "clipped_h_end",
)


def episode_row(model: SAC, env: gym.Env, seed: int, net: RewardNet | None) -> tuple[float, ...]:
    """One whole episode of the deterministic policy as :data:`COLUMNS` (``h`` NaN without a net)."""
    obs, _ = env.reset(seed=seed)
    progress, success, done = [], False, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        progress.append(env.unwrapped.progress())
        success |= bool(info["is_success"])
        done = terminated or truncated
    state = env.unwrapped.get_state()  # gripper xyz, block xyz, closed fraction, grasped flag
    last = obs[None].astype(np.float32)
    h_end = (float(net.potential(last)[0]), float(net.clipped_potential(last)[0])) if net else (np.nan,) * 2
    return (
        float(success),
        max(progress),
        progress[9],
        progress[24],
        progress[-1],
        state[2],
        state[5],
        state[6],
        *h_end,
    )


def demos_max_h(net: RewardNet, dataset: Path) -> float:
    """The highest ``h`` over every state of the dataset's demonstrations, held to the horizon."""
    demos = load_demonstrations(ENV_IDS["pointlift"], dataset, hold_until=50)
    return float(np.max(net.potential(np.concatenate([demos.expert.obs, demos.expert.next_obs]))))


def main() -> None:
    """Print one summary line per run and the end of its failed episodes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run folders holding policy.zip")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per run")
    parser.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    parser.add_argument("--dataset", type=Path, help="the runs' demonstrations, for the highest h on them")
    args = parser.parse_args()
    env = gym.make(ENV_IDS["pointlift"])
    for run in args.runs:
        model = SAC.load(run / "policy.zip", device="cpu")
        net = RewardNet.load(run / REWARD_FILE) if (run / REWARD_FILE).exists() else None
        rows = np.array([episode_row(model, env, args.seed + i, net) for i in range(args.episodes)])
        median = dict(zip(COLUMNS, np.median(rows, axis=0), strict=True))
        potential = ""
        if net is not None:
            succeeded = rows[rows[:, 0] == 1]
            if len(succeeded):
                potential = f"; h at the end of successes {np.median(succeeded[:, 8]):.2f}"
            if args.dataset is not None:
                potential += f", highest h on the demos {demos_max_h(net, args.dataset):.2f}"
        print(
            f"{run}: success {rows[:, 0].mean():.2f}, median progress {median['progress_10']:.0f} at step "
            f"10, {median['progress_25']:.0f} at 25, {median['end_progress']:.0f} at the end; block at "
            f"{median['block_z']:.2f}{potential}"
        )
        for row in rows[rows[:, 0] == 0]:
            h = "" if net is None else f"; h {row[8]:.2f} (clipped {row[9]:.2f})"
            print(
                f"  failed: progress max {row[1]:.0f}, end {row[4]:.0f}; gripper at z {row[5]:.2f}, "
                f"closed {row[7]:.2f}{h}"
            )


if __name__ == "__main__":
    main()
