"""SB3 callbacks running one round of PHIRL's Algorithm 1 alongside PPO or SAC.

Hook order (SB3 2.x):

- PPO (on-policy): the rollout is collected with the current learned reward (through
  :class:`~phirl_gym.wrappers.PHIRLVecReward`); in ``_on_rollout_end`` the callback runs the
  discriminator steps on demonstration and fresh policy transitions, then the shaping steps, then
  rewrites the rollout buffer's rewards with the updated net and recomputes returns and advantages, so
  PPO's update uses the updated reward.
- SAC (off-policy): every ``update_every`` env steps (``_on_step``) a round runs on the most recent
  policy transitions of the replay buffer; :class:`PHIRLReplayBuffer` computes rewards at sample time
  with the current net, so stored rewards never go stale.

``log π(a|s)`` of demonstration and policy actions comes from the current policy; for SAC the actions are
clipped to ``±(1 - 1e-3)`` first (a tanh-squashed policy gives -inf at the bounds).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from phirl_gym._core import Trainer, Transitions
from phirl_gym.wrappers import PHIRLVecReward, StepRecord

SAC_ACTION_CLIP = 1.0 - 1e-3


@dataclass
class ExpertData:
    """Demonstration transitions as flat float32 arrays.

    ``terminated`` is 0 everywhere for tasks like Lift that end only by time limit.
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray

    def __post_init__(self) -> None:
        self.obs = np.ascontiguousarray(self.obs, np.float32)
        self.next_obs = np.ascontiguousarray(self.next_obs, np.float32)
        self.actions = np.ascontiguousarray(self.actions, np.float32)
        self.terminated = np.ascontiguousarray(self.terminated, np.float32)

    def __len__(self) -> int:
        return len(self.obs)

    @classmethod
    def from_dataset(cls, dataset: Any, obs_keys: list[str] | None = None) -> ExpertData:
        """Every transition of a :class:`~phirl_gym.data.RobomimicDataset`.

        ``terminated`` is 0: the tasks here end only by time limit.
        """
        obs = np.concatenate([dataset.flat_obs(d, obs_keys) for d in dataset.demos])
        next_obs = np.concatenate([dataset.flat_next_obs(d, obs_keys) for d in dataset.demos])
        actions = np.concatenate([d.actions for d in dataset.demos])
        return cls(obs, actions, next_obs, np.zeros(len(obs), np.float32))


class RunningStd:
    """Running standard deviation of a scalar stream (for reward normalisation)."""

    def __init__(self) -> None:
        self.count, self.mean, self.m2 = 0.0, 0.0, 0.0

    def update(self, x: np.ndarray) -> None:
        """Merge a batch (Chan et al.)."""
        n = float(x.size)
        if n == 0:
            return
        mean_b, var_b = float(x.mean()), float(x.var())
        delta, total = mean_b - self.mean, self.count + n
        self.m2 += var_b * n + delta * delta * self.count * n / total
        self.mean += delta * n / total
        self.count = total

    @property
    def std(self) -> float:
        """Standard deviation so far (1 before any data)."""
        return float(np.sqrt(self.m2 / self.count + 1e-8)) if self.count > 0 else 1.0

    def state(self) -> list[float]:
        """Serialisable state."""
        return [self.count, self.mean, self.m2]

    def load(self, state: list[float]) -> None:
        """Restore :meth:`state`."""
        self.count, self.mean, self.m2 = state


