"""Contract tests of phirl_gym/Lift-v0 and phirl_gym/PointLift-v0.

Lift steps at ~100/s and takes ~3 s to build, so one Lift env is shared per module and episodes are short.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym.envs import PointLiftEnv, TaskState
from phirl_gym.errors import ConfigError, InvalidValueError, ShapeError

LIFT_HORIZON = 25
LIFT_DEFAULT_KEYS = ["object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]


@pytest.fixture(scope="module")
def lift():
    env = gym.make("phirl_gym/Lift-v0", horizon=LIFT_HORIZON)
    yield env
    env.close()


@pytest.fixture
def pointlift():
    env = gym.make("phirl_gym/PointLift-v0")
    yield env
    env.close()


@pytest.fixture(params=["pointlift", "lift"])
def env(request):
    return request.getfixturevalue(request.param)


# ------------------------------------------------------------------ registration and spaces


def test_registered_without_time_limit():
    for env_id in ("phirl_gym/Lift-v0", "phirl_gym/PointLift-v0"):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps is None


def test_lift_spaces_and_default_keys(lift):
    u = lift.unwrapped
    assert u.obs_keys == LIFT_DEFAULT_KEYS
    assert lift.observation_space.shape == (19,)
    assert lift.observation_space.dtype == np.float32
    assert lift.action_space == gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
    assert {k: u.obs_key_dims[k] for k in LIFT_DEFAULT_KEYS} == {
        "object": 10,
        "robot0_eef_pos": 3,
        "robot0_eef_quat": 4,
        "robot0_gripper_qpos": 2,
    }


def test_pointlift_spaces_and_default_keys(pointlift):
    u = pointlift.unwrapped
    assert u.obs_keys == ["object", "robot0_eef_pos", "robot0_gripper_qpos"]
    assert pointlift.observation_space.shape == (11,)
    assert pointlift.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert u.horizon == 50


def test_passes_gymnasium_and_sb3_env_checkers(env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checkers report problems as warnings
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)


def test_robosuite_noise_is_filtered_but_real_messages_are_not():
    code = (
        "import gymnasium, phirl_gym\n"
        "env = gymnasium.make('phirl_gym/Lift-v0', horizon=5)\n"
        "env.reset(seed=0)\n"
        "import logging; logging.getLogger('robosuite_logs').error('a real error')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert "macro" not in out.stderr + out.stdout
    assert "Loading controller configuration" not in out.stderr + out.stdout
    assert "a real error" in out.stderr + out.stdout
    from phirl_gym.envs._common import _drop_robosuite_noise

    keep = logging.LogRecord("robosuite_logs", logging.WARNING, "x.py", 1, "joint limit reached", None, None)
    assert _drop_robosuite_noise(keep)


# ------------------------------------------------------------------ seeding


def test_same_seed_same_start_different_seed_different_start(env):
    u = env.unwrapped
    obs_a, _ = env.reset(seed=11)
    cube_a = u.task_state().object_pos
    obs_b, _ = env.reset(seed=11)
    cube_b = u.task_state().object_pos
    obs_c, _ = env.reset(seed=12)
    cube_c = u.task_state().object_pos
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(cube_a, cube_b)
    assert not np.allclose(cube_a, cube_c)
    assert not np.allclose(obs_a, obs_c)


def test_seeded_trajectory_reproducible_and_unseeded_reset_continues_stream(env):
    actions = np.random.default_rng(0).uniform(-1, 1, (8, env.action_space.shape[0]))

    def rollout():
        env.reset(seed=5)
        first_unseeded, _ = env.reset()  # continues the seeded stream: reproducible too
        return [first_unseeded] + [env.step(a)[0] for a in actions]

    run_a, run_b = rollout(), rollout()
    np.testing.assert_array_equal(np.array(run_a), np.array(run_b))
    seeded, _ = env.reset(seed=5)
    assert not np.array_equal(seeded, run_a[0])


def test_lift_same_seed_same_trajectory_in_a_fresh_instance(lift):
    # `lift` has run other episodes already; a fresh env must not differ (workers rely on this).
    actions = np.random.default_rng(3).uniform(-1, 1, (10, 7))
    other = gym.make("phirl_gym/Lift-v0", horizon=LIFT_HORIZON)
    try:
        for env in (lift, other):
            env.reset(seed=99)
            env.step(actions[0])
        runs = []
        for env in (lift, other):
            first, _ = env.reset(seed=3)
            runs.append(np.array([first] + [env.step(a)[0] for a in actions]))
        np.testing.assert_array_equal(runs[0], runs[1])
        assert other.unwrapped.model_xml() == lift.unwrapped.model_xml()  # same model_seed, same cube
    finally:
        other.close()


def test_lift_env_args_rebuild_the_same_model(lift):
    import robosuite

    args = json.loads(json.dumps(lift.unwrapped.env_args()))
    rebuilt = robosuite.make(args["env_name"], **args["env_kwargs"])
    try:
        lift.reset(seed=0)
        rebuilt.reset()  # reset toggles visualisation sites: compare both after one
        assert rebuilt.sim.model.get_xml() == lift.unwrapped.model_xml()
        assert rebuilt.sim.get_state().flatten().shape == lift.unwrapped.get_state().shape
    finally:
        rebuilt.close()


# ------------------------------------------------------------------ step contract


def test_step_contract_and_truncation_at_horizon(env):
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["is_success"] is False
    rng = np.random.default_rng(1)
    for t in range(1, u.horizon + 1):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
        assert terminated is False
        assert truncated is (t == u.horizon)
        assert isinstance(info["is_success"], bool)
        assert isinstance(reward, float) and reward == info["env_reward"]
        assert info["is_success"] == u.task_state().success
        np.testing.assert_array_equal(obs, u.flat_obs(u.raw_observation()))


def test_raw_observation_has_documented_keys(env):
    u = env.unwrapped
    env.reset(seed=0)
    raw = u.raw_observation()
    assert set(u.obs_keys) <= set(raw)
    assert {k: int(np.size(v)) for k, v in raw.items()} == u.obs_key_dims
    if u.spec.id == "phirl_gym/Lift-v0":
        assert {"robot0_joint_pos", "robot0_joint_vel", "robot0_gripper_qvel", "object"} <= set(raw)
        assert "object-state" not in raw  # robomimic name only
        np.testing.assert_array_equal(raw["object"][:3], raw["cube_pos"])


def test_task_state_fields(env):
    u = env.unwrapped
    env.reset(seed=0)
    ts = u.task_state()
    assert isinstance(ts, TaskState)
    assert ts.eef_pos.shape == (3,) and ts.object_pos.shape == (3,)
    assert 0.0 <= ts.gripper_closed_fraction <= 1.0
    assert ts.grasped is False and ts.success is False
    assert abs(ts.object_height) < 0.02
    np.testing.assert_allclose(ts.gripper_to_object, ts.object_pos - ts.eef_pos)


def test_env_args_are_json_and_model_xml(env):
    u = env.unwrapped
    args = json.loads(json.dumps(u.env_args()))
    if u.spec.id == "phirl_gym/Lift-v0":
        assert args["env_name"] == "Lift" and args["type"] == 1 and args["env_type"] == 1
        assert args["env_kwargs"]["robots"] == ["Panda"]
        assert args["env_kwargs"]["control_freq"] == 20
        assert args["env_kwargs"]["horizon"] == LIFT_HORIZON
        assert u.model_xml().lstrip().startswith("<mujoco")
    else:
        assert args["env_name"] == "phirl_gym/PointLift-v0" and args["type"] == 2
        rebuilt = gym.make(args["env_name"], **args["env_kwargs"])
        assert rebuilt.unwrapped.obs_keys == u.obs_keys
        assert u.model_xml() == ""


# ------------------------------------------------------------------ state playback


def test_state_playback_reproduces_observations(env):
    u = env.unwrapped
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(7)
    states, observations, raws, progresses = [], [], [], []
    for _ in range(min(u.horizon, 20)):
        states.append(u.get_state())
        observations.append(obs)
        raws.append(u.raw_observation())
        progresses.append(u.progress())
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
    assert states[0].dtype == np.float64 and states[0].ndim == 1
    # Restore in a scrambled order: nothing may depend on the previous state.
    for t in rng.permutation(len(states)):
        restored = u.set_state(states[t])
        np.testing.assert_allclose(restored, observations[t], rtol=0, atol=1e-6)
        for key, value in raws[t].items():
            np.testing.assert_allclose(u.raw_observation()[key], value, rtol=0, atol=1e-6, err_msg=key)
        assert u.progress() == pytest.approx(progresses[t], abs=1e-6)
        np.testing.assert_array_equal(u.get_state(), states[t])


def test_lift_state_is_robosuite_sim_state(lift):
    u = lift.unwrapped
    lift.reset(seed=0)
    np.testing.assert_array_equal(u.get_state(), u.robosuite_env.sim.get_state().flatten())


# ------------------------------------------------------------------ bad input


def test_bad_actions_are_rejected(env):
    env.reset(seed=0)
    dim = env.action_space.shape[0]
    with pytest.raises(ShapeError, match=r"action: expected shape"):
        env.unwrapped.step(np.zeros(dim + 1))
    bad = np.zeros(dim)
    bad[0] = np.nan
    with pytest.raises(InvalidValueError, match="action: contains NaN"):
        env.unwrapped.step(bad)


def test_out_of_range_actions_are_clipped(pointlift):
    u = pointlift.unwrapped
    pointlift.reset(seed=0)
    state = u.get_state()
    clipped, *_ = u.step(np.array([1.0, 1.0, 1.0, 1.0]))
    u.set_state(state)
    beyond, *_ = u.step(np.array([5.0, 5.0, 5.0, 5.0]))
    np.testing.assert_array_equal(clipped, beyond)


def test_bad_states_are_rejected(env):
    u = env.unwrapped
    env.reset(seed=0)
    state = u.get_state()
    with pytest.raises(ShapeError, match="state: expected shape"):
        u.set_state(state[:-1])
    state[1] = np.inf
    with pytest.raises(InvalidValueError, match="state: contains NaN or infinity"):
        u.set_state(state)


def test_unknown_obs_key_and_bad_kwargs():
    with pytest.raises(ConfigError, match=r"obs_keys: unknown key\(s\) \['nope'\]"):
        PointLiftEnv(obs_keys=["robot0_eef_pos", "nope"])
    with pytest.raises(ConfigError, match="horizon"):
        PointLiftEnv(horizon=0)
    with pytest.raises(ConfigError, match="render_mode"):
        PointLiftEnv(render_mode="human")


def test_lift_unknown_obs_key_names_the_key_and_the_choices():
    with pytest.raises(
        ConfigError, match=r"obs_keys: unknown key\(s\) \['object-state'\]; available: .*'object'"
    ):
        gym.make("phirl_gym/Lift-v0", obs_keys=["object-state"])


def test_custom_obs_keys_order():
    env = PointLiftEnv(obs_keys=["robot0_gripper_qpos", "robot0_eef_pos"])
    obs, _ = env.reset(seed=0)
    raw = env.raw_observation()
    assert obs.shape == (5,)
    expected = np.concatenate([raw["robot0_gripper_qpos"], raw["robot0_eef_pos"]]).astype(np.float32)
    np.testing.assert_array_equal(obs, expected)


# ------------------------------------------------------------------ PointLift mechanics and reward


def _pointlift_at(eef, block, closed=0.0, grasped=False) -> PointLiftEnv:
    env = PointLiftEnv()
    env.reset(seed=0)
    env.set_state(np.array([*eef, *block, closed, float(grasped)]))
    return env


def test_pointlift_grasps_with_a_closed_gripper_near_the_block():
    near = _pointlift_at([0.05, 0.0, 0.03], [0.0, 0.0, 0.0])
    near.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert near.task_state().grasped
    np.testing.assert_array_equal(near.task_state().object_pos, near.task_state().eef_pos)
    far = _pointlift_at([0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    far.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert not far.task_state().grasped  # closed out of reach: a miss
    far.step(np.array([0.0, 0.0, 1.0, 1.0]))
    assert not far.task_state().grasped and far.task_state().object_height == 0.0
    half_open = _pointlift_at([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], closed=0.2)
    half_open.step(np.array([0.0, 0.0, 0.0, 0.5]))  # 0.2 -> 0.45: not closed enough
    assert not half_open.task_state().grasped
    half_open.step(np.array([-1.0, 0.0, 0.0, 0.2]))  # 0.45 -> 0.55 and onto the block
    assert half_open.task_state().grasped


def test_pointlift_lift_success_and_drop():
    env = _pointlift_at([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0, 1.0]))
    assert env.task_state().grasped and not info["is_success"]
    np.testing.assert_allclose(env.task_state().object_pos, [0.0, 0.0, 0.1])
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0, 1.0]))
    assert not info["is_success"]  # 0.2 is not above 0.2
    _, reward, _, _, info = env.step(np.array([0.0, 0.0, 1.0, 1.0]))
    assert info["is_success"] and reward == pytest.approx(1.0)
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, -1.0]))  # closed 1.0 -> 0.5: still holds
    assert env.task_state().grasped
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, -1.0]))  # opens: the block falls
    ts = env.task_state()
    assert not ts.grasped and not info["is_success"] and ts.object_height == 0.0


def test_pointlift_reward_matches_robosuite_formula():
    env = _pointlift_at([0.2, 0.0, 0.0], [0.0, 0.0, 0.0])
    _, reward, *_ = env.step(np.zeros(4))
    assert reward == pytest.approx((1 - np.tanh(10 * 0.2)) / 2.25)
    sparse = PointLiftEnv(reward_shaping=False)
    sparse.reset(seed=0)
    sparse.set_state(np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    _, reward, *_ = sparse.step(np.zeros(4))
    assert reward == 0.0


def test_pointlift_render_frame():
    env = PointLiftEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 256, 3) and frame.dtype == np.uint8
    assert PointLiftEnv().render() is None


def test_lift_render_frame():
    env = gym.make("phirl_gym/Lift-v0", horizon=5, render_mode="rgb_array", width=64, height=48)
    try:
        env.reset(seed=0)
        try:
            frame = env.render()
        except Exception as exc:  # no OpenGL backend on this machine
            pytest.skip(f"offscreen rendering unavailable: {exc}")
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert frame.std() > 0  # not a blank frame
    finally:
        env.close()
