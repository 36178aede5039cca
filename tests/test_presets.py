"""Per-task defaults come from preset files: a new task is a TOML file, with no Python changed."""

from __future__ import annotations

import gymnasium as gym
import pytest

import phirl_gym  # noqa: F401  (registers the envs)
from phirl_gym.errors import ConfigError
from phirl_gym.presets import PATH_VARIABLE, preset, presets
from phirl_gym.settings import RunConfig, choices

TOY = """
env_id = "phirl_gym/PointLift-v0"
extends = "pointlift"
[run]
update_every = 7
[trainer]
n_disc = 3
[algo.sac]
learning_starts = 11
"""


def test_the_built_in_presets_name_registered_envs_and_extend_the_shared_trainer():
    built_in = presets()
    assert set(built_in) == {"lift", "pointlift"}  # _shared is a base, not a task
    for task in built_in.values():
        assert task.env_id in gym.registry
        assert task.trainer["label_smoothing"] == 0.2 and task.trainer["hidden"] == [64, 64]
    assert built_in["lift"].trainer["n_disc"] == 1 and built_in["pointlift"].trainer["n_disc"] == 8


def test_a_toy_preset_file_adds_a_task_that_runs_resolve(tmp_path, monkeypatch):
    (tmp_path / "toy.toml").write_text(TOY)
    monkeypatch.setenv(PATH_VARIABLE, str(tmp_path))
    assert "toy" in choices()["env"]
    run = RunConfig.of(env="toy", dataset="d.hdf5", annotations="a.json").resolved()
    assert run.env_id == "phirl_gym/PointLift-v0" and run.rounds.update_every == 7
    assert run.trainer["n_disc"] == 3 and run.trainer["progress_scale"] == 20.0  # its own, then PointLift's
    assert run.algo_kwargs["learning_starts"] == 11 and "policy_kwargs" not in run.algo_kwargs  # replaced
    assert run.eval.every == preset("pointlift").run["eval_every"]  # the rest extends PointLift's


@pytest.mark.parametrize(
    ("text", "word"),
    [
        ('env_id = "x"\n[runs]\na = 1\n', "runs: not a preset field"),
        ("[run]\nupdate_every = 1\n", "env_id"),
        ('env_id = "x"\nextends = "nope"\n', "extends: no preset 'nope'"),
        ('env_id = "x"\nextends = "toy"\n', "loop"),
        ('env_id = "x"\nrun = 3\n', "run: must be a table"),
        ('env_id = "x"\n[run]\nbc_stepz = 3\n', "run.bc_stepz: not a run setting"),
        ('env_id = "x"\n[trainer]\nlevel_weight = 0.5\n', "trainer.level_weight: a reward setting"),
        ("env_id = [", "not a readable preset file"),
    ],
)
def test_a_bad_preset_file_is_one_error_naming_the_file_and_the_field(tmp_path, monkeypatch, text, word):
    (tmp_path / "toy.toml").write_text(text)
    monkeypatch.setenv(PATH_VARIABLE, str(tmp_path))
    with pytest.raises(ConfigError, match=word) as err:
        presets()
    assert str(tmp_path / "toy.toml") in str(err.value)


def test_a_preset_cannot_replace_a_built_in_one_and_an_unknown_env_lists_the_known(tmp_path, monkeypatch):
    (tmp_path / "lift.toml").write_text('env_id = "x"\n')
    monkeypatch.setenv(PATH_VARIABLE, str(tmp_path))
    with pytest.raises(ConfigError, match="already defined"):
        presets()
    monkeypatch.delenv(PATH_VARIABLE)
    with pytest.raises(ConfigError, match="env must be one of lift, pointlift, got 'cartpole'"):
        RunConfig.of(env="cartpole", dataset="d.hdf5").resolved()
