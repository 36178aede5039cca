"""``phirl_gym.Trainer``: the PHIRL reward trainer, whichever backend computes it.

Two backends implement one API (the methods below; ``phirl_gym/_core.pyi`` documents each in full):

- ``"rust"`` (default): :class:`phirl_gym._core.Trainer`, the single-threaded Rust core;
- ``"torch"``: :class:`phirl_gym.torch_backend.TorchTrainer`, the same equations in torch on
  ``TrainerConfig.device`` (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...), for nets larger than the core suits
  or a GPU.

Both take the same inputs (:class:`~phirl_gym.Transitions`, :class:`~phirl_gym.AnnotatedDemo`), return
the same metrics, raise the same errors under the same conditions, draw the same minibatches and demos
from the same seed, and read and write the same files; ``reward_net()`` is a
:class:`~phirl_gym.RewardNet` from either. ``tests/test_parity.py`` is the contract.

``Trainer(obs_dim, config, obs_keys)`` builds the backend named by ``config.backend``, and
:meth:`Trainer.load` the one named in the file's stored config. Both backend classes are registered
here, so ``isinstance(trainer, phirl_gym.Trainer)`` holds for either; neither inherits from this class.

Example:
    >>> from phirl_gym import Trainer, TrainerConfig
    >>> in_rust = Trainer(19, TrainerConfig())
    >>> in_torch = Trainer(19, TrainerConfig(backend="torch", device="cpu"))
    >>> type(in_torch).__name__, isinstance(in_rust, Trainer) and isinstance(in_torch, Trainer)
    ('TorchTrainer', True)
"""

from __future__ import annotations

import abc
import importlib
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

import phirl_gym._core as _core
from phirl_gym.config import BACKENDS, TrainerConfig
from phirl_gym.errors import ConfigError

_F32 = npt.NDArray[np.float32]


