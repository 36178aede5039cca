"""SAC's policy for learning from demonstrations: LayerNorm critics, and the clone proposing actions.

:class:`DemoSACPolicy` is SB3's SAC policy (what ``"MlpPolicy"`` means to :class:`~phirl_gym.sac.DemoSAC`)
with two additions, each off unless its policy kwarg asks for it:

- ``critic_layer_norm``: a LayerNorm after every hidden layer of each Q-network (:class:`LayerNormCritic`),
  as RLPD's critics, which keeps their values from running away off the data's actions;
- ``clone_choice``: a frozen copy of the clone (:meth:`DemoSACPolicy.keep_clone`, after behaviour
  cloning) proposes its action beside the actor's, and the critic picks the one it values more, when
  acting (:meth:`DemoSACPolicy.choose`) and in the TD target (:mod:`phirl_gym.sac_update`), as IBRL
  does: the RL policy takes over a state only once the critic rates it above the clone there.

Both are built by SB3's own policy machinery, so SB3's ``SAC.load`` rebuilds them from a saved model.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

from phirl_gym.errors import ConfigError


class LayerNormCritic(ContinuousCritic):
    """SB3's SAC critic with a LayerNorm after every hidden linear layer of each Q-network."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        net_arch, activation_fn = kwargs["net_arch"], kwargs.get("activation_fn", nn.ReLU)
        in_dim = kwargs["features_dim"] + get_action_dim(self.action_space)
        self.q_networks = []
        for idx in range(self.n_critics):
            layers = create_mlp(in_dim, 1, net_arch, activation_fn, post_linear_modules=[nn.LayerNorm])
            q_net = nn.Sequential(*layers)
            self.add_module(f"qf{idx}", q_net)  # replaces the plain network of that name
            self.q_networks.append(q_net)


def kept_clone(policy: object) -> Actor | None:
    """The clone a policy keeps to propose actions (``clone_choice``); None for any other policy."""
    return getattr(policy, "clone_actor", None)


def min_q(critic: ContinuousCritic, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """The critic's value of each action, ``(batch, 1)``: the minimum over its Q-networks, as SAC's."""
    return torch.min(torch.cat(critic(obs, actions), dim=1), dim=1, keepdim=True).values


class DemoSACPolicy(SACPolicy):
    """SAC's MLP policy, with LayerNorm critics and the clone's proposals when asked for.

    Args:
        *args: SACPolicy's.
        critic_layer_norm: Build the critic (and its target) as :class:`LayerNormCritic`.
        clone_choice: Keep a frozen copy of the clone (``clone_actor``) whose action the critic may pick
            instead of the actor's.
        **kwargs: SACPolicy's.

    Raises:
        ConfigError: A flag is not a bool.
    """

    clone_actor: Actor | None

    def __init__(
        self, *args: Any, critic_layer_norm: bool = False, clone_choice: bool = False, **kwargs: Any
    ) -> None:
        for name, flag in (("critic_layer_norm", critic_layer_norm), ("clone_choice", clone_choice)):
            if not isinstance(flag, bool):
                raise ConfigError(f"algo_kwargs.policy_kwargs.{name} must be true or false, got {flag!r}")
        self.critic_layer_norm, self.clone_choice = critic_layer_norm, clone_choice
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self.clone_actor = None
        if self.clone_choice:  # filled by keep_clone; a module of the policy, so saved and loaded with it
            self.clone_actor = self.make_actor()
            self.clone_actor.requires_grad_(False)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        """SAC's critic, or with ``critic_layer_norm`` a :class:`LayerNormCritic` of the same shape."""
        if not self.critic_layer_norm:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**critic_kwargs).to(self.device)

    def keep_clone(self) -> None:
        """Copy the actor, just cloned from the demos, into ``clone_actor``.

        Raises:
            ConfigError: The policy was built without ``clone_choice``.
        """
        self._clone().load_state_dict(self.actor.state_dict())

    def _clone(self) -> Actor:
        if self.clone_actor is None:
            raise ConfigError("algo_kwargs.policy_kwargs.clone_choice: the policy keeps no clone; set it")
        return self.clone_actor

    def choose(
        self, obs: torch.Tensor, proposed: torch.Tensor, critic: ContinuousCritic | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per state, the clone's deterministic action where ``critic`` values it above ``proposed``.

        Returns:
            The chosen actions and, per state, whether the clone's was chosen (``(batch, 1)``, bool).

        Raises:
            ConfigError: The policy was built without ``clone_choice``.
        """
        critic = self.critic if critic is None else critic
        cloned = self._clone()(obs, deterministic=True)
        picked = min_q(critic, obs, cloned) > min_q(critic, obs, proposed)
        return torch.where(picked, cloned, proposed), picked

    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        actions = self.actor(observation, deterministic)
        if self.clone_actor is not None:
            actions, _ = self.choose(observation, actions)
        return actions

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            **super()._get_constructor_parameters(),
            "critic_layer_norm": self.critic_layer_norm,
            "clone_choice": self.clone_choice,
        }


__all__ = ["DemoSACPolicy", "LayerNormCritic", "kept_clone", "min_q"]
