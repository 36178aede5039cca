"""``phirl train``: demonstrations plus progress annotations in, a learned reward and a policy out.

A run directory holds ``config.json`` (the resolved :class:`~phirl_gym.settings.RunConfig`: every
setting the run used), ``reward.safetensors`` (the learned reward net), ``trainer.safetensors`` (full
trainer state), ``policy.zip`` (the final SB3 policy; for SAC also ``actor.safetensors``, its actor
alone, which ``phirl evaluate`` plays without ``policy.zip``), ``eval_curve.csv`` (the current policy
evaluated every ``eval_every`` steps, a row appended as each is measured), ``policy_best.zip`` (the best of
those evaluations, for reference), ``metrics.csv`` (one row per PHIRL round, rewritten at each
evaluation) and the latest checkpoint (:mod:`phirl_gym.checkpoints`, for ``--resume``). With the same seed
a resumed PointLift run ends with exactly the reward net of an uninterrupted one.

Labelled policy rollouts (``online_demos``: ``phirl rollouts``, then labels) join the trainer as online
demos whenever a run is built, fresh or resumed: the checkpoint does not hold them, ``config.json`` does.
"""

from __future__ import annotations

import functools
import io
import os
import time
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
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from phirl_gym import bc
from phirl_gym.algorithm import PHIRL, EnvReward
from phirl_gym.checkpoints import Checkpoint, Stateful, has_checkpoint, load_checkpoint
from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError
from phirl_gym.evaluate import evaluate_policy, save_actor
from phirl_gym.expert import load_demonstrations
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.periodic import (
    EVAL_SEED_OFFSET,
    CheckpointCallback,
    EvalCurveCallback,
    make_eval_env,
    write_csv,
)
from phirl_gym.progress import Mode, ProgressCallback
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.run_demos import cloned_demos
from phirl_gym.run_files import ACTOR_FILE, CLONE_FILE, CONFIG_FILE, REWARD_FILE, read_run_config
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import ENV_REWARD_METHODS, RunConfig
from phirl_gym.training_stats import TrainingStatsCallback
from phirl_gym.wrappers import EndAtSuccess, RecordingVecEnv


@dataclass
class Run:
    """The live pieces of a training run."""

    config: RunConfig
    trainer: Any
    """The PHIRL trainer; None for the SAC baselines on the env's reward."""
    env: RecordingVecEnv
    model: BaseAlgorithm
    rounds: TrainingStatsCallback
    """The PHIRL rounds (or, on the env's reward, the training stats): ``metrics.csv``'s rows."""
    evals: EvalCurveCallback
    stateful: dict[str, Stateful]
    """The callbacks a checkpoint keeps, by name (``phirl``, ``eval``, ``online``)."""


def resolve(config: RunConfig) -> RunConfig:
    """The resolved config (:meth:`RunConfig.resolved`), with the horizon read off the env when unset."""
    resolved = config.resolved()
    if resolved.episodes.horizon is None:
        env = gym.make(config.env_id)
        resolved = resolved.replace(horizon=int(env.unwrapped.horizon))
        env.close()
    return resolved


def _training_env(env_id: str, **kwargs: Any) -> gym.Env:
    """One training env (a module-level function, so that a subprocess env can unpickle it)."""
    return gym.make(env_id, **kwargs)


def make_env(config: RunConfig) -> VecEnv:
    """The vectorised training env (not yet wrapped with the learned reward).

    With ``subproc_envs`` each env steps in its own process.
    """
    return make_vec_env(
        functools.partial(_training_env, config.env_id),
        n_envs=config.loop.n_envs,
        seed=config.seed,
        env_kwargs=config.training_env_kwargs(),
        wrapper_class=EndAtSuccess if config.episodes.terminate_on_success else None,
        vec_env_cls=SubprocVecEnv if config.loop.subproc_envs else DummyVecEnv,
    )


