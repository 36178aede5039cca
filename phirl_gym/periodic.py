"""The periodic callbacks of a training run: checkpoints, the learning curve, PHIRL's online step.

Each fires at the first rollout boundary after every ``every`` env steps, counted from the model's own
step count (so a resumed run does not fire again at once). They read a resolved
:class:`~phirl_gym.settings.RunConfig`.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from phirl_gym._core import AnnotatedDemo
from phirl_gym.checkpoints import Stateful, save_checkpoint
from phirl_gym.data import atomic_path, write_atomic
from phirl_gym.data.annotate import DEFAULT_SEGMENTS, equal_boundaries
from phirl_gym.data.annotators import annotate_demo, default_annotators
from phirl_gym.evaluate import evaluate_policy
from phirl_gym.settings import RunConfig
from phirl_gym.wrappers import RecordingVecEnv

#: The learning curve's episodes are seeded with the run's seed plus this (apart from training's).
EVAL_SEED_OFFSET = 10_000


def make_eval_env(config: RunConfig) -> gym.Env:
    """A single env of the run's kind and horizon, separate from the training envs."""
    return gym.make(config.env_id, **config.env_kwargs())


class _PeriodicCallback(BaseCallback):
    """Calls :meth:`_run` at the first rollout boundary after every ``every`` env steps (resume-safe)."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every
        """Env steps between calls; 0: never."""
        self.next_at: int | None = every or None

    def _init_callback(self) -> None:
        # the model's count: a resumed run's callbacks see its steps only from their first on_step
        self.next_at = (self.model.num_timesteps // self.every + 1) * self.every if self.every > 0 else None

    def _on_rollout_start(self) -> None:
        if self.next_at is not None and self.num_timesteps >= self.next_at:
            self.next_at = (self.num_timesteps // self.every + 1) * self.every
            self._run()

    def _run(self) -> None:
        raise NotImplementedError

    def _on_step(self) -> bool:
        return True


class CheckpointCallback(_PeriodicCallback):
    """Saves a checkpoint at the first rollout boundary after every ``every`` env steps."""

    def __init__(
        self, run_dir: Path, every: int, trainer: Any, env: RecordingVecEnv, callbacks: dict[str, Stateful]
    ) -> None:
        super().__init__(every)
        self.run_dir, self.trainer, self.env, self.callbacks = run_dir, trainer, env, callbacks

    def _run(self) -> None:
        save_checkpoint(self.run_dir, self.model, self.trainer, self.env, self.callbacks)


class EvalCurveCallback(_PeriodicCallback):
    """The learning curve: the current deterministic policy evaluated every ``eval_every`` env steps.

    The first evaluation is at step 0, of the policy training starts from (a clone, with ``bc_steps``).
    Each evaluation plays ``eval_episodes`` episodes of a separate env from a fixed seed (``seed + 10000``)
    and is appended to ``eval_curve.csv`` at once, so a run can be watched from another terminal; the last
    one is taken at the end of training. The best policy so far is kept as ``policy_best.zip``
    (best-of-run, for reference: the run's result is its final ``policy.zip``). ``on_eval`` is called
    after each evaluation (the loop rewrites ``metrics.csv`` there).
    """

    FILE = "eval_curve.csv"
    COLUMNS = ("timesteps", "success_rate", "success_at_end_rate", "env_reward_mean", "seconds")
    """``success_rate``: success at any step of an episode; ``success_at_end_rate``: at its last step;
    ``seconds``: wall time since training started (across resumes)."""

    def __init__(self, config: RunConfig, run_dir: Path, on_eval: Callable[[], None] | None = None) -> None:
        super().__init__(config.eval.every)
        self.config, self.run_dir, self.on_eval = config, run_dir, on_eval
        self.history: list[dict[str, float]] = []
        self.episodes = config.eval.episodes
        # PointLift envs are cheap: all episodes at once, one batched predict per step (robosuite: one env)
        n_envs = self.episodes if config.env == "pointlift" else 1
        self.envs = [make_eval_env(config) for _ in range(n_envs)]
        self._start = time.perf_counter()

    @property
    def last(self) -> dict[str, float] | None:
        """The latest evaluation."""
        return self.history[-1] if self.history else None

    def _run(self) -> None:
        seed = self.config.seed + EVAL_SEED_OFFSET
        result = evaluate_policy(self.model, self.envs, self.episodes, seed=seed)
        self.logger.record("phirl/eval_success_rate", result["success_rate"])
        best = max(map(self._score, self.history), default=None)
        row = {
            "timesteps": self.model.num_timesteps,
            "success_rate": result["success_rate"],
            "success_at_end_rate": result["success_at_end_rate"],
            "env_reward_mean": result["env_reward_mean"],
            "seconds": round(time.perf_counter() - self._start, 1),
        }
        self.history.append(row)
        self._append(row)
        if best is None or self._score(row) > best:
            buffer = io.BytesIO()
            self.model.save(buffer)
            write_atomic(self.run_dir / "policy_best.zip", buffer.getvalue())
        if self.on_eval is not None:
            self.on_eval()

    def _append(self, row: dict[str, float]) -> None:
        path = self.run_dir / self.FILE
        new = not path.exists() or len(self.history) == 1
        with open(path, "w" if new else "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)

    @staticmethod
    def _score(evaluation: dict[str, float]) -> tuple[float, float]:
        return evaluation["success_rate"], evaluation["env_reward_mean"]

    def state(self) -> Any:
        """Every evaluation so far (for checkpoints; the best is the highest score among them)."""
        return self.history

    def load_state(self, state: Any) -> None:
        """Restore :meth:`state`, and ``eval_curve.csv`` as it was at the checkpoint."""
        self.history = list(state)
        if self.history:
            write_csv(self.run_dir / self.FILE, self.history, self.COLUMNS)
            self._start = time.perf_counter() - self.history[-1]["seconds"]

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0 and not self.history:
            self._run()  # the curve starts with the policy training starts from (on Lift: the clone)

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] < self.num_timesteps:
            self._run()  # the final policy is always evaluated
        for env in self.envs:
            env.close()


def write_csv(path: Path, rows: list[dict[str, float]], columns: Sequence[str] | None = None) -> None:
    """Write rows as CSV atomically; default columns: every key any row has, ``timesteps`` first."""
    if columns is None:
        columns = sorted({k for row in rows for k in row}, key=lambda k: (k != "timesteps", k))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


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
        super().__init__(config.online.every)
        self.trainer, self.rollouts = trainer, config.online.rollouts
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
