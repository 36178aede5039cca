"""SAC's gradient steps while subprocess envs step (``RunConfig.overlap_updates``).

SB3's off-policy loop is serial: step the envs, then train. On Lift both take about as long (robosuite
~10 ms per step here, a SAC gradient step ~15 ms), so with the envs in their own processes the main
process waits for them, and they for it. :class:`TrainWhileStepping` sits under the reward wrapper and
runs the gradient steps between sending the actions (``step_async``) and receiving the step
(``step_wait``): the envs step on the other cores meanwhile. The model is built with ``gradient_steps``
0 so that SB3 does not train again after the step. The updates see the replay buffer one joint step
behind SB3's own schedule: the transitions of the step being simulated are not in it yet.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


class TrainWhileStepping(VecEnvWrapper):
    """Runs the attached model's gradient steps while the wrapped envs step.

    Until :meth:`attach` it only passes steps through.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.model: OffPolicyAlgorithm | None = None
        self.train_freq = self.gradient_steps = 1
        self._steps = 0

    def attach(self, model: OffPolicyAlgorithm, train_freq: int, gradient_steps: int) -> None:
        """Train ``model`` ``gradient_steps`` steps during every ``train_freq``-th joint env step.

        Its own schedule must do nothing (``gradient_steps`` 0), or it would train twice.

        Raises:
            ValueError: The model trains on its own.
        """
        if model.gradient_steps != 0:
            raise ValueError("TrainWhileStepping: build the model with gradient_steps=0")
        self.model, self.train_freq, self.gradient_steps = model, train_freq, gradient_steps

    def reset(self) -> np.ndarray:
        """Reset every env."""
        return self.venv.reset()

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Train (when due, as SB3 would: past ``learning_starts``), then receive the envs' step."""
        model = self.model
        self._steps += 1
        due = model is not None and self._steps % self.train_freq == 0
        if due and model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
            model.train(gradient_steps=self.gradient_steps, batch_size=model.batch_size)
        return self.venv.step_wait()


__all__ = ["TrainWhileStepping"]
