"""SAC's gradient steps while subprocess envs step (``loop.overlap_updates``), and a run that uses it."""

import json

import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import phirl_gym  # noqa: F401
from phirl_gym.checkpoints import has_checkpoint
from phirl_gym.overlap import TrainWhileStepping
from phirl_gym.sac import DemoSAC
from phirl_gym.settings import RunConfig
from phirl_gym.train import train

ENV = "phirl_gym/PointLift-v0"


class _RecordingSAC(DemoSAC):
    """DemoSAC that records, at each of its gradient-step runs, whether the envs were stepping."""

    def _train_now(self, gradient_steps: int, batch_size: int) -> None:
        self.waiting.append(self.env.venv.waiting)
        self.seen.append(self.replay_buffer.pos * self.n_envs == self.num_timesteps)
        super()._train_now(gradient_steps, batch_size)


def test_the_gradient_steps_run_while_the_envs_step_and_as_many_as_sb3_would_run():
    venv = TrainWhileStepping(make_vec_env(f"phirl_gym:{ENV}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv))
    model = _RecordingSAC("MlpPolicy", venv, learning_starts=100, train_freq=2, gradient_steps=3, seed=0)
    model.waiting, model.seen = [], []
    model.learn(400)
    venv.close()
    assert model.waiting and all(model.waiting)  # the envs had the actions and were stepping
    # SB3 trains after each second joint step past 100 env steps, (400 - 100) / 2 / 2 = 75 times; each
    # runs during the next step, so the last one, asked for after the final step, does not
    assert len(model.waiting) == 74 and model._n_updates == 3 * len(model.waiting)
    assert all(model.seen)  # every transition stored so far, none of the step being simulated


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
    assert (stored["loop"]["n_envs"], stored["loop"]["subproc_envs"], stored["loop"]["overlap_updates"]) == (
        2,
        True,
        True,
    )
    assert (run / "actor.safetensors").exists() and (run / "reward.safetensors").exists()
    assert len((run / "metrics.csv").read_text().splitlines()) > 2  # PHIRL rounds ran
