"""Progress output of a training run: a rich progress bar, and/or a report hook for other processes."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from stable_baselines3.common.callbacks import BaseCallback

from phirl_gym.callbacks import PHIRLCallback


class RichProgressCallback(BaseCallback):
    """A rich progress bar with env steps/s and the current success rate, and/or a ``report`` hook."""

    def __init__(
        self,
        total: int,
        phirl: PHIRLCallback,
        enabled: bool = True,
        report: Callable[[int, float | None], None] | None = None,
    ) -> None:
        super().__init__()
        self.total, self.phirl, self.enabled, self.report = total, phirl, enabled, report
        self.bar: Progress | None = None

    def _success(self) -> float | None:
        return float(np.mean(self.phirl.successes)) if self.phirl.successes else None

    def _on_training_start(self) -> None:
        if not self.enabled:
            return
        self.bar = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} steps"),
            TextColumn("{task.fields[rate]:.0f} steps/s"),
            TextColumn("success {task.fields[success]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        self.bar.start()
        self.task = self.bar.add_task(
            "train", total=self.total, completed=self.num_timesteps, rate=0.0, success="-"
        )
        self.start, self.start_steps = time.perf_counter(), self.num_timesteps

    def _on_step(self) -> bool:
        if self.report is not None and self.n_calls % 500 == 0:
            self.report(self.num_timesteps, self._success())
        if self.bar is not None and self.n_calls % 50 == 0:
            rate = (self.num_timesteps - self.start_steps) / max(time.perf_counter() - self.start, 1e-9)
            success = self._success()
            label = "-" if success is None else f"{success:.0%}"
            self.bar.update(self.task, completed=self.num_timesteps, rate=rate, success=label)
        return True

    def _on_training_end(self) -> None:
        if self.report is not None:
            self.report(self.num_timesteps, self._success())
        if self.bar is not None:
            self.bar.update(self.task, completed=self.num_timesteps)
            self.bar.stop()
