"""Demonstration transitions as the discriminator and the replay buffer read them."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from phirl_gym._core import AnnotatedDemo
from phirl_gym.data import load_annotations, read_robomimic, to_annotated_demos
from phirl_gym.errors import DatasetError


@dataclass
class ExpertData:
    """Demonstration transitions as flat float32 arrays.

    ``terminated`` is 0 everywhere for tasks like Lift that end only by time limit. ``rewards`` are the
    dataset's own (the env's reward as recorded; zeros when not given), used only by ``method = "dense"``.
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    rewards: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.rewards = np.ascontiguousarray(
            np.zeros(len(self.obs)) if self.rewards is None else self.rewards, np.float32
        )
        self.obs = np.ascontiguousarray(self.obs, np.float32)
        self.next_obs = np.ascontiguousarray(self.next_obs, np.float32)
        self.actions = np.ascontiguousarray(self.actions, np.float32)
        self.terminated = np.ascontiguousarray(self.terminated, np.float32)

    def __len__(self) -> int:
        return len(self.obs)

    @classmethod
    def from_dataset(
        cls,
        dataset: Any,
        obs_keys: list[str] | None = None,
        terminal_at_success: bool = False,
        hold_until: int = 0,
    ) -> ExpertData:
        """Every transition of a :class:`~phirl_gym.data.RobomimicDataset`.

        ``terminated`` is 0 (the tasks end only by time limit), except with ``terminal_at_success`` for
        the last transition of each successful demo (the training episodes then end at success too). A
        demo is successful unless its ``success`` attribute says otherwise (robomimic's human demos end
        at the task's success and carry no such attribute).

        ``hold_until`` > 0 extends each successful demo shorter than that with its final state held (the
        transition ``(s_T, a_last, s_T)`` repeated up to that many steps): an absorbing self-loop, so a
        discriminator has seen what staying at success looks like (demos stop at their first success,
        training episodes do not).
        """
        obs = np.concatenate([dataset.flat_obs(d, obs_keys) for d in dataset.demos])
        next_obs = np.concatenate([dataset.flat_next_obs(d, obs_keys) for d in dataset.demos])
        actions = np.concatenate([d.actions for d in dataset.demos])
        rewards = np.concatenate([d.rewards for d in dataset.demos])
        terminated = np.zeros(len(obs), np.float32)
        ends = np.cumsum([len(d.actions) for d in dataset.demos]) - 1
        successful = np.array([bool(d.attrs.get("success", True)) for d in dataset.demos])
        if terminal_at_success:
            terminated[ends[successful]] = 1.0
        lengths = np.array([len(d.actions) for d in dataset.demos])
        holds = np.where(successful, np.maximum(hold_until - lengths, 0), 0)
        if any(holds):
            rows = np.repeat(ends, holds)
            obs = np.concatenate([obs, next_obs[rows]])
            actions = np.concatenate([actions, actions[rows]])
            next_obs = np.concatenate([next_obs, next_obs[rows]])
            terminated = np.concatenate([terminated, terminated[rows]])
            rewards = np.concatenate([rewards, rewards[rows]])
        return cls(obs, actions, next_obs, terminated, rewards)


@dataclass
class Demonstrations:
    """A dataset read for training: its transitions, its annotated demos and the obs keys used."""

    expert: ExpertData
    annotated: list[AnnotatedDemo]
    obs_keys: list[str]
    dataset: Any

    @property
    def obs_dim(self) -> int:
        """Width of one observation."""
        return int(self.expert.obs.shape[1])

    def level_anchors(self) -> tuple[np.ndarray, np.ndarray]:
        """``f_neg_top``'s level anchors: every demo's first state, every successful demo's last state.

        They go to ``Trainer.set_level_anchors``.

        Raises:
            DatasetError: No demo of the dataset is successful.
        """
        demos = self.dataset.demos
        successful = [d for d in demos if d.attrs.get("success", True)]
        if not successful:
            raise DatasetError(
                f"{self.dataset.path}: no demo is successful (attribute 'success'), so reward f_neg_top "
                "has no success states to anchor its level"
            )
        ends = [self.dataset.flat_next_obs(d, self.obs_keys)[-1] for d in successful]
        starts = [self.dataset.flat_obs(d, self.obs_keys)[0] for d in demos]
        return np.asarray(starts, np.float32), np.asarray(ends, np.float32)


def load_demonstrations(
    env_id: str,
    dataset: str | os.PathLike[str],
    annotations: str | os.PathLike[str] | None = None,
    filter_key: str | None = None,
    terminal_at_success: bool = False,
    hold_until: int = 0,
) -> Demonstrations:
    """Read a robomimic dataset (and its progress annotations) with the obs keys of the env ``env_id``.

    Args:
        env_id: A registered env whose ``obs_keys`` select the dataset's observations.
        dataset: robomimic HDF5 file.
        annotations: Progress annotations (project JSON or the authors' folder); None for none.
        filter_key: Use only the demos of this dataset mask.
        terminal_at_success: Mark the last transition of each successful demo terminal.
        hold_until: Extend successful demos with their final state held (see :meth:`ExpertData.from_dataset`).

    Raises:
        DatasetError: The dataset is unreadable or lacks a key.
        AnnotationError: The annotations are unreadable or do not fit the dataset.
    """
    env = gym.make(env_id)
    obs_keys = list(env.unwrapped.obs_keys)
    env.close()
    data = read_robomimic(dataset, obs_keys=obs_keys, filter_key=filter_key)
    annotated = []
    if annotations is not None:
        annotated = to_annotated_demos(load_annotations(annotations), data, obs_keys)
    expert = ExpertData.from_dataset(data, obs_keys, terminal_at_success, hold_until)
    return Demonstrations(expert, annotated, obs_keys, data)


__all__ = ["Demonstrations", "ExpertData", "load_demonstrations"]