def _backend_of(config: TrainerConfig) -> str:
    backend = config.backend  # checked by TrainerConfig, unless the field was changed afterwards
    if backend not in BACKENDS:
        raise ConfigError(f"TrainerConfig.backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


#: Where the torch backend lives: a backend module imports this one (it implements this interface), not
#: the other way round, so the class is looked up by name when a torch trainer is first asked for.
_TORCH_BACKEND = ("phirl_gym.torch_backend", "TorchTrainer")


def _torch_trainer() -> Any:
    """The torch backend's trainer class (importing torch on first use)."""
    module, name = _TORCH_BACKEND
    return getattr(importlib.import_module(module), name)


class Trainer(abc.ABC):
    """The PHIRL reward trainer: a reward net, two Adam states, annotated demos and a seeded RNG.

    Calling the class returns an instance of the backend named by ``config.backend`` (see the module
    docstring); the methods below are the API both provide.

    Args:
        obs_dim: Width of one observation.
        config: Hyper-parameters and backend (defaults when None).
        obs_keys: Names of the observation keys, stored in saved files.

    Raises:
        ConfigError: An invalid config, an unknown backend, or a torch device that cannot be used.
    """

    def __new__(
        cls, obs_dim: int, config: TrainerConfig | None = None, obs_keys: Sequence[str] | None = None
    ) -> Any:
        """The backend named by ``config.backend``: a Rust ``_core.Trainer`` or a ``TorchTrainer``."""
        config = TrainerConfig() if config is None else config
        if _backend_of(config) == "torch":
            return _torch_trainer()(obs_dim, config, obs_keys)
        # Not a subclass of this class, so Python does not call an __init__ after __new__.
        return _core.Trainer(obs_dim, config, obs_keys)

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Any:
        """Restore a trainer saved by either backend, as the backend named in the file's config.

        Raises:
            ModelFileError: The file is missing, corrupt, or not a trainer file.
        """
        core = _core.Trainer.load(path)
        if _backend_of(core.config) == "torch":
            return _torch_trainer().from_core(core)
        return core

    @property
    @abc.abstractmethod
    def obs_dim(self) -> int:
        """Width of one observation."""

    @property
    @abc.abstractmethod
    def config(self) -> TrainerConfig:
        """A copy of the config the trainer was built with."""

    @property
    @abc.abstractmethod
    def n_annotated(self) -> int:
        """Number of annotated demos held (the dataset's and the online ones)."""

    @property
    @abc.abstractmethod
    def n_rounds(self) -> int:
        """Rounds run so far."""

    @abc.abstractmethod
    def add_annotated_demos(self, demos: Sequence[_core.AnnotatedDemo], online: bool = False) -> None:
        """Hand annotated demos to the trainer; ``online`` ones fill at most half of a sampled step."""

    @abc.abstractmethod
    def train_round(self, expert: _core.Transitions, policy: _core.Transitions) -> dict[str, float]:
        """``n_disc`` discriminator steps on minibatches, then ``n_shape`` shaping steps; mean metrics."""

    @abc.abstractmethod
    def discriminator_step(self, expert: _core.Transitions, policy: _core.Transitions) -> dict[str, float]:
        """Normaliser update with all four observation sets, then one Adam step on exactly this batch."""

    @abc.abstractmethod
    def shaping_step(self, demo_indices: Sequence[int] | None = None) -> dict[str, float]:
        """One Adam step of the weighted shaping loss (default: ``demos_per_step`` sampled demos)."""

    @abc.abstractmethod
    def warm_up(self, n_steps: int) -> dict[str, float]:
        """Fit the net to progress alone before training; mean losses.

        The normaliser first absorbs every demo's annotated span (when ``normalize_obs``), then
        ``n_steps`` shaping steps run.
        """

    @abc.abstractmethod
    def discriminator_gradients(
        self, expert: _core.Transitions, policy: _core.Transitions
    ) -> tuple[dict[str, float], dict[str, _F32]]:
        """Discriminator metrics and the gradient of every parameter by name; nothing changes."""

    @abc.abstractmethod
    def shaping_gradients(self, demo_indices: Sequence[int]) -> tuple[dict[str, float], dict[str, _F32]]:
        """Shaping metrics and the gradient of the weighted shaping loss; nothing changes."""

    @abc.abstractmethod
    def reward_net(self) -> _core.RewardNet:
        """A frozen snapshot of the current net (a Rust :class:`~phirl_gym.RewardNet`)."""

    @abc.abstractmethod
    def reward(self, obs: npt.ArrayLike) -> _F32:
        """``g`` of the current net: ``(N, obs_dim)`` -> ``(N,)``."""

    @abc.abstractmethod
    def potential(self, obs: npt.ArrayLike) -> _F32:
        """``h`` of the current net."""

    @abc.abstractmethod
    def clipped_potential(self, obs: npt.ArrayLike) -> _F32:
        """``h`` of each row clipped, per dimension, to :attr:`demo_range` (``potential`` without one)."""

    @property
    @abc.abstractmethod
    def demo_range(self) -> tuple[_F32, _F32] | None:
        """Per-dimension ``(low, high)`` of the demonstrations' states, or None."""

    @abc.abstractmethod
    def set_demo_range(self, states: npt.ArrayLike) -> None:
        """Set :attr:`demo_range` to the per-dimension min and max of ``states`` ``(N, obs_dim)``."""

    @abc.abstractmethod
    def set_level_anchors(self, start: npt.ArrayLike, end: npt.ArrayLike) -> None:
        """Anchor ``f_neg_top``'s threshold at ``level_from``.

        The threshold is ``level_from`` of the way from the mean clipped potential of ``start`` (the demos'
        first states) to that of ``end`` (the successful demos' last states).
        """

    @property
    @abc.abstractmethod
    def level_threshold(self) -> float | None:
        """The potential above which ``f_neg_top`` pays the level under the current ``h``, or None."""

    @abc.abstractmethod
    def shaped(self, obs: npt.ArrayLike, next_obs: npt.ArrayLike, terminated: npt.ArrayLike) -> _F32:
        """``f`` of the current net."""

    @abc.abstractmethod
    def policy_reward(
        self, kind: str, obs: npt.ArrayLike, next_obs: npt.ArrayLike, terminated: npt.ArrayLike
    ) -> _F32:
        """The policy's reward of ``kind`` (one of ``_core.REWARD_KINDS``) of the current net."""

    @abc.abstractmethod
    def state_dict(self) -> dict[str, npt.NDArray[np.floating]]:
        """Net tensors, Adam moments (``disc_adam.m.<name>``, ...) and ``obs_count`` (float64)."""

    @abc.abstractmethod
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the whole trainer state atomically (a superset of a RewardNet file)."""


Trainer.register(_core.Trainer)

__all__ = ["Trainer"]
