"""The rewards a policy can be trained on (``RunConfig.reward.kind``): the learned ones and the env's own."""

from __future__ import annotations

from phirl_gym._core import REWARD_KINDS as _IN_CORE

#: A reward a policy is trained on (``RunConfig.reward.kind``): one of :data:`REWARD_KINDS` or `ENV_REWARD`.
RewardKind = str
#: The reward kinds the core computes from a learned net (``RewardNet.policy_reward``).
REWARD_KINDS: tuple[RewardKind, ...] = tuple(_IN_CORE)
#: The kinds that pay the potential-based shaping ``γh(s') − h(s)`` (``f_neg_level`` and ``f_neg_top`` at
#: states clipped to the demos' range); ``g`` and ``gail`` pay none.
SHAPED_KINDS: tuple[RewardKind, ...] = ("f", "f_neg", "f_neg_level", "f_neg_top")
#: The env's own reward, passed through (``method = "dense"`` and ``"sparse"``).
ENV_REWARD: RewardKind = "env"

__all__ = ["ENV_REWARD", "REWARD_KINDS", "SHAPED_KINDS", "RewardKind"]
