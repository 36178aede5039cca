"""Gymnasium environments of phirl_gym: robosuite Lift and a fast toy with the same shape of task.

* :class:`LiftEnv` (``"phirl_gym/Lift-v0"``): robosuite Lift, Panda, OSC_POSE, 20 Hz, low-dim obs.
* :class:`PointLiftEnv` (``"phirl_gym/PointLift-v0"``): pure numpy, tens of thousands of steps/s.

Both share one extra API used by the scripted operators, data collection and annotation:
``obs_keys``, ``obs_key_dims``, ``raw_observation()``, ``flat_obs(raw)``, ``get_state()``,
``set_state(state)``, ``task_state()`` (a :class:`TaskState`), ``progress()`` (the oracle,
:func:`staged_progress`), ``model_xml()`` and ``env_args()``. Reach them through ``env.unwrapped``.

:data:`ENV_IDS` is the one definition of the env ids. Each id's entry point is an :class:`EnvFactory`:
``gymnasium.make(id, reward_model="runs/x/reward.safetensors")`` returns the env wrapped in
:class:`~phirl_gym.wrappers.PHIRLReward` (``reward="g"`` for the state reward), and the spec of that env
rebuilds it.

Importing this module imports neither robosuite nor the environments' modules; they load on first use.
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

from phirl_gym.envs._common import TaskState, staged_progress
from phirl_gym.errors import ConfigError

if TYPE_CHECKING:
    import gymnasium as gym

    from phirl_gym import RewardNet
    from phirl_gym.envs.lift import LiftEnv
    from phirl_gym.envs.pointlift import PointLiftEnv

__all__ = [
    "ENTRY_POINTS",
    "ENV_IDS",
    "EnvFactory",
    "LiftEnv",
    "PointLiftEnv",
    "TaskState",
    "make_lift",
    "make_pointlift",
    "staged_progress",
]

#: Gymnasium id of each env kind (registered when :mod:`phirl_gym` is imported).
ENV_IDS: dict[str, str] = {"lift": "phirl_gym/Lift-v0", "pointlift": "phirl_gym/PointLift-v0"}
_CLASSES = {
    "lift": ("phirl_gym.envs.lift", "LiftEnv"),
    "pointlift": ("phirl_gym.envs.pointlift", "PointLiftEnv"),
}


class EnvFactory:
    """The gymnasium entry point of one env id: the env, in a learned reward when one is named.

    Args:
        kind: ``"lift"`` or ``"pointlift"``.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind

    @property
    def env_class(self) -> type[gym.Env]:
        """The environment class (imported on first use: Lift's imports robosuite)."""
        module, name = _CLASSES[self.kind]
        return getattr(importlib.import_module(module), name)

    @property
    def metadata(self) -> dict[str, Any]:
        """The class's metadata (gymnasium.make reads the render modes here)."""
        return self.env_class.metadata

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
        env = self.env_class(**kwargs)
        if reward_model is None:
            return env
        from phirl_gym.wrappers import PHIRLReward

        return PHIRLReward.from_entry_point(env, reward_model, reward)


make_lift = EnvFactory("lift")
make_pointlift = EnvFactory("pointlift")
#: Entry point of each env id.
ENTRY_POINTS = {"lift": "phirl_gym.envs:make_lift", "pointlift": "phirl_gym.envs:make_pointlift"}


def __getattr__(name: str) -> Any:
    for module, class_name in _CLASSES.values():
        if name == class_name:
            return getattr(importlib.import_module(module), class_name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
