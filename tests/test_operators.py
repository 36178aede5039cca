"""Scripted operators: graded skill, documented failure kinds, measured success rates."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import phirl_gym  # noqa: F401 - registers the environments
from phirl_gym.data.operators import (
    FAILURE_KINDS,
    GEOMETRY,
    SKILLS,
    ScriptedOperator,
    measure,
    run_episode,
)
from phirl_gym.envs import TaskState
from phirl_gym.errors import ConfigError

POINTLIFT_EPISODES = 60


@pytest.fixture(scope="module")
def pointlift_rates():
    return measure("pointlift", POINTLIFT_EPISODES)


def test_pointlift_success_rates_are_graded_by_skill(pointlift_rates):
    better, okay, worse = (pointlift_rates[s]["success_rate"] for s in SKILLS)
    assert better >= 0.95
    assert 0.5 <= okay <= 0.9
    assert worse <= 0.5
    assert better - okay >= 0.1 and okay - worse >= 0.2


def test_pointlift_failures_of_every_kind_occur_for_okay_and_worse(pointlift_rates):
    for skill in ("okay", "worse"):
        failures = pointlift_rates[skill]["failures"]
        assert set(failures) == set(FAILURE_KINDS)
        for kind in FAILURE_KINDS:
            assert failures[kind] >= 1, (skill, kind, failures)
        n_failed = round((1 - pointlift_rates[skill]["success_rate"]) * POINTLIFT_EPISODES)
        assert sum(failures.values()) == n_failed
    assert sum(pointlift_rates["better"]["failures"].values()) == 0


def test_better_operators_are_faster(pointlift_rates):
    steps = [pointlift_rates[s]["mean_steps_success"] for s in SKILLS]
    assert steps[0] < steps[1] < steps[2]


def _actions(env, operator, seed):
    actions = []

    def on_step(action, reward, info):
        if action is not None:
            actions.append(action.copy())

    result = run_episode(env, operator, seed, on_step=on_step)
    return np.array(actions), result


def test_episodes_are_reproducible_from_seeds():
    env = gym.make("phirl_gym/PointLift-v0", disable_env_checker=True)
    a1, r1 = _actions(env, ScriptedOperator("pointlift", "worse", seed=3), seed=11)
    _actions(env, ScriptedOperator("pointlift", "worse", seed=3), seed=12)  # other history in between
    a2, r2 = _actions(env, ScriptedOperator("pointlift", "worse", seed=3), seed=11)
    assert r1 == r2
    np.testing.assert_array_equal(a1, a2)
    a3, _ = _actions(env, ScriptedOperator("pointlift", "worse", seed=4), seed=11)  # another persona
    assert a3.shape != a1.shape or not np.array_equal(a1, a3)


def test_episode_stops_a_few_steps_after_success():
    env = gym.make("phirl_gym/PointLift-v0", disable_env_checker=True)
    operator = ScriptedOperator("pointlift", "better", seed=0)
    for seed in range(10):
        result = run_episode(env, operator, seed)
        assert result["success"] and result["failure"] is None
        assert result["steps"] - result["first_success"] == GEOMETRY["pointlift"].done_after - 1


@pytest.mark.parametrize("env_kind", ["lift", "pointlift"])
def test_actions_are_bounded_with_the_env_layout(env_kind):
    geo = GEOMETRY[env_kind]
    operator = ScriptedOperator(env_kind, "worse", seed=0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        state = TaskState(
            eef_pos=rng.uniform(-1, 1, 3),
            object_pos=rng.uniform(-1, 1, 3),
            gripper_closed_fraction=float(rng.uniform()),
            grasped=bool(rng.integers(2)),
            object_height=float(rng.uniform(0, 0.3)),
            success=bool(rng.integers(2)),
        )
        action = operator.act(state)
        assert action.shape == (geo.action_dim,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
        assert action[geo.grip_index] in (-1.0, 1.0)
        if env_kind == "lift":
            np.testing.assert_array_equal(action[3:6], 0.0)  # no rotation


def test_unknown_skill_or_env_is_refused():
    with pytest.raises(ConfigError, match="skill"):
        ScriptedOperator("pointlift", "expert", seed=0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="env_kind"):
        ScriptedOperator("can", "better", seed=0)  # type: ignore[arg-type]


@pytest.mark.slow
def test_lift_operators_by_skill():
    """A few Lift episodes per skill (about 30-60 s): proficient lifts are short, others can fail."""
    rates = measure("lift", 3, skills=["better"])
    better = rates["better"]
    assert better["success_rate"] == 1.0
    assert 30 <= better["mean_steps_success"] <= 120
    assert 5 <= better["mean_steps_after_success"] <= 10
    others = measure("lift", 4, skills=["okay", "worse"], seed=1)
    failed = sum(sum(others[s]["failures"].values()) for s in ("okay", "worse"))
    assert failed >= 1
    assert others["worse"]["mean_steps"] > better["mean_steps"]
