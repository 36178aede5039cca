"""Gymnasium environments of phirl_gym: robosuite Lift and a fast toy with the same shape of task.

* :class:`LiftEnv` (``"phirl_gym/Lift-v0"``): robosuite Lift, Panda, OSC_POSE, 20 Hz, low-dim obs.
* :class:`PointLiftEnv` (``"phirl_gym/PointLift-v0"``): pure numpy, tens of thousands of steps/s.

Both share one extra API used by the scripted operators, data collection and annotation:
``obs_keys``, ``obs_key_dims``, ``raw_observation()``, ``flat_obs(raw)``, ``get_state()``,
``set_state(state)``, ``task_state()`` (a :class:`TaskState`), ``progress()`` (the oracle,
:func:`staged_progress`), ``model_xml()`` and ``env_args()``. Reach them through ``env.unwrapped``.

:data:`ENV_IDS` is the one definition of the env ids; :mod:`phirl_gym.registration` registers them, each
with an entry point that can wrap the env in a learned reward.

Importing this module imports neither robosuite nor the environments' modules; they load on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from phirl_gym.envs._common import TaskState, staged_progress

if TYPE_CHECKING:
    import gymnasium as gym

    from phirl_gym.envs.lift import LiftEnv
    from phirl_gym.envs.pointlift import PointLiftEnv

__all__ = [
    "ENV_IDS",
    "LiftEnv",
    "PointLiftEnv",
    "TaskState",
    "env_class",
    "staged_progress",
]

#: Gymnasium id of each env kind (registered when :mod:`phirl_gym` is imported).
ENV_IDS: dict[str, str] = {"lift": "phirl_gym/Lift-v0", "pointlift": "phirl_gym/PointLift-v0"}
_CLASSES = {
    "lift": ("phirl_gym.envs.lift", "LiftEnv"),
    "pointlift": ("phirl_gym.envs.pointlift", "PointLiftEnv"),
}


def env_class(kind: str) -> type[gym.Env]:
    """The environment class of ``kind`` (imported on first use: Lift's imports robosuite)."""
    module, name = _CLASSES[kind]
    return getattr(importlib.import_module(module), name)


def __getattr__(name: str) -> Any:
    for module, class_name in _CLASSES.values():
        if name == class_name:
            return getattr(importlib.import_module(module), class_name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
