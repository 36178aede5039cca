"""SAC's gradient steps written out, for the two changes SB3's ``SAC.train`` has no place for.

:class:`~phirl_gym.sac.DemoSAC` runs SB3's own ``SAC.train`` unless one of these is asked for; then it
runs :func:`train_steps`, the same update (and with neither change the same numbers, a test checks) with:

- ``critic_subset`` (REDQ's and RLPD's ensemble, with ``policy_kwargs.n_critics`` Q-networks): the TD
  target is the minimum over a random subset of this many target networks, drawn afresh for every
  gradient step, and the actor follows the mean over all of them rather than their minimum, so that a
  large ensemble is not the more pessimistic the larger it is;
- the clone's proposals (``policy_kwargs.clone_choice``, IBRL's bootstrap): the next state's value is the
  larger of the clone's action's value and the actor's sampled action's soft value,
  ``max(Q'(s', a_clone), Q'(s', a) − α log π(a|s'))``, so the critic learns the values of the better of
  the two policies, which is the one the agent acts with.

A step's order (batch, actor sample, entropy coefficient, target, critic, actor, target networks) and
its random draws are SB3's, and so are the logged ``train/*`` means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import Actor
from torch.nn import functional


@dataclass(frozen=True)
class Changes:
    """What these gradient steps change in SAC's: see the module's docstring."""

    critic_subset: int | None = None
    """The TD target's minimum is over a random subset of this many target critics (None: all)."""
    clone_actor: Actor | None = None
    """The clone whose action the next state's value may take instead of the actor's (None: none)."""


def _entropy_coefficient(model: SAC, log_prob: torch.Tensor, losses: list[float]) -> torch.Tensor:
    """SAC's α for this step; with a learned α, its gradient step first (on ``log_prob``, detached)."""
    if model.ent_coef_optimizer is None or model.log_ent_coef is None:
        return model.ent_coef_tensor
    ent_coef = torch.exp(model.log_ent_coef.detach())
    loss = -(model.log_ent_coef * (log_prob + model.target_entropy).detach()).mean()
    losses.append(loss.item())
    model.ent_coef_optimizer.zero_grad()
    loss.backward()
    model.ent_coef_optimizer.step()
    return ent_coef


def _next_value(model: SAC, changes: Changes, next_obs: torch.Tensor, ent_coef: torch.Tensor) -> torch.Tensor:
    """The next states' soft value under the target critics (no gradient), ``(batch, 1)``.

    With an ensemble's subset, the clone's action is valued by the same subset as the actor's.
    """
    next_actions, next_log_prob = model.actor.action_log_prob(next_obs)
    q_values = torch.cat(model.critic_target(next_obs, next_actions), dim=1)
    chosen = None
    if changes.critic_subset is not None and changes.critic_subset < q_values.shape[1]:
        chosen = torch.randperm(q_values.shape[1], device=q_values.device)[: changes.critic_subset]
        q_values = q_values[:, chosen]
    value = torch.min(q_values, dim=1, keepdim=True).values - ent_coef * next_log_prob.reshape(-1, 1)
    if changes.clone_actor is not None:
        proposed = changes.clone_actor(next_obs, deterministic=True)
        cloned = torch.cat(model.critic_target(next_obs, proposed), dim=1)
        cloned = cloned if chosen is None else cloned[:, chosen]
        value = torch.maximum(value, torch.min(cloned, dim=1, keepdim=True).values)
    return value


def _actor_loss(
    model: SAC,
    changes: Changes,
    obs: torch.Tensor,
    actions_pi: torch.Tensor,
    log_prob: torch.Tensor,
    ent_coef: torch.Tensor,
) -> torch.Tensor:
    """SAC's actor loss; with an ensemble subset the actor follows the critics' mean, not their minimum."""
    q_values = torch.cat(model.critic(obs, actions_pi), dim=1)
    if changes.critic_subset is not None:
        q_pi = q_values.mean(dim=1, keepdim=True)
    else:
        q_pi = torch.min(q_values, dim=1, keepdim=True).values
    return (ent_coef * log_prob - q_pi).mean()


def _step(
    model: SAC, changes: Changes, batch_size: int, gradient_step: int, logs: dict[str, list[float]]
) -> None:
    """One gradient step of the entropy coefficient, the critics, the actor and the target networks."""
    data = model.replay_buffer.sample(batch_size, env=model._vec_normalize_env)  # type: ignore[union-attr]
    discounts = data.discounts if data.discounts is not None else model.gamma
    if model.use_sde:
        model.actor.reset_noise()
    actions_pi, log_prob = model.actor.action_log_prob(data.observations)
    log_prob = log_prob.reshape(-1, 1)
    ent_coef = _entropy_coefficient(model, log_prob, logs["ent_coef_loss"])
    logs["ent_coef"].append(ent_coef.item())
    with torch.no_grad():
        next_value = _next_value(model, changes, data.next_observations, ent_coef)
        target = data.rewards + (1 - data.dones) * discounts * next_value
    current = model.critic(data.observations, data.actions)
    critic_loss = 0.5 * sum(functional.mse_loss(q, target) for q in current)
    assert isinstance(critic_loss, torch.Tensor)
    logs["critic_loss"].append(critic_loss.item())
    model.critic.optimizer.zero_grad()
    critic_loss.backward()
    model.critic.optimizer.step()
    actor_loss = _actor_loss(model, changes, data.observations, actions_pi, log_prob, ent_coef)
    logs["actor_loss"].append(actor_loss.item())
    model.actor.optimizer.zero_grad()
    actor_loss.backward()
    model.actor.optimizer.step()
    if gradient_step % model.target_update_interval == 0:
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
        polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)


def train_steps(model: SAC, gradient_steps: int, batch_size: int, changes: Changes) -> None:
    """``gradient_steps`` SAC updates of ``model`` with ``changes``; logs as SB3's ``SAC.train``."""
    model.policy.set_training_mode(True)
    optimizers = [model.actor.optimizer, model.critic.optimizer]
    if model.ent_coef_optimizer is not None:
        optimizers.append(model.ent_coef_optimizer)
    model._update_learning_rate(optimizers)
    logs: dict[str, list[float]] = {"ent_coef": [], "ent_coef_loss": [], "critic_loss": [], "actor_loss": []}
    for gradient_step in range(gradient_steps):
        _step(model, changes, batch_size, gradient_step, logs)
    model._n_updates += gradient_steps
    model.logger.record("train/n_updates", model._n_updates, exclude="tensorboard")
    for name, values in logs.items():
        if values:
            model.logger.record(f"train/{name}", np.mean(values))


__all__ = ["Changes", "train_steps"]
