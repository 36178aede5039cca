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

import dataclasses
import functools
import io
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from phirl_gym import Trainer, bc
from phirl_gym._core import AnnotatedDemo
from phirl_gym.callbacks import PHIRLCallback, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.checkpoints import Checkpoint, Stateful, has_checkpoint, load_checkpoint
from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError, DatasetError
from phirl_gym.evaluate import evaluate_policy, save_actor
from phirl_gym.expert import Demonstrations, ExpertData, load_demonstrations
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.periodic import (
    EVAL_SEED_OFFSET,
    CheckpointCallback,
    EvalCurveCallback,
    OnlineAnnotationCallback,
    make_eval_env,
    write_csv,
)
from phirl_gym.progress import Mode, ProgressCallback
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.run_files import ACTOR_FILE, BC_DEMOS_FILE, CONFIG_FILE, REWARD_FILE, read_run_config
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import ENV_REWARD_METHODS, RunConfig
from phirl_gym.wrappers import ACTION_KEY, EndAtSuccess, PHIRLVecReward, reward_inputs


@dataclass
class Run:
    """The live pieces of a training run."""

    config: RunConfig
    trainer: Any
    env: PHIRLVecReward
    model: BaseAlgorithm
    phirl: PHIRLCallback
    evals: EvalCurveCallback
    stateful: dict[str, Stateful]
    """The callbacks a checkpoint keeps, by name (``phirl``, ``eval``, ``online``)."""


def resolve(config: RunConfig) -> RunConfig:
    """The resolved config (:meth:`RunConfig.resolved`), with the horizon read off the env when unset."""
    resolved = config.resolved()
    if resolved.horizon is None:
        env = gym.make(config.env_id)
        resolved = dataclasses.replace(resolved, horizon=int(env.unwrapped.horizon))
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
        n_envs=config.n_envs,
        seed=config.seed,
        env_kwargs=config.training_env_kwargs(),
        wrapper_class=EndAtSuccess if config.terminate_on_success else None,
        vec_env_cls=SubprocVecEnv if config.subproc_envs else DummyVecEnv,
    )


def make_model(config: RunConfig, env: PHIRLVecReward) -> BaseAlgorithm:
    """A fresh SB3 model with the resolved config's algorithm settings."""
    if config.algo == "sac":
        train_freq, gradient_steps = config.sac_schedule()
        return DemoSAC(
            "MlpPolicy",
            env,
            seed=config.seed,
            replay_buffer_class=PHIRLReplayBuffer,
            replay_buffer_kwargs={
                "demo_fraction": config.demo_batch_fraction,
                "reward_kind": config.reward,
                "keep_terminal_potential": config.keep_terminal_potential,
            },
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            actor_hold=config.critic_warmup_steps,
            **config.algo_kwargs,
        )
    return PPO("MlpPolicy", env, seed=config.seed, **config.algo_kwargs)


def make_phirl_callback(config: RunConfig, trainer: Any, expert: ExpertData) -> PHIRLCallback:
    """The PHIRL callback of the run's algorithm."""
    shared = {
        "log_pi": config.disc_log_pi,
        "log_pi_floor": config.disc_log_pi_floor,
        "seed": config.seed,
        "reward_rate": config.policy_reward_rate,
    }
    if config.algo == "sac":
        return SACPHIRLCallback(
            trainer, expert, update_every=config.update_every, policy_window=config.policy_window, **shared
        )
    return PPOPHIRLCallback(trainer, expert, normalize_reward=config.normalize_reward, **shared)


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
    added = [pair for pair in config.online_demos if pair not in stored.online_demos]
    return dataclasses.replace(stored, online_demos=stored.online_demos + added), bool(added)


def _online_demos(config: RunConfig, demos: Demonstrations, **load: Any) -> list[AnnotatedDemo]:
    """The annotated demos of the run's labelled rollouts (``online_demos``), read like its demos.

    Raises:
        DatasetError: A rollout file is unreadable, lacks one of the run's obs keys, or its observations
            are not as wide as the run's demos' (naming the file).
        AnnotationError: Its annotations are unreadable or do not fit it.
    """
    annotated: list[AnnotatedDemo] = []
    for dataset, labels in config.online_demos:
        rollouts = load_demonstrations(config.env_id, dataset, labels, **load)
        if rollouts.obs_dim != demos.obs_dim:
            raise DatasetError(
                f"{dataset}: obs: {rollouts.obs_dim} values per step over {', '.join(rollouts.obs_keys)}; "
                f"the run's demos have {demos.obs_dim}"
            )
        annotated.extend(rollouts.annotated)
    return annotated


