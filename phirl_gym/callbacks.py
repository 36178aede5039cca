"""SB3 callbacks running one round of PHIRL's Algorithm 1 alongside PPO or SAC.

:class:`PHIRLCallback` holds what both share (the trainer, the demonstrations; the bookkeeping and the
metrics rows are :class:`~phirl_gym.training_stats.TrainingStatsCallback`'s); each algorithm has its own
callback for its own hook:

- :class:`PPOPHIRLCallback` (on-policy): the rollout is collected with the current learned reward
  (through :class:`~phirl_gym.wrappers.PHIRLVecReward`); in ``_on_rollout_end`` it runs the
  discriminator steps on demonstration and fresh policy transitions, then the shaping steps, then
  rewrites the rollout buffer's rewards with the updated net and recomputes returns and advantages, so
  PPO's update uses the updated reward.
- :class:`SACPHIRLCallback` (off-policy): every ``update_every`` env steps (``_on_step``) a round runs on
  the most recent policy transitions of the replay buffer; :class:`~phirl_gym.replay.PHIRLReplayBuffer`
  computes rewards at sample time with the current net, so stored rewards never go stale.

``log π(a|s)`` of demonstration and policy actions comes from the current policy; for SAC the actions are
clipped to ``±(1 - 1e-3)`` first (a tanh-squashed density is extreme at the bounds).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd

from phirl_gym._core import RewardNet, Transitions
from phirl_gym.expert import ExpertData
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.settings import LOG_PI_MODES
from phirl_gym.trainer import Trainer
from phirl_gym.training_stats import TrainingStatsCallback
from phirl_gym.wrappers import (
    PHIRLVecReward,
    RewardSource,
    learned_reward,
    reward_inputs,
)

SAC_ACTION_CLIP = 1.0 - 1e-3


def policy_log_prob(model: PPO | SAC, obs: np.ndarray, actions: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """``log π(a|s)`` under the model's current policy, in chunks, without gradients."""
    out = []
    with torch.no_grad():
        for start in range(0, len(obs), chunk):
            o = torch.as_tensor(obs[start : start + chunk], device=model.device)
            a = torch.as_tensor(actions[start : start + chunk], device=model.device)
            if isinstance(model, SAC):
                a = a.clamp(-SAC_ACTION_CLIP, SAC_ACTION_CLIP)
                mean, log_std, _ = model.actor.get_action_dist_params(o)
                dist = model.actor.action_dist.proba_distribution(mean, log_std)
                out.append(dist.log_prob(a).cpu().numpy())
            else:
                _, log_prob, _ = model.policy.evaluate_actions(o, a)
                out.append(log_prob.cpu().numpy())
    return np.concatenate(out).astype(np.float32)


