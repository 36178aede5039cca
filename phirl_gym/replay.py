"""SAC's replay buffer for PHIRL: rewards from the live reward net at sample time, demonstrations inside."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from phirl_gym.expert import ExpertData
from phirl_gym.reward_kinds import RewardKind
from phirl_gym.wrappers import RewardSource, learned_reward


class PHIRLReplayBuffer(ReplayBuffer):
    """A replay buffer whose sampled rewards come from the live reward net, never from storage.

    Without a reward kind (``reward_kind`` None: the env's own reward, methods ``dense`` and ``sparse``)
    the stored rewards are returned, the demos' being the dataset's.

    ``demo_fraction``, ``reward_kind`` and ``keep_terminal_potential`` arrive through SAC's
    ``replay_buffer_kwargs``: the share of every batch drawn from the demonstrations, and the reward the
    env's wrapper pays (the callback refuses a buffer whose reward differs from the wrapper's).
    :class:`~phirl_gym.callbacks.SACPHIRLCallback` sets :attr:`reward_source` (the trainer) when training
    starts; until then the stored rewards are returned. :meth:`add_expert` writes demonstration
    transitions at the start of the buffer (as in DAC); the buffer then knows which rows are policy
    samples (:meth:`recent_policy_transitions`).
    """

    def __init__(
        self,
        *args: Any,
        demo_fraction: float = 0.0,
        reward_kind: RewardKind | None = "f",
        keep_terminal_potential: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.reward_source: RewardSource | None = None
        self.reward_kind = reward_kind
        """The reward kind sampled batches get: the one the env's :class:`PHIRLVecReward` pays (None: the
        stored rewards, as :class:`~phirl_gym.wrappers.RecordingVecEnv` pays the env's own)."""
        self.keep_terminal_potential = keep_terminal_potential
        """Compute ``f`` as if no transition were terminal (``RunConfig.reward.keep_terminal_potential``)."""
        self.expert_rows = 0
        """Rows at the start of the buffer that hold demonstrations (until it wraps)."""
        self.demo_fraction = demo_fraction
        """Share of each sampled batch drawn from the demonstration rows (``RunConfig.demos.batch_fraction``,
        as RLPD's symmetric sampling); the rest from the policy's. 0: uniform over every row."""

    def add_expert(self, expert: ExpertData) -> int:
        """Write demonstration transitions at the start of the (empty) buffer; returns the rows used.

        At most half the buffer is used. Their rewards are computed at sample time like any other's.

        Raises:
            ValueError: The buffer already holds transitions.
        """
        if self.pos != 0 or self.full:
            raise ValueError("add_expert: the replay buffer must be empty")
        rows = min(len(expert) // self.n_envs, self.buffer_size // 2)
        n, shape = rows * self.n_envs, (rows, self.n_envs)
        self.observations[:rows] = expert.obs[:n].reshape(*shape, -1)
        self.next_observations[:rows] = expert.next_obs[:n].reshape(*shape, -1)
        self.actions[:rows] = expert.actions[:n].reshape(*shape, -1)
        self.rewards[:rows] = expert.rewards[:n].reshape(shape)  # read only under the env's reward
        self.dones[:rows] = expert.terminated[:n].reshape(shape)
        self.timeouts[:rows] = 0.0
        self.pos = self.expert_rows = rows
        return rows

    def n_policy_rows(self) -> int:
        """Rows that hold policy transitions."""
        return self.buffer_size if self.full else self.pos - self.expert_rows

    def recent_policy_transitions(self, window: int) -> tuple[np.ndarray, ...]:
        """``(obs, next_obs, actions, terminated)`` of the last ``window`` rows of policy transitions.

        Until the buffer wraps, the demonstration rows are never among them. Arrays are flat over the
        sub-environments; ``terminated`` excludes time-limit truncation (and is 0 with
        :attr:`keep_terminal_potential`).
        """
        end = self.pos  # the next write position: the newest transition is end - 1
        start = end - window if self.full else max(end - window, self.expert_rows)
        steps = np.arange(start, end) % self.buffer_size
        obs = self.observations[steps].reshape(-1, *self.obs_shape)
        next_obs = self.next_observations[steps].reshape(-1, *self.obs_shape)
        actions = self.actions[steps].reshape(-1, self.action_dim)
        terminated = (self.dones[steps] * (1 - self.timeouts[steps])).reshape(-1)
        return obs, next_obs, actions, terminated * (not self.keep_terminal_potential)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """A batch: ``demo_fraction`` of it from the demo rows while they are intact, else uniform."""
        policy_rows = self.n_policy_rows()
        if self.demo_fraction <= 0.0 or self.full or self.expert_rows == 0 or policy_rows == 0:
            return super().sample(batch_size, env)
        demos = round(self.demo_fraction * batch_size)
        inds = np.concatenate(
            [
                np.random.randint(0, self.expert_rows, size=demos),
                np.random.randint(self.expert_rows, self.pos, size=batch_size - demos),
            ]
        )
        return self._get_samples(inds, env)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        samples = super()._get_samples(batch_inds, env)
        if self.reward_source is None or self.reward_kind is None:
            return samples
        obs = samples.observations.cpu().numpy()
        next_obs = samples.next_observations.cpu().numpy()
        terminated = samples.dones.cpu().numpy().reshape(-1) * (not self.keep_terminal_potential)
        actions = samples.actions.cpu().numpy()
        rewards = learned_reward(self.reward_source, self.reward_kind, obs, next_obs, terminated, actions)
        return samples._replace(rewards=torch.as_tensor(rewards.reshape(-1, 1), device=self.device))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("reward_source", None)  # the trainer is saved on its own (safetensors)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.reward_source = None


__all__ = ["PHIRLReplayBuffer"]