def make_model(config: RunConfig, env: RecordingVecEnv) -> BaseAlgorithm:
    """A fresh SB3 model with the resolved config's algorithm settings."""
    if config.algo == "sac":
        train_freq, gradient_steps = config.sac_schedule()
        return DemoSAC(
            "MlpPolicy",
            env,
            seed=config.seed,
            replay_buffer_class=PHIRLReplayBuffer,
            replay_buffer_kwargs={
                "demo_fraction": config.demos.batch_fraction,
                "reward_kind": env.reward_kind,  # what the env pays; None: the env's own, stored
                "keep_terminal_potential": env.keep_terminal_potential,
            },
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            actor_hold=config.demos.critic_warmup_steps,
            **config.algo_kwargs,
        )
    return PPO("MlpPolicy", env, seed=config.seed, **config.algo_kwargs)


def _open_run_dir(run_dir: Path, config: RunConfig, resume: bool) -> tuple[RunConfig, bool]:
    """Write ``config.json`` for a new run; for a resume, check the stored config equals ``config``.

    A resume may add labelled rollouts: its ``online_demos`` are the stored pairs followed by the given
    ones not among them; every other field must equal the stored one.

    Returns:
        The config to run, and whether ``config.json`` must be rewritten with it (a resume added pairs).
    """
    config_path = run_dir / CONFIG_FILE
    if not resume:
        if has_checkpoint(run_dir):
            raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it or another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(config_path, config.to_json())
        return config, False
    if not config_path.exists():
        raise ConfigError(f"{run_dir}: nothing to resume (no {CONFIG_FILE})")
    stored = resolve(RunConfig.from_stored(read_run_config(run_dir)))
    diff = [
        f"{name}: stored {old!r}, given {new!r}"
        for name, (old, new) in stored.differences(config, ignore={"online_demos"}).items()
    ]
    if diff:
        raise ConfigError(f"{run_dir}: refusing to resume with a different config ({'; '.join(diff)})")
    added = [pair for pair in config.online.demos if pair not in stored.online.demos]
    return stored.replace(online_demos=stored.online.demos + added), bool(added)


def _build(config: RunConfig, run_dir: Path, checkpoint: Checkpoint | None) -> Run:
    """The reward side, env, model and callbacks of a run: fresh, or as the checkpoint left them."""
    side: PHIRL | EnvReward
    if config.method in ENV_REWARD_METHODS:  # plain SAC runs: no discriminator
        side = EnvReward.build(config, run_dir, fresh=checkpoint is None)
    else:
        side = PHIRL.build(config, run_dir, None if checkpoint is None else checkpoint.trainer_path)
    overlap = TrainWhileStepping(make_env(config)) if config.loop.overlap_updates else None
    env = side.reward_env(make_env(config) if overlap is None else overlap)
    rounds = side.rounds()
    evals = EvalCurveCallback(
        config, run_dir, on_eval=lambda: write_csv(run_dir / "metrics.csv", rounds.history)
    )
    stateful: dict[str, Stateful] = {"phirl": rounds, "eval": evals}
    if (online := side.online_step()) is not None:
        stateful["online"] = online
    if checkpoint is None:
        model = make_model(config, env)
    else:
        model = checkpoint.load_model(DemoSAC if config.algo == "sac" else PPO, env)
    if (term := side.prepare(model, fresh=checkpoint is None)) is not None:
        stateful["bc"] = term
    if checkpoint is None and isinstance(model, SAC) and config.demos.bc_steps > 0:
        save_actor(model, run_dir / CLONE_FILE)  # the clone, to evaluate as the final policy is
    if checkpoint is not None:
        checkpoint.restore(model, env, stateful)
    return Run(config, side.trainer, env, model, rounds, evals, stateful)


def _learn(
    run: Run, run_dir: Path, progress: Mode, report: Callable[[int, float | None], None] | None
) -> None:
    config = run.config
    callbacks = [part for part in run.stateful.values() if isinstance(part, BaseCallback)]
    # after the evaluations, so that the last status line shows the final one
    callbacks.append(ProgressCallback(config.timesteps, run.rounds, progress, report, lambda: run.evals.last))
    if config.loop.checkpoint_every > 0:
        callbacks.append(
            CheckpointCallback(run_dir, config.loop.checkpoint_every, run.trainer, run.env, run.stateful)
        )
    remaining = config.timesteps - run.model.num_timesteps
    if remaining > 0:
        fresh = run.model.num_timesteps == 0
        run.model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=fresh)


