"""A run's reward side: PHIRL's learned reward, or the env's own for the SAC baselines.

As imitation's adversarial trainers own their discriminator and demonstrations, :class:`PHIRL` owns a
run's learned reward: it reads the demonstrations (and the labelled rollouts of ``online_demos``), builds
or restores the trainer, warms it up on the annotated demos, chooses the demos BC clones (``bc_demos``,
ranked by the warmed-up reward for a ranked clone), and hands SB3 what it needs: the env paying the
learned reward (:meth:`PHIRL.reward_env`), the callback that runs the rounds (:meth:`PHIRL.rounds`), the
online step (:meth:`PHIRL.online_step`), and the demos in the model's buffer, clone and BC term
(:meth:`PHIRL.prepare`). AIRL and GAIL are the same object with their own trainer settings.

:class:`EnvReward` is the plain run of methods ``dense`` and ``sparse``: the same demo use
(:mod:`phirl_gym.run_demos`), the env's own reward, no trainer and no rounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from phirl_gym import Trainer, bc
from phirl_gym._core import AnnotatedDemo
from phirl_gym.callbacks import PHIRLCallback, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.errors import DatasetError
from phirl_gym.expert import Demonstrations, ExpertData, load_demonstrations
from phirl_gym.periodic import OnlineAnnotationCallback
from phirl_gym.run_demos import cloned_demos, demo_load_kwargs, load_run_demos, prepare_model
from phirl_gym.settings import RunConfig
from phirl_gym.training_stats import TrainingStatsCallback
from phirl_gym.wrappers import ACTION_KEY, PHIRLVecReward, RecordingVecEnv, reward_inputs


@dataclass
class _DemoSide:
    """What every SAC method's side holds: its config, its demonstrations and the ones BC clones."""

    config: RunConfig
    demos: Demonstrations
    cloned: ExpertData
    """The demonstration transitions BC clones and keeps (``bc_demos``)."""

    def prepare(self, model: BaseAlgorithm, fresh: bool) -> bc.BCTerm | None:
        """Demos in a fresh model's buffer and its clone; for SAC the BC term (returned, to checkpoint)."""
        return prepare_model(self.config, self.demos, self.cloned, model, fresh)


@dataclass
class PHIRL(_DemoSide):
    """A run's learned reward: its config, demonstrations, the demos BC clones, and its trainer.

    Build one with :meth:`build`.
    """

    trainer: Trainer

    @classmethod
    def build(cls, config: RunConfig, run_dir: Path, saved_trainer: Path | None = None) -> PHIRL:
        """Read the demos, build the trainer (or load ``saved_trainer``) and choose the cloned demos.

        A fresh trainer is warmed up on the annotated demos (PHIRL's ``shape_warmup``); a restored one
        has been already, and the cloned demos are then read back from ``bc_demos.json``.

        Raises:
            DatasetError: A dataset is unreadable or does not fit the run.
            AnnotationError: The annotations are unreadable or do not fit their dataset.
            ConfigError: A resumed run's ``bc_demos.json`` is missing or unreadable.
        """
        demos = load_run_demos(config, config.data.annotations if config.method == "phirl" else None)
        online = _online_demos(config, demos, **demo_load_kwargs(config))
        fresh = saved_trainer is None
        trainer = _new_trainer(config, demos) if saved_trainer is None else Trainer.load(saved_trainer)
        if config.reward.kind == "f_neg_top":
            trainer.set_level_anchors(*demos.level_anchors())
        trainer.add_annotated_demos(demos.annotated)
        if online:
            trainer.add_annotated_demos(online, online=True)
        if fresh and config.demos.shape_warmup > 0 and config.method == "phirl":  # others: for a ranking
            trainer.warm_up(config.demos.shape_warmup)
        return cls(config, demos, cloned_demos(config, run_dir, demos, trainer, fresh), trainer)

    def reward_env(self, venv: VecEnv) -> PHIRLVecReward:
        """``venv`` paying the run's reward (``RunConfig.reward.kind``) of the live trainer."""
        keep = self.config.reward.keep_terminal_potential
        return PHIRLVecReward(
            venv, self.trainer, reward=self.config.reward.kind, keep_terminal_potential=keep
        )

    def rounds(self) -> PHIRLCallback:
        """The callback that runs the trainer's rounds inside the run's SB3 algorithm."""
        return round_callback(self.config, self.trainer, self.demos.expert)

    def online_step(self) -> OnlineAnnotationCallback | None:
        """PHIRL's online step (``online_every``), or None where it is off."""
        if self.config.method == "phirl" and self.config.online.every > 0:
            return OnlineAnnotationCallback(self.config, self.trainer)
        return None


