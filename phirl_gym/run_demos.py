"""The demos a run uses besides its reward: which it reads, which BC clones, and what SAC gets of them.

Every SAC method shares this side: the demos' transitions in the replay buffer, the clone of the
demos ``bc_demos`` chooses (ranked by a warmed-up PHIRL reward for a ranked clone, label-free
otherwise) and the BC term. :func:`load_run_demos` reads the demos as the run's episodes run,
:func:`cloned_demos` chooses the clone's, :func:`prepare_model` puts them into a model.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from phirl_gym import Trainer, bc
from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError, DatasetError
from phirl_gym.expert import Demonstrations, ExpertData, load_demonstrations
from phirl_gym.run_files import BC_DEMOS_FILE
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import RunConfig


def demo_load_kwargs(config: RunConfig) -> dict[str, Any]:
    """``load_demonstrations``' keyword arguments for the run's demos, read as its episodes run.

    Their last transition is terminal where episodes end at success; their last state is held to the
    horizon where episodes run on.
    """
    return {
        "terminal_at_success": config.episodes.terminate_on_success
        and not config.reward.keep_terminal_potential,
        "hold_until": config.episodes.horizon if config.data.hold_success else 0,
    }


def load_run_demos(config: RunConfig, annotations: str | None) -> Demonstrations:
    """The run's demos, read as its episodes run; for ``sparse`` with the success reward as their reward.

    Raises:
        DatasetError: The dataset is unreadable or does not fit the run (for ``dense``: its recorded
            rewards are robosuite's sparse ones).
        AnnotationError: The annotations are unreadable or do not fit their dataset.
    """
    demos = load_demonstrations(
        config.env_id, config.data.dataset, annotations, config.data.filter_key, **demo_load_kwargs(config)
    )
    if config.method == "dense":
        _check_recorded_rewards(demos)
    if config.method == "sparse":
        demos.expert.rewards = _success_rewards(demos)
    return demos


def prepare_model(
    config: RunConfig, demos: Demonstrations, cloned: ExpertData, model: BaseAlgorithm, fresh: bool
) -> bc.BCTerm | None:
    """Demos in a fresh model's buffer and its clone; for SAC the BC term (returned, to checkpoint)."""
    if fresh and isinstance(model, DemoSAC):
        if config.demos.in_replay:
            model.replay_buffer.add_expert(demos.expert)  # type: ignore[union-attr]
        if config.demos.bc_steps > 0:
            bc.clone(model, cloned, config.demos.bc_steps, seed=config.seed, std=config.demos.bc_std)
    if isinstance(model, DemoSAC) and config.demos.bc_weight > 0:
        demo = config.demos
        term = bc.BCTerm(
            model, cloned, demo.bc_weight, demo.bc_q_filter, seed=config.seed, q_scale=demo.bc_q_scale
        )
        model.use_bc_term(term)
        return term
    return None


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


def cloned_demos(
    config: RunConfig,
    run_dir: Path,
    demos: Demonstrations,
    trainer: Trainer | None,
    fresh: bool,
) -> ExpertData:
    """The transitions BC clones and keeps: every demo's, or those ``bc_demos`` chooses.

    The clone reads the demos as recorded, whatever the run's episodes: a successful demo's last state
    held to the horizon (``hold_success``) is the discriminator's and the replay buffer's, not the
    clone's. So every method's clone of a seed is the BC baseline's clone of it.

    A fresh run chooses them (a ranked clone with PHIRL's warmed-up reward: the run's own ``trainer``
    for PHIRL, one warmed up for it alone otherwise) and writes the choice to ``bc_demos.json``; a
    resumed one reads it back from there, since its trainer has moved on since.
    """
    if config.demos.bc_demos == "all":
        return ExpertData.from_dataset(demos.dataset, demos.obs_keys)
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
    return ExpertData.from_dataset(subset, demos.obs_keys)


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


__all__ = ["cloned_demos", "demo_load_kwargs", "load_run_demos", "prepare_model"]
