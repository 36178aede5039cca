"""SAC's gradient steps while subprocess envs step (RunConfig.overlap_updates), and a run that uses it."""

import json

import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import phirl_gym  # noqa: F401
from phirl_gym.checkpoints import has_checkpoint
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.settings import RunConfig
from phirl_gym.train import train

ENV = "phirl_gym/PointLift-v0"


def test_the_gradient_steps_run_while_the_envs_step_and_as_many_as_sb3_would_run():
    venv = TrainWhileStepping(make_vec_env(f"phirl_gym:{ENV}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv))
    model = SAC("MlpPolicy", venv, learning_starts=100, train_freq=1, gradient_steps=0, seed=0)
    with pytest.raises(ValueError, match="gradient_steps=0"):
        venv.attach(SAC("MlpPolicy", venv, gradient_steps=1), 1, 1)
    venv.attach(model, train_freq=2, gradient_steps=3)
    waiting = []
    inner_train = model.train

    def train_and_record(**kwargs):
        waiting.append(venv.venv.waiting)  # the envs have the actions and are stepping
        inner_train(**kwargs)

    model.train = train_and_record
    model.learn(400)
    venv.close()
    assert waiting and all(waiting)
    # SB3 would train after each second joint step past 100 env steps: (400 - 100) / 2 / 2 = 75 updates
    assert abs(len(waiting) - 75) <= 1 and model._n_updates == 3 * len(waiting)


def test_a_run_with_subprocess_envs_demo_batches_and_a_bc_term_resumes(tiny_data, tmp_path):
    data, ann = tiny_data
    fields = {
        "env": "pointlift", "dataset": str(data), "annotations": str(ann), "timesteps": 800,
        "eval_every": 0, "checkpoint_every": 200, "n_envs": 2, "subproc_envs": True,
        "overlap_updates": True, "demo_batch_fraction": 0.5, "bc_steps": 50, "bc_weight": 1.0,
        "bc_q_filter": True, "critic_warmup_steps": 50,
    }  # fmt: skip
    config = RunConfig.from_dict(fields)
    train(RunConfig.from_dict({**fields, "timesteps": 400}), tmp_path / "run", progress=False)
    assert has_checkpoint(tmp_path / "run")
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    stored["timesteps"] = 800
    (tmp_path / "run" / "config.json").write_text(json.dumps(stored))
    train(config, tmp_path / "run", resume=True, progress=False)
    curve = (tmp_path / "run" / "eval_curve.csv").read_text().splitlines()
    assert curve[-1].startswith("800")


@pytest.mark.slow
def test_a_lift_run_with_its_defaults_steps_two_subprocess_envs_and_trains(tmp_path):
    from phirl_gym.data.annotate import annotate
    from phirl_gym.data.collect import collect

    data, ann = tmp_path / "lift.hdf5", tmp_path / "lift_ann.json"
    collect("lift", "ph", data, n_demos=2, seed=0, progress=False)
    annotate(data, ann, fraction=1.0, seed=0, progress=False)
    fields = {
        "env": "lift", "dataset": str(data), "annotations": str(ann), "timesteps": 400, "horizon": 50,
        "eval_every": 0, "eval_episodes": 1, "checkpoint_every": 0, "algo_kwargs": {"learning_starts": 100},
    }  # fmt: skip
    run = train(RunConfig.from_dict(fields), tmp_path / "run", progress=False)
    stored = json.loads((run / "config.json").read_text())
    assert (stored["n_envs"], stored["subproc_envs"], stored["overlap_updates"]) == (2, True, True)
    assert (run / "actor.safetensors").exists() and (run / "reward.safetensors").exists()
    assert len((run / "metrics.csv").read_text().splitlines()) > 2  # PHIRL rounds ran
