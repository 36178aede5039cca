"""The rewards a policy can be trained on (``RunConfig.reward.kind``): the learned ones and the env's own."""

from __future__ import annotations

from phirl_gym._core import REWARD_KINDS as _IN_CORE

#: A reward a policy is trained on (``RunConfig.reward.kind``): one of :data:`REWARD_KINDS` or `ENV_REWARD`.
RewardKind = str
#: The reward kinds the core computes from a learned net (``RewardNet.policy_reward``).
REWARD_KINDS: tuple[RewardKind, ...] = tuple(_IN_CORE)
#: The env's own reward, passed through (``method = "dense"`` and ``"sparse"``).
ENV_REWARD: RewardKind = "env"

__all__ = ["ENV_REWARD", "REWARD_KINDS", "RewardKind"]
