"""Run configs: per-env defaults, validation, and how `phirl train` reports a bad one."""

import json
import subprocess
import sys

import pytest

from phirl_gym.errors import ConfigError
from phirl_gym.train import DEFAULT_RUN, RunConfig


def config(**fields):
    return RunConfig(**{"env": "pointlift", "dataset": "d.hdf5", "annotations": "a.json", **fields})


def test_unset_loop_fields_take_the_env_defaults():
    for env in ("pointlift", "lift"):
        run = config(env=env)
        assert {name: run.setting(name) for name in DEFAULT_RUN[env]} == DEFAULT_RUN[env]
    assert config(select_episodes=3).setting("select_episodes") == 3


@pytest.mark.parametrize(
    ("fields", "word"),
    [
        ({"env": "cartpole"}, "env"),
        ({"method": "gail"}, "method"),
        ({"timesteps": 0}, "timesteps"),
        ({"update_every": 0}, "update_every"),
        ({"policy_window": -5}, "policy_window"),
        ({"select_every": -1}, "select_every"),
        ({"select_episodes": 0}, "select_episodes"),
        ({"select_episodes": 2.5}, "select_episodes"),
        ({"annotations": ""}, "annotations"),
    ],
)
def test_invalid_run_configs_are_refused_by_name(fields, word):
    with pytest.raises(ConfigError, match=word):
        config(**fields).validate()


def test_unknown_fields_are_named():
    with pytest.raises(ConfigError, match="select_evry"):
        RunConfig.from_dict({"env": "pointlift", "dataset": "d.hdf5", "select_evry": 5})


def test_phirl_train_reports_a_bad_config_file_in_one_line(tmp_path):
    bad = tmp_path / "run.json"
    bad.write_text(json.dumps({"select_episodes": 0}))
    out = tmp_path / "r"
    args = ["--env", "pointlift", "--dataset", "d.hdf5", "--annotations", "a.json", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, "-m", "phirl_gym.cli", "train", *args, "--config", str(bad)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert "select_episodes" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not out.exists()
