"""A run's ``metrics.csv`` rows: the training episodes' success and reward, read off the recorded steps.

:class:`TrainingStatsCallback` reads the steps a :class:`~phirl_gym.wrappers.RecordingVecEnv` kept. On
its own (the SAC baselines on the env's reward, methods ``dense`` and ``sparse``) it writes a row every
``every`` env steps; the PHIRL callbacks extend it and write a row per round, with the round's metrics
(SAC's rounds are its rows, every ``every`` env steps).
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from phirl_gym.wrappers import RecordingVecEnv, StepRecord


class TrainingStatsCallback(BaseCallback):
    """Training success over the last 100 episodes and the reward means since the last row.

    Args:
        every: Env steps between rows (SAC's PHIRL rounds: between rounds, each a row); None: only when a
            subclass logs (PPO's rounds, one per rollout).
        verbose: SB3 verbosity.
    """

    #: The wrapper the model's env must be wrapped in.
    wrapper: type[RecordingVecEnv] = RecordingVecEnv

    def __init__(self, every: int | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.every = every
        self.history: list[dict[str, float]] = []
        """Every row so far (``metrics.csv``)."""
        self.successes: collections.deque[float] = collections.deque(maxlen=100)
        """Whether each of the last 100 training episodes succeeded at some step."""
        self._episode_success: np.ndarray | None = None
        self._last_row_step = 0

    def _init_callback(self) -> None:
        env = self.model.get_env()
        while env is not None and not isinstance(env, self.wrapper):
            env = getattr(env, "venv", None)
        if env is None:
            raise TypeError(f"the model's env must be wrapped in {self.wrapper.__name__}")
        self.venv = env

    def _on_step(self) -> bool:
        due = self.every is not None and self.num_timesteps - self._last_row_step >= self.every
        if due and self._ready():
            self._row()
            self._last_row_step = self.num_timesteps
        return True

    def _ready(self) -> bool:
        """Whether a due row can be written now (a subclass may wait for its data)."""
        return True

    def _row(self) -> None:
        """Write the due row: the training stats since the last one (a PHIRL round writes its own)."""
        self._log(self._bookkeeping(self.venv.pop_records()))

    def _bookkeeping(self, records: list[StepRecord]) -> dict[str, float]:
        """Episode success flags and reward means over these steps."""
        if not records:
            return {}
        if self._episode_success is None or len(self._episode_success) != len(records[0].dones):
            self._episode_success = np.zeros(len(records[0].dones), bool)
        for r in records:
            self._episode_success |= r.successes
            for i in np.flatnonzero(r.dones):
                self.successes.append(float(self._episode_success[i]))
                self._episode_success[i] = False
        return {
            "learned_reward_mean": float(np.mean([r.learned_reward.mean() for r in records])),
            "env_reward_mean": float(np.mean([r.env_reward.mean() for r in records])),
        }

    def _log(self, metrics: dict[str, float]) -> None:
        """Append a row (and record it in SB3's logger as ``phirl/<name>``)."""
        if self.successes:
            metrics["success_rate"] = float(np.mean(self.successes))
        metrics["timesteps"] = float(self.num_timesteps)
        for key, value in metrics.items():
            if key != "timesteps":
                self.logger.record(f"phirl/{key}", value)
        self.history.append(metrics)

    def state(self) -> dict[str, Any]:
        """Picklable state for checkpoints."""
        return {
            "successes": list(self.successes),
            "episode_success": None if self._episode_success is None else self._episode_success.tolist(),
            "history": self.history,
            "last_row_step": self._last_row_step,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.successes = collections.deque(state["successes"], maxlen=100)
        flags = state["episode_success"]
        self._episode_success = None if flags is None else np.array(flags, bool)
        self.history = list(state["history"])
        self._last_row_step = int(state.get("last_row_step", 0))


__all__ = ["TrainingStatsCallback"]
