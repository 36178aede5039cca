"""``TorchTrainer``: the ``"torch"`` backend of :class:`phirl_gym.Trainer`, a second implementation of it.

Its state lives in torch on ``config.device``: the net, its normaliser, both Adam states and the annotated
demos (packed once). What must be the core's to be the same in both backends comes from the core's own
pieces, not from a core trainer it keeps:

- its draws (the demos of each shaping step, the rows of each minibatch) are a :class:`~phirl_gym._core.
  Sampler`, the one the Rust trainer draws from, so the same seed draws the same demos and minibatches;
- a fresh trainer starts from the core's checks of the config and the core's initial weights for the seed
  (read off a core trainer built for that and dropped);
- files are the core's format, written and read by the core (through a core trainer built from this
  state for the purpose), and so is a :meth:`reward_net` snapshot;
- its input checks are :mod:`phirl_gym.torch_backend.inputs`', which raise the core's errors.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import torch

from phirl_gym import _core
from phirl_gym.config import TrainerConfig
from phirl_gym.errors import ConfigError, InvalidValueError
from phirl_gym.torch_backend import inputs
from phirl_gym.torch_backend.demos import DemoBank
from phirl_gym.torch_backend.inputs import TransitionTensors
from phirl_gym.torch_backend.losses import ShapingLosses, discriminator_loss, shaping_losses
from phirl_gym.torch_backend.net import TorchRewardNet
from phirl_gym.trainer import Trainer

#: The core's wording when ``f_neg_top`` is asked of a net without a level threshold.
NO_LEVEL_THRESHOLD = (
    "reward kind f_neg_top needs the net's level threshold: none was set (Trainer.set_level_anchors)"
)

_F32 = npt.NDArray[np.float32]
_SHAPING_METRICS = ("loss_r", "loss_rr", "loss_phi", "loss_rank", "loss_shape")
_OPTIMIZERS = ("disc_adam", "shape_adam")


def torch_device(name: str) -> torch.device:
    """The torch device called ``name``, checked to be usable here.

    Raises:
        ConfigError: ``name`` is not a device torch knows, or it is not available on this machine.
    """
    try:
        device = torch.device(name)
        torch.empty(1, device=device)
    except (RuntimeError, AssertionError, ValueError, TypeError) as err:
        raise ConfigError(f"TrainerConfig.device {name!r} cannot be used by torch here: {err}") from err
    return device


class TorchTrainer:
    """The PHIRL reward trainer in torch, with the API of :class:`phirl_gym.Trainer` (``_core.pyi``).

    Args:
        obs_dim: Width of one observation.
        config: Hyper-parameters; ``config.device`` is where the math runs (defaults when None).
        obs_keys: Names of the observation keys, stored in saved files.
        dtype: Dtype of the parameters and the math: float32 (the product, saved files are float32);
            float64 only to measure float32 rounding against.

    Raises:
        ConfigError: An invalid config or an unusable device.
    """

    def __init__(
        self,
        obs_dim: int,
        config: TrainerConfig | None = None,
        obs_keys: Sequence[str] | None = None,
        *,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        config = dataclasses.replace(TrainerConfig() if config is None else config, backend="torch")
        device = torch_device(config.device)
        fresh = _core.Trainer(obs_dim, config, obs_keys)  # the core's checks and initial weights
        self._setup(fresh, config, device, dtype)

    @classmethod
    def from_core(
        cls, core: _core.Trainer, device: str | None = None, dtype: torch.dtype = torch.float32
    ) -> TorchTrainer:
        """A torch trainer continuing a core trainer (weights, moments, normaliser, draws and rounds).

        Args:
            core: The trainer to continue, holding no annotated demos (as :meth:`_core.Trainer.load`
                returns it); its state is copied, and it is not kept.
            device: Where to compute (default: the ``device`` of ``core.config``).
            dtype: See the class docstring.

        Returns:
            The torch trainer.

        Raises:
            InvalidValueError: ``core`` holds annotated demos (they cannot be read back out of it).
        """
        if core.n_annotated:
            raise InvalidValueError("from_core needs a trainer without annotated demos (add them afterwards)")
        config = dataclasses.replace(core.config, backend="torch")
        if device is not None:
            config = dataclasses.replace(config, device=device)
        trainer = cls.__new__(cls)
        trainer._setup(core, config, torch_device(config.device), dtype)
        return trainer

    @staticmethod
    def load(
        path: str | os.PathLike[str], device: str | None = None, dtype: torch.dtype = torch.float32
    ) -> TorchTrainer:
        """Restore a trainer file written by either backend into torch.

        Args:
            path: A file written by ``save``.
            device: Where to compute (default: the ``device`` stored in the file's config).
            dtype: See the class docstring.

        Returns:
            The trainer, exactly as saved; annotated demos are not stored in files (add them again).

        Raises:
            ModelFileError: The file is missing, corrupt, or not a trainer file.
        """
        return TorchTrainer.from_core(_core.Trainer.load(path), device, dtype)

    def _setup(
        self, core: _core.Trainer, config: TrainerConfig, device: torch.device, dtype: torch.dtype
    ) -> None:
        """Take ``core``'s state (weights, moments, normaliser, draws, rounds, range, threshold)."""
        self._config = config
        self.device = device
        snapshot = core.reward_net()
        self._obs_keys = snapshot.obs_keys
        self.net = TorchRewardNet(
            core.obs_dim, config.hidden, config.gamma, config.level_weight, dtype, device
        )
        reward, potential = list(self.net.reward.parameters()), list(self.net.potential.parameters())
        self._adam = {
            "disc_adam": self._new_adam(reward, potential, config.disc_lr, 0.0),
            "shape_adam": self._new_adam(reward, potential, config.shape_lr, config.potential_decay),
        }
        self._load_state(core.state_dict(), core.adam_steps)
        self._sampler = core.sampler
        self._demo_range = core.demo_range
        self._level_anchors: tuple[_F32, _F32] | None = core.level_anchors
        # a file's threshold without anchors is fixed (a net saved before anchors were kept)
        self._fixed_threshold = None if self._level_anchors is not None else core.level_threshold
        self._n_rounds = core.n_rounds
        self._demos = DemoBank(core.obs_dim, config.progress_scale, config.success_threshold, device, dtype)

    def _new_adam(
        self,
        reward: list[torch.nn.Parameter],
        potential: list[torch.nn.Parameter],
        lr: float,
        potential_decay: float,
    ) -> torch.optim.Adam:
        c = self._config
        groups = [
            {"params": reward},
            {"params": potential, "weight_decay": c.weight_decay + potential_decay},
        ]
        return torch.optim.Adam(
            groups, lr=lr, betas=c.adam_betas, eps=c.adam_eps, weight_decay=c.weight_decay
        )

    # ------------------------------------------------------------------------------------- properties

    @property
    def obs_dim(self) -> int:
        """Width of one observation."""
        return self.net.obs_dim

    @property
    def config(self) -> TrainerConfig:
        """A copy of the config (``backend="torch"``)."""
        return dataclasses.replace(self._config)

    @property
    def n_annotated(self) -> int:
        """Number of annotated demos held (the dataset's and the online ones)."""
        return len(self._demos)

    @property
    def n_rounds(self) -> int:
        """Rounds run so far."""
        return self._n_rounds

    @property
    def adam_steps(self) -> tuple[int, int]:
        """Steps taken by the discriminator and the shaping optimiser."""
        return self._adam_step("disc_adam"), self._adam_step("shape_adam")

    # ------------------------------------------------------------------------------------------ demos

    def add_annotated_demos(self, demos: Sequence[_core.AnnotatedDemo], online: bool = False) -> None:
        """Hand annotated demos to the trainer (see ``_core.pyi``; packed into torch once, here).

        Raises:
            ShapeError: A demo's state width is not ``obs_dim`` (then no demo is added).
        """
        demos = list(demos)
        inputs.check_demo_widths(demos, self.obs_dim)
        self._demos.add(demos, online)

    # ---------------------------------------------------------------------------------- discriminator

    def _batches(
        self, expert: _core.Transitions, policy: _core.Transitions
    ) -> tuple[TransitionTensors, TransitionTensors]:
        return (
            TransitionTensors.from_core(expert, "expert", self.obs_dim, self.device),
            TransitionTensors.from_core(policy, "policy", self.obs_dim, self.device),
        )

    def discriminator_gradients(
        self, expert: _core.Transitions, policy: _core.Transitions
    ) -> tuple[dict[str, float], dict[str, _F32]]:
        """Discriminator metrics and the gradient of every parameter by name; nothing changes."""
        out, metrics = self._discriminator(*self._batches(expert, policy))
        return _floats(metrics), self._gradients(out)

    def discriminator_step(self, expert: _core.Transitions, policy: _core.Transitions) -> dict[str, float]:
        """Normaliser update with all four observation sets, then one Adam step on exactly this batch."""
        return _floats(self._discriminator_step(*self._batches(expert, policy)))

    def _discriminator_step(
        self, expert: TransitionTensors, policy: TransitionTensors
    ) -> dict[str, torch.Tensor]:
        if self._config.normalize_obs:
            self.net.update_normalizer(torch.cat([expert.obs, expert.next_obs, policy.obs, policy.next_obs]))
        loss, metrics = self._discriminator(expert, policy)
        self._step("disc_adam", loss)
        return metrics

    def _discriminator(
        self, expert: TransitionTensors, policy: TransitionTensors
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        c = self._config
        out = discriminator_loss(
            self.net,
            expert,
            policy,
            c.label_smoothing,
            c.disc_trains_potential,
            c.disc_sees_potential,
            c.grad_penalty,
        )
        metrics = {
            "disc_loss": out.loss.detach().double(),
            "disc_acc_expert": out.correct_expert.double() / len(expert),
            "disc_acc_policy": out.correct_policy.double() / len(policy),
        }
        if out.grad_sq is not None:
            metrics["disc_grad_sq"] = out.grad_sq.double()
        return out.loss, metrics

    # ---------------------------------------------------------------------------------------- shaping

    def shaping_gradients(self, demo_indices: Sequence[int]) -> tuple[dict[str, float], dict[str, _F32]]:
        """Shaping metrics and the gradient of the weighted shaping loss; nothing changes."""
        losses = self._shaping(inputs.demo_indices(demo_indices))
        return _shaping_metrics(losses), self._gradients(losses.total)

    def shaping_step(self, demo_indices: Sequence[int] | None = None) -> dict[str, float]:
        """One Adam step of the weighted shaping loss (default: ``demos_per_step`` sampled demos).

        Raises:
            InvalidValueError: No annotated demos, an index out of range, or a non-finite loss.
        """
        if demo_indices is None:
            n_data, n_online = self._demos.counts
            # empty without demos: `_shaping` names the error
            indices = self._sampler.demo_indices(n_data, n_online, self._config.demos_per_step)
        else:
            indices = inputs.demo_indices(demo_indices)
        losses = self._shaping(indices)
        self._step("shape_adam", losses.total)
        return _shaping_metrics(losses)

    def _shaping(self, indices: list[int]) -> ShapingLosses:
        """The shaping losses over the demos at ``indices``, checked as the core checks them."""
        n = self.n_annotated
        if n == 0:
            raise InvalidValueError("no annotated demos: call add_annotated_demos first")
        outside = [i for i in indices if i >= n]
        if outside:
            raise InvalidValueError(
                f"demo index {outside[0]} out of range (the trainer holds {n} annotated demos)"
            )
        if not indices:
            raise InvalidValueError("shaping needs at least one annotated demo")
        losses = shaping_losses(self.net, self._demos.select(indices), self._config)
        total = float(losses.total.detach())
        if not np.isfinite(total):
            raise InvalidValueError(f"shaping loss contains a non-finite value ({total}) at flat index 0")
        return losses

    def warm_up(self, n_steps: int) -> dict[str, float]:
        """Fit the net to progress alone before training (see :meth:`phirl_gym.Trainer.warm_up`).

        Raises:
            ConfigError: A negative ``n_steps``.
            InvalidValueError: No annotated demos.
        """
        if n_steps < 0:
            raise ConfigError(f"n_steps must be non-negative, got {n_steps}")
        if self.n_annotated == 0:
            raise InvalidValueError("warm-up needs annotated demos: none were added")
        if self._config.normalize_obs:
            self.net.update_normalizer(self._demos.all_span_states)
        totals: dict[str, torch.Tensor | float] = {}
        self._shaping_steps(n_steps, totals)
        return _floats(totals)

    def _shaping_steps(self, n: int, totals: dict[str, torch.Tensor | float]) -> None:
        """``n`` sampled shaping steps; adds the mean of each loss to ``totals``."""
        for _ in range(n):
            _accumulate(totals, self.shaping_step(), n)

    # ------------------------------------------------------------------------------------------ round

    def train_round(self, expert: _core.Transitions, policy: _core.Transitions) -> dict[str, float]:
        """``n_disc`` discriminator steps on minibatches, then ``n_shape`` shaping steps; mean metrics.

        Minibatches and demos are drawn by the core's :class:`~phirl_gym._core.Sampler`, as the Rust
        backend draws them.

        Raises:
            ShapeError: A batch's width is not ``obs_dim``.
            InvalidValueError: Shaping is on (a non-zero weight and ``n_shape > 0``) but no demos were added.
        """
        config = self._config
        e, p = self._batches(expert, policy)
        shaping = config.shaping_enabled and config.n_shape > 0
        if shaping and self.n_annotated == 0:
            raise InvalidValueError("shaping weights are non-zero but no annotated demos were added")
        totals: dict[str, torch.Tensor | float] = {}
        for _ in range(config.n_disc):
            e_rows = self._sampler.minibatch_indices(len(e), config.disc_batch_size)
            p_rows = self._sampler.minibatch_indices(len(p), config.disc_batch_size)
            _accumulate(totals, self._discriminator_step(e.select(e_rows), p.select(p_rows)), config.n_disc)
        n_shape = config.n_shape if shaping else 0
        self._shaping_steps(n_shape, totals)
        totals["n_disc_steps"] = float(config.n_disc)
        totals["n_shape_steps"] = float(n_shape)
        self._n_rounds += 1
        return _floats(totals)

    # --------------------------------------------------------------------------------------- the net

    @torch.no_grad()
    def reward(self, obs: npt.ArrayLike) -> _F32:
        """``g`` of the current net: ``(N, obs_dim)`` -> ``(N,)`` float32."""
        x = self._tensor(inputs.observations(obs, "obs", self.obs_dim))
        return _numpy(self.net.g(self.net.normalize(x)))

    @torch.no_grad()
    def potential(self, obs: npt.ArrayLike) -> _F32:
        """``h`` of the current net."""
        x = self._tensor(inputs.observations(obs, "obs", self.obs_dim))
        return _numpy(self.net.h(self.net.normalize(x)))

    def clipped_potential(self, obs: npt.ArrayLike) -> _F32:
        """``h`` of each row clipped, per dimension, to :attr:`demo_range` (``potential`` without one)."""
        x = inputs.observations(obs, "obs", self.obs_dim)
        demo_range = self.demo_range
        return self.potential(x if demo_range is None else np.clip(x, *demo_range))

    @property
    def demo_range(self) -> tuple[_F32, _F32] | None:
        """Per-dimension ``(low, high)`` of the demonstrations' states, or None."""
        return None if self._demo_range is None else (self._demo_range[0].copy(), self._demo_range[1].copy())

    def set_demo_range(self, states: npt.ArrayLike) -> None:
        """Set :attr:`demo_range` to the per-dimension min and max of ``states`` ``(N, obs_dim)``."""
        x = inputs.range_states(states, "states", self.obs_dim)
        self._demo_range = (x.min(axis=0), x.max(axis=0))

    def set_level_anchors(self, start: npt.ArrayLike, end: npt.ArrayLike) -> None:
        """Anchor ``f_neg_top``'s threshold at ``level_from`` of the way from ``start``'s to ``end``'s."""
        self._level_anchors = (
            inputs.anchor_states(start, "start", self.obs_dim),
            inputs.anchor_states(end, "end", self.obs_dim),
        )
        self._fixed_threshold = None

    @property
    def level_threshold(self) -> float | None:
        """``level_from`` of the way between the anchors' mean clipped potentials.

        Without anchors: a loaded file's fixed threshold, or None.
        """
        if self._level_anchors is None:
            return self._fixed_threshold
        start, end = (float(self.clipped_potential(states).mean()) for states in self._level_anchors)
        return start + self._config.level_from * (end - start)

    def shaped(self, obs: npt.ArrayLike, next_obs: npt.ArrayLike, terminated: npt.ArrayLike) -> _F32:
        """``f`` of the current net; ``terminated`` ``(N,)`` bool or 0/1."""
        return self.policy_reward("f", obs, next_obs, terminated)

    @torch.no_grad()
    def policy_reward(
        self, kind: str, obs: npt.ArrayLike, next_obs: npt.ArrayLike, terminated: npt.ArrayLike
    ) -> _F32:
        """The policy's reward of ``kind`` (one of ``_core.REWARD_KINDS``) of the current net."""
        if kind not in _core.REWARD_KINDS:
            names = json.dumps(list(_core.REWARD_KINDS))  # the core's wording
            raise ConfigError(f"reward kind must be one of {names}, got {json.dumps(kind)}")
        # The core converts all three arrays before checking any of them.
        x, x_next = inputs.float_array(obs, "obs", 2), inputs.float_array(next_obs, "next_obs", 2)
        done = inputs.float_array(terminated, "terminated", 1)
        x, x_next = (
            inputs.observations(x, "obs", self.obs_dim),
            inputs.observations(x_next, "next_obs", self.obs_dim),
        )
        inputs.check_same_len(len(x), [("next_obs", len(x_next)), ("terminated", len(done))])
        inputs.check_finite(done, "terminated")
        demo_range = self.demo_range
        bounds = None if demo_range is None else (self._tensor(demo_range[0]), self._tensor(demo_range[1]))
        threshold = self.level_threshold if kind == "f_neg_top" else None
        if kind == "f_neg_top" and threshold is None:
            raise ConfigError(NO_LEVEL_THRESHOLD)
        return _numpy(
            self.net.policy_reward(
                kind, self._tensor(x), self._tensor(x_next), self._tensor(done), bounds, threshold
            )
        )

    def reward_net(self) -> _core.RewardNet:
        """A frozen snapshot of the current net as a Rust :class:`~phirl_gym.RewardNet`."""
        return self._as_core().reward_net()

    # ----------------------------------------------------------------------------------- state, files

    def state_dict(self) -> dict[str, npt.NDArray[np.floating]]:
        """Net tensors, normaliser (``obs_count`` float64) and Adam moments, named as the core names them."""
        state = self.net.arrays()
        for prefix in _OPTIMIZERS:
            optimizer = self._adam[prefix]
            for kind, key in (("m", "exp_avg"), ("v", "exp_avg_sq")):
                for name, param in self.net.named_parameters():
                    moment = optimizer.state.get(param, {}).get(key)
                    moment = torch.zeros_like(param) if moment is None else moment
                    state[f"{prefix}.{kind}.{name}"] = moment.detach().to("cpu", torch.float32).numpy().copy()
        return state

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the whole trainer state atomically, in the core's format (the core writes it)."""
        self._as_core().save(path)

    def _as_core(self) -> _core.Trainer:
        """A core trainer holding this state (no demos): the core's file writer and snapshot."""
        core = _core.Trainer(self.obs_dim, self._config, self._obs_keys)
        core.load_state_dict(self.state_dict(), self.adam_steps, self._n_rounds)
        core.set_sampler(self._sampler)
        if self._demo_range is not None:
            core.set_demo_range(np.stack(self._demo_range))
        if self._level_anchors is not None:
            core.set_level_anchors(*self._level_anchors)
        elif self._fixed_threshold is not None:
            core.set_fixed_level_threshold(self._fixed_threshold)
        return core

    def _load_state(self, state: dict[str, npt.NDArray[np.floating]], adam_steps: tuple[int, int]) -> None:
        """Load a core state dict (net, normaliser and Adam states) into torch."""
        self.net.load_arrays(state)
        for prefix, steps in zip(_OPTIMIZERS, adam_steps, strict=True):
            optimizer = self._adam[prefix]
            saved = optimizer.state_dict()
            saved["state"] = {
                i: {
                    "step": torch.tensor(float(steps)),
                    "exp_avg": torch.from_numpy(state[f"{prefix}.m.{name}"]),
                    "exp_avg_sq": torch.from_numpy(state[f"{prefix}.v.{name}"]),
                }
                for i, (name, _) in enumerate(self.net.named_parameters())
                if steps > 0
            }
            optimizer.load_state_dict(saved)

    # ---------------------------------------------------------------------------------------- helpers

    def _adam_step(self, prefix: str) -> int:
        steps = [int(s["step"]) for s in self._adam[prefix].state.values() if "step" in s]
        return max(steps, default=0)

    def _step(self, prefix: str, loss: torch.Tensor) -> None:
        """One Adam step of optimiser ``prefix`` on ``loss``.

        A parameter outside the loss's graph still steps with a zero gradient (moment decay and weight
        decay), as in the core; torch would skip a parameter whose ``.grad`` is None.
        """
        params = list(self.net.parameters())
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        for param, grad in zip(params, grads, strict=True):
            param.grad = torch.zeros_like(param) if grad is None else grad
        self._adam[prefix].step()
        for param in params:
            param.grad = None

    def _gradients(self, loss: torch.Tensor) -> dict[str, _F32]:
        names, params = zip(*self.net.named_parameters(), strict=True)
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        return {
            name: _numpy(torch.zeros_like(p) if g is None else g)
            for name, p, g in zip(names, params, grads, strict=True)
        }

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).to(self.device)

    def __repr__(self) -> str:
        return (
            f"TorchTrainer(obs_dim={self.obs_dim}, rounds={self._n_rounds}, "
            f"annotated_demos={self.n_annotated}, device={self.device})"
        )


def _numpy(tensor: torch.Tensor) -> _F32:
    return tensor.detach().to("cpu", torch.float32).numpy()


def _shaping_metrics(losses: ShapingLosses) -> dict[str, float]:
    values = (losses.r, losses.rr, losses.phi, losses.rank, losses.total)
    return _floats(dict(zip(_SHAPING_METRICS, values, strict=True)))


def _floats(metrics: dict[str, torch.Tensor | float]) -> dict[str, float]:
    """Python floats in the core's order (sorted by name)."""
    return {
        name: float(value.detach()) if isinstance(value, torch.Tensor) else float(value)
        for name, value in sorted(metrics.items())
    }


def _accumulate(totals: dict[str, torch.Tensor | float], metrics: dict, n_steps: int) -> None:
    """Add each metric's share of a mean over ``n_steps`` steps (the core adds ``value / n`` likewise)."""
    for name, value in metrics.items():
        totals[name] = totals.get(name, 0.0) + (1.0 / n_steps) * value


Trainer.register(TorchTrainer)

__all__ = ["TorchTrainer", "torch_device"]
