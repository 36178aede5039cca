"""Progress output of a training run: a rich bar on a terminal, a status line every few percent elsewhere.

Without a terminal (a log file, a batch job, a pipe) a bar would print nothing useful, so the run prints
one plain line every ``STATUS_EVERY`` of its steps instead: steps, steps/s, the recent training success
and the last evaluation of the current policy. A ``report`` hook lets a parent process show runs in
workers.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Literal

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from stable_baselines3.common.callbacks import BaseCallback

from phirl_gym.training_stats import TrainingStatsCallback

#: Share of the run between two status lines (no terminal).
STATUS_EVERY = 0.05
Mode = Literal["auto", "bar", "lines", "off"]


class ProgressCallback(BaseCallback):
    """A progress bar (terminal) or status lines (no terminal), and/or a ``report`` hook.

    Args:
        total: Env steps of the whole run.
        stats: The run's training stats (their recent training success is shown).
        mode: ``auto`` (a bar on a terminal, lines otherwise), ``bar``, ``lines`` or ``off``.
        report: Called every 500 env steps with (env steps, recent training success or None).
        last_eval: Returns the latest evaluation of the current policy (a dict with ``timesteps`` and
            ``success_rate``), or None.
    """

    def __init__(
        self,
        total: int,
        stats: TrainingStatsCallback,
        mode: Mode = "auto",
        report: Callable[[int, float | None], None] | None = None,
        last_eval: Callable[[], dict[str, float] | None] | None = None,
    ) -> None:
        super().__init__()
        if mode == "auto":
            mode = "bar" if Console().is_terminal else "lines"
        self.total, self.stats, self.mode, self.report, self.last_eval = total, stats, mode, report, last_eval
        self.bar: Progress | None = None

    def _success(self) -> float | None:
        return float(np.mean(self.stats.successes)) if self.stats.successes else None

    def _rate(self) -> float:
        return (self.num_timesteps - self.start_steps) / max(time.perf_counter() - self.start, 1e-9)

    def _on_training_start(self) -> None:
        self.start, self.start_steps = time.perf_counter(), self.num_timesteps
        self.next_line = self.num_timesteps + STATUS_EVERY * self.total
        if self.mode != "bar":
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

    def status_line(self) -> str:
        """``train 1500/30000 (5%) 812 steps/s, training success 40%, eval 0.45 at 1000``."""
        success = self._success()
        parts = [
            f"train {self.num_timesteps}/{self.total} ({self.num_timesteps / self.total:.0%})",
            f"{self._rate():.0f} steps/s",
            "training success " + ("-" if success is None else f"{success:.0%}"),
        ]
        last = self.last_eval() if self.last_eval is not None else None
        if last is not None:
            parts.append(f"eval {last['success_rate']:.2f} at {int(last['timesteps'])}")
        return ", ".join(parts)

    def _on_step(self) -> bool:
        if self.report is not None and self.n_calls % 500 == 0:
            self.report(self.num_timesteps, self._success())
        if self.mode == "lines" and self.num_timesteps >= self.next_line:
            self.next_line += STATUS_EVERY * self.total
            print(self.status_line(), file=sys.stdout, flush=True)
        if self.bar is not None and self.n_calls % 50 == 0:
            success = self._success()
            label = "-" if success is None else f"{success:.0%}"
            self.bar.update(self.task, completed=self.num_timesteps, rate=self._rate(), success=label)
        return True

    def _on_training_end(self) -> None:
        if self.report is not None:
            self.report(self.num_timesteps, self._success())
        if self.mode == "lines":
            print(self.status_line(), file=sys.stdout, flush=True)
        if self.bar is not None:
            self.bar.update(self.task, completed=self.num_timesteps)
            self.bar.stop()


__all__ = ["STATUS_EVERY", "ProgressCallback"]
