"""Pieces shared by the two environments: the task state, the progress oracle, input checks, resume."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from phirl_gym.errors import InvalidValueError, ShapeError

# robosuite logs a handful of advisory messages at import (no private macro file, optional robot and IK
# packages missing) and an INFO line on every make (controller config path). They are noise for users of
# this package; drop exactly those, keep every other message and all errors. Installed here, the first
# module of phirl_gym.envs, so that it is in place before robosuite is imported through this package.
_NOISY_ROBOSUITE_PREFIXES = (
    "No private macro file found",
    "It is recommended to use a private macro file",
    "To setup, run:",
    "Could not import robosuite_models",
    "Could not load the mink-based whole-body IK",
    "Loading controller configuration from",
)


def _drop_robosuite_noise(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR or not str(record.msg).startswith(_NOISY_ROBOSUITE_PREFIXES)


logging.getLogger("robosuite_logs").addFilter(_drop_robosuite_noise)

#: Reach-stage weight of approaching the object, and of closing the gripper around it (sum 39: a
#: reach never scores 40, the start of the grasp stage).
APPROACH_WEIGHT = 35.0
CLOSING_WEIGHT = 4.0
#: Start of the grasp stage: any grasp scores at least this much.
GRASP_MIN = 40.0
#: Progress of a grasped object at (just below) the success height.
LIFT_MAX = 99.0


@dataclass(frozen=True, eq=False)
class TaskState:
    """What a scripted operator or an annotator needs to know about the current step.

    Immutable; compared by identity (it holds arrays), so compare fields, not whole task states.

    Attributes:
        eef_pos: Gripper (end effector grip site) position, world frame, shape ``(3,)``.
        object_pos: Object (cube / block) centre position, world frame, shape ``(3,)``.
        gripper_closed_fraction: 0 when the gripper is fully open, 1 when fully closed.
        grasped: Whether the gripper holds the object (Lift: both finger pads touch the cube).
        object_height: Height of the object centre above its resting height on the table, metres
            (PointLift: workspace units).
        success: Whether the task's success condition holds at this step.
    """

    eef_pos: np.ndarray
    object_pos: np.ndarray
    gripper_closed_fraction: float
    grasped: bool
    object_height: float
    success: bool

    @property
    def gripper_to_object(self) -> np.ndarray:
        """Vector from the gripper to the object centre, shape ``(3,)``."""
        return np.asarray(self.object_pos) - np.asarray(self.eef_pos)


def staged_progress(
    distance: float,
    closed_fraction: float,
    grasped: bool,
    object_height: float,
    success: bool,
    *,
    reach_length: float,
    grasp_zone: float,
    success_height: float,
) -> float:
    """The progress oracle of both environments, in ``[0, 100]``.

    The task has three stages, each scored from the simulator state alone:

    * reach (not grasped), in ``[0, 39]``: ``35 (1 - tanh(d / reach_length)) + 4 c clip(1 - d /
      grasp_zone, 0, 1)`` with ``d`` the gripper-to-object distance and ``c`` the gripper's closed
      fraction: approaching the object raises it, and so does closing the gripper while it is around
      the object (within ``grasp_zone``), so the small push the fingers give the object as they close
      does not read as lost progress; far from the object the gripper opening does not matter;
    * grasp and lift (grasped), in ``[40, 99]``: ``40 + 59 clip(h / success_height, 0, 1)`` with ``h`` the
      object's height above its resting height: a fresh grasp on the table scores 40 (``[40, 60)`` is the
      grasp stage, ``[60, 99]`` the lift stage) and raising the object raises the score linearly;
    * success: exactly 100 whenever the success condition holds, and only then (also while a released
      object is still falling through the success height, as robosuite counts it).

    Progress is monotone in distance and closure within the reach stage and in height within the grasp
    stage; any grasp outscores any reach, and a dropped object falls back to the reach stage below 40.

    Args:
        distance: Gripper-to-object distance.
        closed_fraction: Gripper closed fraction in ``[0, 1]``.
        grasped: Whether the gripper holds the object.
        object_height: Object height above its resting height.
        success: Whether the success condition holds.
        reach_length: Distance scale of approaching (Lift 0.1 m, as robosuite's reaching reward).
        grasp_zone: Distance within which closing the gripper counts (Lift 0.02 m).
        success_height: ``object_height`` at which the success condition starts to hold.

    Returns:
        Progress in ``[0, 100]``.
    """
    if success:
        return 100.0
    if grasped:
        lifted = min(max(object_height / success_height, 0.0), 1.0)
        return GRASP_MIN + (LIFT_MAX - GRASP_MIN) * lifted
    distance = max(distance, 0.0)
    around = min(max(1.0 - distance / grasp_zone, 0.0), 1.0)
    closing = min(max(closed_fraction, 0.0), 1.0) * around
    return APPROACH_WEIGHT * (1.0 - math.tanh(distance / reach_length)) + CLOSING_WEIGHT * closing


def check_action(action: object, dim: int, env_name: str) -> np.ndarray:
    """Validates an action and returns it as a float64 vector clipped to ``[-1, 1]``.

    Raises:
        ShapeError: The action does not have ``dim`` values.
        InvalidValueError: The action holds NaN or infinity.
    """
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != (dim,):
        arr = arr.reshape(-1) if arr.size == dim else arr
        if arr.shape != (dim,):
            raise ShapeError(f"{env_name}: action: expected shape ({dim},), got {np.shape(action)}")
    if not np.isfinite(arr).all():
        raise InvalidValueError(f"{env_name}: action: contains NaN or infinity: {arr.tolist()}")
    return np.clip(arr, -1.0, 1.0)


def check_state(state: object, size: int, env_name: str) -> np.ndarray:
    """Validates a flat simulator state vector and returns it as float64.

    Raises:
        ShapeError: The state does not have ``size`` values.
        InvalidValueError: The state holds NaN or infinity.
    """
    arr = np.asarray(state, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] != size:
        raise ShapeError(f"{env_name}: state: expected shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InvalidValueError(f"{env_name}: state: contains NaN or infinity")
    return arr


class ResumableEnv(gym.Env):
    """An env whose whole state (simulator, RNG, step counter) can be saved and restored (checkpoints).

    Subclasses provide ``get_state`` / ``set_state`` (the simulator state) and count steps in ``_t``.
    """

    _t: int = 0

    def get_state(self) -> np.ndarray:
        """The simulator state."""
        raise NotImplementedError

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Restore a simulator state; returns its observation."""
        raise NotImplementedError

    def resume_state(self) -> dict[str, object]:
        """Everything needed to continue this episode exactly: simulator state, RNG state, step count."""
        return {"state": self.get_state(), "rng": self.np_random.bit_generator.state, "t": self._t}

    def load_resume_state(self, state: dict[str, object]) -> None:
        """Restore :meth:`resume_state` (the env must have been reset once)."""
        self.set_state(np.asarray(state["state"]))
        self.np_random.bit_generator.state = state["rng"]
        self._t = int(state["t"])  # type: ignore[call-overload]
