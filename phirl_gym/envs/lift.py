"""robosuite Lift (Panda, OSC_POSE, 20 Hz) as a gymnasium environment with low-dimensional observations."""

from __future__ import annotations

import contextlib
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

# torch loads triton lazily (at the first optimiser step or dynamo import). Measured here: loading
# libtriton after a robosuite env has been built inside an SB3 DummyVecEnv segfaults, so load it first.
with contextlib.suppress(ImportError):
    import triton  # noqa: F401

# phirl_gym.envs (always imported before this module) has already filtered robosuite's import-time noise.
import robosuite
from robosuite.controllers import load_composite_controller_config

from phirl_gym.envs import ENV_IDS
from phirl_gym.envs._common import ResumableEnv, TaskState, check_action, check_state, staged_progress
from phirl_gym.errors import ConfigError

#: Default observation keys (robomimic names), 10 + 3 + 4 + 2 = 19 values.
DEFAULT_OBS_KEYS: tuple[str, ...] = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")

#: robosuite observation keys that are not a function of the simulator state (``qacc`` depends on the
#: last control input, which ``sim.get_state()`` does not hold) or that merely repeat other keys.
_EXCLUDED_KEYS = frozenset({"robot0_joint_acc", "robot0_proprio-state"})
#: robosuite name -> robomimic name.
_RENAMED_KEYS = {"object-state": "object"}

#: Success margin of robosuite's ``Lift._check_success``: cube centre higher than table top + 0.04 m.
SUCCESS_MARGIN = 0.04
#: Distance scale of the oracle's reach stage, metres (robosuite's reaching reward uses tanh(10 d)).
REACH_LENGTH = 0.1
#: Grip-site-to-cube distance within which closing the gripper counts as progress, metres (about the
#: cube's half size: the fingers straddle the cube).
GRASP_ZONE = 0.02

_ENV_NAME = ENV_IDS["lift"]


def _obs_bound(key: str) -> float:
    """A generous finite bound of an observation key (the env checkers warn about infinite ones)."""
    return 1.0 if key.endswith(("quat", "quat_site", "_cos", "_sin")) else 10.0


