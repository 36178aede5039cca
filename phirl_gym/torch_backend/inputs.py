"""The torch backend's inputs, checked as the core checks them (``rust/python.rs``, ``rust/reward.rs``).

Arrays of any float dtype and layout are converted to float32 once, then validated with the core's error
classes and conditions: :class:`~phirl_gym.errors.ShapeError` for a wrong number of dimensions, width or
batch size, :class:`~phirl_gym.errors.InvalidValueError` for NaN/Inf or negative demo indices.
Transitions arrive as the core's validated :class:`~phirl_gym.Transitions` and are only moved to torch.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from phirl_gym import _core
from phirl_gym.errors import InvalidValueError, ShapeError


def float_array(value: npt.ArrayLike, field: str, ndim: int) -> np.ndarray:
    """``value`` as a contiguous float32 array of exactly ``ndim`` dimensions.

    Args:
        value: Any array-like.
        field: Its name in error messages.
        ndim: 2 for ``(N, obs_dim)`` observations, 1 for ``(N,)`` vectors.

    Returns:
        The array (a view when ``value`` already is one).

    Raises:
        InvalidValueError: ``value`` cannot be converted to float32.
        ShapeError: It has another number of dimensions.
    """
    try:
        array = np.ascontiguousarray(value, dtype=np.float32)
    except (TypeError, ValueError) as err:
        raise InvalidValueError(f"{field} cannot be converted to a float32 array: {err}") from err
    if array.ndim != ndim:
        expected = "2-D (N, obs_dim)" if ndim == 2 else "1-D (N,)"
        raise ShapeError(f"{field} must be {expected}, got shape {list(array.shape)}")
    return array


def check_finite(array: np.ndarray, field: str) -> None:
    """Raise InvalidValueError naming the first NaN or infinite value of ``array``."""
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        value = float(array.flat[bad[0]])
        shown = "NaN" if np.isnan(value) else str(value)  # as Rust prints an f32: NaN, inf, -inf
        raise InvalidValueError(f"{field} contains a non-finite value ({shown}) at flat index {bad[0]}")


def observations(value: npt.ArrayLike, field: str, obs_dim: int) -> np.ndarray:
    """Finite float32 observations ``(N, obs_dim)``; the checks of the core's ``RewardNet.check_obs``."""
    array = float_array(value, field, 2)
    if array.shape[1] != obs_dim:
        raise ShapeError(
            f"{field} has width {array.shape[1]} but the reward net expects obs_dim {obs_dim} "
            f"(shape {list(array.shape)})"
        )
    check_finite(array, field)
    return array


def range_states(value: npt.ArrayLike, field: str, obs_dim: int) -> np.ndarray:
    """The states a demo range is taken over: the core's ``RewardNet.set_demo_range`` checks."""
    array = observations(value, field, obs_dim)
    if len(array) == 0:
        raise InvalidValueError(f"{field} must hold at least one row")
    return array


def anchor_states(value: npt.ArrayLike, field: str, obs_dim: int) -> np.ndarray:
    """One end's anchor states of ``f_neg_top``'s threshold: the core's ``set_level_anchors`` checks."""
    array = observations(value, field, obs_dim)
    if len(array) == 0:
        raise InvalidValueError(f"level anchors {field} must hold at least one state")
    return array


def check_demo_widths(demos: Sequence[_core.AnnotatedDemo], obs_dim: int) -> None:
    """The core trainer's check of annotated demos: every demo's states are ``obs_dim`` wide."""
    for demo in demos:
        width = demo.arrays()[0].shape[1]
        if width != obs_dim:
            raise ShapeError(
                f"annotated demo states have width {width} but the trainer's obs_dim is {obs_dim}"
            )


def check_same_len(n: int, others: Sequence[tuple[str, int]]) -> None:
    """Raise ShapeError when any named length differs from ``n`` (the rows of ``obs``)."""
    for name, length in others:
        if length != n:
            raise ShapeError(f"batch size mismatch: obs has {n} rows but {name} has {length}")


def demo_indices(values: Sequence[int]) -> list[int]:
    """Demo indices as ints; TypeError for non-integers, InvalidValueError for negative ones."""
    if isinstance(values, (str, bytes)):
        raise TypeError("demo_indices must be a sequence of integers, not a string")
    indices = [operator.index(i) for i in values]
    negative = [i for i in indices if i < 0]
    if negative:
        raise InvalidValueError(f"demo index {negative[0]} out of range (indices start at 0)")
    return indices


@dataclass(frozen=True)
class TransitionTensors:
    """A batch of transitions on the backend's device: ``obs``/``next_obs`` ``(N, D)``, the rest ``(N,)``."""

    obs: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    log_pi: torch.Tensor

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @classmethod
    def from_core(
        cls, batch: _core.Transitions, name: str, obs_dim: int, device: torch.device
    ) -> TransitionTensors:
        """Move the core's validated transitions to ``device``, refusing another width.

        Args:
            batch: Validated transitions.
            name: ``"expert"`` or ``"policy"``, for error messages.
            obs_dim: The trainer's observation width.
            device: Destination device.

        Returns:
            The batch as float32 tensors.

        Raises:
            TypeError: ``batch`` is not a :class:`~phirl_gym.Transitions`.
            ShapeError: Its width is not ``obs_dim``.
        """
        if not isinstance(batch, _core.Transitions):
            raise TypeError(f"{name} must be a phirl_gym.Transitions, got {type(batch).__name__}")
        if batch.obs_dim != obs_dim:
            raise ShapeError(
                f"{name} transitions have obs width {batch.obs_dim} but the trainer's obs_dim is {obs_dim}"
            )
        arrays = batch.arrays()
        return cls(*(torch.from_numpy(a).to(device) for a in arrays))

    def select(self, rows: Sequence[int] | None) -> TransitionTensors:
        """The given rows (all of them for None, as the core does when the minibatch is the whole set)."""
        if rows is None:
            return self
        index = torch.as_tensor(rows, dtype=torch.int64).to(self.obs.device)
        return TransitionTensors(
            self.obs[index], self.next_obs[index], self.terminated[index], self.log_pi[index]
        )

    @staticmethod
    def cat(*batches: TransitionTensors) -> TransitionTensors:
        """The batches one after the other."""
        return TransitionTensors(
            torch.cat([b.obs for b in batches]),
            torch.cat([b.next_obs for b in batches]),
            torch.cat([b.terminated for b in batches]),
            torch.cat([b.log_pi for b in batches]),
        )


__all__ = [
    "TransitionTensors",
    "check_finite",
    "check_same_len",
    "demo_indices",
    "float_array",
    "observations",
]