class PHIRLCallback(TrainingStatsCallback):
    """What the PPO and SAC callbacks share: the trainer, the demonstrations, bookkeeping and metrics.

    The model's env must be wrapped in :class:`~phirl_gym.wrappers.PHIRLVecReward` fed by the same
    ``trainer``. Use :class:`PPOPHIRLCallback` or :class:`SACPHIRLCallback` (or :meth:`for_model`).

    Args:
        trainer: The PHIRL trainer (annotated demos already added for PHIRL; shaping weights 0 for AIRL).
        expert: Demonstration transitions for the discriminator.
        log_pi: The discriminator's ``log π`` term: ``policy`` (AIRL's logit ``f − log π``), ``alpha``
            (``log π`` times SAC's entropy coefficient) or ``none`` (logit ``f``: state-only).
        log_pi_floor: Lower bound on ``log π`` before it is scaled (``RunConfig.reward.disc_log_pi_floor``);
            None: unbounded.
        seed: Seed of the callback's demonstration and policy subsampling.
        verbose: SB3 verbosity.
        reward_rate: How far the reward the policy is trained on moves toward the trainer's after each
            round (``RunConfig.reward.policy_rate``): 1 is the trainer's own; below 1 a Polyak average of
            the reward net, starting from the trainer's initial net.
    """

    algorithm: type[BaseAlgorithm] = BaseAlgorithm
    wrapper = PHIRLVecReward

    def __init__(
        self,
        trainer: Trainer,
        expert: ExpertData,
        log_pi: str = "policy",
        seed: int = 0,
        verbose: int = 0,
        log_pi_floor: float | None = None,
        reward_rate: float = 1.0,
    ) -> None:
        super().__init__(verbose=verbose)
        if len(expert) == 0:
            raise ValueError("PHIRLCallback needs at least one demonstration transition")
        if log_pi not in LOG_PI_MODES:
            raise ValueError(f"log_pi must be one of {LOG_PI_MODES}, got {log_pi!r}")
        if not 0.0 < reward_rate <= 1.0:
            raise ValueError(f"reward_rate must be in (0, 1], got {reward_rate!r}")
        self.trainer, self.expert, self.log_pi, self.log_pi_floor = trainer, expert, log_pi, log_pi_floor
        self.reward_rate = reward_rate
        self._averaged_reward: RewardNet | None = trainer.reward_net() if reward_rate < 1.0 else None
        self.rng = np.random.default_rng(seed)
        self._diagnostics: dict[str, float] = {}

    @staticmethod
    def for_model(model: BaseAlgorithm, trainer: Trainer, expert: ExpertData, **kwargs: Any) -> PHIRLCallback:
        """The callback for ``model``'s algorithm (PPO or SAC), built with ``kwargs``."""
        for cls in (PPOPHIRLCallback, SACPHIRLCallback):
            if isinstance(model, cls.algorithm):
                return cls(trainer, expert, **kwargs)
        raise TypeError(f"PHIRL supports PPO and SAC, got {type(model).__name__}")

    def _init_callback(self) -> None:
        if not isinstance(self.model, self.algorithm):
            raise TypeError(
                f"{type(self).__name__} drives {self.algorithm.__name__}, got {type(self.model).__name__}"
            )
        super()._init_callback()

    @property
    def policy_reward(self) -> RewardSource:
        """The reward the policy is trained on: the trainer's, or its average when ``reward_rate`` < 1."""
        return self.trainer if self._averaged_reward is None else self._averaged_reward

    def _follow_trainer(self) -> None:
        """After a round: move the averaged reward toward the trainer's (nothing at ``reward_rate`` 1)."""
        if self._averaged_reward is not None:
            self._averaged_reward = self._averaged_reward.moved_toward(
                self.trainer.reward_net(), self.reward_rate
            )

    def _log_pi_scale(self) -> float:
        """The factor of ``log π`` in the discriminator's logit."""
        if self.log_pi == "none":
            return 0.0
        if self.log_pi == "alpha" and isinstance(self.model, SAC):
            if self.model.log_ent_coef is not None:  # learned entropy coefficient
                return float(torch.exp(self.model.log_ent_coef.detach()))
            return float(self.model.ent_coef_tensor)
        return 1.0

    def _transitions(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        terminated: np.ndarray,
        log_pi: np.ndarray,
        kind: str,
    ) -> Transitions:
        """The discriminator's input; records ``log π`` and ``g`` of these samples for the round's metrics.

        A trainer whose net reads actions (GAIL's ``D(s, a)``) gets them after both observations.
        """
        obs = reward_inputs(self.trainer, obs, actions)
        next_obs = reward_inputs(self.trainer, next_obs, actions)
        self._diagnostics[f"log_pi_{kind}_median"] = float(np.median(log_pi))
        self._diagnostics[f"g_{kind}_mean"] = float(np.mean(self.trainer.reward(obs)))
        if self.log_pi_floor is not None:
            log_pi = np.maximum(log_pi, np.float32(self.log_pi_floor))
        return Transitions(obs, next_obs, terminated, (self._log_pi_scale() * log_pi).astype(np.float32))

    def _expert_batch(self, n: int) -> Transitions:
        n = min(n, len(self.expert))
        idx = self.rng.choice(len(self.expert), size=n, replace=False)
        obs, actions = self.expert.obs[idx], self.expert.actions[idx]
        log_pi = policy_log_prob(self.model, obs, actions)
        next_obs, terminated = self.expert.next_obs[idx], self.expert.terminated[idx]
        return self._transitions(obs, next_obs, actions, terminated, log_pi, "demo")

    def _round_size(self) -> int:
        config = self.trainer.config
        return max(1, config.n_disc) * (config.disc_batch_size or len(self.expert))

    def _log(self, metrics: dict[str, float]) -> None:
        metrics.update(self._diagnostics)
        super()._log(metrics)

    def state(self) -> dict[str, Any]:
        """Picklable state for checkpoints (the trainer is saved separately)."""
        own = {"rng": self.rng.bit_generator.state, "averaged_reward": self._averaged_reward}
        return {**super().state(), **own}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        super().load_state(state)
        self.rng.bit_generator.state = state["rng"]
        self._averaged_reward = state.get("averaged_reward")


