"""Behaviour cloning of the demonstrations into SAC's actor: before training, and beside SAC's loss.

- :func:`clone`: fit the actor's deterministic action ``tanh(μ(s))`` to the demos' actions (mean squared
  error, as robomimic's BC) for a number of Adam steps, and its log std to that of a std
  (``RunConfig.demos.bc_std``, default :data:`CLONE_STD`).
  With no RL after it this is the BC baseline; before SAC it is a BC-initialised actor
  (``RunConfig.demos.bc_steps``) that explores around the demos' actions rather than with SB3's initial std of
  about 1, under which a cloned mean acts almost at random.
- :class:`BCTerm`: adds ``weight · MSE`` on a fresh demo batch to every SAC actor update
  (``RunConfig.demos.bc_weight``), as TD3+BC does: :class:`~phirl_gym.sac.DemoSAC` accumulates its gradient
  just before the actor's optimiser steps. SB3's own loss and schedule are untouched. With ``q_filter``
  (``RunConfig.demos.bc_q_filter``) only the demo actions the critic values above the actor's own count (Nair
  et al., 2018), so the learned reward decides where the demos are followed. With ``q_scale``
  (``RunConfig.demos.bc_q_scale``) the weight is per unit of the critic's mean ``|Q|``, TD3+BC's
  normalisation, so the term keeps its weight against SAC's as the reward's scale moves.
- :func:`rank_demos`: every demo scored by the progress per step PHIRL's warmed-up potential sees it
  make (the warm-up fits ``h`` to the annotated demos' progress): with ``RunConfig.demos.bc_keep`` < 1 the
  clone and the BC term use only the best-ranked share, the operators who get the task done quickly.
- :func:`successful_demos`: the label-free choices of demos (``RunConfig.demos.bc_demos`` ``successful`` and
  ``shortest``): the demos a success detector keeps, in the dataset's order or shortest first.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC

from phirl_gym._core import Trainer
from phirl_gym.errors import DatasetError
from phirl_gym.expert import Demonstrations, ExpertData
from phirl_gym.sac_policy import kept_clone, min_q
from phirl_gym.setting_groups import DemoSettings

#: The std (before the tanh) a cloned actor explores with, unless the run sets ``bc_std``.
CLONE_STD: float = DemoSettings.bc_std


def _fit(
    model: SAC, obs: torch.Tensor, actions: torch.Tensor, std: float = CLONE_STD
) -> tuple[torch.Tensor, ...]:
    """The deterministic action, its squared error per demo, and log std's squared distance to ``std``'s."""
    mean, log_std, _ = model.actor.get_action_dist_params(obs)
    std_error = torch.mean((log_std - math.log(std)) ** 2)
    action = torch.tanh(mean)
    return action, torch.mean((action - actions) ** 2, dim=1), std_error


class _DemoBatches:
    """Random demo batches as tensors on the model's device."""

    def __init__(self, model: SAC, expert: ExpertData, batch_size: int, seed: int) -> None:
        device = model.device
        self.obs = torch.as_tensor(expert.obs, device=device)
        self.actions = torch.as_tensor(np.clip(expert.actions, -1.0, 1.0), device=device)
        self.batch_size = min(batch_size, len(expert))
        self.rng = np.random.default_rng(seed)

    def draw(self) -> tuple[torch.Tensor, torch.Tensor]:
        idx = torch.as_tensor(self.rng.integers(0, len(self.obs), self.batch_size))
        return self.obs[idx], self.actions[idx]


def clone(
    model: SAC,
    expert: ExpertData,
    steps: int,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    std: float = CLONE_STD,
) -> list[float]:
    """Fit ``model``'s actor to the demos for ``steps`` Adam steps; returns the action's MSE every 1000.

    The actor's std (before the tanh) is fitted to ``std`` everywhere. The actor's own optimiser is left
    as it was (a separate Adam does the cloning). A policy that keeps the clone to propose its actions
    (``policy_kwargs.clone_choice``) keeps this one.
    """
    batches = _DemoBatches(model, expert, batch_size, seed)
    optimizer = torch.optim.Adam(model.actor.parameters(), lr=lr)
    model.actor.set_training_mode(True)
    losses = []
    for step in range(steps):
        _, errors, std_error = _fit(model, *batches.draw(), std=std)
        loss = errors.mean()
        optimizer.zero_grad()
        (loss + std_error).backward()
        optimizer.step()
        if step % 1000 == 0 or step == steps - 1:
            losses.append(loss.item())
    model.actor.set_training_mode(False)
    if kept_clone(model.policy) is not None:
        model.policy.keep_clone()  # type: ignore[attr-defined]
    return losses