def policy_log_prob(model: PPO | SAC, obs: np.ndarray, actions: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """``log π(a|s)`` under the model's current policy, in chunks, without gradients."""
    out = []
    policy = model.policy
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
                _, log_prob, _ = policy.evaluate_actions(o, a)
                out.append(log_prob.cpu().numpy())
    return np.concatenate(out).astype(np.float32)


class PHIRLReplayBuffer(ReplayBuffer):
    """A replay buffer whose sampled rewards come from the live reward net, never from storage.

    Set :attr:`reward_source` (a :class:`~phirl_gym.Trainer`) after the model is built; until then the
    stored rewards are returned. ``reward_kind`` is ``"f"`` (default) or ``"g"``.
    """

    reward_source: Trainer | None = None
    reward_kind: str = "f"

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        samples = super()._get_samples(batch_inds, env)
        if self.reward_source is None:
            return samples
        obs = samples.observations.cpu().numpy()
        next_obs = samples.next_observations.cpu().numpy()
        terminated = samples.dones.cpu().numpy().reshape(-1)
        if self.reward_kind == "g":
            rewards = self.reward_source.reward(obs)
        else:
            rewards = self.reward_source.shaped(obs, next_obs, terminated)
        return samples._replace(rewards=torch.as_tensor(rewards.reshape(-1, 1), device=self.device))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("reward_source", None)  # the trainer is saved on its own (safetensors)
        return state


class PHIRLCallback(BaseCallback):
    """Runs PHIRL (or AIRL: a trainer whose shaping weights are all 0) alongside an SB3 PPO or SAC model.

    The model's env must be wrapped in :class:`~phirl_gym.wrappers.PHIRLVecReward` fed by the same
    ``trainer``; for SAC use ``replay_buffer_class=PHIRLReplayBuffer`` (the callback connects it).

    Args:
        trainer: The PHIRL trainer (annotated demos already added for PHIRL).
        expert: Demonstration transitions for the discriminator.
        update_every: SAC only: env steps between rounds.
        policy_window: SAC only: how many recent replay transitions form a round's policy set.
        normalize_reward: PPO only: divide the relabelled rewards by their running std (default on).
        seed: Seed of the callback's demonstration subsampling.
        verbose: SB3 verbosity.
    """

    def __init__(
        self,
        trainer: Trainer,
        expert: ExpertData,
        update_every: int = 1000,
        policy_window: int = 5000,
        normalize_reward: bool = True,
        seed: int = 0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if len(expert) == 0:
            raise ValueError("PHIRLCallback needs at least one demonstration transition")
        self.trainer = trainer
        self.expert = expert
        self.update_every = update_every
        self.policy_window = policy_window
        self.normalize_reward = normalize_reward
        self.rng = np.random.default_rng(seed)
        self.reward_std = RunningStd()
        self.history: list[dict[str, float]] = []
        self.successes: collections.deque[float] = collections.deque(maxlen=100)
        self._episode_success: np.ndarray | None = None
        self._last_round_step = 0
        self.expert_rows = 0
        """SAC: replay rows at the start of the buffer that hold demonstrations (never policy samples)."""

    # ------------------------------------------------------------------------------------ plumbing

    def _init_callback(self) -> None:
        self.venv = self._find_reward_wrapper()
        if isinstance(self.model, SAC):
            buffer = self.model.replay_buffer
            if not isinstance(buffer, PHIRLReplayBuffer):
                raise TypeError("SAC with PHIRLCallback needs replay_buffer_class=PHIRLReplayBuffer")
            buffer.reward_source = self.trainer
            buffer.reward_kind = self.venv.reward_kind
        elif not isinstance(self.model, PPO):
            raise TypeError(f"PHIRLCallback supports PPO and SAC, got {type(self.model).__name__}")

    def _find_reward_wrapper(self) -> PHIRLVecReward:
        env = self.model.get_env()
        while env is not None:
            if isinstance(env, PHIRLVecReward):
                return env
            env = getattr(env, "venv", None)
        raise TypeError("the model's env must be wrapped in PHIRLVecReward")

    def _expert_batch(self, n: int) -> Transitions:
        n = min(n, len(self.expert))
        idx = self.rng.choice(len(self.expert), size=n, replace=False)
        obs, actions = self.expert.obs[idx], self.expert.actions[idx]
        log_pi = policy_log_prob(self.model, obs, actions)
        return Transitions(obs, self.expert.next_obs[idx], self.expert.terminated[idx], log_pi)

    def _round_size(self) -> int:
        config = self.trainer.config
        return max(1, config.n_disc) * (config.disc_batch_size or len(self.expert))

    def _bookkeeping(self, records: list[StepRecord]) -> dict[str, float]:
        """Episode success flags and reward means over these steps."""
        if not records:
            return {}
        if self._episode_success is None or len(self._episode_success) != len(records[0].dones):
            self._episode_success = np.zeros(len(records[0].dones), bool)
        for r in records:
            self._episode_success |= r.successes
            for i in np.flatnonzero(r.dones):
                self.successes.append(float(self._episode_success[i]))
                self._episode_success[i] = False
        return {
            "learned_reward_mean": float(np.mean([r.learned_reward.mean() for r in records])),
            "env_reward_mean": float(np.mean([r.env_reward.mean() for r in records])),
        }

    def _log(self, metrics: dict[str, float]) -> None:
        if self.successes:
            metrics["success_rate"] = float(np.mean(self.successes))
        metrics["timesteps"] = float(self.num_timesteps)
        for key, value in metrics.items():
            if key != "timesteps":
                self.logger.record(f"phirl/{key}", value)
        self.history.append(metrics)

    # ----------------------------------------------------------------------------------------- PPO

    def _on_step(self) -> bool:
        if isinstance(self.model, SAC):
            due = self.num_timesteps - self._last_round_step >= self.update_every
            buffer = self.model.replay_buffer
            if due and (buffer.full or buffer.pos > self.expert_rows):
                self._sac_round()
        return True

    def _on_rollout_end(self) -> None:
        if not isinstance(self.model, PPO):
            return
        buffer = self.model.rollout_buffer
        records = self.venv.pop_records()[-buffer.buffer_size :]
        if len(records) != buffer.buffer_size:
            raise RuntimeError(f"expected {buffer.buffer_size} recorded steps, got {len(records)}")
        stats = self._bookkeeping(records)
        obs = np.stack([r.obs for r in records])  # (n_steps, n_envs, D)
        next_obs = np.stack([r.next_obs for r in records])
        terminated = np.stack([r.terminated for r in records])
        emitted = buffer.rewards.copy()
        old = np.stack([r.learned_reward for r in records])
        flat = (-1, obs.shape[-1])
        policy = Transitions(
            obs.reshape(flat), next_obs.reshape(flat), terminated.reshape(-1), buffer.log_probs.reshape(-1)
        )
        metrics = self.trainer.train_round(self._expert_batch(self._round_size()), policy)
        new = self.trainer.shaped(obs.reshape(flat), next_obs.reshape(flat), terminated.reshape(-1))
        new = new.reshape(old.shape)
        if self.normalize_reward:
            self.reward_std.update(new)
            new = new / self.reward_std.std
        # Keep SB3's time-limit bootstrap (γ·V(terminal obs)) that collect_rollouts added to the reward.
        buffer.rewards[:] = emitted - old + new
        buffer.compute_returns_and_advantage(last_values=self.locals["values"], dones=self.locals["dones"])
        self._log({**metrics, **stats, "relabelled_reward_mean": float(new.mean())})

    # ----------------------------------------------------------------------------------------- SAC

    def _sac_round(self) -> None:
        buffer: PHIRLReplayBuffer = self.model.replay_buffer
        end = buffer.pos  # the next write position: the newest transition is end - 1
        # Until the buffer wraps, rows [0, expert_rows) are demonstrations, not policy transitions.
        start = end - self.policy_window if buffer.full else max(end - self.policy_window, self.expert_rows)
        steps = (np.arange(start, end) % buffer.buffer_size).astype(np.int64)
        env_idx = np.arange(buffer.n_envs)
        obs = buffer.observations[steps][:, env_idx].reshape(-1, buffer.obs_shape[0])
        next_obs = buffer.next_observations[steps][:, env_idx].reshape(-1, buffer.obs_shape[0])
        actions = buffer.actions[steps][:, env_idx].reshape(-1, buffer.action_dim)
        terminated = (buffer.dones[steps] * (1 - buffer.timeouts[steps])).reshape(-1)
        n = min(len(obs), self._round_size())
        pick = self.rng.choice(len(obs), size=n, replace=False)
        obs, next_obs, actions, terminated = obs[pick], next_obs[pick], actions[pick], terminated[pick]
        policy = Transitions(obs, next_obs, terminated, policy_log_prob(self.model, obs, actions))
        metrics = self.trainer.train_round(self._expert_batch(self._round_size()), policy)
        stats = self._bookkeeping(self.venv.pop_records())
        self._last_round_step = self.num_timesteps
        self._log({**metrics, **stats})

    # ---------------------------------------------------------------------------------- checkpoints

    def state(self) -> dict[str, Any]:
        """JSON-serialisable state for checkpoints (the trainer is saved separately)."""
        return {
            "rng": self.rng.bit_generator.state,
            "reward_std": self.reward_std.state(),
            "successes": list(self.successes),
            "episode_success": None if self._episode_success is None else self._episode_success.tolist(),
            "last_round_step": self._last_round_step,
            "history": self.history,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.rng.bit_generator.state = state["rng"]
        self.reward_std.load(state["reward_std"])
        self.successes = collections.deque(state["successes"], maxlen=100)
        flags = state["episode_success"]
        self._episode_success = None if flags is None else np.array(flags, bool)
        self._last_round_step = int(state["last_round_step"])
        self.history = list(state["history"])