class PPOPHIRLCallback(PHIRLCallback):
    """One PHIRL round per PPO rollout, then the rollout is relabelled with the updated reward.

    Args:
        trainer: The PHIRL trainer.
        expert: Demonstration transitions for the discriminator.
        normalize_reward: Divide the relabelled rewards by their running std.
        seed: Seed of the demonstration subsampling.
        verbose: SB3 verbosity.
    """

    algorithm = PPO

    def __init__(
        self,
        trainer: Trainer,
        expert: ExpertData,
        normalize_reward: bool = True,
        log_pi: str = "policy",
        seed: int = 0,
        verbose: int = 0,
        log_pi_floor: float | None = None,
        reward_rate: float = 1.0,
    ) -> None:
        super().__init__(trainer, expert, log_pi, seed, verbose, log_pi_floor, reward_rate)
        self.normalize_reward = normalize_reward
        self.reward_stats = RunningMeanStd(shape=())

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        records = self.venv.pop_records()[-buffer.buffer_size :]
        if len(records) != buffer.buffer_size:
            raise RuntimeError(f"expected {buffer.buffer_size} recorded steps, got {len(records)}")
        stats = self._bookkeeping(records)
        obs = np.stack([r.obs for r in records]).reshape(-1, buffer.obs_shape[0])  # (n_steps * n_envs, D)
        next_obs = np.stack([r.next_obs for r in records]).reshape(obs.shape)
        actions = np.stack([r.actions for r in records]).reshape(len(obs), -1)
        terminated = np.stack([r.terminated for r in records]).reshape(-1)
        old = np.stack([r.learned_reward for r in records])
        log_pi = buffer.log_probs.reshape(-1)
        policy = self._transitions(obs, next_obs, actions, terminated, log_pi, "policy")
        metrics = self.trainer.train_round(self._expert_batch(self._round_size()), policy)
        self._follow_trainer()
        new = learned_reward(self.policy_reward, self.venv.reward_kind, obs, next_obs, terminated, actions)
        new = new.reshape(old.shape)
        if self.normalize_reward:
            self.reward_stats.update(new.reshape(-1))
            new = new / np.sqrt(self.reward_stats.var + 1e-8)
        # Keep SB3's time-limit bootstrap (γ·V(terminal obs)) that collect_rollouts added to the reward.
        buffer.rewards[:] = buffer.rewards - old + new
        buffer.compute_returns_and_advantage(last_values=self.locals["values"], dones=self.locals["dones"])
        self._log({**metrics, **stats, "relabelled_reward_mean": float(new.mean())})

    def state(self) -> dict[str, Any]:
        """:meth:`PHIRLCallback.state` and the reward statistics."""
        stats = self.reward_stats
        return {**super().state(), "reward_stats": [float(stats.mean), float(stats.var), float(stats.count)]}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        super().load_state(state)
        self.reward_stats.mean, self.reward_stats.var, self.reward_stats.count = state["reward_stats"]


class SACPHIRLCallback(PHIRLCallback):
    """A PHIRL round every ``update_every`` SAC env steps on the replay buffer's recent policy transitions.

    The model must use ``replay_buffer_class=PHIRLReplayBuffer``; the callback connects the buffer to the
    trainer, so every sampled batch gets the current learned reward.

    Args:
        trainer: The PHIRL trainer.
        expert: Demonstration transitions for the discriminator.
        update_every: Env steps between rounds.
        policy_window: How many recent replay rows a round's policy set is drawn from.
        seed: Seed of the demonstration and policy subsampling.
        verbose: SB3 verbosity.
    """

    algorithm = SAC

    def __init__(
        self,
        trainer: Trainer,
        expert: ExpertData,
        update_every: int,
        policy_window: int,
        log_pi: str = "policy",
        seed: int = 0,
        verbose: int = 0,
        log_pi_floor: float | None = None,
        reward_rate: float = 1.0,
    ) -> None:
        super().__init__(trainer, expert, log_pi, seed, verbose, log_pi_floor, reward_rate)
        self.every, self.policy_window = update_every, policy_window

    def _init_callback(self) -> None:
        super()._init_callback()
        buffer = self.model.replay_buffer
        if not isinstance(buffer, PHIRLReplayBuffer):
            raise TypeError("SAC with PHIRL needs replay_buffer_class=PHIRLReplayBuffer")
        paid = (self.venv.reward_kind, self.venv.keep_terminal_potential)
        if (buffer.reward_kind, buffer.keep_terminal_potential) != paid:
            raise ValueError(
                f"PHIRLReplayBuffer samples reward {buffer.reward_kind!r} (keep_terminal_potential "
                f"{buffer.keep_terminal_potential}) but the env pays {paid[0]!r} ({paid[1]}): pass "
                f"replay_buffer_kwargs={{'reward_kind': {paid[0]!r}, 'keep_terminal_potential': {paid[1]}}}"
            )
        buffer.reward_source = self.policy_reward

    def _ready(self) -> bool:
        return self.model.replay_buffer.n_policy_rows() > 0

    def _row(self) -> None:
        """One PHIRL round on the buffer's recent policy transitions, logged as a row."""
        obs, next_obs, actions, terminated = self.model.replay_buffer.recent_policy_transitions(
            self.policy_window
        )
        n = min(len(obs), self._round_size())
        pick = self.rng.choice(len(obs), size=n, replace=False)
        obs, next_obs, actions, terminated = obs[pick], next_obs[pick], actions[pick], terminated[pick]
        log_pi = policy_log_prob(self.model, obs, actions)
        policy = self._transitions(obs, next_obs, actions, terminated, log_pi, "policy")
        metrics = self.trainer.train_round(self._expert_batch(self._round_size()), policy)
        self._follow_trainer()
        self.model.replay_buffer.reward_source = self.policy_reward
        stats = self._bookkeeping(self.venv.pop_records())
        self._log({**metrics, **stats})


__all__ = [
    "ExpertData",
    "PHIRLCallback",
    "PHIRLReplayBuffer",
    "PPOPHIRLCallback",
    "SACPHIRLCallback",
    "policy_log_prob",
]
