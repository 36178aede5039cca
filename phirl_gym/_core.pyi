"""Type stubs of ``phirl_gym._core``, the Rust core (rust/python.rs).

Arrays go in as numpy arrays of any float dtype and layout (they are converted to contiguous float32
once per call) and come out as float32 arrays. Every error is one of :mod:`phirl_gym.errors`.
Long calls release the GIL.

Math (see docs/method.md): inputs are normalised ``ŝ = (s - mean) / sqrt(var + 1e-8)``;
``g(ŝ)`` is the reward MLP, ``h(ŝ)`` the potential MLP and
``f(s, a, s') = g(ŝ) + gamma * (1 - terminated) * h(ŝ') - h(ŝ)``.
"""

from collections.abc import Mapping, Sequence
from os import PathLike

import numpy as np
import numpy.typing as npt

from phirl_gym.config import TrainerConfig

_F32 = npt.NDArray[np.float32]
_ArrayLike = npt.ArrayLike

FORMAT_VERSION: int
"""Version of the safetensors model format this build writes and reads."""
REWARD_KINDS: list[str]
"""The rewards a policy can be trained on (``RunConfig.reward``): ``f``, ``g``, ``f_neg``, ``f_neg_level``."""

class RewardNet:
    """AIRL state-only shaped reward net: reward MLP ``g``, potential MLP ``h``, frozen input normaliser.

    Tensors follow a torch ``nn.Sequential`` state dict: ``reward.0.weight`` (shape ``(out, in)``),
    ``reward.0.bias``, ``reward.2.weight``, ..., ``potential.0.weight``, ..., ``obs_mean``, ``obs_var``.
    Pickles by value (safetensors bytes), so it can be sent to subprocess environments.
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int] = (256, 256),
        gamma: float = 0.99,
        seed: int = 0,
        obs_keys: Sequence[str] | None = None,
        level_weight: float = 0.1,
    ) -> None:
        """A freshly initialised net (torch-default uniform init, deterministic in ``seed``).

        Raises:
            ConfigError: An argument is out of range (``level_weight`` must be a finite number >= 0).
        """
    @property
    def obs_dim(self) -> int:
        """Width of one observation."""
    @property
    def hidden(self) -> tuple[int, ...]:
        """Hidden layer widths of both MLPs."""
    @property
    def gamma(self) -> float:
        """Discount used in ``f``."""
    @property
    def level_weight(self) -> float:
        """Weight ``w`` of the potential's level in ``f_neg_level`` (``TrainerConfig.level_weight``)."""
    @property
    def obs_keys(self) -> list[str] | None:
        """Names of the observation keys the net was trained on, in order (None if unknown)."""
    @property
    def obs_mean(self) -> _F32:
        """Normaliser mean, shape ``(obs_dim,)`` (a copy)."""
    @property
    def obs_var(self) -> _F32:
        """Normaliser variance, shape ``(obs_dim,)`` (a copy)."""
    def reward(self, obs: _ArrayLike) -> _F32:
        """Disentangled reward ``g(ŝ)``: ``(N, obs_dim)`` -> ``(N,)``."""
    def potential(self, obs: _ArrayLike) -> _F32:
        """Potential ``h(ŝ)``: ``(N, obs_dim)`` -> ``(N,)``."""
    def clipped_potential(self, obs: _ArrayLike) -> _F32:
        """``h`` of each row clipped, per dimension, to :attr:`demo_range` (``potential`` without one)."""
    @property
    def demo_range(self) -> tuple[_F32, _F32] | None:
        """Per-dimension ``(low, high)`` of the demonstrations' states, or None (saved with the net)."""
    def with_demo_range(self, states: _ArrayLike) -> RewardNet:
        """A copy whose :attr:`demo_range` is the per-dimension min and max of ``states`` ``(N, obs_dim)``.

        Raises:
            ShapeError: ``states`` is not ``(N, obs_dim)``.
            InvalidValueError: ``states`` is empty or holds NaN or Inf.
        """
    @property
    def level_threshold(self) -> float | None:
        """The potential above which ``f_neg_top`` pays the level, or None; saved with the net as a value."""
    def with_level_anchors(self, start: _ArrayLike, end: _ArrayLike, level_from: float) -> RewardNet:
        """A copy with :attr:`level_threshold` anchored at ``level_from`` (in [0, 1)).

        The threshold is ``level_from`` of the way from the mean clipped potential of ``start`` (the
        demos' first states) to that of ``end`` (the successful demos' last states), under the net's own
        ``h``.

        Raises:
            ConfigError: ``level_from`` is not in [0, 1).
            ShapeError, InvalidValueError: ``start`` or ``end`` is not ``(N, obs_dim)``, empty or not finite.
        """
    def shaped(self, obs: _ArrayLike, next_obs: _ArrayLike, terminated: _ArrayLike) -> _F32:
        """Shaped reward ``f``: obs and next_obs ``(N, obs_dim)``, terminated ``(N,)`` (bool or 0/1)."""
    def policy_reward(self, kind: str, obs: _ArrayLike, next_obs: _ArrayLike, terminated: _ArrayLike) -> _F32:
        """The reward a policy is trained on, of ``kind`` (one of :data:`REWARD_KINDS`), per transition.

        ``f``: :meth:`shaped`; ``g``: :meth:`reward`; ``f_neg``: ``log σ(g) + γ(1 − terminated)h(ŝ') − h(ŝ)``;
        ``f_neg_level``: ``log σ(g) + γ(1 − terminated)ĥ' − ĥ + w·ĥ'`` with ``ĥ`` the
        :meth:`clipped_potential` and ``w`` :attr:`level_weight`; ``f_neg_top``: the same with the level
        paid only above :attr:`level_threshold`, ``w·max(ĥ' − t, 0)``. Inputs as in :meth:`shaped`.

        Raises:
            ConfigError: ``kind`` is unknown, or ``f_neg_top`` on a net without a level threshold.
            ShapeError, InvalidValueError: As :meth:`shaped`.
        """
    def moved_toward(self, target: RewardNet, rate: float) -> RewardNet:
        """This net moved ``rate`` (in (0, 1]) of the way toward ``target`` (a Polyak average).

        Every tensor and the normaliser's mean and variance become ``(1 - rate) * self + rate * target``.

        Raises:
            ConfigError: The nets differ in shape or gamma, or ``rate`` is outside (0, 1].
        """
    def state_dict(self) -> dict[str, _F32]:
        """Every tensor by its torch name (copies)."""
    def save(self, path: str | PathLike[str]) -> None:
        """Write a safetensors file atomically (temporary file in the same folder, then rename)."""
    @staticmethod
    def load(path: str | PathLike[str]) -> RewardNet:
        """Read a file written by :meth:`save` or :meth:`Trainer.save` (trainer state is ignored)."""
    def to_bytes(self) -> bytes:
        """The safetensors file content."""
    @staticmethod
    def from_bytes(data: bytes) -> RewardNet:
        """Inverse of :meth:`to_bytes`."""
    def __reduce__(self) -> tuple[object, tuple[bytes]]: ...

