"""The progress oracle: staged, monotone within stages on scripted successes, 100 exactly at success."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import phirl_gym  # noqa: F401  (registers the environments)
from phirl_gym.envs import TaskState, staged_progress


def _stage(ts: TaskState) -> str:
    if ts.success:
        return "success"
    return "grasped" if ts.grasped else "reach"


class PointLiftScript:
    """Straight to the block, close, lift; optionally open again once lifted (a drop)."""

    def __init__(self, drop_at_height: float | None = None):
        self.drop_at_height = drop_at_height
        self.dropping = False

    def act(self, ts: TaskState) -> np.ndarray:
        if self.dropping:
            return np.array([0.0, 0.0, 0.0, -1.0])
        if ts.grasped:
            if self.drop_at_height is not None and ts.object_height >= self.drop_at_height:
                self.dropping = True
                return np.array([0.0, 0.0, 0.0, -1.0])
            return np.array([0.0, 0.0, 1.0, 1.0])
        to_block = ts.gripper_to_object
        move = np.clip(to_block / 0.1, -1.0, 1.0)
        grip = 1.0 if np.linalg.norm(to_block) < 0.05 else -1.0
        return np.array([*move, grip])


class LiftScript:
    """Above the cube, down, close for a few steps, up; optionally open again once lifted (a drop)."""

    def __init__(self, drop_at_height: float | None = None):
        self.phase = "above"
        self.closing_steps = 0
        self.drop_at_height = drop_at_height

    def act(self, ts: TaskState) -> np.ndarray:
        to_cube = ts.gripper_to_object
        if self.phase == "above" and np.linalg.norm(to_cube[:2]) < 0.005 and abs(to_cube[2] + 0.06) < 0.01:
            self.phase = "descend"
        elif self.phase == "descend" and np.linalg.norm(to_cube) < 0.01:
            self.phase = "close"
        elif self.phase == "close":
            self.closing_steps += 1
            if self.closing_steps >= 8:
                self.phase = "lift"
        elif (
            self.phase == "lift"
            and self.drop_at_height is not None
            and ts.object_height >= self.drop_at_height
        ):
            self.phase = "drop"
        target, grip = ts.object_pos.copy(), -1.0
        if self.phase == "above":
            target[2] += 0.06
        elif self.phase == "close":
            target, grip = ts.eef_pos, 1.0
        elif self.phase == "lift":
            target[2] += 0.15
            grip = 1.0
        elif self.phase == "drop":
            target = ts.eef_pos
        action = np.zeros(7)
        action[:3] = np.clip(10.0 * (target - ts.eef_pos), -1.0, 1.0)
        action[6] = grip
        return action


def run(env, script, seed: int, steps: int):
    u = env.unwrapped
    env.reset(seed=seed)
    states, progress = [u.task_state()], [u.progress()]
    for _ in range(steps):
        _, _, _, _, info = env.step(script.act(states[-1]))
        states.append(u.task_state())
        progress.append(u.progress())
        assert info["is_success"] == states[-1].success
    return states, np.array(progress)


@pytest.fixture(scope="module")
def lift():
    env = gym.make("phirl_gym/Lift-v0", horizon=70)
    yield env
    env.close()


@pytest.fixture(scope="module")
def pointlift():
    return gym.make("phirl_gym/PointLift-v0")


def _settled(states) -> int:
    """First step at which the object rests or is held: robosuite places the cube 1 cm above the table
    and it falls during the first step, which moves it away from the gripper (not the operator's doing)."""
    return next(t for t, ts in enumerate(states) if ts.object_height < 1e-3 or ts.grasped)


def _check_successful_run(states, progress):
    stages = [_stage(ts) for ts in states]
    assert stages[-1] == "success", "the scripted controller must succeed"
    assert np.all((progress >= 0.0) & (progress <= 100.0))
    for ts, p in zip(states, progress, strict=True):
        assert (p == 100.0) == ts.success
    # Stages come in order reach -> grasped -> success, and progress never falls inside one.
    order = {"reach": 0, "grasped": 1, "success": 2}
    ranks = [order[s] for s in stages]
    assert ranks == sorted(ranks)
    assert {"reach", "grasped", "success"} <= set(stages)
    for t in range(_settled(states) + 1, len(stages)):
        if stages[t] == stages[t - 1]:
            assert progress[t] >= progress[t - 1], (t, stages[t], progress[t - 1], progress[t])
    # Any grasp outscores any reach.
    reach = progress[[s == "reach" for s in stages]]
    grasped = progress[[s == "grasped" for s in stages]]
    assert reach.max() < 40.0 <= grasped.min()


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_pointlift_scripted_success_is_staged_and_monotone(pointlift, seed):
    states, progress = run(pointlift, PointLiftScript(), seed, steps=20)
    _check_successful_run(states, progress)


@pytest.mark.parametrize("seed", [0, 1])
def test_lift_scripted_success_is_staged_and_monotone(lift, seed):
    states, progress = run(lift, LiftScript(), seed, steps=55)
    _check_successful_run(states, progress)


def _check_drop(states, progress):
    grasped_at = [t for t, ts in enumerate(states) if ts.grasped]
    assert grasped_at, "the scripted controller must grasp"
    last_grasped = grasped_at[-1]
    assert last_grasped < len(states) - 1, "the scripted controller must let go"
    assert progress[last_grasped] >= 40.0
    # Once released, the object may still fall through the success height (progress 100 while it holds,
    # as robosuite counts it); every other step after the release is back in the reach stage.
    after = [(p, ts) for p, ts in zip(progress[last_grasped + 1 :], states[last_grasped + 1 :], strict=True)]
    assert all(p < 40.0 for p, ts in after if not ts.success)
    assert not after[-1][1].success and after[-1][0] < progress[last_grasped]
    assert np.all((progress >= 0.0) & (progress <= 100.0))


def test_pointlift_drop_lowers_progress(pointlift):
    states, progress = run(pointlift, PointLiftScript(drop_at_height=0.1), seed=0, steps=20)
    assert not any(ts.success for ts in states)
    _check_drop(states, progress)


def test_lift_drop_after_success_lowers_progress(lift):
    states, progress = run(lift, LiftScript(drop_at_height=0.05), seed=0, steps=65)
    assert any(ts.success for ts in states)
    assert not states[-1].success and states[-1].object_height < 0.005  # back on the table
    _check_drop(states, progress)


def test_lift_progress_survives_state_restore(lift):
    states, progress = [], []
    u = lift.unwrapped
    script = LiftScript()
    lift.reset(seed=1)
    sim_states = []
    for _ in range(50):
        sim_states.append(u.get_state())
        progress.append(u.progress())
        states.append(u.task_state())
        lift.step(script.act(states[-1]))
    for t in (0, 20, 35, 42, 49):
        u.set_state(sim_states[t])
        assert u.progress() == pytest.approx(progress[t], abs=1e-9)
        assert u.task_state().grasped == states[t].grasped


def test_staged_progress_formula():
    kw = {"reach_length": 0.1, "grasp_zone": 0.02, "success_height": 0.02}
    assert staged_progress(0.0, 0.0, False, 0.0, False, **kw) == 35.0
    assert staged_progress(0.0, 1.0, False, 0.0, False, **kw) == 39.0
    assert staged_progress(0.05, 1.0, False, 0.0, False, **kw) == pytest.approx(35 * (1 - np.tanh(0.5)))
    assert staged_progress(0.01, 0.5, False, 0.0, False, **kw) == pytest.approx(35 * (1 - np.tanh(0.1)) + 1)
    assert staged_progress(0.0, 0.3, True, 0.0, False, **kw) == 40.0
    assert staged_progress(0.0, 0.3, True, -0.001, False, **kw) == 40.0
    assert staged_progress(0.0, 0.3, True, 0.01, False, **kw) == pytest.approx(69.5)
    assert staged_progress(0.0, 0.3, True, 0.5, False, **kw) == 99.0  # never 100 without success
    assert staged_progress(1.0, 0.0, False, 0.5, True, **kw) == 100.0
    rng = np.random.default_rng(0)
    for _ in range(2000):
        d, c, h = rng.uniform(0, 2), rng.uniform(-0.1, 1.1), rng.uniform(-0.1, 0.5)
        grasped, success = bool(rng.integers(2)), bool(rng.integers(2))
        p = staged_progress(d, c, grasped, h, success, **kw)
        assert 0.0 <= p <= 100.0
        assert (p == 100.0) == success
        if not success:
            assert (p >= 40.0) == grasped
        if not grasped and not success:  # monotone: closer or more closed never scores less
            assert staged_progress(d * 0.9, c, False, h, False, **kw) >= p
            assert staged_progress(d, min(c + 0.1, 1.0), False, h, False, **kw) >= p
