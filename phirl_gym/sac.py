"""SB3's SAC, subclassed for learning from demonstrations: a BC term, a critic warm-up, overlapped updates.

:class:`DemoSAC` is SAC with these additions, each off unless asked for:

- a BC term (:class:`~phirl_gym.bc.BCTerm`, :meth:`DemoSAC.use_bc_term`): its gradient joins every actor
  update just before the actor's optimiser steps (a step pre-hook of torch's optimiser, registered when
  the model is set up), as TD3+BC adds its BC loss to the actor's;
- a critic warm-up (``actor_hold``, ``RunConfig.demos.critic_warmup_steps``): until SAC has made that many
  gradient steps its actor does not learn, so the critic learns the clone's values first;
- overlapped updates: when the model's env stack holds a :class:`~phirl_gym.overlap.TrainWhileStepping`,
  the gradient steps SB3's schedule asks for after an env step run while the envs simulate the next one;
- its policy, :class:`~phirl_gym.sac_policy.DemoSACPolicy` (``"MlpPolicy"``): LayerNorm critics, and
  the clone proposing actions beside the actor's (``policy_kwargs``);
- an ensemble's random subset in the TD target (``critic_subset``) and the clone's proposals there too:
  the gradient steps of :mod:`phirl_gym.sac_update`, which are SB3's ``SAC.train`` otherwise.

The model saves and loads as SB3's SAC does (``actor_hold`` with it); the BC term, which holds the demos,
is not saved: a resumed run attaches its own.
"""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import unwrap_vec_wrapper

from phirl_gym.bc import BCTerm
from phirl_gym.errors import ConfigError
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.sac_policy import DemoSACPolicy, kept_clone
from phirl_gym.sac_update import Changes, train_steps


class DemoSAC(SAC):
    """SAC with an optional BC term, critic warm-up and updates overlapped with the envs' steps.

    Args:
        *args: SAC's.
        actor_hold: Gradient steps during which the actor does not learn (0: none). SB3 counts its
            gradient steps once per :meth:`train` call, so the hold ends at that granularity.
        critic_subset: The TD target's minimum is over a random subset of this many of the
            ``policy_kwargs.n_critics`` target critics, and the actor follows their mean (None: SAC's
            minimum over all, for both).
        **kwargs: SAC's.

    Raises:
        ConfigError: ``critic_subset`` is not a whole number from 1 to the number of critics.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**SAC.policy_aliases, "MlpPolicy": DemoSACPolicy}

    policy: DemoSACPolicy

    def __init__(
        self, *args: Any, actor_hold: int = 0, critic_subset: int | None = None, **kwargs: Any
    ) -> None:
        self.actor_hold, self.critic_subset = actor_hold, critic_subset
        self.bc_term: BCTerm | None = None
        self._due: tuple[int, int] | None = None
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self._check_critic_subset()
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

    def _check_critic_subset(self) -> None:
        subset, n_critics = self.critic_subset, self.critic.n_critics
        if subset is not None and (
            isinstance(subset, bool) or not isinstance(subset, int) or not 1 <= subset <= n_critics
        ):
            raise ConfigError(
                f"algo_kwargs.critic_subset must be a whole number from 1 to policy_kwargs.n_critics "
                f"({n_critics}), got {subset!r}"
            )

    def _changes(self) -> Changes:
        """What the gradient steps change in SB3's (none: SB3's own ``SAC.train`` runs)."""
        return Changes(self.critic_subset, kept_clone(self.policy))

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
            changes = self._changes()
            if changes != Changes():
                train_steps(self, gradient_steps, batch_size, changes)
            else:
                super().train(gradient_steps, batch_size)
        finally:
            if held:
                self.actor.requires_grad_(True)


__all__ = ["DemoSAC"]