class Transitions:
    """A validated batch of transitions ``(s, a, s')`` with the policy's ``log π(a|s)``.

    Raises ShapeError on mismatched batch sizes or widths, InvalidValueError on NaN/Inf, and refuses
    empty batches.
    """

    def __init__(
        self, obs: _ArrayLike, next_obs: _ArrayLike, terminated: _ArrayLike, log_pi: _ArrayLike
    ) -> None: ...
    def __len__(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    def arrays(self) -> tuple[_F32, _F32, _F32, _F32]:
        """The validated ``(obs, next_obs, terminated, log_pi)`` as float32 copies (terminated 0/1)."""

class AnnotatedDemo:
    """One demo with progress annotations at segment boundaries.

    Args:
        states: ``(T + 1, obs_dim)``: every state of the demo including the final one (``next_obs`` of
            the last step), so boundary ``b`` indexes ``states[b]``.
        boundaries: ``(K + 1,)`` integers ``0 <= b_0 < b_1 < ... < b_K <= T``; segment k covers steps
            ``b_{k-1} .. b_k - 1``.
        progress: ``(K + 1,)`` progress in [0, 100] at each boundary state.
    """

    def __init__(self, states: _ArrayLike, boundaries: _ArrayLike, progress: _ArrayLike) -> None: ...
    @property
    def n_segments(self) -> int: ...
    @property
    def n_states(self) -> int: ...
    @property
    def final_progress(self) -> float: ...
    def arrays(self) -> tuple[_F32, npt.NDArray[np.int64], _F32]:
        """The validated ``(states, boundaries, progress)`` as float32, int64 and float32 copies."""

class Trainer:
    """Owns a RewardNet, two Adam states (discriminator, shaping), the normaliser and a seeded RNG.

    One round (``train_round``) runs ``n_disc`` discriminator steps on minibatches drawn from the
    given demonstration and policy transitions, then ``n_shape`` shaping steps on the annotated demos.
    Its whole state saves to and restores from one safetensors file exactly.
    """

    def __init__(
        self, obs_dim: int, config: TrainerConfig | None = None, obs_keys: Sequence[str] | None = None
    ) -> None:
        """A fresh trainer.

        The core reads ``config.core_json()`` and refuses, by name, a missing, unknown or mistyped field
        (ConfigError), then checks every value's range.
        """
    @property
    def obs_dim(self) -> int: ...
    @property
    def config(self) -> TrainerConfig:
        """A copy of the config the trainer was built with.

        The core fields as the core holds them (float32 values), the Python-only fields (``backend``,
        ``device``) as given. A trainer file stores the core fields only, so after :meth:`load` the
        Python-only ones are at their defaults.
        """
    @property
    def n_annotated(self) -> int:
        """Number of annotated demos held (the dataset's and the online ones)."""
    @property
    def n_rounds(self) -> int:
        """Rounds run so far."""
    def add_annotated_demos(self, demos: Sequence[AnnotatedDemo], online: bool = False) -> None:
        """Hand annotated demos to the trainer (kept in Rust; may be called again to add more).

        ``online=True`` marks annotated policy rollouts (PHIRL's online step): a sampled shaping step takes
        at most half of its ``demos_per_step`` demos from them (the dataset's demos get the odd one and are
        topped up by online ones when too few), so the dataset's demos keep their weight.
        """
    def train_round(self, expert: Transitions, policy: Transitions) -> dict[str, float]:
        """One round of discriminator steps then shaping steps.

        Returns the mean over its steps of every metric of ``discriminator_step`` and ``shaping_step``,
        plus ``n_disc_steps`` and ``n_shape_steps``.
        """
    def discriminator_step(self, expert: Transitions, policy: Transitions) -> dict[str, float]:
        """Update the normaliser with all four observation sets, then one Adam step on exactly this batch.

        Returns ``disc_loss``, ``disc_acc_expert`` (share of demo logits > 0) and ``disc_acc_policy``
        (share of policy logits < 0), computed before the step.
        """
    def shaping_step(self, demo_indices: Sequence[int] | None = None) -> dict[str, float]:
        """One Adam step on the weighted shaping loss over the given demos.

        By default a random sample of ``demos_per_step`` demos. Returns ``loss_r``, ``loss_rr``,
        ``loss_phi``, ``loss_rank`` (unweighted) and ``loss_shape`` (weighted sum), before the step.
        """
    def warm_up(self, n_steps: int) -> dict[str, float]:
        """Fit the net to progress alone before training; mean losses.

        The normaliser first absorbs every demo's annotated span (when ``normalize_obs``), then
        ``n_steps`` shaping steps run.
        """
    def discriminator_gradients(
        self, expert: Transitions, policy: Transitions
    ) -> tuple[dict[str, float], dict[str, _F32]]:
        """Loss metrics and the gradient of every parameter by torch name; nothing is updated."""
    def shaping_gradients(self, demo_indices: Sequence[int]) -> tuple[dict[str, float], dict[str, _F32]]:
        """Loss metrics and the gradient of the weighted shaping loss; nothing is updated."""
    def reward_net(self) -> RewardNet:
        """A snapshot copy of the current net (normaliser frozen at its current statistics)."""
    def reward(self, obs: _ArrayLike) -> _F32:
        """``g`` of the current net, without taking a snapshot."""
    def potential(self, obs: _ArrayLike) -> _F32:
        """``h`` of the current net."""
    def clipped_potential(self, obs: _ArrayLike) -> _F32:
        """``h`` of each row clipped, per dimension, to :attr:`demo_range` (``potential`` without one)."""
    @property
    def demo_range(self) -> tuple[_F32, _F32] | None:
        """Per-dimension ``(low, high)`` of the demo states, or None; kept by snapshots and files."""
    def set_demo_range(self, states: _ArrayLike) -> None:
        """Set :attr:`demo_range` to the per-dimension min and max of ``states`` ``(N, obs_dim)``.

        Raises:
            ShapeError: ``states`` is not ``(N, obs_dim)``.
            InvalidValueError: ``states`` is empty or holds NaN or Inf.
        """
    def set_level_anchors(self, start: _ArrayLike, end: _ArrayLike) -> None:
        """Anchor the net's ``f_neg_top`` threshold at ``TrainerConfig.level_from``.

        See :meth:`RewardNet.with_level_anchors`; snapshots keep the anchors, files the threshold's value.

        Raises:
            ShapeError, InvalidValueError: ``start`` or ``end`` is not ``(N, obs_dim)``, empty or not finite.
        """
    @property
    def level_threshold(self) -> float | None:
        """:attr:`RewardNet.level_threshold` of the current net."""
    def shaped(self, obs: _ArrayLike, next_obs: _ArrayLike, terminated: _ArrayLike) -> _F32:
        """``f`` of the current net."""
    def policy_reward(self, kind: str, obs: _ArrayLike, next_obs: _ArrayLike, terminated: _ArrayLike) -> _F32:
        """:meth:`RewardNet.policy_reward` of the current net."""
    def state_dict(self) -> dict[str, npt.NDArray[np.floating]]:
        """Net tensors, optimiser moments and the normaliser count.

        Moments are named ``disc_adam.m.<name>``, ``disc_adam.v.<name>``, ``shape_adam.m.<name>``, ...;
        ``obs_count`` is float64 of shape ``(1,)``.
        """
    def save(self, path: str | PathLike[str]) -> None:
        """Write the full trainer state atomically (a superset of a RewardNet file)."""
    @staticmethod
    def load(path: str | PathLike[str]) -> Trainer:
        """Restore a trainer saved by :meth:`save`, bit for bit (weights, moments, normaliser, RNG)."""

    # The torch backend (phirl_gym.torch_backend) keeps its state in torch and its draws in a Sampler; it
    # reads and writes the core's files through a trainer built for the purpose, with these.
    @property
    def adam_steps(self) -> tuple[int, int]:
        """Steps taken so far by the discriminator and the shaping Adam optimisers."""
    @property
    def sampler(self) -> Sampler:
        """A copy of the trainer's draws at their current position."""
    def set_sampler(self, sampler: Sampler) -> None:
        """Continue from the draws of ``sampler`` (a copy of it)."""
    @property
    def level_anchors(self) -> tuple[_F32, _F32] | None:
        """The ``f_neg_top`` threshold's anchor states ``(start, end)``; None if unanchored or fixed."""
    def set_fixed_level_threshold(self, value: float) -> None:
        """Fix the ``f_neg_top`` threshold at ``value`` (as a net saved with an anchored one loads)."""
    def load_state_dict(
        self, state: Mapping[str, npt.ArrayLike], adam_steps: tuple[int, int], n_rounds: int
    ) -> None:
        """Replace the tensors, the Adam step counts ``(disc, shape)`` and the round count.

        ``state`` must hold every tensor :meth:`state_dict` names and no other. Raises ShapeError for a
        tensor of another shape and InvalidValueError for a missing or unknown tensor, a non-finite value
        or a negative variance; then nothing has changed.
        """

class Sampler:
    """A trainer's random draws: the demos of each shaping step, the rows of each discriminator minibatch.

    One ChaCha8 stream from the trainer's seed; :class:`Trainer` draws from one, and so does the torch
    backend, so both draw the same demos and minibatches from the same seed.
    """

    def __init__(self, seed: int) -> None: ...
    def demo_indices(self, n_data: int, n_online: int, per_step: int) -> list[int]:
        """``per_step`` indices into ``n_data`` dataset demos, then ``n_online`` online ones.

        At most half of them online, topped up from the other kind when one has too few; empty without demos.
        """
    def minibatch_indices(self, n: int, size: int) -> list[int] | None:
        """Rows of one minibatch of ``size`` of ``n`` transitions.

        None (and no draw) when ``size`` is 0 or at least ``n``.
        """
