"""``phirl train``: demonstrations plus progress annotations in, a learned reward and a policy out.

A run directory holds ``config.json`` (everything that defines the run), ``reward.safetensors`` (the
learned reward net), ``trainer.safetensors`` (full trainer state), ``policy.zip`` (SB3), ``metrics.csv``
(one row per PHIRL round) and ``checkpoint/`` (the latest checkpoint, for ``--resume``). Runs that select
their best policy (``select_every`` > 0) also write ``selection.csv`` (one row per evaluation); their
``policy.zip`` is the best policy and ``policy_last.zip`` the last.

Checkpoints are taken every ``checkpoint_every`` env steps at a rollout boundary and hold the trainer,
the policy with its optimisers, the replay buffer (SAC), the callback state, every RNG state and the
environments' simulator states, so a killed run resumes where the checkpoint left it; with the same
seed a resumed PointLift run ends with exactly the reward net of an uninterrupted one. A checkpoint is
written into a fresh folder and becomes current by an atomic rename of a pointer file.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import pickle
import random
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from phirl_gym._core import AnnotatedDemo, Trainer
from phirl_gym.callbacks import ExpertData, PHIRLCallback, PHIRLReplayBuffer
from phirl_gym.config import TrainerConfig, check_fields
from phirl_gym.data import atomic_path, load_annotations, read_robomimic, to_annotated_demos
from phirl_gym.data.annotate import DEFAULT_SEGMENTS, equal_boundaries
from phirl_gym.data.annotators import annotate_demo, default_annotators
from phirl_gym.data.operators import ENV_IDS
from phirl_gym.errors import ConfigError
from phirl_gym.evaluate import evaluate_policy
from phirl_gym.wrappers import PHIRLVecReward

CHECKPOINT_POINTER = "checkpoint.json"


@dataclass
class RunConfig:
    """Everything that defines a training run (stored as ``config.json``; a resume must match it)."""

    env: str = "pointlift"
    """``lift`` or ``pointlift``."""
    dataset: str = ""
    """robomimic HDF5 file of demonstrations."""
    annotations: str = ""
    """Progress annotations (project JSON file or the authors' folder); unused by AIRL."""
    method: str = "phirl"
    """``phirl`` or ``airl`` (the same run with every shaping weight 0)."""
    algo: str = "sac"
    """``sac`` or ``ppo``."""
    timesteps: int = 30_000
    """Env steps to train for."""
    seed: int = 0
    """Seeds the policy, the environments, the trainer and the callback."""
    n_envs: int = 1
    """Parallel environments (in one process)."""
    horizon: int | None = None
    """Episode length (default: the env's own, 300 for Lift, 50 for PointLift)."""
    filter_key: str | None = None
    """Use only the demos of this dataset mask."""
    trainer: dict[str, Any] = field(default_factory=dict)
    """TrainerConfig fields overriding the env's defaults."""
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the SB3 algorithm overriding the env's defaults."""
    update_every: int | None = None
    """SAC: env steps between PHIRL rounds (default per env, DEFAULT_RUN)."""
    policy_window: int | None = None
    """SAC: recent replay transitions a round's policy set is drawn from (recent, so that their actions
    are close to the current policy's; default per env)."""
    expert_in_replay: bool = True
    """SAC: put the demonstration transitions into the replay buffer too (as in DAC); their rewards are
    computed at sample time like every other transition."""
    normalize_reward: bool = True
    """PPO: divide relabelled rewards by their running std."""
    reward: str = "f"
    """Reward the policy is trained on: ``f`` (AIRL's) or ``g``."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: none)."""
    torch_threads: int = 1
    """Threads of torch (small policy nets run fastest single-threaded)."""
    select_every: int | None = None
    """Every this many env steps, evaluate the deterministic policy on ``select_episodes`` episodes of a
    separate env (fixed seed) and keep the best one as ``policy.zip`` (the last is ``policy_last.zip``), as
    the paper picks its best models; 0 keeps the last policy (default per env)."""
    select_episodes: int | None = None
    """Episodes of each selection evaluation (default per env)."""
    online_every: int | None = None
    """PHIRL's optional online step (Algorithm 1, line 10): every this many env steps the policy plays
    ``online_rollouts`` episodes in a separate env, simulated annotators label them from the env's oracle
    progress, and they join the annotated demos; 0: off (default per env; method phirl only)."""
    online_rollouts: int = 1
    """Episodes annotated at each online step."""

    def setting(self, name: str) -> Any:
        """A field's value, or the env's default (DEFAULT_RUN) when the field is None."""
        value = getattr(self, name)
        return DEFAULT_RUN[self.env][name] if value is None else value

    def trainer_config(self) -> TrainerConfig:
        """The trainer config: env defaults, then overrides, then AIRL's zero shaping weights."""
        config = TrainerConfig.from_dict({**DEFAULT_TRAINER[self.env], **self.trainer, "seed": self.seed})
        if self.method == "airl":
            config = dataclasses.replace(config, w_r=0.0, w_rr=0.0, w_phi=0.0, w_rank=0.0)
        return config

    def validate(self) -> None:
        """Raise ConfigError on unknown choices."""
        choices = {"env": ENV_IDS, "method": ("phirl", "airl"), "algo": ("sac", "ppo"), "reward": ("f", "g")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {sorted(allowed)}, got {getattr(self, name)!r}")
        if self.timesteps <= 0 or self.n_envs <= 0:
            raise ConfigError("timesteps and n_envs must be positive")
        lowest = {
            "update_every": 1,
            "policy_window": 1,
            "select_every": 0,
            "select_episodes": 1,
            "online_every": 0,
            "online_rollouts": 1,
        }
        for name, low in lowest.items():
            value = self.setting(name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        if not self.dataset:
            raise ConfigError("a dataset is required (--dataset)")
        if self.method == "phirl" and not self.annotations:
            raise ConfigError("method phirl needs progress annotations (--annotations)")
        if self.method == "airl" and self.online_every:
            raise ConfigError("online_every: the online step annotates for PHIRL's shaping; AIRL has none")
        self.trainer_config()

    def to_json(self) -> str:
        """Stable JSON text."""
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Build from a dict, refusing unknown fields."""
        check_fields(cls, data)
        return cls(**data)


#: Trainer defaults per env. PointLift's are tuned so that `phirl train --env pointlift` reaches >= 80%
#: success at 30k steps from 25 demos (tests/test_learning.py): eight discriminator steps and eight shaping
#: steps, both at lr 3e-4, every 50 env steps. The shaping alone makes g(s) peak half-way up the lift (g
#: follows progress *rate*), and a policy hovering there earns the most; the discriminator is what pushes
#: g down where the policy dwells and the demos do not, so the shaping must not outpace it. Measured (30k
#: steps, best-of-run policy, 50 episodes; six 25-demo PH dataset/seed pairs, four 60-demo MH pairs):
#: shaping lr 1e-3 gave PH 0.98, 0.92, 0.78, 0.92, 0.50, 0.74 (mean 0.81) and MH 0.00, 0.58, 0.02, 0.72
#: (mean 0.33); 3e-4 gives PH 0.98, 0.84, 0.88, 0.80, 0.92, 0.82 (mean 0.87) and MH 0.86, 0.44, 0.76,
#: 0.62 (mean 0.67); 1e-4 gave PH 0.64 and MH 0.72 on the two pairs tried. One discriminator step instead of
#: eight gave PH mean 0.83 and MH 0.00 (before fused Adam). The online step (RunConfig.online_every, off
#: here) is not a default: with lr 1e-3 it lifted MH (0, 0) to 0.84 but cost PH (0.20 and 0.06 on two pairs).
DEFAULT_TRAINER: dict[str, dict[str, Any]] = {
    "pointlift": {
        "hidden": (64, 64),
        "disc_lr": 3e-4,
        "shape_lr": 3e-4,
        "disc_batch_size": 256,
        "n_disc": 8,
        "n_shape": 8,
    },
    "lift": {
        "hidden": (256, 256),
        "disc_lr": 3e-4,
        "shape_lr": 1e-3,
        "disc_batch_size": 256,
        "n_disc": 1,
        "n_shape": 8,
    },
}
#: Loop defaults per env (RunConfig fields left at None). PointLift's training success rises and collapses
#: as the learned reward moves, so its runs evaluate the policy every 1000 steps (20 episodes in lockstep,
#: ~0.03 s) and keep the best: measured on seven PH datasets/seeds this lifted the mean success from 0.80
#: to 0.86.
DEFAULT_RUN: dict[str, dict[str, Any]] = {
    "pointlift": {
        "update_every": 50,
        "policy_window": 1000,
        "select_every": 1000,
        "select_episodes": 20,
        "online_every": 0,
    },
    "lift": {
        "update_every": 100,
        "policy_window": 5000,
        "select_every": 50_000,
        "select_episodes": 10,
        "online_every": 0,
    },
}
#: SB3 defaults per env and algorithm. SAC's actor and critic use torch's fused Adam (one kernel per step
#: instead of a few per tensor): ~10% faster PointLift SAC steps here (4.6 against 5.2 ms).
DEFAULT_ALGO: dict[tuple[str, str], dict[str, Any]] = {
    ("pointlift", "sac"): {
        "learning_starts": 1000,
        "policy_kwargs": {"net_arch": [64, 64], "optimizer_kwargs": {"fused": True}},
    },
    ("pointlift", "ppo"): {"n_steps": 1024, "batch_size": 256, "policy_kwargs": {"net_arch": [64, 64]}},
    ("lift", "sac"): {
        "learning_starts": 1000,
        "policy_kwargs": {"net_arch": [256, 256], "optimizer_kwargs": {"fused": True}},
    },
    ("lift", "ppo"): {"n_steps": 2048, "batch_size": 256, "policy_kwargs": {"net_arch": [256, 256]}},
}


def load_expert(config: RunConfig) -> tuple[ExpertData, Any, list[str]]:
    """Demonstration transitions, the dataset and its obs keys (the env's default keys)."""
    env = gym.make(ENV_IDS[config.env])
    obs_keys = list(env.unwrapped.obs_keys)
    env.close()
    dataset = read_robomimic(config.dataset, obs_keys=obs_keys, filter_key=config.filter_key)
    return ExpertData.from_dataset(dataset, obs_keys), dataset, obs_keys


def env_kwargs(config: RunConfig) -> dict[str, Any]:
    """Keyword arguments of the run's env (its horizon, when the config sets one)."""
    return {} if config.horizon is None else {"horizon": config.horizon}


def make_env(config: RunConfig) -> DummyVecEnv:
    """The vectorised training env (not yet wrapped with the learned reward)."""
    return make_vec_env(
        ENV_IDS[config.env], n_envs=config.n_envs, seed=config.seed, env_kwargs=env_kwargs(config)
    )


def make_model(config: RunConfig, env: PHIRLVecReward) -> BaseAlgorithm:
    """A fresh SB3 model with the env's defaults and the config's overrides."""
    kwargs = {**DEFAULT_ALGO[(config.env, config.algo)], **config.algo_kwargs}
    if config.algo == "sac":
        return SAC("MlpPolicy", env, seed=config.seed, replay_buffer_class=PHIRLReplayBuffer, **kwargs)
    return PPO("MlpPolicy", env, seed=config.seed, **kwargs)


def put_expert_in_replay(model: SAC, expert: ExpertData) -> int:
    """Write demonstration transitions at the start of SAC's replay buffer; returns the rows used."""
    buffer = model.replay_buffer
    n_envs = buffer.n_envs
    rows = min(len(expert) // n_envs, buffer.buffer_size // 2)
    n = rows * n_envs
    shape = (rows, n_envs)
    buffer.observations[:rows] = expert.obs[:n].reshape(*shape, -1)
    buffer.next_observations[:rows] = expert.next_obs[:n].reshape(*shape, -1)
    buffer.actions[:rows] = expert.actions[:n].reshape(*shape, -1)
    buffer.rewards[:rows] = 0.0
    buffer.dones[:rows] = expert.terminated[:n].reshape(shape)
    buffer.timeouts[:rows] = 0.0
    buffer.pos = rows
    return rows


# ------------------------------------------------------------------------------------ checkpoints


def _rng_states() -> dict[str, Any]:
    return {
        "numpy": np.random.get_state(),
        "python": random.getstate(),
        "torch": torch.get_rng_state().numpy().tolist(),
    }


def _set_rng_states(states: dict[str, Any]) -> None:
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    torch.set_rng_state(torch.tensor(states["torch"], dtype=torch.uint8))


def _env_snapshot(venv: DummyVecEnv) -> list[dict[str, Any]]:
    out = []
    for env in venv.envs:
        base = env.unwrapped
        out.append({"state": base.get_state(), "rng": base.np_random.bit_generator.state, "t": base._t})
    return out


def _restore_envs(venv: DummyVecEnv, snapshots: list[dict[str, Any]]) -> None:
    for env, snap in zip(venv.envs, snapshots, strict=True):
        base = env.unwrapped
        base.set_state(snap["state"])
        base.np_random.bit_generator.state = snap["rng"]
        base._t = snap["t"]


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def save_checkpoint(
    run_dir: Path,
    model: BaseAlgorithm,
    trainer: Trainer,
    callback: PHIRLCallback,
    stateful: dict[str, Any] | None = None,
) -> Path:
    """Write a complete checkpoint into a new folder, then point ``checkpoint.json`` at it.

    ``stateful`` maps names to further callbacks whose ``state()`` the checkpoint keeps.
    """
    steps = model.num_timesteps
    folder = run_dir / f"checkpoint-{steps}"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    trainer.save(folder / "trainer.safetensors")
    buffer = io.BytesIO()
    model.save(buffer)
    _write_bytes(folder / "policy.zip", buffer.getvalue())
    if isinstance(model, SAC):
        model.save_replay_buffer(folder / "replay_buffer.pkl")
    venv = callback.venv
    state = {
        "num_timesteps": steps,
        "rng": _rng_states(),
        "action_space_rng": model.action_space.np_random.bit_generator.state,
        "envs": _env_snapshot(venv.venv),
        "wrapper_last_obs": venv._last_obs,
        "callback": callback.state(),
        "expert_rows": callback.expert_rows,
        "callbacks": {name: cb.state() for name, cb in (stateful or {}).items()},
    }
    _write_bytes(folder / "state.pkl", pickle.dumps(state))
    pointer = run_dir / CHECKPOINT_POINTER
    previous = json.loads(pointer.read_text())["folder"] if pointer.exists() else None
    _write_bytes(pointer, json.dumps({"folder": folder.name, "num_timesteps": steps}).encode())
    if previous and previous != folder.name:
        shutil.rmtree(run_dir / previous, ignore_errors=True)
    return folder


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
        self,
        run_dir: Path,
        every: int,
        trainer: Trainer,
        phirl: PHIRLCallback,
        stateful: dict[str, Any],
    ) -> None:
        super().__init__(every)
        self.run_dir, self.trainer, self.phirl, self.stateful = run_dir, trainer, phirl, stateful

    def _run(self) -> None:
        save_checkpoint(self.run_dir, self.model, self.trainer, self.phirl, self.stateful)


class SelectBestCallback(_PeriodicCallback):
    """Keeps the policy with the best success rate (then env reward) under periodic evaluation.

    Evaluates every ``select_every`` env steps and once more at the end of training.
    """

    def __init__(self, config: RunConfig, run_dir: Path) -> None:
        super().__init__(config.setting("select_every"))
        self.config, self.run_dir = config, run_dir
        self.history: list[dict[str, float]] = []  # every evaluation, written to selection.csv
        self.episodes = config.setting("select_episodes")
        # PointLift envs are cheap: all episodes at once, one batched predict per step (robosuite: one env)
        n_envs = self.episodes if config.env == "pointlift" else 1
        self.envs = [gym.make(ENV_IDS[config.env], **env_kwargs(config)) for _ in range(n_envs)]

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
            _write_bytes(self.run_dir / "policy_best.zip", buffer.getvalue())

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

    def __init__(self, config: RunConfig, trainer: Trainer) -> None:
        super().__init__(config.setting("online_every"))
        self.trainer, self.rollouts = trainer, config.online_rollouts
        self.env = gym.make(ENV_IDS[config.env], **env_kwargs(config))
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


# ----------------------------------------------------------------------------------------- running


def write_metrics(path: Path, history: list[dict[str, float]]) -> None:
    """Write the per-round metrics as CSV (atomically)."""
    columns = sorted({k for row in history for k in row}, key=lambda k: (k != "timesteps", k))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(history)


def train(
    config: RunConfig,
    out: str | os.PathLike[str],
    resume: bool = False,
    progress: bool = True,
    report: Callable[[int, float | None], None] | None = None,
) -> Path:
    """Run (or resume) a training run and write its outputs under ``out``.

    Args:
        config: The run definition.
        out: Run directory.
        resume: Continue from the last checkpoint; the stored config must equal ``config``.
        progress: Show a progress bar.
        report: Called every 500 env steps with (env steps, recent training success rate or None), e.g.
            to show the progress of runs in other processes.

    Returns:
        The run directory.

    Raises:
        ConfigError: Invalid config, or resuming with a config that differs from the stored one.
    """
    config.validate()
    torch.set_num_threads(config.torch_threads)
    run_dir = Path(out)
    config_path = run_dir / "config.json"
    pointer = run_dir / CHECKPOINT_POINTER
    if resume:
        if not config_path.exists():
            raise ConfigError(f"{run_dir}: nothing to resume (no config.json)")
        stored = RunConfig.from_dict(json.loads(config_path.read_text()))
        if stored != config:
            diff = [
                f"{f.name}: stored {getattr(stored, f.name)!r}, given {getattr(config, f.name)!r}"
                for f in dataclasses.fields(RunConfig)
                if getattr(stored, f.name) != getattr(config, f.name)
            ]
            raise ConfigError(f"{run_dir}: refusing to resume with a different config ({'; '.join(diff)})")
    else:
        if pointer.exists():
            raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it or another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        _write_bytes(config_path, config.to_json().encode())

    expert, dataset, obs_keys = load_expert(config)
    trainer_config = config.trainer_config()
    venv = make_env(config)
    checkpoint = json.loads(pointer.read_text()) if resume and pointer.exists() else None

    if checkpoint is None:
        trainer = Trainer(expert.obs.shape[1], trainer_config, obs_keys)
    else:
        trainer = Trainer.load(run_dir / checkpoint["folder"] / "trainer.safetensors")
    if config.method == "phirl":
        trainer.add_annotated_demos(
            to_annotated_demos(load_annotations(config.annotations), dataset, obs_keys)
        )
    reward_env = PHIRLVecReward(venv, trainer, reward=config.reward)
    phirl = PHIRLCallback(
        trainer,
        expert,
        update_every=config.setting("update_every"),
        policy_window=config.setting("policy_window"),
        normalize_reward=config.normalize_reward,
        seed=config.seed,
    )

    if checkpoint is None:
        model = make_model(config, reward_env)
        phirl.expert_rows = (
            put_expert_in_replay(model, expert) if config.algo == "sac" and config.expert_in_replay else 0
        )
    else:
        folder = run_dir / checkpoint["folder"]
        algo_class = SAC if config.algo == "sac" else PPO
        model = algo_class.load(folder / "policy.zip", env=reward_env, force_reset=False)
        if isinstance(model, SAC):
            model.load_replay_buffer(folder / "replay_buffer.pkl")
        state = pickle.loads((folder / "state.pkl").read_bytes())
        reward_env.reset()  # gymnasium's order enforcement; the snapshot below overwrites its effects
        _restore_envs(venv, state["envs"])
        reward_env._last_obs = state["wrapper_last_obs"]
        phirl.load_state(state["callback"])
        phirl.expert_rows = state["expert_rows"]
        _set_rng_states(state["rng"])
        model.action_space.np_random.bit_generator.state = state["action_space_rng"]

    stateful: dict[str, Any] = {}
    select = SelectBestCallback(config, run_dir) if config.setting("select_every") > 0 else None
    if select is not None:
        stateful["select"] = select
    if config.method == "phirl" and config.setting("online_every") > 0:
        stateful["online"] = OnlineAnnotationCallback(config, trainer)
    if checkpoint is not None:
        for name, callback in stateful.items():
            callback.load_state(state["callbacks"][name])
    callbacks: list[BaseCallback] = [phirl, RichProgressCallback(config.timesteps, phirl, progress, report)]
    callbacks.extend(stateful.values())
    if config.checkpoint_every > 0:
        callbacks.append(CheckpointCallback(run_dir, config.checkpoint_every, trainer, phirl, stateful))
    remaining = config.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=checkpoint is None)

    trainer.reward_net().save(run_dir / "reward.safetensors")
    trainer.save(run_dir / "trainer.safetensors")
    buffer = io.BytesIO()
    model.save(buffer)
    if select is not None and (run_dir / "policy_best.zip").exists():
        _write_bytes(run_dir / "policy_last.zip", buffer.getvalue())
        os.replace(run_dir / "policy_best.zip", run_dir / "policy.zip")
    else:
        _write_bytes(run_dir / "policy.zip", buffer.getvalue())
    write_metrics(run_dir / "metrics.csv", phirl.history)
    if select is not None and select.history:
        write_metrics(run_dir / "selection.csv", select.history)
    venv.close()
    return run_dir
