"""The AIRL state-only shaped reward net in torch: reward MLP ``g``, potential MLP ``h``, input normaliser.

The same equations as ``rust/reward.rs`` and ``rust/nn.rs``, with the same tensor names (a torch
``nn.Sequential`` state dict: ``reward.0.weight`` of shape ``(out, in)``, ``reward.0.bias``, ...,
``potential.0.weight``, ..., ``obs_mean``, ``obs_var``, ``obs_count``), so tensors move between the two
by name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn

NORMALIZER_EPS = 1e-8
"""Added to the running variance before the square root (``ŝ = (s - mean) / sqrt(var + 1e-8)``)."""


def _mlp(n_in: int, hidden: Sequence[int], dtype: torch.dtype, device: torch.device) -> nn.Sequential:
    """``Linear, ReLU, ..., Linear(-> 1)``: state-dict names ``0.weight``, ``2.weight``, ..."""
    layers: list[nn.Module] = []
    width = n_in
    for size in hidden:
        layers += [nn.Linear(width, size, dtype=dtype, device=device), nn.ReLU()]
        width = size
    layers.append(nn.Linear(width, 1, dtype=dtype, device=device))
    return nn.Sequential(*layers)


class TorchRewardNet(nn.Module):
    """``f(s, a, s') = g(ŝ) + gamma * (1 - terminated) * h(ŝ') - h(ŝ)`` with a running input normaliser.

    The weights start as torch's defaults; :class:`~phirl_gym.torch_backend.TorchTrainer` replaces them
    with the Rust core's initialisation (:meth:`load_arrays`), so both backends start from the same net.
    The normaliser statistics are float32 (``obs_count`` float64) whatever ``dtype`` is, as in the core.

    Args:
        obs_dim: Width of one observation.
        hidden: Hidden layer widths of both MLPs.
        gamma: Discount used in ``f``.
        level_weight: Weight of the potential's level in ``f_neg_level``.
        dtype: Dtype of the parameters and of the computations (float32 is the product; float64 gives an
            exact-arithmetic reference when judging float32 rounding).
        device: Torch device of every tensor.
    """

    obs_mean: torch.Tensor
    obs_var: torch.Tensor
    obs_count: torch.Tensor

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int],
        gamma: float,
        level_weight: float,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        device = torch.device(device)
        self.obs_dim = int(obs_dim)
        self.gamma = float(gamma)
        self.level_weight = float(level_weight)
        self.dtype = dtype
        self.reward = _mlp(self.obs_dim, hidden, dtype, device)
        self.potential = _mlp(self.obs_dim, hidden, dtype, device)
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim, dtype=torch.float32, device=device))
        self.register_buffer("obs_var", torch.ones(self.obs_dim, dtype=torch.float32, device=device))
        self.register_buffer("obs_count", torch.zeros(1, dtype=torch.float64, device=device))

    @property
    def device(self) -> torch.device:
        """Device of every tensor of the net."""
        return self.obs_mean.device

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """``ŝ = (s - mean) / sqrt(var + 1e-8)`` of ``(N, obs_dim)`` observations, in the net's dtype."""
        return ((obs.to(torch.float32) - self.obs_mean) / torch.sqrt(self.obs_var + NORMALIZER_EPS)).to(
            self.dtype
        )

    def g(self, obs_hat: torch.Tensor) -> torch.Tensor:
        """Reward MLP on normalised observations: ``(N, obs_dim)`` -> ``(N,)``."""
        return self.reward(obs_hat).squeeze(-1)

    def h(self, obs_hat: torch.Tensor) -> torch.Tensor:
        """Potential MLP on normalised observations: ``(N, obs_dim)`` -> ``(N,)``."""
        return self.potential(obs_hat).squeeze(-1)

    def shaped(
        self, obs: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor, potential_grad: bool = True
    ) -> torch.Tensor:
        """``f`` of raw transitions, ``h`` in one pass over ``s`` and ``s'``.

        Args:
            obs: States ``(N, obs_dim)``.
            next_obs: Next states ``(N, obs_dim)``.
            terminated: ``(N,)`` 0/1 true terminations (time-limit truncation is not termination).
            potential_grad: False: ``h`` enters as a constant (no gradient reaches its parameters).

        Returns:
            ``f`` of every transition, shape ``(N,)``.
        """
        obs_hat, next_hat = self.normalize(obs), self.normalize(next_obs)
        return self.shaped_normalized(obs_hat, next_hat, terminated, potential_grad)

    def shaped_normalized(
        self,
        obs_hat: torch.Tensor,
        next_hat: torch.Tensor,
        terminated: torch.Tensor,
        potential_grad: bool = True,
    ) -> torch.Tensor:
        """:meth:`shaped` of normalised states ``ŝ``, ``ŝ'`` (differentiable with respect to them)."""
        n = obs_hat.shape[0]
        potentials = self.h(torch.cat([obs_hat, next_hat]))
        if not potential_grad:
            potentials = potentials.detach()
        not_done = 1.0 - terminated.to(self.dtype)
        return self.g(obs_hat) + self.gamma * not_done * potentials[n:] - potentials[:n]

    def policy_reward(
        self,
        kind: str,
        obs: torch.Tensor,
        next_obs: torch.Tensor,
        terminated: torch.Tensor,
        demo_range: tuple[torch.Tensor, torch.Tensor] | None,
        level_threshold: float | None = None,
    ) -> torch.Tensor:
        """The policy's reward of ``kind`` (``RewardNet.policy_reward`` in ``rust/reward.rs``).

        ``kind`` is one of ``_core.REWARD_KINDS`` (checked by the caller); ``demo_range`` is the
        ``(low, high)`` ``f_neg_level`` and ``f_neg_top`` clip the potential's states to (None: no
        clipping); ``level_threshold`` is where ``f_neg_top`` starts paying the level (needed for it).
        """
        if kind == "f":
            return self.shaped(obs, next_obs, terminated)
        g = self.g(self.normalize(obs))
        if kind == "g":
            return g
        if kind == "gail":
            return torch.nn.functional.softplus(g)
        level = kind in ("f_neg_level", "f_neg_top")
        if level and demo_range is not None:
            obs, next_obs = torch.clamp(obs, *demo_range), torch.clamp(next_obs, *demo_range)
        h, h_next = self.h(self.normalize(obs)), self.h(self.normalize(next_obs))
        live = 1.0 - terminated.to(self.dtype)
        weight = self.level_weight if level else 0.0
        paid = h_next
        if kind == "f_neg_top":
            if level_threshold is None:
                raise ValueError("f_neg_top needs level_threshold")
            paid = torch.clamp(h_next - level_threshold, min=0.0)
        return torch.nn.functional.logsigmoid(g) + self.gamma * live * h_next - h + weight * paid

    @torch.no_grad()
    def update_normalizer(self, x: torch.Tensor) -> None:
        """Merge a batch ``(B, obs_dim)`` into the running statistics (Chan et al., float64 maths).

        Args:
            x: Observations; an empty batch changes nothing.
        """
        n_b = x.shape[0]
        if n_b == 0:
            return
        x64 = x.to(torch.float64)
        batch_mean = x64.mean(dim=0)
        batch_var = x64.var(dim=0, correction=0)
        mean, var = self.obs_mean.to(torch.float64), self.obs_var.to(torch.float64)
        count = self.obs_count.to(torch.float64)
        total = count + n_b
        delta = batch_mean - mean
        m2 = var * count + batch_var * n_b + delta * delta * count * n_b / total
        self.obs_mean.copy_(mean + delta * n_b / total)
        self.obs_var.copy_(m2 / total)
        self.obs_count.copy_(total)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every tensor by its name, in the core's order, as numpy copies (float32; ``obs_count`` float64)."""
        tensors = [*self.named_parameters(), *self.named_buffers()]
        return {
            name: t.detach().to("cpu", torch.float64 if name == "obs_count" else torch.float32).numpy().copy()
            for name, t in tensors
        }

    @torch.no_grad()
    def load_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Copy tensors by name (the keys of :meth:`arrays`; other keys are ignored).

        Args:
            arrays: Arrays of the shapes of this net's tensors (as the core's ``state_dict()`` gives).
        """
        for name, tensor in self.state_dict().items():
            tensor.copy_(torch.from_numpy(np.asarray(arrays[name])).to(tensor.dtype))


__all__ = ["NORMALIZER_EPS", "TorchRewardNet"]
