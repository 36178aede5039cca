"""A training run's learned reward along a demo, drawn beside the person's labels (``phirl label --run``).

Where the learned potential ``h`` or the reward's running sum disagrees with what a person sees is where
a label teaches the reward most, which is why the page shows them on the demo's timeline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from phirl_gym import RewardNet
from phirl_gym.data.robomimic import RobomimicDataset
from phirl_gym.errors import DatasetError
from phirl_gym.run_files import REWARD_FILE, read_run_config
from phirl_gym.wrappers import learned_reward, run_reward_kind


class RunCurves:
    """The learned reward of a run, evaluated along the demos of a dataset.

    Args:
        run_dir: A ``phirl train`` run directory (its ``config.json`` and ``reward.safetensors``).
        dataset: The dataset being labelled.

    Raises:
        ConfigError: ``run_dir`` is not a run, or its reward kind is unknown.
        ModelFileError: Its reward file is missing or unreadable.
        DatasetError: The dataset lacks an observation key the reward reads.
    """

    def __init__(self, run_dir: Path, dataset: RobomimicDataset) -> None:
        self.run_dir, self.dataset = run_dir, dataset
        self.kind = run_reward_kind(read_run_config(run_dir), run_dir)
        self.net = RewardNet.load(run_dir / REWARD_FILE)
        missing = [k for k in self.net.obs_keys if k not in dataset.obs_key_dims]
        if missing:
            raise DatasetError(
                f"{run_dir / REWARD_FILE}: obs_keys: {missing} are not in the labelled dataset"
            )

    def along(self, demo: str) -> dict[str, Any]:
        """``h`` at every state of ``demo`` and the running sum of the run's reward up to each state."""
        states = self.dataset.demo_states(demo, self.net.obs_keys)
        reward = learned_reward(
            self.net, self.kind, states[:-1], states[1:], np.zeros(len(states) - 1, np.float32)
        )
        cumulative = np.concatenate([[0.0], np.cumsum(reward, dtype=np.float64)])
        return {
            "run": str(self.run_dir),
            "reward": self.kind,
            "potential": [round(float(v), 4) for v in self.net.potential(states)],
            "cumulative_reward": [round(float(v), 4) for v in cumulative],
        }


__all__ = ["RunCurves"]
