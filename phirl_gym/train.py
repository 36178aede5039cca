"""``phirl train``: demonstrations plus progress annotations in, a learned reward and a policy out.

A run directory holds ``config.json`` (the resolved :class:`~phirl_gym.settings.RunConfig`: every
setting the run used), ``reward.safetensors`` (the learned reward net), ``trainer.safetensors`` (full
trainer state), ``policy.zip`` (SB3), ``metrics.csv`` (one row per PHIRL round) and the latest
checkpoint (:mod:`phirl_gym.checkpoints`, for ``--resume``). Runs that select their best policy
(``select_every`` > 0) also write ``selection.csv`` (one row per evaluation); their ``policy.zip`` is the
best policy and ``policy_last.zip`` the last. With the same seed a resumed PointLift run ends with exactly
the reward net of an uninterrupted one.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from phirl_gym import Trainer
from phirl_gym.callbacks import PHIRLCallback, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.checkpoints import Checkpoint, Stateful, has_checkpoint, load_checkpoint
from phirl_gym.data import atomic_path, write_atomic
from phirl_gym.envs import ENV_IDS
from phirl_gym.errors import ConfigError
from phirl_gym.expert import ExpertData, load_demonstrations
from phirl_gym.periodic import CheckpointCallback, OnlineAnnotationCallback, SelectBestCallback
from phirl_gym.progress import RichProgressCallback
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.settings import RunConfig
from phirl_gym.wrappers import PHIRLVecReward

CONFIG_FILE = "config.json"


@dataclass
class Run:
    """The live pieces of a training run."""

    config: RunConfig
    trainer: Any
    env: PHIRLVecReward
    model: BaseAlgorithm
    phirl: PHIRLCallback
    periodic: dict[str, Stateful]
    """Stateful periodic callbacks by name (``select``, ``online``)."""


def resolve(config: RunConfig) -> RunConfig:
    """The resolved config (:meth:`RunConfig.resolved`), with the horizon read off the env when unset."""
    resolved = config.resolved()
    if resolved.horizon is None:
        env = gym.make(ENV_IDS[config.env])
        resolved = dataclasses.replace(resolved, horizon=int(env.unwrapped.horizon))
        env.close()
    return resolved


def make_env(config: RunConfig) -> VecEnv:
    """The vectorised training env (not yet wrapped with the learned reward)."""
    return make_vec_env(
        ENV_IDS[config.env], n_envs=config.n_envs, seed=config.seed, env_kwargs=config.env_kwargs()
    )


def make_model(config: RunConfig, env: PHIRLVecReward) -> BaseAlgorithm:
    """A fresh SB3 model with the resolved config's algorithm settings."""
    if config.algo == "sac":
        return SAC(
            "MlpPolicy", env, seed=config.seed, replay_buffer_class=PHIRLReplayBuffer, **config.algo_kwargs
        )
    return PPO("MlpPolicy", env, seed=config.seed, **config.algo_kwargs)


def make_phirl_callback(config: RunConfig, trainer: Any, expert: ExpertData) -> PHIRLCallback:
    """The PHIRL callback of the run's algorithm."""
    if config.algo == "sac":
        return SACPHIRLCallback(
            trainer,
            expert,
            update_every=config.update_every,
            policy_window=config.policy_window,
            seed=config.seed,
        )
    return PPOPHIRLCallback(trainer, expert, normalize_reward=config.normalize_reward, seed=config.seed)


def _open_run_dir(run_dir: Path, config: RunConfig, resume: bool) -> None:
    """Write ``config.json`` for a new run; for a resume, check the stored config equals ``config``."""
    config_path = run_dir / CONFIG_FILE
    if not resume:
        if has_checkpoint(run_dir):
            raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it or another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(config_path, config.to_json())
        return
    if not config_path.exists():
        raise ConfigError(f"{run_dir}: nothing to resume (no {CONFIG_FILE})")
    stored = resolve(RunConfig.from_dict(json.loads(config_path.read_text())))
    diff = [
        f"{f.name}: stored {getattr(stored, f.name)!r}, given {getattr(config, f.name)!r}"
        for f in dataclasses.fields(RunConfig)
        if getattr(stored, f.name) != getattr(config, f.name)
    ]
    if diff:
        raise ConfigError(f"{run_dir}: refusing to resume with a different config ({'; '.join(diff)})")


