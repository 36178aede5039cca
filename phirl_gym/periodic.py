"""The periodic callbacks of a training run: checkpoints, best-policy selection, PHIRL's online step.

Each fires at the first rollout boundary after every ``every`` env steps, counted from the model's own
step count (so a resumed run does not fire again at once). They read a resolved
:class:`~phirl_gym.settings.RunConfig`.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from phirl_gym._core import AnnotatedDemo
from phirl_gym.checkpoints import Stateful, save_checkpoint
from phirl_gym.data import write_atomic
from phirl_gym.data.annotate import DEFAULT_SEGMENTS, equal_boundaries
from phirl_gym.data.annotators import annotate_demo, default_annotators
from phirl_gym.envs import ENV_IDS
from phirl_gym.evaluate import evaluate_policy
from phirl_gym.settings import RunConfig
from phirl_gym.wrappers import PHIRLVecReward


def make_eval_env(config: RunConfig) -> gym.Env:
    """A single env of the run's kind and horizon, separate from the training envs."""
    return gym.make(ENV_IDS[config.env], **config.env_kwargs())


class _PeriodicCallback(BaseCallback):
    """Calls :meth:`_run` at the first rollout boundary after every ``every`` env steps (resume-safe)."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every
        self.next_at = every

    def _init_callback(self) -> None:
        # the model's count: a resumed run's callbacks see its steps only from their first on_step
        self.next_at = (self.model.num_timesteps // self.every + 1) * self.every

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self.next_at:
            self.next_at = (self.num_timesteps // self.every + 1) * self.every
            self._run()

    def _run(self) -> None:
        raise NotImplementedError

    def _on_step(self) -> bool:
        return True


class CheckpointCallback(_PeriodicCallback):
    """Saves a checkpoint at the first rollout boundary after every ``every`` env steps."""

    def __init__(
        self, run_dir: Path, every: int, trainer: Any, env: PHIRLVecReward, callbacks: dict[str, Stateful]
    ) -> None:
        super().__init__(every)
        self.run_dir, self.trainer, self.env, self.callbacks = run_dir, trainer, env, callbacks

    def _run(self) -> None:
        save_checkpoint(self.run_dir, self.model, self.trainer, self.env, self.callbacks)


class SelectBestCallback(_PeriodicCallback):
    """Keeps the policy with the best success rate (then env reward) under periodic evaluation.

    Evaluates every ``select_every`` env steps and once more at the end of training.
    """

    def __init__(self, config: RunConfig, run_dir: Path) -> None:
        super().__init__(config.select_every)
        self.config, self.run_dir = config, run_dir
        self.history: list[dict[str, float]] = []  # every evaluation, written to selection.csv
        self.episodes = config.select_episodes
        # PointLift envs are cheap: all episodes at once, one batched predict per step (robosuite: one env)
        n_envs = self.episodes if config.env == "pointlift" else 1
        self.envs = [make_eval_env(config) for _ in range(n_envs)]

    def _run(self) -> None:
        result = evaluate_policy(self.model, self.envs, self.episodes, seed=self.config.seed + 10_000)
        self.logger.record("phirl/select_success_rate", result["success_rate"])
        best = max(map(self._score, self.history), default=None)
        self.history.append(
            {
                "timesteps": self.model.num_timesteps,
                "success_rate": result["success_rate"],
                "env_reward_mean": result["env_reward_mean"],
            }
        )
        if best is None or self._score(self.history[-1]) > best:
            buffer = io.BytesIO()
            self.model.save(buffer)
            write_atomic(self.run_dir / "policy_best.zip", buffer.getvalue())

    @staticmethod
    def _score(evaluation: dict[str, float]) -> tuple[float, float]:
        return evaluation["success_rate"], evaluation["env_reward_mean"]

    def state(self) -> Any:
        """Every evaluation so far (for checkpoints; the best is the highest score among them)."""
        return self.history

    def load_state(self, state: Any) -> None:
        """Restore :meth:`state`."""
        self.history = list(state)

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] < self.num_timesteps:
            self._run()  # the final policy competes too
        for env in self.envs:
            env.close()


class OnlineAnnotationCallback(_PeriodicCallback):
    """PHIRL's optional online step: annotate the policy's own rollouts and add them to the annotated demos.

    Every ``online_every`` env steps the current policy (sampling, as in training) plays ``online_rollouts``
    episodes in a separate env; the simulated annotators of ``phirl annotate`` label their equal-segment
    boundaries from the env's oracle progress, and the rollouts join the trainer's annotated demos (as
    online demos: they fill at most half of each shaping step's demos). Later shaping steps then see the
    policy's own failures, e.g. segments spent holding the block without lifting it earn no progress, and a
    failed rollout must earn less than the successful demos (eq. 8).
    """

    def __init__(self, config: RunConfig, trainer: Any) -> None:
        super().__init__(config.online_every)
        self.trainer, self.rollouts = trainer, config.online_rollouts
        self.env = make_eval_env(config)
        self.annotators = default_annotators(seed=config.seed + 20_000)
        self.rng = np.random.default_rng(config.seed + 20_000)
        self.demos: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def _run(self) -> None:
        new = [self._annotated_rollout() for _ in range(self.rollouts)]
        self._add(new)
        self.logger.record("phirl/online_demos", len(self.demos))
        self.logger.record("phirl/online_final_progress", float(np.mean([d[2][-1] for d in new])))

    def _add(self, demos: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        self.trainer.add_annotated_demos([AnnotatedDemo(*d) for d in demos], online=True)
        self.demos.extend(demos)

    def _annotated_rollout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states, boundaries, mean label) of one episode of the current policy."""
        obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)))
        states, oracle = [obs], [self.env.unwrapped.progress()]
        done = False
        while not done:
            action, _ = self.model.predict(obs, deterministic=False)
            obs, _, terminated, truncated, _ = self.env.step(action)
            states.append(obs)
            oracle.append(self.env.unwrapped.progress())
            done = terminated or truncated
        boundaries = equal_boundaries(len(states) - 1, DEFAULT_SEGMENTS)
        labels = annotate_demo(np.asarray(oracle)[boundaries], self.annotators)
        return np.asarray(states, np.float32), boundaries, np.mean(list(labels.values()), axis=0)

    def state(self) -> dict[str, Any]:
        """The rollouts added so far and the generators (for checkpoints)."""
        return {"demos": self.demos, "annotators": self.annotators, "rng": self.rng.bit_generator.state}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`, adding its rollouts to the trainer again."""
        self.annotators = state["annotators"]
        self.rng.bit_generator.state = state["rng"]
        self._add(state["demos"])

    def _on_training_end(self) -> None:
        self.env.close()
