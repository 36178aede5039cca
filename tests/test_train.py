"""Run configs: per-env defaults, validation, and how `phirl train` reports a bad one."""

import dataclasses
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from phirl_gym import Trainer, TrainerConfig
from phirl_gym.data.annotate import DEFAULT_SEGMENTS
from phirl_gym.errors import ConfigError
from phirl_gym.periodic import OnlineAnnotationCallback
from phirl_gym.settings import DEFAULT_RUN, DEFAULT_TRAINER, RunConfig


def config(**fields):
    return RunConfig(**{"env": "pointlift", "dataset": "d.hdf5", "annotations": "a.json", **fields})


def test_unset_loop_fields_take_the_env_defaults():
    for env in ("pointlift", "lift"):
        run = config(env=env).resolved()
        assert {name: getattr(run, name) for name in DEFAULT_RUN[env]} == DEFAULT_RUN[env]
    assert config(select_episodes=3).resolved().select_episodes == 3


def test_resolved_configs_hold_every_setting_and_resolve_to_themselves():
    run = config(method="airl", trainer={"n_disc": 3}, algo_kwargs={"batch_size": 64}).resolved()
    assert run.resolved() == run
    assert set(run.trainer) == {f.name for f in dataclasses.fields(TrainerConfig)}
    assert run.trainer["n_disc"] == 3 and run.trainer["w_r"] == 0.0  # override kept, AIRL's weights
    assert run.trainer["hidden"] == list(DEFAULT_TRAINER["pointlift"]["hidden"])
    assert run.algo_kwargs["batch_size"] == 64 and run.algo_kwargs["learning_starts"] == 1000
    assert RunConfig.from_dict(json.loads(run.to_json())) == run  # what config.json holds compares equal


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
        ({"online_every": -1}, "online_every"),
        ({"online_rollouts": 0}, "online_rollouts"),
        ({"method": "airl", "online_every": 100}, "online_every"),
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


def test_the_online_step_annotates_policy_rollouts_into_the_trainer():
    run = config(online_every=100, online_rollouts=3, horizon=30)
    env = gym.make("phirl_gym/PointLift-v0", horizon=30)
    trainer = Trainer(env.observation_space.shape[0], TrainerConfig(hidden=(16, 16)))
    online = OnlineAnnotationCallback(run, trainer)
    model = SAC("MlpPolicy", env, seed=0)
    model.set_logger(configure(None, []))
    online.init_callback(model)
    online._run()
    assert trainer.n_annotated == 3 and len(online.demos) == 3
    for states, boundaries, progress in online.demos:
        assert states.shape == (31, env.observation_space.shape[0])
        np.testing.assert_array_equal(boundaries, np.round(np.linspace(0, 30, DEFAULT_SEGMENTS + 1)))
        assert progress.shape == (DEFAULT_SEGMENTS + 1,) and np.all((progress >= 0) & (progress <= 100))
        assert progress[0] < 10  # the block rests on the table at reset: (nearly) no progress
    # the episodes differ (reset seeds from the callback's own generator) and resume restores them
    assert not np.array_equal(online.demos[0][0][0], online.demos[1][0][0])
    again = OnlineAnnotationCallback(
        run, Trainer(env.observation_space.shape[0], TrainerConfig(hidden=(16, 16)))
    )
    again.load_state(online.state())
    assert again.trainer.n_annotated == 3
    assert again.rng.integers(2**31) == online.rng.integers(2**31)
