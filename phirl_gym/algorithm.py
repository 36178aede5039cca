"""PHIRL as one object: the reward trainer, its demonstrations, and what it adds to SB3's loop.

As imitation's adversarial trainers own their discriminator and demonstrations, :class:`PHIRL` owns a
run's reward side: it reads the demonstrations (and the labelled rollouts of ``online_demos``), builds
or restores the trainer, warms it up on the annotated demos, chooses the demos BC clones (``bc_demos``,
ranked by the warmed-up reward for a ranked clone), and hands SB3 what it needs: the env paying the
learned reward (:meth:`PHIRL.reward_env`), the callback that runs the rounds (:meth:`PHIRL.rounds`), the
online step (:meth:`PHIRL.online_step`), and the demos in the model's buffer, clone and BC term
(:meth:`PHIRL.prepare`). AIRL and GAIL are the same object with their own trainer settings; methods
``dense`` and ``sparse`` use it for their demos only (their SAC trains on the env's reward).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from phirl_gym import Trainer, bc
from phirl_gym._core import AnnotatedDemo
from phirl_gym.callbacks import PHIRLCallback, PPOPHIRLCallback, SACPHIRLCallback
from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError, DatasetError
from phirl_gym.expert import Demonstrations, ExpertData, load_demonstrations
from phirl_gym.periodic import OnlineAnnotationCallback
from phirl_gym.run_files import BC_DEMOS_FILE
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import RunConfig
from phirl_gym.wrappers import ACTION_KEY, PHIRLVecReward, reward_inputs


@dataclass
class PHIRL:
    """A run's reward side: its config, demonstrations, trainer and the demos BC clones.

    Build one with :meth:`build`.
    """

    config: RunConfig
    demos: Demonstrations
    trainer: Trainer
    cloned: ExpertData
    """The demonstration transitions BC clones and keeps (``bc_demos``)."""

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
        annotations = config.data.annotations if config.method == "phirl" else None
        load = {
            "terminal_at_success": config.episodes.terminate_on_success
            and not config.reward.keep_terminal_potential,
            "hold_until": config.episodes.horizon if config.data.hold_success else 0,
        }
        demos = load_demonstrations(
            config.env_id, config.data.dataset, annotations, config.data.filter_key, **load
        )
        online = _online_demos(config, demos, **load)
        if config.method == "dense":
            _check_recorded_rewards(demos)
        if config.method == "sparse":
            demos.expert.rewards = _success_rewards(demos)
        fresh = saved_trainer is None
        trainer = _new_trainer(config, demos) if saved_trainer is None else Trainer.load(saved_trainer)
        if config.reward.kind == "f_neg_top":
            trainer.set_level_anchors(*demos.level_anchors())
        trainer.add_annotated_demos(demos.annotated)
        if online:
            trainer.add_annotated_demos(online, online=True)
        if fresh and config.demos.shape_warmup > 0 and config.method == "phirl":  # others: for a ranking
            trainer.warm_up(config.demos.shape_warmup)
        cloned = cloned_demos(config, run_dir, demos, trainer, fresh, load)
        return cls(config, demos, trainer, cloned)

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

    def prepare(self, model: BaseAlgorithm, fresh: bool) -> bc.BCTerm | None:
        """Demos in a fresh model's buffer and its clone; for SAC the BC term (returned, to checkpoint)."""
        config = self.config
        if fresh and isinstance(model, DemoSAC):
            if config.demos.in_replay:
                model.replay_buffer.add_expert(self.demos.expert)  # type: ignore[union-attr]
            if config.demos.bc_steps > 0:
                bc.clone(model, self.cloned, config.demos.bc_steps, seed=config.seed)
        if isinstance(model, DemoSAC) and config.demos.bc_weight > 0:
            term = bc.BCTerm(
                model, self.cloned, config.demos.bc_weight, config.demos.bc_q_filter, seed=config.seed
            )
            model.use_bc_term(term)
            return term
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


def cloned_demos(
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
    if config.demos.bc_demos == "all":
        return demos.expert
    path = run_dir / BC_DEMOS_FILE
    if fresh:
        ranking = _demo_ranking(config, demos, trainer)
        count = len(ranking)
        if config.demos.bc_demos != "successful":  # a share of every demo, from the top of the ranking
            count = min(count, max(1, round(config.demos.bc_keep * len(demos.dataset.demos))))
        kept = [name for name, _ in ranking[:count]]
        scores = [{"demo": name, "score": score} for name, score in ranking]
        record = {"bc_demos": config.demos.bc_demos, "kept": kept, "ranking": scores}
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
    if config.demos.bc_demos in ("successful", "shortest"):
        return bc.successful_demos(demos.dataset, shortest_first=config.demos.bc_demos == "shortest")
    if config.method != "phirl" or trainer is None:
        trainer = _ranking_trainer(config)
    return bc.rank_demos(demos, trainer)


def _ranking_trainer(config: RunConfig) -> Trainer:
    """A PHIRL reward warmed up on the annotated demos only to rank them: a ranked clone for any method."""
    demos = load_demonstrations(
        config.env_id, config.data.dataset, config.data.annotations, config.data.filter_key
    )
    trainer = Trainer(demos.obs_dim, config.ranking_trainer_config(), demos.obs_keys)
    trainer.add_annotated_demos(demos.annotated)
    trainer.warm_up(config.demos.shape_warmup)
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


__all__ = ["PHIRL", "cloned_demos", "round_callback"]
