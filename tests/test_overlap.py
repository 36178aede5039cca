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