def _write_outputs(run: Run, run_dir: Path) -> None:
    if run.trainer is not None:  # the SAC baselines on the env's reward learn none
        run.trainer.reward_net().save(run_dir / REWARD_FILE)
        run.trainer.save(run_dir / "trainer.safetensors")
    _save_policy(run.model, run_dir)
    write_csv(run_dir / "metrics.csv", run.rounds.history)


def _save_policy(model: BaseAlgorithm, run_dir: Path) -> None:
    """The final ``policy.zip`` and, for SAC, its actor alone (``actor.safetensors``)."""
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomic(run_dir / "policy.zip", buffer.getvalue())
    if isinstance(model, SAC):
        save_actor(model, run_dir / ACTOR_FILE)


def _train_bc(config: RunConfig, run_dir: Path) -> None:
    """The BC baseline: clone the demos into a fresh SAC actor, evaluate it once, save it as the policy.

    ``bc_demos`` chooses the demos as for any SAC run's clone: a ranked clone keeps those PHIRL's run of
    the seed would keep, ranked by the same warmed-up reward.
    """
    demos = load_demonstrations(config.env_id, config.data.dataset, None, config.data.filter_key)
    cloned = cloned_demos(config, run_dir, demos, None, fresh=True)
    env = make_eval_env(config)
    model = DemoSAC("MlpPolicy", env, seed=config.seed, **config.algo_kwargs)
    start = time.perf_counter()
    bc.clone(model, cloned, config.demos.bc_steps, seed=config.seed, std=config.demos.bc_std)
    result = evaluate_policy(model, env, config.eval.episodes, seed=config.seed + EVAL_SEED_OFFSET)
    env.close()
    row = {
        "timesteps": 0,
        "success_rate": result["success_rate"],
        "success_at_end_rate": result["success_at_end_rate"],
        "env_reward_mean": result["env_reward_mean"],
        "seconds": round(time.perf_counter() - start, 1),
    }
    write_csv(run_dir / EvalCurveCallback.FILE, [row], EvalCurveCallback.COLUMNS)
    _save_policy(model, run_dir)


def train(
    config: RunConfig,
    out: str | os.PathLike[str],
    resume: bool = False,
    progress: bool | Mode = True,
    report: Callable[[int, float | None], None] | None = None,
) -> Path:
    """Run (or resume) a training run and write its outputs under ``out``.

    Args:
        config: The run definition (defaults are resolved here and stored in ``config.json``).
        out: Run directory.
        resume: Continue from the last checkpoint; the stored config must equal ``config``, except that
            ``config.online.demos`` may add labelled rollouts (``config.json`` then lists them too).
        progress: ``True``/``"auto"``: a progress bar on a terminal, a status line every 5% otherwise;
            ``"bar"``, ``"lines"``, or ``False``/``"off"`` for nothing.
        report: Called every 500 env steps with (env steps, recent training success rate or None), e.g.
            to show the progress of runs in other processes.

    Returns:
        The run directory.

    Raises:
        ConfigError: Invalid config, or resuming with a config that differs from the stored one.
        DatasetError: A dataset (the demos' or an ``online_demos`` one) is unreadable or does not fit.
        AnnotationError: Annotations are unreadable or do not fit their dataset.
    """
    config.validate()
    config = resolve(config)
    torch.set_num_threads(config.loop.torch_threads)
    run_dir = Path(out)
    config, added_online_demos = _open_run_dir(run_dir, config, resume)
    if config.method == "bc":
        _train_bc(config, run_dir)
        return run_dir
    run = _build(config, run_dir, load_checkpoint(run_dir) if resume else None)
    if added_online_demos:  # once they have loaded: a later plain --resume keeps them
        write_atomic(run_dir / CONFIG_FILE, config.to_json())
    try:
        mode: Mode = "auto" if progress is True else "off" if progress is False else progress
        _learn(run, run_dir, mode, report)
        _write_outputs(run, run_dir)
    finally:
        run.env.close()
    return run_dir


__all__ = ["Run", "RunConfig", "make_env", "make_model", "resolve", "train"]