def _build(config: RunConfig, run_dir: Path, checkpoint: Checkpoint | None) -> Run:
    """Trainer, env, model and callbacks of a run: fresh, or as the checkpoint left them."""
    annotations = config.annotations if config.method == "phirl" else None
    demos = load_demonstrations(ENV_IDS[config.env], config.dataset, annotations, config.filter_key)
    expert = demos.expert
    if checkpoint is None:
        trainer = Trainer(demos.obs_dim, config.trainer_config(), demos.obs_keys)
    else:
        trainer = Trainer.load(checkpoint.trainer_path)
    trainer.add_annotated_demos(demos.annotated)
    env = PHIRLVecReward(make_env(config), trainer, reward=config.reward)
    phirl = make_phirl_callback(config, trainer, expert)
    periodic: dict[str, Stateful] = {}
    if config.select_every > 0:
        periodic["select"] = SelectBestCallback(config, run_dir)
    if config.method == "phirl" and config.online_every > 0:
        periodic["online"] = OnlineAnnotationCallback(config, trainer)
    if checkpoint is None:
        model = make_model(config, env)
        if config.algo == "sac" and config.expert_in_replay:
            model.replay_buffer.add_expert(expert)
    else:
        model = checkpoint.load_model(SAC if config.algo == "sac" else PPO, env)
        checkpoint.restore(model, env, {"phirl": phirl, **periodic})
    return Run(config, trainer, env, model, phirl, periodic)


def _learn(
    run: Run, run_dir: Path, progress: bool, report: Callable[[int, float | None], None] | None
) -> None:
    config = run.config
    callbacks: list[BaseCallback] = [
        run.phirl,
        RichProgressCallback(config.timesteps, run.phirl, progress, report),
    ]
    callbacks.extend(run.periodic.values())  # type: ignore[arg-type]
    if config.checkpoint_every > 0:
        stateful = {"phirl": run.phirl, **run.periodic}
        callbacks.append(CheckpointCallback(run_dir, config.checkpoint_every, run.trainer, run.env, stateful))
    remaining = config.timesteps - run.model.num_timesteps
    if remaining > 0:
        fresh = run.model.num_timesteps == 0
        run.model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=fresh)


def _write_outputs(run: Run, run_dir: Path) -> None:
    run.trainer.reward_net().save(run_dir / "reward.safetensors")
    run.trainer.save(run_dir / "trainer.safetensors")
    buffer = io.BytesIO()
    run.model.save(buffer)
    select = run.periodic.get("select")
    if select is not None and (run_dir / "policy_best.zip").exists():
        write_atomic(run_dir / "policy_last.zip", buffer.getvalue())
        os.replace(run_dir / "policy_best.zip", run_dir / "policy.zip")
    else:
        write_atomic(run_dir / "policy.zip", buffer.getvalue())
    write_metrics(run_dir / "metrics.csv", run.phirl.history)
    if isinstance(select, SelectBestCallback) and select.history:
        write_metrics(run_dir / "selection.csv", select.history)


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
        config: The run definition (defaults are resolved here and stored in ``config.json``).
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
    config = resolve(config)
    torch.set_num_threads(config.torch_threads)
    run_dir = Path(out)
    _open_run_dir(run_dir, config, resume)
    run = _build(config, run_dir, load_checkpoint(run_dir) if resume else None)
    try:
        _learn(run, run_dir, progress, report)
        _write_outputs(run, run_dir)
    finally:
        run.env.close()
    return run_dir


__all__ = ["Run", "RunConfig", "make_env", "make_model", "resolve", "train", "write_metrics"]
