"""PointLift: a fast pure-numpy task with the shape of robosuite Lift (reach, grasp, lift)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from phirl_gym._version import __version__
from phirl_gym.envs import ENV_IDS
from phirl_gym.envs._common import ResumableEnv, TaskState, check_action, check_state, staged_progress
from phirl_gym.errors import ConfigError

#: Largest gripper displacement per step along each axis (action 1.0).
ACTION_STEP = 0.1
#: The gripper grasps the block when it closes within this distance of the block centre.
GRASP_RADIUS = 0.1
#: The block starts uniformly within ``±BLOCK_RANGE`` in x and y, resting on the table (z = 0).
BLOCK_RANGE = 0.3
#: Success: the block centre is higher than this above the table.
SUCCESS_HEIGHT = 0.2
#: Change of the gripper's closed fraction per step at grip action ±1.
GRIP_RATE = 0.5
#: Workspace of the gripper: x, y in ``±WORKSPACE_XY``, z in ``[0, WORKSPACE_Z]``.
WORKSPACE_XY = 0.5
WORKSPACE_Z = 0.5
#: Finger opening (per finger) of the fully open gripper, as Panda's ``robot0_gripper_qpos``.
FINGER_OPEN = 0.04
#: Distance scale of the oracle's reach stage.
REACH_LENGTH = 0.25

#: Dimension of each observation key.
OBS_KEY_DIMS: dict[str, int] = {
    "object": 6,
    "robot0_eef_pos": 3,
    "robot0_gripper_qpos": 2,
}
_W, _Z = WORKSPACE_XY, WORKSPACE_Z
#: Exact (low, high) bounds of each observation key.
OBS_KEY_BOUNDS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "object": (np.array([-_W, -_W, 0.0, -2 * _W, -2 * _W, -_Z]), np.array([_W, _W, _Z, 2 * _W, 2 * _W, _Z])),
    "robot0_eef_pos": (np.array([-_W, -_W, 0.0]), np.array([_W, _W, _Z])),
    "robot0_gripper_qpos": (np.array([0.0, -FINGER_OPEN]), np.array([FINGER_OPEN, 0.0])),
}
DEFAULT_OBS_KEYS: tuple[str, ...] = ("object", "robot0_eef_pos", "robot0_gripper_qpos")

#: Layout of the flat state vector.
STATE_SIZE = 8  # eef xyz, block xyz, closed fraction, grasped flag

_ENV_NAME = ENV_IDS["pointlift"]


class PointLiftEnv(ResumableEnv):
    """A point gripper reaches a block on a table, grasps it and lifts it; ~70,000 steps/s on one core.

    Same structure, observation names and extra methods as :class:`phirl_gym.envs.LiftEnv`, at the scale
    the architecture notes measured learnable by SAC in 20k steps (action step 0.1, grasp radius 0.1,
    horizon 50, block within ±0.3). Measured: SB3 SAC (64x64, defaults, seed 0) on the env reward
    succeeds in 50/50 evaluation episodes after 15k steps (0/50 after 10k). No physics: kinematics and
    one grasp rule.

    * **World**: the table top is ``z = 0``. The block (a point) starts at a uniform position within
      ``±0.3`` in x and y, resting at ``z = 0``. The gripper starts near ``(0, 0, 0.3)`` (uniform
      ``±0.05`` per axis), open. It stays within x, y in ``[-0.5, 0.5]`` and z in ``[0, 0.5]``.
    * **Action** ``Box(-1, 1, (4,))`` = ``(dx, dy, dz, grip)``: the gripper moves by ``0.1 * (dx, dy,
      dz)``; ``grip`` changes the closed fraction by ``0.5 * grip`` (``-1`` opens, ``+1`` closes).
    * **Grasp**: a gripper at least half closed (closed fraction >= 0.5) within 0.1 of the block centre
      holds it; a held block moves with the gripper (its centre at the grip point). Opening below 0.5
      releases it and it falls to the table in the same step. (A stricter rule, grasping only while the
      gripper closes through 0.5 near the block, measured 0/50 successes for SAC 64x64 after 15k steps
      against 50/50 with this one; closing early away from the block and lifting still misses it.)
    * **Success** (``info["is_success"]``, never terminates): block higher than 0.2 above the table.
    * **Observation** (float32), the concatenation of ``obs_keys``, default ``["object",
      "robot0_eef_pos", "robot0_gripper_qpos"]`` = 6 + 3 + 2 = 11 values: ``object`` = block position
      (3) and block minus gripper position (3), as robosuite's ``object-state`` (``cube_pos``,
      ``gripper_to_cube_pos``, without the quaternion); ``robot0_gripper_qpos`` = the two finger
      positions of a Panda gripper, ``(0.04, -0.04) * (1 - closed_fraction)``.
    * **Reward** (``info["env_reward"]`` too), robosuite Lift's formula with ``reward_scale``: 2.25 at
      success, else with ``reward_shaping`` ``1 - tanh(10 d)`` (d = gripper-to-block distance) plus 0.25
      when grasped, else 0; all times ``reward_scale / 2.25`` (so success earns ``reward_scale``).
    * **Episode**: truncated after ``horizon`` steps, never terminated.
    * **State** (``get_state``/``set_state``): 8 floats: gripper xyz, block xyz, closed fraction,
      grasped flag. The step counter is not part of it.
    * **Oracle** (``progress()``): :func:`phirl_gym.envs.staged_progress` with reach length 0.25, grasp
      zone 0.1 (the grasp radius) and success height 0.2: reach ``35 (1 - tanh(d / 0.25)) + 4 c clip(1 -
      d / 0.1, 0, 1)`` (d gripper-to-block distance, c closed fraction), grasped ``40 + 59 clip(h / 0.2,
      0, 1)`` (h block height), 100 exactly at success.

    Example:
        >>> import gymnasium as gym
        >>> import phirl_gym  # registers the environments
        >>> env = gym.make("phirl_gym/PointLift-v0", horizon=50)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (11,)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(info)
        ['env_reward', 'is_success']
        >>> 0.0 <= env.unwrapped.progress() <= 100.0
        True

    Args:
        horizon: Steps per episode; the episode is truncated (never terminated) at this step.
        obs_keys: Observation keys to concatenate, in order; default :data:`DEFAULT_OBS_KEYS`.
        reward_shaping: Dense staged reward if True, else 2.25 at success only (before scaling).
        render_mode: None or ``"rgb_array"`` (a 128x256 top and side view).
        reward_scale: Scale of the reward, as robosuite's: success earns this much.

    Raises:
        ConfigError: Unknown observation key, horizon < 1 or unknown render mode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        horizon: int = 50,
        obs_keys: list[str] | tuple[str, ...] | None = None,
        reward_shaping: bool = True,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
    ) -> None:
        if int(horizon) < 1:
            raise ConfigError(f"{_ENV_NAME}: horizon: must be >= 1, got {horizon}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"{_ENV_NAME}: render_mode: expected None or 'rgb_array', got {render_mode!r}")
        keys = list(DEFAULT_OBS_KEYS if obs_keys is None else obs_keys)
        unknown = [k for k in keys if k not in OBS_KEY_DIMS]
        if unknown or not keys:
            raise ConfigError(
                f"{_ENV_NAME}: obs_keys: unknown key(s) {unknown or keys}; available: {sorted(OBS_KEY_DIMS)}"
            )
        self.horizon = int(horizon)
        self.reward_shaping = bool(reward_shaping)
        self.reward_scale = float(reward_scale)
        self.render_mode = render_mode
        self._obs_keys = keys
        low = np.concatenate([OBS_KEY_BOUNDS[k][0] for k in keys]).astype(np.float32)
        high = np.concatenate([OBS_KEY_BOUNDS[k][1] for k in keys]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._eef = np.zeros(3)
        self._block = np.zeros(3)
        self._closed = 0.0
        self._grasped = False
        self._t = 0

    # ---------------------------------------------------------------- gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode: block at a random spot on the table, gripper open above the centre.

        Args:
            seed: Seeds the episode's randomness (same seed, same start).
            options: Unused.

        Returns:
            The observation and ``{"is_success": False, "env_reward": 0.0}``.
        """
        super().reset(seed=seed)
        rng = self.np_random
        self._block = np.array([*rng.uniform(-BLOCK_RANGE, BLOCK_RANGE, 2), 0.0])
        self._eef = np.array([0.0, 0.0, 0.3]) + rng.uniform(-0.05, 0.05, 3)
        self._closed = 0.0
        self._grasped = False
        self._t = 0
        return self._flat(), {"is_success": self._success(), "env_reward": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Moves the gripper, updates the grip and the block; see the class docstring.

        Args:
            action: ``(dx, dy, dz, grip)`` in ``[-1, 1]`` (clipped).

        Returns:
            ``(obs, env_reward, False, truncated, {"is_success", "env_reward"})``.

        Raises:
            ShapeError: The action does not have 4 values.
            InvalidValueError: The action holds NaN or infinity.
        """
        a = check_action(action, 4, _ENV_NAME)
        eef = self._eef + ACTION_STEP * a[:3]
        eef[0] = min(max(eef[0], -WORKSPACE_XY), WORKSPACE_XY)
        eef[1] = min(max(eef[1], -WORKSPACE_XY), WORKSPACE_XY)
        eef[2] = min(max(eef[2], 0.0), WORKSPACE_Z)
        self._eef = eef
        closed = min(max(self._closed + GRIP_RATE * float(a[3]), 0.0), 1.0)
        self._closed = closed
        if self._grasped:
            if closed < 0.5:
                self._grasped = False
                self._block = np.array([eef[0], eef[1], 0.0])
            else:
                self._block = eef.copy()
        elif closed >= 0.5 and self._distance() <= GRASP_RADIUS:
            self._grasped = True
            self._block = eef.copy()
        self._t += 1
        success = self._success()
        reward = self._reward(success)
        return (
            self._flat(),
            reward,
            False,
            self._t >= self.horizon,
            {"is_success": success, "env_reward": reward},
        )

    def render(self) -> np.ndarray | None:
        """A 128x256 RGB frame: top view (x right, y up) on the left, side view (x right, z up) on the right.

        Returns:
            ``uint8`` array of shape ``(128, 256, 3)`` when ``render_mode="rgb_array"``, else None.
        """
        if self.render_mode != "rgb_array":
            return None
        size = 128
        frame = np.full((size, 2 * size, 3), 235, dtype=np.uint8)
        frame[:, size - 1 : size + 1] = 120

        def pixel(u: float, v: float, v_lo: float, v_hi: float) -> tuple[int, int]:
            col = int((u + WORKSPACE_XY) / (2 * WORKSPACE_XY) * (size - 1))
            row = int((v_hi - v) / (v_hi - v_lo) * (size - 1))
            return min(max(row, 0), size - 1), min(max(col, 0), size - 1)

        def dot(row: int, col: int, offset: int, color: tuple[int, int, int], radius: int) -> None:
            frame[
                max(row - radius, 0) : row + radius + 1,
                offset + max(col - radius, 0) : offset + col + radius + 1,
            ] = color

        block_color = (40, 170, 40) if self._success() else (200, 40, 40)
        grip_color = (30, 30, 200) if self._closed >= 0.5 else (120, 120, 230)
        for pos, color, radius in ((self._block, block_color, 4), (self._eef, grip_color, 2)):
            dot(*pixel(pos[0], pos[1], -WORKSPACE_XY, WORKSPACE_XY), 0, color, radius)
            dot(*pixel(pos[0], pos[2], -0.05, WORKSPACE_Z), size, color, radius)
        return frame

    # ---------------------------------------------------------------- extra API

    @property
    def obs_keys(self) -> list[str]:
        """Observation keys concatenated into the flat observation, in order."""
        return list(self._obs_keys)

    @property
    def obs_key_dims(self) -> dict[str, int]:
        """Dimension of every observation key :meth:`raw_observation` returns."""
        return dict(OBS_KEY_DIMS)

    def raw_observation(self) -> dict[str, np.ndarray]:
        """Every observation key of the current state (robomimic-style names), float64 copies."""
        finger = FINGER_OPEN * (1.0 - self._closed)
        return {
            "object": np.concatenate([self._block, self._block - self._eef]),
            "robot0_eef_pos": self._eef.copy(),
            "robot0_gripper_qpos": np.array([finger, -finger]),
        }

    def flat_obs(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        """Concatenates ``raw[k]`` for ``k`` in :attr:`obs_keys`, as float32."""
        return np.concatenate([np.asarray(raw[k], dtype=np.float32).reshape(-1) for k in self._obs_keys])

    def get_state(self) -> np.ndarray:
        """The flat state: gripper xyz, block xyz, closed fraction, grasped flag (float64, 8 values)."""
        return np.array([*self._eef, *self._block, self._closed, float(self._grasped)])

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Restores a state from :meth:`get_state` and returns its flat observation.

        The step counter (truncation) is left unchanged.

        Raises:
            ShapeError: The state does not have 8 values.
            InvalidValueError: The state holds NaN or infinity.
        """
        s = check_state(state, STATE_SIZE, _ENV_NAME)
        self._eef = s[0:3].copy()
        self._block = s[3:6].copy()
        self._closed = float(s[6])
        self._grasped = bool(s[7] >= 0.5)
        return self._flat()

    def task_state(self) -> TaskState:
        """Gripper and block positions, closed fraction, grasp, block height and success."""
        return TaskState(
            eef_pos=self._eef.copy(),
            object_pos=self._block.copy(),
            gripper_closed_fraction=self._closed,
            grasped=self._grasped,
            object_height=float(self._block[2]),
            success=self._success(),
        )

    def progress(self) -> float:
        """Oracle progress in ``[0, 100]`` of the current state (class docstring, ``staged_progress``)."""
        return staged_progress(
            self._distance(),
            self._closed,
            self._grasped,
            float(self._block[2]),
            self._success(),
            reach_length=REACH_LENGTH,
            grasp_zone=GRASP_RADIUS,
            success_height=SUCCESS_HEIGHT,
        )

    def model_xml(self) -> str:
        """PointLift has no simulator model: the empty string."""
        return ""

    def env_args(self) -> dict[str, Any]:
        """The robomimic ``env_args`` (gym type 2): ``gymnasium.make(env_name, **env_kwargs)`` rebuilds it."""
        kwargs = {
            "horizon": self.horizon,
            "obs_keys": self.obs_keys,
            "reward_shaping": self.reward_shaping,
            "reward_scale": self.reward_scale,
        }
        return {
            "env_name": _ENV_NAME,
            "type": 2,
            "env_type": 2,
            "env_version": __version__,
            "env_kwargs": kwargs,
        }

    # ---------------------------------------------------------------- internals

    def _distance(self) -> float:
        d = self._block - self._eef
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])

    def _success(self) -> bool:
        return bool(self._block[2] > SUCCESS_HEIGHT)

    def _reward(self, success: bool) -> float:
        if success:
            reward = 2.25
        elif self.reward_shaping:
            reward = 1.0 - math.tanh(10.0 * self._distance()) + (0.25 if self._grasped else 0.0)
        else:
            reward = 0.0
        return reward * self.reward_scale / 2.25

    def _flat(self) -> np.ndarray:
        return self.flat_obs(self.raw_observation())
