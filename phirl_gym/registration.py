"""The gymnasium ids of phirl_gym's envs, registered with entry points that can add a learned reward.

``gymnasium.make("phirl_gym/Lift-v0", reward_model="runs/x/reward.safetensors")`` returns the env wrapped
in :class:`~phirl_gym.wrappers.PHIRLReward` (``reward="g"`` for the state reward), and the spec of that
env rebuilds it. Importing :mod:`phirl_gym` registers the ids (:func:`register`); neither robosuite nor
the reward wrappers load until an env is made.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import gymnasium

from phirl_gym._core import RewardNet
from phirl_gym.envs import ENV_IDS, env_class
from phirl_gym.errors import ConfigError

if TYPE_CHECKING:
    import gymnasium as gym


class EnvFactory:
    """The gymnasium entry point of one env id: the env, in a learned reward when one is named.

    Args:
        kind: ``"lift"`` or ``"pointlift"``.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind

    @property
    def metadata(self) -> dict[str, Any]:
        """The env class's metadata (gymnasium.make reads the render modes here)."""
        return env_class(self.kind).metadata

    def __call__(
        self,
        reward_model: RewardNet | str | os.PathLike[str] | None = None,
        reward: str | None = None,
        **kwargs: Any,
    ) -> gym.Env:
        """Build the env with ``kwargs``; wrap it in ``PHIRLReward(env, reward_model, reward)`` if given.

        Raises:
            ConfigError: ``reward`` without ``reward_model``.
            ModelFileError: ``reward_model`` names a missing or unreadable model file.
        """
        if reward_model is None and reward is not None:
            raise ConfigError(f"{ENV_IDS[self.kind]}: reward={reward!r} needs a reward_model (a model file)")
        env = env_class(self.kind)(**kwargs)
        if reward_model is None:
            return env
        from phirl_gym.wrappers import PHIRLReward  # on first use: it imports stable-baselines3

        return PHIRLReward.from_entry_point(env, reward_model, reward)


make_lift = EnvFactory("lift")
make_pointlift = EnvFactory("pointlift")
#: Entry point of each env id.
ENTRY_POINTS = {"lift": f"{__name__}:make_lift", "pointlift": f"{__name__}:make_pointlift"}


def register() -> None:
    """Register every env id with gymnasium (once: ids already registered are left as they are)."""
    for kind, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINTS[kind])


__all__ = ["ENTRY_POINTS", "EnvFactory", "make_lift", "make_pointlift", "register"]
