"""The AIRL discriminator loss and the four progress-shaping losses in torch, differentiated by autograd.

The same definitions as ``rust/airl.rs`` and ``rust/shaping.rs`` (which derive their gradients by hand):

* ``BCE(t, x) = softplus(x) - t·x``, binary cross-entropy of logit ``x`` against a soft target ``t``;
* discriminator: logits ``f(s, a, s') - log π(a|s)``, loss ``½·mean_demo BCE(1 - ε/2, ·) + ½·mean_policy
  BCE(ε/2, ·)`` (balanced whatever the two batch sizes; ``ε`` is the label smoothing);
* with segment returns ``G_k = Σ g(ŝ_t)`` over the steps of segment ``k`` and ``h_k = h(ŝ_{b_k})``:
  ``loss_r = mean_k BCE(σ(κΔp̂_k), G_k)`` (eq. 5), ``loss_rr = mean BCE(σ(κ(Δp̂_i − Δp̂_j)), G_i − G_j)``
  over segment pairs of one demo (eq. 6), ``loss_phi = mean BCE(σ(κ(p̂_j − p̂_i)), h_j − h_i)`` over
  boundary pairs of one demo (eq. 7), and ``loss_rank = mean_failed max(0, G(d) − min_successful G(d') +
  margin)`` (eq. 8, 0 unless the step holds both kinds). Pairs never mix demos; terms pool over the step.
* with ``shape_form`` "corr", eq. 5 is ``1 − ρ(G_k, Δp̂_k)`` and eq. 7 ``1 − ρ(h_k, p̂_k)``: Pearson's ρ
  pooled over the step (variances plus ``CORR_EPS``).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)

from phirl_gym.config import TrainerConfig
from phirl_gym.torch_backend.demos import StepDemos
from phirl_gym.torch_backend.inputs import TransitionTensors
from phirl_gym.torch_backend.net import TorchRewardNet


def soft_bce_with_logits(target: torch.Tensor, logit: torch.Tensor) -> torch.Tensor:
    """Elementwise ``softplus(logit) - target * logit``: the stable BCE of ``logit`` against ``target``."""
    return F.softplus(logit) - target * logit


class DiscriminatorLoss(NamedTuple):
    """One discriminator evaluation (tensors on the net's device)."""

    loss: torch.Tensor
    """0-d, differentiable."""
    correct_expert: torch.Tensor
    """Number of demonstration logits > 0."""
    correct_policy: torch.Tensor
    """Number of policy logits < 0."""
    logits: torch.Tensor
    """``(n_expert + n_policy,)`` detached logits, demonstrations first."""
    grad_sq: torch.Tensor | None
    """Detached mean squared norm of the penalised gradient (only with a gradient penalty)."""


def discriminator_loss(
    net: TorchRewardNet,
    expert: TransitionTensors,
    policy: TransitionTensors,
    label_smoothing: float,
    train_potential: bool = True,
    sees_potential: bool = True,
    grad_penalty: float = 0.0,
) -> DiscriminatorLoss:
    """The AIRL discriminator loss of ``net`` on demonstration (label 1) and policy (label 0) transitions.

    Args:
        net: The reward net (its normaliser is not updated here).
        expert: Demonstration transitions.
        policy: Policy transitions.
        label_smoothing: ``ε``: targets ``1 - ε/2`` and ``ε/2``.
        train_potential: False: no gradient reaches ``h`` (``TrainerConfig.disc_trains_potential``).
        sees_potential: False: the logit is ``g − log π`` (``TrainerConfig.disc_sees_potential``).
        grad_penalty: ``λ`` of ``λ·mean ‖∇ logit‖²`` (``TrainerConfig.grad_penalty``): the gradient of the
            trained part of the logit with respect to the normalised states (``ŝ`` and, when ``h`` is
            trained, ``ŝ'``); 0: none.

    Returns:
        The loss, the counts of correctly classified transitions and the mean squared gradient norm.
    """
    both = TransitionTensors.cat(expert, policy)
    penalised = grad_penalty > 0.0
    obs_hat = net.normalize(both.obs).requires_grad_(penalised)
    next_hat = net.normalize(both.next_obs).requires_grad_(penalised)
    if sees_potential:
        f = net.shaped_normalized(obs_hat, next_hat, both.terminated, potential_grad=train_potential)
    else:
        f = net.g(obs_hat)
    grad_sq = None
    if penalised:
        inputs = [obs_hat, next_hat] if sees_potential and train_potential else [obs_hat]
        slopes = torch.autograd.grad(f.sum(), inputs, create_graph=True)
        grad_sq = sum(slope.square().sum() for slope in slopes) / len(f)
    logits = f - both.log_pi.to(net.dtype)
    logit_e, logit_p = logits[: len(expert)], logits[len(expert) :]
    half = 0.5 * label_smoothing
    loss_e = soft_bce_with_logits(torch.full_like(logit_e, 1.0 - half), logit_e).mean()
    loss_p = soft_bce_with_logits(torch.full_like(logit_p, half), logit_p).mean()
    loss = 0.5 * loss_e + 0.5 * loss_p
    return DiscriminatorLoss(
        loss=loss if grad_sq is None else loss + grad_penalty * grad_sq,
        correct_expert=(logit_e > 0).sum(),
        correct_policy=(logit_p < 0).sum(),
        logits=logits.detach(),
        grad_sq=None if grad_sq is None else grad_sq.detach(),
    )


#: Added to both variances of :func:`corr_loss` (the core's ``CORR_EPS``).
CORR_EPS = 1e-6


def corr_loss(values: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
    """``1 − ρ(values, signal)``, Pearson's correlation; 0 with fewer than two entries or a flat signal."""
    if values.numel() < 2 or bool(torch.all(signal == signal[0])):
        return values.new_zeros(())
    dv, ds = values - values.mean(), (signal - signal.mean()).to(values.dtype)
    spread_v, spread_s = (dv.square().mean() + CORR_EPS).sqrt(), (ds.square().mean() + CORR_EPS).sqrt()
    return 1.0 - (dv * ds).mean() / (spread_v * spread_s)


def reward_loss(returns: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 5: ``mean_k BCE(σ(κΔp̂_k), G_k)`` over every segment of the step."""
    return soft_bce_with_logits(target, returns).mean()


def reward_pairs_loss(
    returns: torch.Tensor, pairs: tuple[torch.Tensor, torch.Tensor], target: torch.Tensor
) -> torch.Tensor:
    """Eq. 6: ``mean BCE(σ(κ(Δp̂_i − Δp̂_j)), G_i − G_j)`` over segment pairs; 0 when there are none."""
    i, j = pairs
    if i.numel() == 0:
        return returns.new_zeros(())
    return soft_bce_with_logits(target, returns[i] - returns[j]).mean()


def potential_pairs_loss(
    potentials: torch.Tensor, pairs: tuple[torch.Tensor, torch.Tensor], target: torch.Tensor
) -> torch.Tensor:
    """Eq. 7: ``mean BCE(σ(κ(p̂_j − p̂_i)), h_j − h_i)`` over the given boundary pairs ``i < j``."""
    i, j = pairs
    return soft_bce_with_logits(target, potentials[j] - potentials[i]).mean()


def rank_loss(
    demo_returns: torch.Tensor, successful: torch.Tensor, failed: torch.Tensor, margin: float
) -> torch.Tensor:
    """Eq. 8: failed demos must earn less than the worst successful one (hinge with ``margin``).

    Args:
        demo_returns: ``(n_demos,)`` return of each demo of the step.
        successful: Indices of the successful demos.
        failed: Indices of the failed demos.
        margin: Margin of the hinge.

    Returns:
        ``mean_failed max(0, G(d) − min_successful G(d') + margin)``; 0 unless both kinds are present. The
        gradient reaches the first successful demo of least return only, as in the core.
    """
    if successful.numel() == 0 or failed.numel() == 0:
        return demo_returns.new_zeros(())
    success_returns = demo_returns[successful]
    worst = success_returns[torch.argmin(success_returns)]
    return F.relu(demo_returns[failed] - worst + margin).mean()


class ShapingLosses(NamedTuple):
    """The unweighted losses of one shaping evaluation and their weighted sum (0-d tensors)."""

    r: torch.Tensor
    rr: torch.Tensor
    phi: torch.Tensor
    rank: torch.Tensor
    total: torch.Tensor
    demo_returns: torch.Tensor
    """``(n_demos,)`` detached return of each demo of the step."""


def shaping_losses(net: TorchRewardNet, step: StepDemos, config: TrainerConfig) -> ShapingLosses:
    """The four progress losses over the step's demos and ``w_r·r + w_rr·rr + w_phi·phi + w_rank·rank``.

    Args:
        net: The reward net (normaliser as it is).
        step: The demos of the step.
        config: Weights (``w_*``) and ``rank_margin``; ``κ`` and the success threshold are in ``step``.

    Returns:
        The losses, differentiable.
    """
    per_step = net.g(net.normalize(step.g_states))
    if config.shape_target == "f":  # f without log π: g(s_t) + γ h(s_{t+1}) − h(s_t) on every annotated step
        h_span = net.h(net.normalize(step.span_states))
        at = torch.arange(len(per_step), device=per_step.device) + step.segment_demo[step.row_segment]
        per_step = per_step + net.gamma * h_span[at + 1] - h_span[at]
    returns = per_step.new_zeros(step.n_segments).index_add(0, step.row_segment, per_step)
    potentials = net.h(net.normalize(step.boundary_states))
    demo_returns = returns.new_zeros(step.n_demos).index_add(0, step.segment_demo, returns)
    corr = config.shape_form == "corr"
    r = corr_loss(returns, step.segment_gains) if corr else reward_loss(returns, step.r_target)
    rr = reward_pairs_loss(returns, step.seg_pairs, step.rr_target)
    if corr:
        phi = corr_loss(potentials, step.boundary_levels)
    elif config.phi_pairs == "all":  # every pair of the step's boundaries, across demos
        i, j = torch.triu_indices(len(potentials), len(potentials), 1, device=potentials.device)
        levels = step.boundary_levels
        target = torch.sigmoid(config.progress_scale * (levels[j] - levels[i]))
        phi = potential_pairs_loss(potentials / config.potential_scale, (i, j), target)
    else:
        phi = potential_pairs_loss(potentials / config.potential_scale, step.boundary_pairs, step.phi_target)
    rank = rank_loss(demo_returns, step.successful, step.failed, config.rank_margin)
    total = config.w_r * r + config.w_rr * rr + config.w_phi * phi + config.w_rank * rank
    return ShapingLosses(r, rr, phi, rank, total, demo_returns.detach())


__all__ = [
    "CORR_EPS",
    "DiscriminatorLoss",
    "ShapingLosses",
    "corr_loss",
    "discriminator_loss",
    "potential_pairs_loss",
    "rank_loss",
    "reward_loss",
    "reward_pairs_loss",
    "shaping_losses",
    "soft_bce_with_logits",
]
