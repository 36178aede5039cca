"""The PHIRL math in torch: the parity oracle of the Rust core and the torch backend of the benchmarks.

Everything here is written independently of ``rust/`` from ARCHITECTURE.md section 3, with autograd
instead of hand-written gradients. The tests (``tests/test_parity.py``) assert that the Rust core and
this module agree on outputs, losses, gradients and Adam steps.

Conventions shared with the Rust core:

* inputs are normalised ``ŝ = (s - mean) / sqrt(var + 1e-8)`` (float32 statistics); the running
  statistics are updated in float64 from the float32 state with the parallel (Chan et al.) formula;
* ``f(s, a, s') = g(ŝ) + gamma * (1 - terminated) * h(ŝ') - h(ŝ)``;
* ``BCE(target, logit) = softplus(logit) - target * logit`` (binary cross-entropy with a soft target);
* the discriminator loss is ``0.5 * mean_expert BCE + 0.5 * mean_policy BCE`` (balanced even when the
  two batches differ in size), with targets ``1 - eps/2`` and ``eps/2`` (``eps = label_smoothing``);
* the four progress losses pool their terms over every demo of a step; pairs never mix demos;
* both optimisers are ``torch.optim.Adam`` (L2 weight decay added to the gradient) with separate states.

A model file is a safetensors file with the tensors of a torch state dict (``reward.0.weight``, ...,
``potential.0.weight``, ..., ``obs_mean``, ``obs_var``; trainer files add ``obs_count`` and optimiser
moments) and metadata ``format``, ``format_version``, ``gamma``, ``hidden``, ``obs_dim``, ``obs_keys``.

Example:
    >>> import numpy as np
    >>> from phirl_gym.config import TrainerConfig
    >>> trainer = TorchTrainer(obs_dim=3, config=TrainerConfig(hidden=(8, 8)))
    >>> rng = np.random.default_rng(0)
    >>> batch = TorchTransitions.from_numpy(
    ...     rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), np.zeros(4), np.zeros(4)
    ... )
    >>> sorted(trainer.discriminator_step(batch, batch))
    ['disc_acc_expert', 'disc_acc_policy', 'disc_loss']
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)
from torch import nn

from phirl_gym.config import TrainerConfig
from phirl_gym.errors import ModelFileError

FORMAT = "phirl_gym.reward_net"
"""Value of the ``format`` metadata key of a reward-net file."""
FORMAT_VERSION = 1
"""Version of the safetensors model format written and read here (the Rust ``FORMAT_VERSION``)."""
NORMALIZER_EPS = 1e-8
"""Added to the running variance before the square root in the input normaliser."""

_OPTIMIZER_PREFIXES = ("disc_adam.", "shape_adam.")
_Array = npt.ArrayLike
_Device = torch.device | str | None


def _mlp(obs_dim: int, hidden: Sequence[int], dtype: torch.dtype) -> nn.Sequential:
    """``Linear, ReLU, ..., Linear(-> 1)`` so that state-dict names are ``0.weight``, ``2.weight``, ..."""
    layers: list[nn.Module] = []
    width = obs_dim
    for size in hidden:
        layers += [nn.Linear(width, size, dtype=dtype), nn.ReLU()]
        width = size
    layers.append(nn.Linear(width, 1, dtype=dtype))
    return nn.Sequential(*layers)


def soft_bce_with_logits(target: torch.Tensor, logit: torch.Tensor) -> torch.Tensor:
    """Elementwise binary cross-entropy of ``logit`` against a soft ``target`` in [0, 1].

    Args:
        target: Soft labels (no gradient flows into them in the PHIRL losses).
        logit: Logits of the same shape.

    Returns:
        ``softplus(logit) - target * logit``, the numerically stable form of
        ``-(target * log σ(logit) + (1 - target) * log(1 - σ(logit)))``.
    """
    return F.softplus(logit) - target * logit


class TorchRewardNet(nn.Module):
    """AIRL state-only shaped reward net in torch: reward MLP ``g``, potential MLP ``h``, normaliser.

    The state dict has exactly the tensor names of the Rust ``RewardNet`` (plus ``obs_count``), so a
    file written by either side loads in the other.

    Args:
        obs_dim: Width of one observation.
        hidden: Hidden layer widths of both MLPs.
        gamma: Discount used in ``f``.
        obs_keys: Names of the observation keys, stored in the file metadata.
        seed: If given, the torch-default initialisation is drawn from this seed (without touching the
            global torch RNG). Weights do not match a Rust net of the same seed.
        dtype: Dtype of the MLP parameters and of the computations (float32 matches the Rust core;
            float64 gives an exact-arithmetic reference). The normaliser statistics are always float32
            (``obs_count`` float64), as in the Rust core.
        normalize_obs: Apply the input normaliser (``False``: the MLPs see raw observations).
        device: Torch device of the parameters.
    """

    obs_mean: torch.Tensor
    obs_var: torch.Tensor
    obs_count: torch.Tensor

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int] = (256, 256),
        gamma: float = 0.99,
        obs_keys: Sequence[str] | None = None,
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
        normalize_obs: bool = True,
        device: _Device = None,
    ) -> None:
        super().__init__()
        if obs_dim <= 0 or not hidden or any(int(h) <= 0 for h in hidden):
            raise ValueError(f"need obs_dim > 0 and non-empty positive hidden, got {obs_dim}, {hidden}")
        self.obs_dim = int(obs_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.gamma = float(gamma)
        self.obs_keys = None if obs_keys is None else [str(k) for k in obs_keys]
        self.dtype = dtype
        self.normalize_obs = normalize_obs
        if seed is None:
            self.reward = _mlp(self.obs_dim, self.hidden, dtype)
            self.potential = _mlp(self.obs_dim, self.hidden, dtype)
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self.reward = _mlp(self.obs_dim, self.hidden, dtype)
                self.potential = _mlp(self.obs_dim, self.hidden, dtype)
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim, dtype=torch.float32))
        self.register_buffer("obs_var", torch.ones(self.obs_dim, dtype=torch.float32))
        self.register_buffer("obs_count", torch.zeros(1, dtype=torch.float64))
        if device is not None:
            self.to(device)

    @property
    def device(self) -> torch.device:
        """Device of the parameters."""
        return self.obs_mean.device

    def _as_input(self, x: torch.Tensor | _Array) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device).to(self.dtype)

    def normalize(self, obs: torch.Tensor | _Array) -> torch.Tensor:
        """``ŝ = (s - mean) / sqrt(var + 1e-8)``, computed in the net's dtype.

        Args:
            obs: Observations ``(N, obs_dim)``.

        Returns:
            The normalised observations (unchanged, cast, when ``normalize_obs`` is off).
        """
        obs = self._as_input(obs)
        if not self.normalize_obs:
            return obs
        mean = self.obs_mean.to(self.dtype)
        var = self.obs_var.to(self.dtype)
        return (obs - mean) / torch.sqrt(var + NORMALIZER_EPS)

    def g(self, obs: torch.Tensor | _Array) -> torch.Tensor:
        """Disentangled reward ``g(ŝ)``: ``(N, obs_dim)`` -> ``(N,)``."""
        return self.reward(self.normalize(obs)).squeeze(-1)

    def h(self, obs: torch.Tensor | _Array) -> torch.Tensor:
        """Potential ``h(ŝ)``: ``(N, obs_dim)`` -> ``(N,)``."""
        return self.potential(self.normalize(obs)).squeeze(-1)

    def f(
        self,
        obs: torch.Tensor | _Array,
        next_obs: torch.Tensor | _Array,
        terminated: torch.Tensor | _Array,
    ) -> torch.Tensor:
        """Shaped reward ``f = g(ŝ) + gamma * (1 - terminated) * h(ŝ') - h(ŝ)``: ``(N,)``.

        Args:
            obs: States ``(N, obs_dim)``.
            next_obs: Next states ``(N, obs_dim)``.
            terminated: ``(N,)`` true terminations (bool or 0/1); truncation is not termination.

        Returns:
            ``f`` for every transition, shape ``(N,)``.
        """
        obs_hat = self.normalize(obs)
        next_hat = self.normalize(next_obs)
        n = obs_hat.shape[0]
        # One pass of the potential MLP over s and s' together.
        potentials = self.potential(torch.cat([obs_hat, next_hat])).squeeze(-1)
        not_done = 1.0 - self._as_input(terminated)
        return self.reward(obs_hat).squeeze(-1) + self.gamma * not_done * potentials[n:] - potentials[:n]

    @torch.no_grad()
    def update_normalizer(self, x: torch.Tensor | _Array) -> None:
        """Merge a batch ``(B, obs_dim)`` into the running mean/variance (float64 maths, float32 state).

        Args:
            x: Observations; an empty batch leaves the statistics unchanged.
        """
        x64 = torch.as_tensor(x, device=self.device).to(torch.float64).reshape(-1, self.obs_dim)
        n_b = x64.shape[0]
        if n_b == 0:
            return
        batch_mean = x64.mean(dim=0)
        batch_var = x64.var(dim=0, correction=0)
        mean = self.obs_mean.to(torch.float64)
        var = self.obs_var.to(torch.float64)
        n = self.obs_count.to(torch.float64)
        delta = batch_mean - mean
        total = n + n_b
        new_mean = mean + delta * n_b / total
        m2 = var * n + batch_var * n_b + delta * delta * n * n_b / total
        self.obs_mean.copy_(new_mean.to(torch.float32))
        self.obs_var.copy_((m2 / total).to(torch.float32))
        self.obs_count.copy_(total)

    def tensors(self, include_count: bool = False) -> dict[str, torch.Tensor]:
        """Every tensor by its file name, as contiguous float32 CPU tensors (detached copies).

        Args:
            include_count: Also return ``obs_count`` (as a trainer file does).

        Returns:
            Mapping of tensor name to tensor.
        """
        out = {
            name: t.detach().to("cpu", torch.float32).contiguous().clone()
            for name, t in self.state_dict().items()
            if name != "obs_count"
        }
        if include_count:
            out["obs_count"] = self.obs_count.detach().to("cpu", torch.float32).clone()
        return out

    def metadata(self) -> dict[str, str]:
        """The safetensors metadata of this net's file."""
        return {
            "format": FORMAT,
            "format_version": str(FORMAT_VERSION),
            "gamma": repr(self.gamma),
            "hidden": json.dumps(list(self.hidden)),
            "obs_dim": str(self.obs_dim),
            "obs_keys": json.dumps(self.obs_keys),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write a reward-net safetensors file (Rust ``RewardNet`` format) atomically.

        Args:
            path: Destination file.
        """
        from safetensors.torch import save_file

        path = Path(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            save_file(self.tensors(), tmp, metadata=self.metadata())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], dtype: torch.dtype = torch.float32, device: _Device = None
    ) -> TorchRewardNet:
        """Read a reward-net or trainer file written by the Rust core or by :meth:`save`.

        Args:
            path: A safetensors file.
            dtype: Parameter dtype of the returned net.
            device: Torch device of the returned net.

        Returns:
            The net, with ``obs_count`` restored when the file holds it (trainer files).

        Raises:
            ModelFileError: The file is missing, not safetensors, of another format or version, or
                lacks / misshapes a tensor.
        """
        from safetensors import SafetensorError, safe_open

        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"model file not found: {path}")
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = f.metadata() or {}
                tensors = {name: f.get_tensor(name) for name in f.keys()}  # noqa: SIM118 (not a dict)
        except (SafetensorError, OSError, ValueError, RuntimeError) as err:
            raise ModelFileError(f"cannot read model file {path}: {err}") from err
        return cls._from_parts(meta, tensors, str(path), dtype, device)

    @classmethod
    def _from_parts(
        cls,
        meta: Mapping[str, str],
        tensors: Mapping[str, torch.Tensor],
        where: str,
        dtype: torch.dtype,
        device: _Device,
    ) -> TorchRewardNet:
        if not str(meta.get("format", "")).startswith("phirl_gym."):
            raise ModelFileError(f"{where}: not a phirl_gym model file (format={meta.get('format')!r})")
        if meta.get("format_version") != str(FORMAT_VERSION):
            raise ModelFileError(
                f"{where}: unknown format_version {meta.get('format_version')!r} (expected {FORMAT_VERSION})"
            )
        try:
            obs_keys = json.loads(meta.get("obs_keys", "null"))
            net = cls(
                obs_dim=int(meta["obs_dim"]),
                hidden=tuple(json.loads(meta["hidden"])),
                gamma=float(meta["gamma"]),
                obs_keys=obs_keys,
                dtype=dtype,
                device=device,
            )
        except (KeyError, ValueError, TypeError) as err:
            raise ModelFileError(f"{where}: bad metadata ({err!r})") from err
        state = {k: v for k, v in tensors.items() if not k.startswith(_OPTIMIZER_PREFIXES)}
        net.load_named_tensors(state, where=where)
        return net

    @torch.no_grad()
    def load_named_tensors(self, tensors: Mapping[str, Any], where: str = "state dict") -> None:
        """Copy tensors (torch or numpy) by name into the net; ``obs_count`` is optional.

        Args:
            tensors: Mapping of the state-dict names to arrays. Optimiser-moment keys must be removed.
            where: Name of the source, for error messages.

        Raises:
            ModelFileError: A tensor is missing, unknown or has the wrong shape.
        """
        own = self.state_dict()
        missing = sorted(set(own) - set(tensors) - {"obs_count"})
        unknown = sorted(set(tensors) - set(own))
        if missing or unknown:
            raise ModelFileError(f"{where}: missing tensors {missing}, unknown tensors {unknown}")
        for name, value in tensors.items():
            src = torch.as_tensor(np.asarray(value) if not isinstance(value, torch.Tensor) else value)
            dst = own[name]
            if tuple(src.shape) != tuple(dst.shape):
                raise ModelFileError(
                    f"{where}: tensor {name} has shape {tuple(src.shape)}, expected {tuple(dst.shape)}"
                )
            dst.copy_(src.to(dst.dtype))


@dataclass
class TorchTransitions:
    """A batch of transitions as torch tensors.

    ``obs`` and ``next_obs`` are ``(N, D)``; ``terminated`` (0/1 floats) and ``log_pi`` are ``(N,)``.
    """

    obs: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    log_pi: torch.Tensor

    def __post_init__(self) -> None:
        n = self.obs.shape[0]
        if self.obs.ndim != 2 or self.next_obs.shape != self.obs.shape:
            raise ValueError(f"obs {tuple(self.obs.shape)} and next_obs {tuple(self.next_obs.shape)}")
        if self.terminated.shape != (n,) or self.log_pi.shape != (n,):
            raise ValueError(f"terminated and log_pi must have shape ({n},)")

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @classmethod
    def from_numpy(
        cls,
        obs: _Array,
        next_obs: _Array,
        terminated: _Array,
        log_pi: _Array,
        dtype: torch.dtype = torch.float32,
        device: _Device = None,
    ) -> TorchTransitions:
        """Convert arrays (any float dtype or layout) once: float32 first, as the Rust core does.

        Args:
            obs: ``(N, D)`` states.
            next_obs: ``(N, D)`` next states.
            terminated: ``(N,)`` bool or 0/1.
            log_pi: ``(N,)`` policy log-likelihoods of the actions.
            dtype: Dtype of the tensors (values are rounded to float32 first in any case).
            device: Torch device.

        Returns:
            The batch.
        """

        def conv(a: _Array) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(device=device, dtype=dtype)

        return cls(conv(obs), conv(next_obs), conv(terminated), conv(log_pi))


@dataclass
class TorchDemo:
    """An annotated demo as torch tensors.

    ``states`` is ``(T + 1, D)``, ``boundaries`` ``(K + 1,)`` int64 with ``0 <= b_0 < ... < b_K <= T``
    and ``progress`` ``(K + 1,)`` in [0, 100].
    """

    states: torch.Tensor
    boundaries: torch.Tensor
    progress: torch.Tensor

    def __post_init__(self) -> None:
        b = self.boundaries
        if self.states.ndim != 2 or b.ndim != 1 or b.shape[0] < 2 or self.progress.shape != b.shape:
            raise ValueError("need states (T+1, D), boundaries (K+1,) with K >= 1 and progress (K+1,)")
        if int(b[0]) < 0 or int(b[-1]) > self.states.shape[0] - 1 or bool((b[1:] <= b[:-1]).any()):
            raise ValueError(f"boundaries must satisfy 0 <= b_0 < ... < b_K <= T, got {b.tolist()}")

    @property
    def n_segments(self) -> int:
        """``K``."""
        return int(self.boundaries.shape[0]) - 1

    @classmethod
    def from_numpy(
        cls,
        states: _Array,
        boundaries: _Array,
        progress: _Array,
        dtype: torch.dtype = torch.float32,
        device: _Device = None,
    ) -> TorchDemo:
        """Convert arrays (float values are rounded to float32 first, as in the Rust core).

        Args:
            states: ``(T + 1, D)`` every state including the final one.
            boundaries: ``(K + 1,)`` integer boundaries.
            progress: ``(K + 1,)`` progress at each boundary state.
            dtype: Dtype of ``states`` and ``progress``.
            device: Torch device.

        Returns:
            The demo.
        """
        f32 = np.float32
        return cls(
            torch.from_numpy(np.ascontiguousarray(states, dtype=f32)).to(device=device, dtype=dtype),
            torch.as_tensor(np.asarray(boundaries).astype(np.int64), device=device),
            torch.from_numpy(np.ascontiguousarray(progress, dtype=f32)).to(device=device, dtype=dtype),
        )


@functools.lru_cache(maxsize=256)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs ``i < j`` of ``range(n)``."""
    i, j = np.triu_indices(n, k=1)
    return i.astype(np.int64), j.astype(np.int64)


@dataclass
class _PackedDemos:
    """Several demos flattened into index tensors so the losses run as a few batched ops."""

    g_states: torch.Tensor  # (R, D): the states of every segment step, demo after demo
    row_segment: torch.Tensor  # (R,): global segment of each row
    boundary_states: torch.Tensor  # (B,): states at every boundary, demo after demo
    progress: torch.Tensor  # (B,)
    seg_start: torch.Tensor  # (S,): global boundary index of b_{k-1} of each segment
    seg_end: torch.Tensor  # (S,): global boundary index of b_k
    segment_demo: torch.Tensor  # (S,): demo of each segment
    seg_pairs: tuple[torch.Tensor, torch.Tensor]  # segment pairs i < j of one demo
    boundary_pairs: tuple[torch.Tensor, torch.Tensor]  # boundary pairs i < j of one demo
    final_progress: torch.Tensor  # (n_demos,)

    @property
    def n_segments(self) -> int:
        return int(self.seg_end.shape[0])

    @property
    def n_demos(self) -> int:
        return int(self.final_progress.shape[0])


def _pack(demos: Sequence[TorchDemo], device: torch.device) -> _PackedDemos:
    if not demos:
        raise ValueError("shaping needs at least one annotated demo")
    g_states, b_states, progress = [], [], []
    ks = np.array([d.n_segments for d in demos], dtype=np.int64)
    seg_lengths = []
    seg_pi, seg_pj, bnd_pi, bnd_pj = [], [], [], []
    seg_offset = bnd_offset = 0
    for demo, k in zip(demos, ks, strict=True):
        b = demo.boundaries.to(demo.states.device)
        g_states.append(demo.states[int(b[0]) : int(b[-1])])
        b_states.append(demo.states[b])
        progress.append(demo.progress)
        seg_lengths.append((b[1:] - b[:-1]).cpu())
        i, j = _pairs(int(k))
        seg_pi.append(i + seg_offset)
        seg_pj.append(j + seg_offset)
        i, j = _pairs(int(k) + 1)
        bnd_pi.append(i + bnd_offset)
        bnd_pj.append(j + bnd_offset)
        seg_offset += int(k)
        bnd_offset += int(k) + 1

    def idx(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a, dtype=torch.int64, device=device)

    n_seg = int(ks.sum())
    first_boundary = np.concatenate([[0], np.cumsum(ks + 1)[:-1]])
    is_seg_end = np.ones(bnd_offset, dtype=bool)
    is_seg_end[first_boundary] = False
    seg_end = np.flatnonzero(is_seg_end)
    progress_t = torch.cat(progress).to(device)
    last_boundary = idx(np.cumsum(ks + 1) - 1)
    return _PackedDemos(
        g_states=torch.cat(g_states).to(device),
        row_segment=torch.repeat_interleave(idx(np.arange(n_seg)), torch.cat(seg_lengths).to(device)),
        boundary_states=torch.cat(b_states).to(device),
        progress=progress_t,
        seg_start=idx(seg_end - 1),
        seg_end=idx(seg_end),
        segment_demo=idx(np.repeat(np.arange(len(demos)), ks)),
        seg_pairs=(idx(np.concatenate(seg_pi)), idx(np.concatenate(seg_pj))),
        boundary_pairs=(idx(np.concatenate(bnd_pi)), idx(np.concatenate(bnd_pj))),
        final_progress=progress_t[last_boundary],
    )


class TorchTrainer:
    """Torch twin of the Rust ``Trainer``: a :class:`TorchRewardNet` and two Adam optimisers.

    Minibatch and demo sampling in :meth:`train_round` use a torch generator, so only the single-step
    methods are comparable with the Rust core number for number.

    Args:
        obs_dim: Width of one observation.
        config: Trainer hyper-parameters (defaults when None).
        obs_keys: Observation key names stored in saved files.
        dtype: Parameter / computation dtype (float32 matches the Rust core).
        device: Torch device.
    """

    def __init__(
        self,
        obs_dim: int,
        config: TrainerConfig | None = None,
        obs_keys: Sequence[str] | None = None,
        dtype: torch.dtype = torch.float32,
        device: _Device = None,
    ) -> None:
        self.config = config if config is not None else TrainerConfig()
        cfg = self.config
        self.net = TorchRewardNet(
            obs_dim,
            cfg.hidden,
            cfg.gamma,
            obs_keys=obs_keys,
            seed=cfg.seed,
            dtype=dtype,
            normalize_obs=cfg.normalize_obs,
            device=device,
        )
        self.disc_adam = self._adam(cfg.disc_lr)
        self.shape_adam = self._adam(cfg.shape_lr)
        self.annotated: list[TorchDemo] = []
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.n_rounds = 0

    def _adam(self, lr: float) -> torch.optim.Adam:
        cfg = self.config
        return torch.optim.Adam(
            self.net.parameters(),
            lr=lr,
            betas=tuple(cfg.adam_betas),
            eps=cfg.adam_eps,
            weight_decay=cfg.weight_decay,
            foreach=False,
        )

    @property
    def obs_dim(self) -> int:
        """Width of one observation."""
        return self.net.obs_dim

    # ----------------------------------------------------------------------------------------- state

    def load_state_dict_from_numpy(self, state: Mapping[str, Any]) -> None:
        """Load a Rust ``Trainer.state_dict()`` or ``RewardNet.state_dict()`` (numpy arrays by name).

        Optimiser moments (``disc_adam.*``, ``shape_adam.*``) are ignored: the torch Adam states are
        left as they are. ``obs_count`` is loaded when present.

        Args:
            state: Mapping of tensor names to arrays.
        """
        tensors = {k: v for k, v in state.items() if not k.startswith(_OPTIMIZER_PREFIXES)}
        self.net.load_named_tensors(tensors, where="state dict")

    def state_numpy(self) -> dict[str, np.ndarray]:
        """Every net tensor (and ``obs_count``) as float32 numpy arrays, by name."""
        return {k: v.numpy() for k, v in self.net.tensors(include_count=True).items()}

    def optimizer_state_numpy(self) -> dict[str, np.ndarray]:
        """Adam moments under the Rust trainer's names (``disc_adam.m.<name>``, ``shape_adam.v.<name>``...).

        Moments of a parameter that has not been stepped yet are zeros, as in a fresh Rust trainer.
        """
        out = {}
        for prefix, optimizer in (("disc_adam", self.disc_adam), ("shape_adam", self.shape_adam)):
            for name, param in self.net.named_parameters():
                state = optimizer.state.get(param, {})
                for key, moment in (("m", "exp_avg"), ("v", "exp_avg_sq")):
                    value = state.get(moment, torch.zeros_like(param))
                    out[f"{prefix}.{key}.{name}"] = value.detach().to("cpu", torch.float32).numpy().copy()
        return out

    def adam_steps(self) -> dict[str, int]:
        """Steps taken by each optimiser (``disc_adam``, ``shape_adam``)."""
        out = {}
        for prefix, optimizer in (("disc_adam", self.disc_adam), ("shape_adam", self.shape_adam)):
            steps = [int(s["step"]) for s in optimizer.state.values() if "step" in s]
            out[prefix] = max(steps, default=0)
        return out

    def add_annotated_demos(self, demos: Sequence[TorchDemo]) -> None:
        """Keep annotated demos for :meth:`train_round` / :meth:`shaping_step` without explicit demos."""
        self.annotated.extend(demos)

    def reward_net(self) -> TorchRewardNet:
        """An independent copy of the current net."""
        copy = TorchRewardNet(
            self.obs_dim,
            self.net.hidden,
            self.net.gamma,
            obs_keys=self.net.obs_keys,
            dtype=self.net.dtype,
            normalize_obs=self.net.normalize_obs,
            device=self.net.device,
        )
        copy.load_state_dict(self.net.state_dict())
        return copy

    # -------------------------------------------------------------------------------- discriminator

    def discriminator_loss(
        self, expert: TorchTransitions, policy: TorchTransitions
    ) -> dict[str, torch.Tensor]:
        """The AIRL discriminator loss with the current normaliser (which is not updated here).

        Args:
            expert: Demonstration transitions (label 1).
            policy: Policy transitions (label 0).

        Returns:
            ``disc_loss`` (differentiable), ``disc_acc_expert``, ``disc_acc_policy``, ``logits``.
        """
        if len(expert) == 0 or len(policy) == 0:
            raise ValueError("the discriminator needs non-empty expert and policy batches")
        n_e = len(expert)
        logits = self.net.f(
            torch.cat([expert.obs, policy.obs]),
            torch.cat([expert.next_obs, policy.next_obs]),
            torch.cat([expert.terminated, policy.terminated]),
        ) - torch.cat([expert.log_pi, policy.log_pi]).to(self.net.dtype)
        half_eps = 0.5 * self.config.label_smoothing
        logit_e, logit_p = logits[:n_e], logits[n_e:]
        loss_e = soft_bce_with_logits(torch.full_like(logit_e, 1.0 - half_eps), logit_e).mean()
        loss_p = soft_bce_with_logits(torch.full_like(logit_p, half_eps), logit_p).mean()
        with torch.no_grad():
            acc_e = (logit_e > 0).to(torch.float64).mean()
            acc_p = (logit_p < 0).to(torch.float64).mean()
        return {
            "disc_loss": 0.5 * loss_e + 0.5 * loss_p,
            "disc_acc_expert": acc_e,
            "disc_acc_policy": acc_p,
            "logits": logits.detach(),
        }

    def _update_normalizer_with(self, expert: TorchTransitions, policy: TorchTransitions) -> None:
        if self.config.normalize_obs:
            self.net.update_normalizer(torch.cat([expert.obs, expert.next_obs, policy.obs, policy.next_obs]))

    def discriminator_step(self, expert: TorchTransitions, policy: TorchTransitions) -> dict[str, float]:
        """Update the normaliser with all four observation sets, then one Adam step on this batch.

        Args:
            expert: Demonstration transitions.
            policy: Policy transitions.

        Returns:
            ``disc_loss``, ``disc_acc_expert``, ``disc_acc_policy`` of the forward pass of this step.
        """
        self._update_normalizer_with(expert, policy)
        out = self.discriminator_loss(expert, policy)
        self._adam_step(self.disc_adam, out["disc_loss"])
        return _metrics(out, ("disc_loss", "disc_acc_expert", "disc_acc_policy"))

    def discriminator_gradients(
        self, expert: TorchTransitions, policy: TorchTransitions
    ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """Loss metrics and the gradient of the disc loss for every parameter; nothing is updated."""
        out = self.discriminator_loss(expert, policy)
        grads = self._gradients(out["disc_loss"])
        return _metrics(out, ("disc_loss", "disc_acc_expert", "disc_acc_policy")), grads

    # -------------------------------------------------------------------------------------- shaping

    def shaping_losses(self, demos: Sequence[TorchDemo]) -> dict[str, torch.Tensor]:
        """The four progress losses (pooled over the demos) and their weighted sum.

        Args:
            demos: The demos of this step (at least one).

        Returns:
            ``loss_r``, ``loss_rr``, ``loss_phi``, ``loss_rank`` and ``loss_shape`` (all differentiable
            0-d tensors) plus ``segment_returns`` and ``demo_returns`` (detached).
        """
        cfg = self.config
        net = self.net
        packed = _pack(demos, net.device)
        kappa = cfg.progress_scale
        g = net.g(packed.g_states)
        returns = torch.zeros(packed.n_segments, dtype=g.dtype, device=g.device)
        returns = returns.index_add(0, packed.row_segment, g)
        h = net.h(packed.boundary_states)
        p_hat = packed.progress.to(g.dtype) / 100.0
        dp = p_hat[packed.seg_end] - p_hat[packed.seg_start]

        loss_r = soft_bce_with_logits(torch.sigmoid(kappa * dp), returns).mean()

        si, sj = packed.seg_pairs
        if si.numel() > 0:
            loss_rr = soft_bce_with_logits(
                torch.sigmoid(kappa * (dp[si] - dp[sj])), returns[si] - returns[sj]
            ).mean()
        else:
            loss_rr = returns.sum() * 0.0

        bi, bj = packed.boundary_pairs
        loss_phi = soft_bce_with_logits(torch.sigmoid(kappa * (p_hat[bj] - p_hat[bi])), h[bj] - h[bi]).mean()

        demo_returns = torch.zeros(packed.n_demos, dtype=g.dtype, device=g.device)
        demo_returns = demo_returns.index_add(0, packed.segment_demo, returns)
        success = packed.final_progress >= cfg.success_threshold
        if bool(success.any()) and bool((~success).any()):
            best_floor = demo_returns[success].min()
            loss_rank = F.relu(demo_returns[~success] - best_floor + cfg.rank_margin).mean()
        else:
            loss_rank = returns.sum() * 0.0

        loss_shape = cfg.w_r * loss_r + cfg.w_rr * loss_rr + cfg.w_phi * loss_phi + cfg.w_rank * loss_rank
        return {
            "loss_r": loss_r,
            "loss_rr": loss_rr,
            "loss_phi": loss_phi,
            "loss_rank": loss_rank,
            "loss_shape": loss_shape,
            "segment_returns": returns.detach(),
            "demo_returns": demo_returns.detach(),
        }

    def _demos(self, demos: Sequence[TorchDemo] | None) -> Sequence[TorchDemo]:
        if demos is not None:
            return demos
        if not self.annotated:
            raise ValueError("no annotated demos: pass demos or call add_annotated_demos first")
        n = len(self.annotated)
        k = min(self.config.demos_per_step, n) if self.config.demos_per_step > 0 else n
        chosen = torch.randperm(n, generator=self.generator)[:k].tolist()
        return [self.annotated[i] for i in chosen]

    def shaping_step(self, demos: Sequence[TorchDemo] | None = None) -> dict[str, float]:
        """One Adam step (shaping optimiser) on the weighted shaping loss; the normaliser is untouched.

        Args:
            demos: The demos of this step (default: ``demos_per_step`` sampled from the held demos).

        Returns:
            The unweighted losses and ``loss_shape``, computed before the step.
        """
        out = self.shaping_losses(self._demos(demos))
        self._adam_step(self.shape_adam, out["loss_shape"])
        return _metrics(out, _SHAPING_METRICS)

    def shaping_gradients(self, demos: Sequence[TorchDemo]) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """Loss metrics and the gradient of the weighted shaping loss; nothing is updated."""
        out = self.shaping_losses(demos)
        return _metrics(out, _SHAPING_METRICS), self._gradients(out["loss_shape"])

    # ---------------------------------------------------------------------------------------- round

    def _minibatch(self, batch: TorchTransitions) -> TorchTransitions:
        size = self.config.disc_batch_size
        if size <= 0 or len(batch) <= size:
            return batch
        idx = torch.randperm(len(batch), generator=self.generator)[:size].to(batch.obs.device)
        return TorchTransitions(batch.obs[idx], batch.next_obs[idx], batch.terminated[idx], batch.log_pi[idx])

    def train_round(
        self,
        expert: TorchTransitions,
        policy: TorchTransitions,
        demos: Sequence[TorchDemo] | None = None,
    ) -> dict[str, float]:
        """One alternating round: ``n_disc`` discriminator steps, then ``n_shape`` shaping steps.

        Each discriminator step draws ``disc_batch_size`` transitions from each set (without
        replacement; all of them when the set is smaller). Shaping steps run on ``demos`` if given,
        else on ``demos_per_step`` demos sampled from the held ones; they are skipped when every
        shaping weight is 0 or there are no demos.

        Args:
            expert: Demonstration transitions.
            policy: Policy transitions.
            demos: Demos for every shaping step of this round.

        Returns:
            Means over the steps of every metric, plus ``n_disc_steps`` and ``n_shape_steps``.
        """
        cfg = self.config
        history: dict[str, list[float]] = {}
        for _ in range(cfg.n_disc):
            for k, v in self.discriminator_step(self._minibatch(expert), self._minibatch(policy)).items():
                history.setdefault(k, []).append(v)
        n_shape = 0
        if cfg.shaping_enabled and (demos is not None or self.annotated):
            for _ in range(cfg.n_shape):
                for k, v in self.shaping_step(demos).items():
                    history.setdefault(k, []).append(v)
                n_shape += 1
        self.n_rounds += 1
        out = {k: float(np.mean(v)) for k, v in history.items()}
        out["n_disc_steps"] = float(cfg.n_disc)
        out["n_shape_steps"] = float(n_shape)
        return out

    # -------------------------------------------------------------------------------------- helpers

    def _gradients(self, loss: torch.Tensor) -> dict[str, np.ndarray]:
        names, params = zip(*self.net.named_parameters(), strict=True)
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        return {
            name: (torch.zeros_like(p) if gr is None else gr).detach().cpu().numpy()
            for name, p, gr in zip(names, params, grads, strict=True)
        }

    def _adam_step(self, optimizer: torch.optim.Adam, loss: torch.Tensor) -> None:
        params = list(self.net.parameters())
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        # A parameter outside the graph still takes a step with a zero gradient (moment decay and
        # weight decay), as in the Rust core; torch would skip a parameter whose .grad is None.
        for p, gr in zip(params, grads, strict=True):
            p.grad = torch.zeros_like(p) if gr is None else gr
        optimizer.step()
        for p in params:
            p.grad = None


_SHAPING_METRICS = ("loss_r", "loss_rr", "loss_phi", "loss_rank", "loss_shape")


def _metrics(out: Mapping[str, torch.Tensor], names: Sequence[str]) -> dict[str, float]:
    return {name: float(out[name].detach()) for name in names}


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "TorchDemo",
    "TorchRewardNet",
    "TorchTrainer",
    "TorchTransitions",
    "soft_bce_with_logits",
]