@dataclass
class EnvReward(_DemoSide):
    """The SAC baselines' side (methods ``dense`` and ``sparse``): the env's own reward, the demos' use.

    No trainer and no rounds: the env records its steps for ``metrics.csv``, and SAC samples the
    rewards its buffer stored (the demos' recorded ones; for ``sparse`` their success reward).
    """

    trainer: None = None

    @classmethod
    def build(cls, config: RunConfig, run_dir: Path, fresh: bool = True) -> EnvReward:
        """Read the demos and choose the cloned ones (a resumed run reads them from ``bc_demos.json``).

        Raises:
            DatasetError: The dataset is unreadable or does not fit the run.
            ConfigError: A resumed run's ``bc_demos.json`` is missing or unreadable.
        """
        demos = load_run_demos(config, None)
        return cls(config, demos, cloned_demos(config, run_dir, demos, None, fresh))

    def reward_env(self, venv: VecEnv) -> RecordingVecEnv:
        """``venv``, its steps recorded; it pays the env's own reward."""
        return RecordingVecEnv(venv, keep_terminal_potential=self.config.reward.keep_terminal_potential)

    def rounds(self) -> TrainingStatsCallback:
        """The callback writing ``metrics.csv``'s rows, every ``update_every`` env steps."""
        return TrainingStatsCallback(every=self.config.rounds.update_every)

    def online_step(self) -> None:
        """No online step: there is no reward to label for."""
        return None


def round_callback(config: RunConfig, trainer: Any, expert: ExpertData) -> PHIRLCallback:
    """The callback that runs the trainer's rounds inside the run's SB3 algorithm."""
    shared = {
        "log_pi": config.reward.disc_log_pi,
        "log_pi_floor": config.reward.disc_log_pi_floor,
        "seed": config.seed,
        "reward_rate": config.reward.policy_rate,
    }
    if config.algo == "sac":
        return SACPHIRLCallback(
            trainer,
            expert,
            update_every=config.rounds.update_every,
            policy_window=config.rounds.policy_window,
            **shared,
        )
    return PPOPHIRLCallback(trainer, expert, normalize_reward=config.loop.normalize_reward, **shared)


def _online_demos(config: RunConfig, demos: Demonstrations, **load: Any) -> list[AnnotatedDemo]:
    """The annotated demos of the run's labelled rollouts (``online_demos``), read like its demos.

    Raises:
        DatasetError: A rollout file is unreadable, lacks one of the run's obs keys, or its observations
            are not as wide as the run's demos' (naming the file).
        AnnotationError: Its annotations are unreadable or do not fit it.
    """
    annotated: list[AnnotatedDemo] = []
    for dataset, labels in config.online.demos:
        rollouts = load_demonstrations(config.env_id, dataset, labels, **load)
        if rollouts.obs_dim != demos.obs_dim:
            raise DatasetError(
                f"{dataset}: obs: {rollouts.obs_dim} values per step over {', '.join(rollouts.obs_keys)}; "
                f"the run's demos have {demos.obs_dim}"
            )
        annotated.extend(rollouts.annotated)
    return annotated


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


__all__ = ["PHIRL", "EnvReward", "round_callback"]
