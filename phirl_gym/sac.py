"""SB3's SAC, subclassed for learning from demonstrations: a BC term, a critic warm-up, overlapped updates.

:class:`DemoSAC` is SAC with four additions, each off unless asked for:

- a BC term (:class:`~phirl_gym.bc.BCTerm`, :meth:`DemoSAC.use_bc_term`): its gradient joins every actor
  update just before the actor's optimiser steps (a step pre-hook of torch's optimiser, registered when
  the model is set up), as TD3+BC adds its BC loss to the actor's;
- a critic warm-up (``actor_hold``, ``RunConfig.demos.critic_warmup_steps``): until SAC has made that many
  gradient steps its actor does not learn, so the critic learns the clone's values first;
- overlapped updates: when the model's env stack holds a :class:`~phirl_gym.overlap.TrainWhileStepping`,
  the gradient steps SB3's schedule asks for after an env step run while the envs simulate the next one;
- LayerNorm critics (``policy_kwargs={"critic_layer_norm": True}``, :class:`DemoSACPolicy`): a LayerNorm
  after every hidden layer of each Q-network, as RLPD's critics, which keeps their values from running
  away off the data's actions.

The model saves and loads as SB3's SAC does (``actor_hold`` with it); the BC term, which holds the demos,
is not saved: a resumed run attaches its own.
"""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.vec_env import unwrap_vec_wrapper
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from phirl_gym.bc import BCTerm
from phirl_gym.errors import ConfigError
from phirl_gym.overlap import TrainWhileStepping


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


class DemoSACPolicy(SACPolicy):
    """SAC's MLP policy, with LayerNorm critics when ``critic_layer_norm`` is set.

    Args:
        *args: SACPolicy's.
        critic_layer_norm: Build the critic (and its target) as :class:`LayerNormCritic`.
        **kwargs: SACPolicy's.

    Raises:
        ConfigError: ``critic_layer_norm`` is not a bool.
    """

    def __init__(self, *args: Any, critic_layer_norm: bool = False, **kwargs: Any) -> None:
        if not isinstance(critic_layer_norm, bool):
            flag = "algo_kwargs.policy_kwargs.critic_layer_norm"
            raise ConfigError(f"{flag} must be true or false, got {critic_layer_norm!r}")
        self.critic_layer_norm = critic_layer_norm
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        """SAC's critic, or with ``critic_layer_norm`` a :class:`LayerNormCritic` of the same shape."""
        if not self.critic_layer_norm:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**critic_kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "critic_layer_norm": self.critic_layer_norm}


class DemoSAC(SAC):
    """SAC with an optional BC term, critic warm-up and updates overlapped with the envs' steps.

    Args:
        *args: SAC's.
        actor_hold: Gradient steps during which the actor does not learn (0: none). SB3 counts its
            gradient steps once per :meth:`train` call, so the hold ends at that granularity.
        **kwargs: SAC's.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**SAC.policy_aliases, "MlpPolicy": DemoSACPolicy}

    def __init__(self, *args: Any, actor_hold: int = 0, **kwargs: Any) -> None:
        self.actor_hold = actor_hold
        self.bc_term: BCTerm | None = None
        self._due: tuple[int, int] | None = None
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.actor.optimizer.register_step_pre_hook(self._before_actor_step)
        stepper = unwrap_vec_wrapper(self.env, TrainWhileStepping) if self.env is not None else None
        self._due = None
        if isinstance(stepper, TrainWhileStepping):
            stepper.run_while_stepping(self._train_due)
            # a resumed run: the gradient steps SB3's schedule asked for after the checkpoint's env step
            if self.num_timesteps > 0 and self.num_timesteps > self.learning_starts:
                self._due = (self.gradient_steps, self.batch_size)
        self._overlapped = isinstance(stepper, TrainWhileStepping)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "bc_term", "_due", "_overlapped"]

    def use_bc_term(self, term: BCTerm | None) -> None:
        """Add ``term``'s gradient to every actor update from now on (``None``: no BC term)."""
        self.bc_term = term

    def _holding(self) -> bool:
        return self._n_updates < self.actor_hold

    def _before_actor_step(self, *_: Any) -> None:
        """The actor optimiser's step pre-hook: add the BC gradient, unless the actor is held."""
        if self.bc_term is not None and not self._holding():
            self.bc_term.add_gradient()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's gradient steps; with overlapped updates, kept for the next env step to run."""
        if self._overlapped:
            self._due = (gradient_steps, batch_size)
            return
        self._train_now(gradient_steps, batch_size)

    def _train_due(self) -> None:
        """Run the gradient steps kept by :meth:`train` (called while the envs step)."""
        if self._due is not None:
            due, self._due = self._due, None
            self._train_now(*due)

    def _train_now(self, gradient_steps: int, batch_size: int) -> None:
        held = self._holding()
        if held:  # no gradient reaches the actor, so its optimiser leaves it and its moments as they were
            self.actor.requires_grad_(False)
        try:
            super().train(gradient_steps, batch_size)
        finally:
            if held:
                self.actor.requires_grad_(True)


__all__ = ["DemoSAC", "DemoSACPolicy", "LayerNormCritic"]
