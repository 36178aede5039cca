"""SAC's gradient steps while subprocess envs step (``RunConfig.loop.overlap_updates``).

SB3's off-policy loop is serial: step the envs, then train. On Lift both take about as long (robosuite
~10 ms per step here, a SAC gradient step ~15 ms), so with the envs in their own processes the main
process waits for them, and they for it. :class:`TrainWhileStepping` sits under the reward wrapper and
runs work given to it (:class:`~phirl_gym.sac.DemoSAC`'s gradient steps, which SB3's schedule asked for
after the previous env step) between sending the actions (``step_async``) and receiving the step
(``step_wait``): the envs step on the other cores meanwhile. The updates see the replay buffer as SB3's
own schedule would: the transitions of the step being simulated are not in it yet.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


class TrainWhileStepping(VecEnvWrapper):
    """Runs the work given to it (:meth:`run_while_stepping`) while the wrapped envs step.

    Until then it only passes steps through.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.work: Callable[[], None] | None = None

    def run_while_stepping(self, work: Callable[[], None]) -> None:
        """Call ``work`` at every step, after the actions are sent and before the step is received."""
        self.work = work

    def reset(self) -> np.ndarray:
        """Reset every env."""
        return self.venv.reset()

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Run the work, then receive the envs' step."""
        if self.work is not None:
            self.work()
        return self.venv.step_wait()


__all__ = ["TrainWhileStepping"]