class BCTerm:
    """``weight · MSE`` of the actor's deterministic action on demos, added to each SAC actor update.

    :meth:`add_gradient` backpropagates the BC loss of a fresh demo batch; :class:`~phirl_gym.sac.DemoSAC`
    calls it just before its actor's optimiser steps, when SAC's actor loss has just been backpropagated
    into the same gradients. With ``q_filter`` a demo's error counts only where
    ``Q(s, a_demo) > Q(s, π(s))``; the loss stays a mean over the whole batch, so ``weight`` means the
    same with and without the filter. With ``q_scale`` the loss is weighted ``weight · mean |Q(s, π(s))|``
    over the batch (no gradient through the scale): TD3+BC's ``λ = α / mean |Q|`` on SAC's Q term is the
    same ratio with ``α = 1 / weight``, so TD3+BC's 2.5 is a weight of 0.4.
    """

    def __init__(
        self,
        model: SAC,
        expert: ExpertData,
        weight: float,
        q_filter: bool = False,
        seed: int = 0,
        q_scale: bool = False,
    ) -> None:
        self.model, self.weight, self.q_filter, self.q_scale = model, weight, q_filter, q_scale
        self.batches = _DemoBatches(model, expert, model.batch_size, seed)
        self.last_loss = float("nan")
        self.last_kept = 1.0  # share of the demo batch the Q filter kept
        self.last_weight = weight  # the weight the last batch's loss had (q_scale: times mean |Q|)

    def state(self) -> dict[str, Any]:
        """Picklable state for checkpoints (the demo sampler's RNG)."""
        return {"rng": self.batches.rng.bit_generator.state}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.batches.rng.bit_generator.state = state["rng"]

    def add_gradient(self) -> None:
        """Backpropagate ``weight ·`` the BC loss of a fresh demo batch into the actor's gradients."""
        obs, actions = self.batches.draw()
        action, errors, _ = _fit(self.model, obs, actions)
        weight, kept = self.weight, None
        if self.q_filter or self.q_scale:
            with torch.no_grad():  # the filter and the scale are read off the critic, not trained through
                q_actor = min_q(self.model.critic, obs, action)[:, 0]
                if self.q_filter:
                    kept = (min_q(self.model.critic, obs, actions)[:, 0] > q_actor).float()
                if self.q_scale:
                    weight = self.weight * q_actor.abs().mean().item()
        if kept is not None:
            self.last_kept = kept.mean().item()
            errors = errors * kept
        loss = errors.mean()
        (weight * loss).backward()
        self.last_loss, self.last_weight = loss.item(), weight


def rank_demos(demos: Demonstrations, trainer: Trainer) -> list[tuple[str, float]]:
    """Every demo's name and score, highest first: ``(h(last state) − h(first state)) / actions``.

    After PHIRL's warm-up (``RunConfig.demos.shape_warmup``) the potential ``h`` follows the annotated demos'
    progress, so the score is the progress per step the reward sees each demo make: a failed demo gains
    little, a hesitant one gains it slowly. Ties keep the dataset's order.
    """
    dataset = demos.dataset
    firsts = np.stack([dataset.flat_obs(d, demos.obs_keys)[0] for d in dataset.demos])
    lasts = np.stack([dataset.flat_next_obs(d, demos.obs_keys)[-1] for d in dataset.demos])
    lengths = np.array([d.num_samples for d in dataset.demos], np.float32)
    gains = trainer.potential(lasts.astype(np.float32)) - trainer.potential(firsts.astype(np.float32))
    scores = gains / lengths
    order = np.argsort(-scores, kind="stable")
    return [(dataset.demos[i].name, float(scores[i])) for i in order]


def successful_demos(dataset: Any, shortest_first: bool = False) -> list[tuple[str, float]]:
    """The successful demos' names and lengths, in the dataset's order or shortest first (ties keep it).

    A demo is successful unless its ``success`` attribute says otherwise, as for ``f_neg_top``'s anchors.

    Raises:
        DatasetError: No demo of the dataset is successful.
    """
    kept = [(d.name, float(d.num_samples)) for d in dataset.demos if d.attrs.get("success", True)]
    if not kept:
        raise DatasetError(f"{dataset.path}: no demo is successful (attribute 'success'), so none to clone")
    return sorted(kept, key=lambda item: item[1]) if shortest_first else kept


__all__ = ["BCTerm", "clone", "rank_demos", "successful_demos"]