def _check_recorded_rewards(demos: Demonstrations) -> None:
    """Method dense puts the demos' recorded rewards beside the env's: they must be the same reward.

    Raises:
        DatasetError: The dataset was recorded with robosuite's sparse reward (robomimic's own files).
    """
    kwargs = demos.dataset.env_args.get("env_kwargs", {})
    if kwargs.get("reward_shaping") is False:
        raise DatasetError(
            f"{demos.dataset.path}: env_args.env_kwargs.reward_shaping is false: its rewards are robosuite's "
            "sparse one, not the dense reward method dense trains on"
        )


def _success_rewards(demos: Demonstrations) -> np.ndarray:
    """The demos' recorded rewards as the sparse success reward, ``reward_scale`` where the task is done.

    Both envs pay ``reward_scale`` at success and at most ``1.25 / 2.25`` of it otherwise, shaped or not,
    so a recorded reward of ``reward_scale`` marks the steps that were a success.
    """
    scale = float(demos.dataset.env_args.get("env_kwargs", {}).get("reward_scale", 1.0))
    rewards = np.asarray(demos.expert.rewards, np.float32)
    return np.where(rewards >= scale * (1 - 1e-4), scale, 0.0).astype(np.float32)


def _new_trainer(config: RunConfig, demos: Demonstrations) -> Trainer:
    """The run's fresh trainer: its net reads the states, or for GAIL each state followed by the action."""
    expert, keys = demos.expert, list(demos.obs_keys)
    if config.method != "gail":
        trainer = Trainer(demos.obs_dim, config.trainer_config(), keys)
        trainer.set_demo_range(np.concatenate([expert.obs, expert.next_obs]))
        return trainer
    trainer = Trainer(demos.obs_dim + expert.actions.shape[1], config.trainer_config(), [*keys, ACTION_KEY])
    inputs = [reward_inputs(trainer, x, expert.actions) for x in (expert.obs, expert.next_obs)]
    trainer.set_demo_range(np.concatenate(inputs))
    return trainer


def _build(config: RunConfig, run_dir: Path, checkpoint: Checkpoint | None) -> Run:
    """Trainer, env, model and callbacks of a run: fresh, or as the checkpoint left them."""
    annotations = config.annotations if config.method == "phirl" else None
    load = {
        "terminal_at_success": config.terminate_on_success and not config.keep_terminal_potential,
        "hold_until": config.horizon if config.hold_success else 0,
    }
    demos = load_demonstrations(config.env_id, config.dataset, annotations, config.filter_key, **load)
    online = _online_demos(config, demos, **load)
    if config.method == "dense":
        _check_recorded_rewards(demos)
    if config.method == "sparse":
        demos.expert.rewards = _success_rewards(demos)
    trainer = _new_trainer(config, demos) if checkpoint is None else Trainer.load(checkpoint.trainer_path)
    if config.reward == "f_neg_top":
        trainer.set_level_anchors(*demos.level_anchors())
    trainer.add_annotated_demos(demos.annotated)
    if online:
        trainer.add_annotated_demos(online, online=True)
    if checkpoint is None and config.shape_warmup > 0 and config.method == "phirl":  # others: for a ranking
        trainer.warm_up(config.shape_warmup)
    cloned = _cloned_demos(config, run_dir, demos, trainer, checkpoint is None, load)
    keep = config.keep_terminal_potential
    overlap = TrainWhileStepping(make_env(config)) if config.overlap_updates else None
    venv = make_env(config) if overlap is None else overlap
    env = PHIRLVecReward(venv, trainer, reward=config.reward, keep_terminal_potential=keep)
    phirl = make_phirl_callback(config, trainer, demos.expert)
    evals = EvalCurveCallback(
        config, run_dir, on_eval=lambda: write_csv(run_dir / "metrics.csv", phirl.history)
    )
    stateful: dict[str, Stateful] = {"phirl": phirl, "eval": evals}
    if config.method == "phirl" and config.online_every > 0:
        stateful["online"] = OnlineAnnotationCallback(config, trainer)
    if checkpoint is None:
        model = make_model(config, env)
        if config.algo == "sac" and config.expert_in_replay:
            model.replay_buffer.add_expert(demos.expert)
        if config.bc_steps > 0:
            bc.clone(model, cloned, config.bc_steps, seed=config.seed)  # type: ignore[arg-type]
    else:
        model = checkpoint.load_model(DemoSAC if config.algo == "sac" else PPO, env)
    if isinstance(model, DemoSAC) and config.bc_weight > 0:
        term = bc.BCTerm(model, cloned, config.bc_weight, config.bc_q_filter, seed=config.seed)
        model.use_bc_term(term)
        stateful["bc"] = term
    if checkpoint is not None:
        checkpoint.restore(model, env, stateful)
    return Run(config, trainer, env, model, phirl, evals, stateful)