class LiftEnv(ResumableEnv):
    """robosuite Lift with a Panda arm: lift the red cube off the table.

    A thin gymnasium layer over ``robosuite.make("Lift", robots="Panda", ...)`` with robosuite's default
    composite controller for Panda (OSC_POSE arm, delta actions), 20 Hz control, no camera observations,
    ``ignore_done=True`` and ``hard_reset=False`` (the model is built once; reset only resets the sim).

    * **Action** ``Box(-1, 1, (7,))``: ``(dx, dy, dz, dax, day, daz, grip)``; OSC_POSE scales the first
      three to at most 0.05 m and the next three to at most 0.5 rad of eef displacement per step (robot
      base frame, which Lift aligns with the world frame);
      ``grip`` -1 opens, +1 closes the gripper. Actions are clipped to the box.
    * **Observation** (float32): the concatenation of ``obs_keys`` (robomimic names), default
      ``["object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]`` = 10 + 3 + 4 + 2 = 19:
      ``object`` is robosuite's ``object-state`` = ``cube_pos`` (3), ``cube_quat`` (4, xyzw),
      ``gripper_to_cube_pos`` (3, cube minus eef). No velocities in the default keys. The space's
      bounds are nominal (±1 for quaternions, cosines and sines, ±10 otherwise);
      :meth:`raw_observation` also offers ``robot0_joint_pos``, ``robot0_joint_pos_cos``,
      ``robot0_joint_pos_sin``, ``robot0_joint_vel``, ``robot0_eef_quat_site``,
      ``robot0_gripper_qvel``, ``cube_pos``, ``cube_quat``, ``gripper_to_cube_pos``.
    * **Reward** (also ``info["env_reward"]``): robosuite Lift's: 2.25 when lifted, else with
      ``reward_shaping`` reaching ``1 - tanh(10 d)`` plus 0.25 when grasped; times ``reward_scale / 2.25``.
    * **Episode**: truncated after ``horizon`` steps, never terminated. ``info["is_success"]`` is
      robosuite's ``_check_success()`` at this step: cube centre > table top + 0.04 m.
    * **Seeding**: ``reset(seed=s)`` drives robosuite's ``env.rng`` and the placement sampler's rng from
      gymnasium's ``np_random``: the same seed gives the same cube pose, robot initial joint noise and
      observation. The cube's size is drawn once, when the env is built, from ``model_seed``: every env
      with the same ``model_seed`` has the same model (and :meth:`model_xml`).
    * **State**: :meth:`get_state` is ``sim.get_state().flatten()`` (time, qpos, qvel: robomimic's
      ``states``); :meth:`set_state` restores it and returns its observation (exactly equal to the
      one recorded with it). The step counter and the controller are not part of it. To make that hold,
      each step's observation, reward and success are computed after a ``sim.forward()`` at the step's
      final state; bare robosuite (``lite_physics``) reads body poses one physics substep (2 ms) older.
    * **Oracle** (:meth:`progress`): :func:`phirl_gym.envs.staged_progress` with reach length 0.1 m,
      grasp zone 0.02 m and success height ``h_s = 0.04 - cube half height`` above the cube's resting
      height (about 0.02 m): reach ``35 (1 - tanh(d / 0.1)) + 4 c clip(1 - d / 0.02, 0, 1)`` with d the
      grip-site-to-cube distance and c the gripper's closed fraction; grasped (both finger pads touch
      the cube, robosuite's ``_check_grasp``) ``40 + 59 clip(h / h_s, 0, 1)`` with h the cube's height
      above rest; 100 exactly when robosuite's success condition holds.

    Example:
        >>> import gymnasium as gym
        >>> import phirl_gym  # registers the environments
        >>> env = gym.make("phirl_gym/Lift-v0", horizon=300)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype
        ((19,), dtype('float32'))
        >>> state = env.unwrapped.get_state()
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["is_success"], env.unwrapped.task_state().grasped
        (False, False)
        >>> restored = env.unwrapped.set_state(state)  # back to the first observation

    Args:
        horizon: Steps per episode; the episode is truncated (never terminated) at this step.
        obs_keys: Observation keys (robomimic names) to concatenate, in order; default
            :data:`DEFAULT_OBS_KEYS`.
        reward_shaping: robosuite's dense staged reward if True, else its sparse success reward.
        render_mode: None or ``"rgb_array"``: ``render()`` returns a ``(height, width, 3)`` uint8 frame
            from ``camera`` (this also builds robosuite's offscreen renderer, which needs an OpenGL backend,
            e.g. ``MUJOCO_GL=egl``).
        reward_scale: robosuite's ``reward_scale``: success earns this much.
        model_seed: Seed of robosuite's construction-time randomness (the cube size).
        camera: Camera of ``render()``.
        width: Width of ``render()`` frames.
        height: Height of ``render()`` frames.

    Raises:
        ConfigError: Unknown observation key, horizon < 1 or unknown render mode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        horizon: int = 300,
        obs_keys: list[str] | tuple[str, ...] | None = None,
        reward_shaping: bool = True,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        model_seed: int = 0,
        camera: str = "agentview",
        width: int = 256,
        height: int = 256,
    ) -> None:
        if int(horizon) < 1:
            raise ConfigError(f"{_ENV_NAME}: horizon: must be >= 1, got {horizon}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"{_ENV_NAME}: render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.horizon = int(horizon)
        self.render_mode = render_mode
        self._camera, self._width, self._height = camera, int(width), int(height)
        self._kwargs: dict[str, Any] = {
            "robots": ["Panda"],
            "controller_configs": load_composite_controller_config(robot="Panda"),
            "has_renderer": False,
            "has_offscreen_renderer": render_mode == "rgb_array",
            "use_camera_obs": False,
            "use_object_obs": True,
            "reward_shaping": bool(reward_shaping),
            "reward_scale": float(reward_scale),
            "control_freq": 20,
            "horizon": self.horizon,
            "ignore_done": True,
            "hard_reset": False,
            "seed": int(model_seed),
        }
        if render_mode == "rgb_array":
            self._kwargs["render_camera"] = camera
        self._env = robosuite.make("Lift", **self._kwargs)
        self._obs = self._env.reset()
        self._set_spaces(obs_keys)
        self._state_size = self.get_state().shape[0]
        self._t = 0
        self._read_geometry()

    def _set_spaces(self, obs_keys: list[str] | tuple[str, ...] | None) -> None:
        """Check the observation keys and set the observation and action spaces (closes the env on error)."""
        raw = self.raw_observation()
        keys = list(DEFAULT_OBS_KEYS if obs_keys is None else obs_keys)
        unknown = [k for k in keys if k not in raw]
        if unknown or not keys:
            self.close()
            raise ConfigError(
                f"{_ENV_NAME}: obs_keys: unknown key(s) {unknown or keys}; available: {sorted(raw)}"
            )
        self._obs_keys = keys
        self._obs_key_dims = {k: int(np.size(v)) for k, v in raw.items()}
        bound = np.concatenate([np.full(self._obs_key_dims[k], _obs_bound(k), np.float32) for k in keys])
        self.observation_space = gym.spaces.Box(-bound, bound, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self._env.action_dim,), np.float32)

    def _read_geometry(self) -> None:
        """Read the table height, the cube's rest and success heights and the finger joints of the scene."""
        env = self._env
        self._table_z = float(env.model.mujoco_arena.table_offset[2])
        self._rest_z = self._table_z + float(env.cube.size[2])
        self._success_height = self._table_z + SUCCESS_MARGIN - self._rest_z
        gripper = env.robots[0].gripper["right"]
        joints = [env.sim.model.joint_name2id(j) for j in gripper.joints]
        self._finger_qpos_addr = [env.sim.model.jnt_qposadr[j] for j in joints]
        ranges = np.array([env.sim.model.jnt_range[j] for j in joints])
        # Panda fingers: joint 1 in [0, 0.04] opens upwards, joint 2 in [-0.04, 0] downwards.
        self._finger_open_width = float(ranges[0, 1] - ranges[1, 0])

    # ---------------------------------------------------------------- gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets the simulation: cube at a random spot near the table centre, arm at its home pose.

        Args:
            seed: Seeds the episode's randomness (same seed, same cube pose and observation).
            options: Unused.

        Returns:
            The observation and ``{"is_success": ..., "env_reward": 0.0}``.
        """
        super().reset(seed=seed)
        # robosuite draws placements from env.rng and the sampler's own reference to it: point both at
        # gymnasium's generator so gymnasium's seeding rules (seed once, then continue) apply.
        self._env.rng = self.np_random
        self._env.placement_initializer.rng = self.np_random
        self._obs = self._env.reset()
        self._t = 0
        return self._flat(), {"is_success": bool(self._env._check_success()), "env_reward": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Runs one 20 Hz control step.

        Args:
            action: ``(dx, dy, dz, dax, day, daz, grip)`` in ``[-1, 1]`` (clipped).

        Returns:
            ``(obs, env_reward, False, truncated, {"is_success", "env_reward"})``.

        Raises:
            ShapeError: The action does not have 7 values.
            InvalidValueError: The action holds NaN or infinity.
        """
        a = check_action(action, self.action_space.shape[0], _ENV_NAME)
        env = self._env
        env.step(a)
        # With lite_physics robosuite computes observations and reward from body and site poses one
        # physics substep old (mj_step2 integrates after kinematics). Recompute both from the state the
        # step ended in, so that set_state(get_state()) reproduces this observation exactly, as
        # robomimic's state-to-observation replay expects.
        env.sim.forward()
        self._obs = env._get_observations(force_update=True)
        reward = float(env.reward(a))
        self._t += 1
        info = {"is_success": bool(self._env._check_success()), "env_reward": reward}
        return self._flat(), reward, False, self._t >= self.horizon, info

    def render(self) -> np.ndarray | None:
        """An RGB frame from the render camera, ``(height, width, 3)`` uint8; None without ``rgb_array``."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_view(self._camera)

    def render_view(self, camera: str) -> np.ndarray:
        """An RGB frame from ``camera`` (e.g. ``"agentview"``, ``"frontview"``), ``(height, width, 3)`` uint8.

        Raises:
            ConfigError: The env was made without ``render_mode="rgb_array"``, or the camera is unknown.
        """
        if self.render_mode != "rgb_array":
            raise ConfigError(f"{_ENV_NAME}: render_mode: rendering needs render_mode='rgb_array'")
        names = self._env.sim.model.camera_names
        if camera not in names:
            raise ConfigError(f"{_ENV_NAME}: camera: {camera!r} is not one of {list(names)}")
        frame = self._env.sim.render(camera_name=camera, width=self._width, height=self._height)
        return np.ascontiguousarray(frame[::-1], dtype=np.uint8)  # OpenGL rows run bottom-up

    def close(self) -> None:
        """Releases the simulator and renderer."""
        env = getattr(self, "_env", None)
        if env is not None:
            env.close()
            self._env = None

    # ---------------------------------------------------------------- extra API

    @property
    def obs_keys(self) -> list[str]:
        """Observation keys concatenated into the flat observation, in order."""
        return list(self._obs_keys)

    @property
    def obs_key_dims(self) -> dict[str, int]:
        """Dimension of every observation key :meth:`raw_observation` returns."""
        return dict(self._obs_key_dims)

    @property
    def robosuite_env(self) -> Any:
        """The wrapped ``robosuite.environments.manipulation.lift.Lift``."""
        return self._env

    def raw_observation(self) -> dict[str, np.ndarray]:
        """Every low-dim observation of the current state, robomimic names, float64 copies.

        Keys: robosuite's observation keys with ``object-state`` renamed ``object``, without
        ``robot0_proprio-state`` (a concatenation of others) and ``robot0_joint_acc`` (not restorable from
        the simulator state).
        """
        return {
            _RENAMED_KEYS.get(k, k): np.array(v, dtype=np.float64)
            for k, v in self._obs.items()
            if k not in _EXCLUDED_KEYS
        }

    def flat_obs(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        """Concatenates ``raw[k]`` for ``k`` in :attr:`obs_keys`, as float32."""
        return np.concatenate([np.asarray(raw[k], dtype=np.float32).reshape(-1) for k in self._obs_keys])

    def get_state(self) -> np.ndarray:
        """``sim.get_state().flatten()``: time, qpos, qvel (float64), robomimic's ``states`` row."""
        return np.asarray(self._env.sim.get_state().flatten(), dtype=np.float64)

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Restores a state from :meth:`get_state` (then ``sim.forward()``) and returns its flat observation.

        Raises:
            ShapeError: The state has the wrong length for this model.
            InvalidValueError: The state holds NaN or infinity.
        """
        s = check_state(state, self._state_size, _ENV_NAME)
        sim = self._env.sim
        sim.set_state_from_flattened(s)
        sim.forward()
        self._obs = self._env._get_observations(force_update=True)
        return self._flat()

    def task_state(self) -> TaskState:
        """Gripper and cube positions, closed fraction, grasp, cube height and success, from the sim."""
        obs = self._obs
        cube_z = float(obs["cube_pos"][2])
        qpos = self._env.sim.data.qpos
        width = float(qpos[self._finger_qpos_addr[0]] - qpos[self._finger_qpos_addr[1]])
        return TaskState(
            eef_pos=np.array(obs["robot0_eef_pos"], dtype=np.float64),
            object_pos=np.array(obs["cube_pos"], dtype=np.float64),
            gripper_closed_fraction=min(max(1.0 - width / self._finger_open_width, 0.0), 1.0),
            grasped=self._grasped(),
            object_height=cube_z - self._rest_z,
            success=bool(self._env._check_success()),
        )

    def progress(self) -> float:
        """Oracle progress in ``[0, 100]`` of the current state (class docstring, ``staged_progress``)."""
        ts = self.task_state()
        return staged_progress(
            float(np.linalg.norm(self._obs["gripper_to_cube_pos"])),
            ts.gripper_closed_fraction,
            ts.grasped,
            ts.object_height,
            ts.success,
            reach_length=REACH_LENGTH,
            grasp_zone=GRASP_ZONE,
            success_height=self._success_height,
        )

    def model_xml(self) -> str:
        """The MJCF model (robomimic's ``model_file`` demo attribute)."""
        return self._env.sim.model.get_xml()

    def env_args(self) -> dict[str, Any]:
        """The robomimic ``env_args``: ``robosuite.make(env_name, **env_kwargs)`` rebuilds this env.

        ``type`` is what robomimic reads (1 = robosuite); ``env_type`` repeats it.
        """
        kwargs = dict(self._kwargs)
        kwargs["robots"] = list(kwargs["robots"])
        return {
            "env_name": "Lift",
            "type": 1,
            "env_type": 1,
            "env_version": robosuite.__version__,
            "env_kwargs": kwargs,
        }

    # ---------------------------------------------------------------- internals

    def _grasped(self) -> bool:
        env = self._env
        return bool(env._check_grasp(gripper=env.robots[0].gripper, object_geoms=env.cube))

    def _flat(self) -> np.ndarray:
        obs = self._obs
        return np.concatenate(
            [
                np.asarray(obs["object-state" if k == "object" else k], dtype=np.float32).reshape(-1)
                for k in self._obs_keys
            ]
        )
