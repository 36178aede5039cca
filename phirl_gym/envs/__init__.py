"""Gymnasium environments of phirl_gym: robosuite Lift and a fast toy with the same shape of task.

* :class:`LiftEnv` (``"phirl_gym/Lift-v0"``): robosuite Lift, Panda, OSC_POSE, 20 Hz, low-dim obs.
* :class:`PointLiftEnv` (``"phirl_gym/PointLift-v0"``): pure numpy, tens of thousands of steps/s.

Both share one extra API used by the scripted operators, data collection and annotation:
``obs_keys``, ``obs_key_dims``, ``raw_observation()``, ``flat_obs(raw)``, ``get_state()``,
``set_state(state)``, ``task_state()`` (a :class:`TaskState`), ``progress()`` (the oracle,
:func:`staged_progress`), ``model_xml()`` and ``env_args()``. Reach them through ``env.unwrapped``.

Importing this module does not import robosuite; :class:`LiftEnv` loads it on first access.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from phirl_gym.envs._common import TaskState, staged_progress
from phirl_gym.envs.pointlift import PointLiftEnv

if TYPE_CHECKING:
    from phirl_gym.envs.lift import LiftEnv

__all__ = ["LiftEnv", "PointLiftEnv", "TaskState", "staged_progress"]


def __getattr__(name: str) -> Any:
    if name == "LiftEnv":
        from phirl_gym.envs.lift import LiftEnv

        return LiftEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