def _cloned_demos(
    config: RunConfig,
    run_dir: Path,
    demos: Demonstrations,
    trainer: Trainer | None,
    fresh: bool,
    load: dict[str, Any],
) -> ExpertData:
    """The transitions BC clones and keeps: every demo's, or those ``bc_demos`` chooses.

    A fresh run chooses them (a ranked clone with PHIRL's warmed-up reward: the run's own ``trainer``
    for PHIRL, one warmed up for it alone otherwise) and writes the choice to ``bc_demos.json``; a
    resumed one reads it back from there, since its trainer has moved on since.
    """
    if config.bc_demos == "all":
        return demos.expert
    path = run_dir / BC_DEMOS_FILE
    if fresh:
        ranking = _demo_ranking(config, demos, trainer)
        count = len(ranking)
        if config.bc_demos != "successful":  # a share of every demo, from the top of the ranking
            count = min(count, max(1, round(config.bc_keep * len(demos.dataset.demos))))
        kept = [name for name, _ in ranking[:count]]
        scores = [{"demo": name, "score": score} for name, score in ranking]
        record = {"bc_demos": config.bc_demos, "kept": kept, "ranking": scores}
        write_atomic(path, json.dumps(record, indent=2))
    else:
        kept = _read_kept(path, demos)
    names = set(kept)
    subset = dataclasses.replace(demos.dataset, demos=[d for d in demos.dataset.demos if d.name in names])
    return ExpertData.from_dataset(subset, demos.obs_keys, **load)


def _demo_ranking(
    config: RunConfig, demos: Demonstrations, trainer: Trainer | None
) -> list[tuple[str, float]]:
    """The demos ``bc_demos`` may clone, best first, with their scores (progress per step, or length)."""
    if config.bc_demos in ("successful", "shortest"):
        return bc.successful_demos(demos.dataset, shortest_first=config.bc_demos == "shortest")
    if config.method != "phirl" or trainer is None:
        trainer = _ranking_trainer(config)
    return bc.rank_demos(demos, trainer)


def _ranking_trainer(config: RunConfig) -> Trainer:
    """A PHIRL reward warmed up on the annotated demos only to rank them: a ranked clone for any method."""
    demos = load_demonstrations(config.env_id, config.dataset, config.annotations, config.filter_key)
    trainer = Trainer(demos.obs_dim, config.ranking_trainer_config(), demos.obs_keys)
    trainer.add_annotated_demos(demos.annotated)
    trainer.warm_up(config.shape_warmup)
    return trainer


def _read_kept(path: Path, demos: Demonstrations) -> list[str]:
    """The ``kept`` demo names of a run's ``bc_demos.json``, each a demo of the run's dataset.

    Raises:
        ConfigError: The file is missing or unreadable, or ``kept`` is not a non-empty list of its demos.
    """
    try:
        kept = json.loads(path.read_text()).get("kept")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as err:
        message = f"{path}: unreadable, so the resumed run cannot tell which demos to clone ({err})"
        raise ConfigError(message) from None
    known = set(demos.dataset.names)
    if not isinstance(kept, list) or not kept or not all(isinstance(n, str) and n in known for n in kept):
        raise ConfigError(f"{path}: kept must be a non-empty list of demo names of {demos.dataset.path}")
    return kept


def _learn(
    run: Run, run_dir: Path, progress: Mode, report: Callable[[int, float | None], None] | None
) -> None:
    config = run.config
    callbacks = [part for part in run.stateful.values() if isinstance(part, BaseCallback)]
    # after the evaluations, so that the last status line shows the final one
    callbacks.append(ProgressCallback(config.timesteps, run.phirl, progress, report, lambda: run.evals.last))
    if config.checkpoint_every > 0:
        callbacks.append(
            CheckpointCallback(run_dir, config.checkpoint_every, run.trainer, run.env, run.stateful)
        )
    remaining = config.timesteps - run.model.num_timesteps
    if remaining > 0:
        fresh = run.model.num_timesteps == 0
        run.model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=fresh)


def _write_outputs(run: Run, run_dir: Path) -> None:
    if run.config.method not in ENV_REWARD_METHODS:  # their SAC trains no reward: an untrained net is none
        run.trainer.reward_net().save(run_dir / REWARD_FILE)
        run.trainer.save(run_dir / "trainer.safetensors")
    _save_policy(run.model, run_dir)
    write_csv(run_dir / "metrics.csv", run.phirl.history)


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
    demos = load_demonstrations(config.env_id, config.dataset, None, config.filter_key)
    cloned = _cloned_demos(config, run_dir, demos, None, fresh=True, load={})
    env = make_eval_env(config)
    model = SAC("MlpPolicy", env, seed=config.seed, **config.algo_kwargs)
    start = time.perf_counter()
    bc.clone(model, cloned, config.bc_steps, seed=config.seed)
    result = evaluate_policy(model, env, config.eval_episodes, seed=config.seed + EVAL_SEED_OFFSET)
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
            ``config.online_demos`` may add labelled rollouts (``config.json`` then lists them too).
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
    torch.set_num_threads(config.torch_threads)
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
