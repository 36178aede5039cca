"""`phirl rollouts` and labelled rollouts joining a run: PHIRL's online step with people, on PointLift."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
from stable_baselines3 import SAC

import phirl_gym.train
from phirl_gym.cli import main
from phirl_gym.data import load_annotations, read_robomimic
from phirl_gym.data.annotate import annotate
from phirl_gym.rollouts import save_rollouts
from phirl_gym.settings import RunConfig
from phirl_gym.train import train

#: The runs' horizon, apart from PointLift's own 50: rollouts must play the run's env.
HORIZON = 30


def run_config(tiny_data: tuple[Path, Path], **fields: object) -> RunConfig:
    data, ann = tiny_data
    base = {"dataset": str(data), "annotations": str(ann), "timesteps": 400, "eval_every": 0}
    return RunConfig.from_dict(
        {"env": "pointlift", "horizon": HORIZON, "checkpoint_every": 200, **base, **fields}
    )


@pytest.fixture(scope="module")
def trained(tiny_data, tmp_path_factory) -> Path:
    """A finished 400-step run: policy.zip at 400 steps, its checkpoint at 200."""
    run = train(run_config(tiny_data), tmp_path_factory.mktemp("trained") / "run", progress=False)
    assert json.loads((run / "checkpoint.json").read_text())["num_timesteps"] == 200
    return run


@pytest.fixture
def interrupted(trained, tmp_path) -> Path:
    """A copy of the run as a kill after its checkpoint leaves it: no policy.zip, 200 of 400 steps."""
    run = tmp_path / "interrupted"
    shutil.copytree(trained, run)
    (run / "policy.zip").unlink()
    return run


@pytest.fixture
def labelled(trained, tmp_path) -> tuple[Path, Path]:
    """Three rollouts of the trained run, every one annotated by the simulated annotators."""
    rollouts, labels = tmp_path / "rollouts.hdf5", tmp_path / "rollouts.json"
    save_rollouts(trained, rollouts, episodes=3, seed=4, progress=False)
    annotate(rollouts, labels, fraction=1.0, seed=0, progress=False)
    return rollouts, labels


@pytest.fixture
def annotated_counts(monkeypatch) -> list[int]:
    """The trainer's number of annotated demos in every run that `train` builds."""
    counts: list[int] = []
    build = phirl_gym.train._build

    def counting_build(*args, **kwargs):
        run = build(*args, **kwargs)
        counts.append(run.trainer.n_annotated)
        return run

    monkeypatch.setattr(phirl_gym.train, "_build", counting_build)
    return counts


def one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_rollouts_are_a_dataset_with_states_that_annotate_and_inspect_read(trained, tmp_path, capsys):
    out = tmp_path / "r.hdf5"
    assert main(["rollouts", str(trained), "--episodes", "3", "--out", str(out), "--no-progress"]) == 0
    assert f"wrote {out}: 3 episodes" in capsys.readouterr().out
    data = read_robomimic(out)
    assert len(data) == 3 and data.env_args["env_kwargs"]["horizon"] == HORIZON
    env = gym.make("phirl_gym/PointLift-v0", horizon=HORIZON)
    with h5py.File(out) as f:
        finals = [f[f"data/{name}/final_state"][()] for name in data.names]
    for demo, final in zip(data.demos, finals, strict=True):
        assert demo.num_samples == HORIZON  # the run's env, played to its horizon
        attrs = demo.attrs
        assert (attrs["source"], attrs["run"], attrs["timesteps"]) == ("rollout", str(trained), 400)
        assert attrs["policy"] == str(trained / "policy.zip") and attrs["deterministic"] is False
        np.testing.assert_allclose(env.reset(seed=attrs["seed"])[0], data.flat_obs(demo)[0], atol=1e-6)
        for t in (0, HORIZON // 2, HORIZON - 1):  # each state reproduces its observation
            np.testing.assert_allclose(
                env.unwrapped.set_state(demo.states[t]), data.flat_obs(demo)[t], atol=1e-6
            )
        np.testing.assert_allclose(env.unwrapped.set_state(final), data.flat_next_obs(demo)[-1], atol=1e-6)
        assert attrs["success"] is bool(env.unwrapped.task_state().success)  # success: at the last state
        assert -1 <= attrs["first_success"] <= HORIZON and (
            attrs["first_success"] > 0 or not attrs["success"]
        )
        assert demo.dones[-1] == 1 and np.all(np.abs(demo.actions) <= 1.0)
    assert len({d.attrs["seed"] for d in data.demos}) == 3
    labels = tmp_path / "r.json"
    args = ["annotate", "--dataset", str(out), "--out", str(labels), "--fraction", "1.0", "--no-progress"]
    assert main(args) == 0  # annotate checks that every restored state reproduces the stored obs
    assert sorted(load_annotations(labels).demos) == data.names
    assert main(["inspect", str(out)]) == 0 and "source" in capsys.readouterr().out


def test_rollouts_are_seeded_and_sample_unless_deterministic(trained, tmp_path):
    def actions(name: str, **kwargs: object) -> list[np.ndarray]:
        save_rollouts(trained, tmp_path / name, episodes=2, progress=False, **kwargs)
        return [d.actions for d in read_robomimic(tmp_path / name).demos]

    same, again, other = actions("a.hdf5", seed=1), actions("b.hdf5", seed=1), actions("c.hdf5", seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(same, again, strict=True))
    assert not np.array_equal(same[0], other[0])
    save_rollouts(trained, tmp_path / "d.hdf5", episodes=1, seed=1, deterministic=True, progress=False)
    data = read_robomimic(tmp_path / "d.hdf5")
    policy = SAC.load(trained / "policy.zip", device="cpu")
    mean, _ = policy.predict(data.flat_obs(0), deterministic=True)
    np.testing.assert_allclose(data.demos[0].actions, mean, atol=1e-6)
    assert data.demos[0].attrs["deterministic"] is True
    assert not np.allclose(same[0], policy.predict(read_robomimic(tmp_path / "a.hdf5").flat_obs(0), True)[0])


def test_rollouts_play_the_run_s_latest_policy(trained, interrupted, tmp_path):
    assert save_rollouts(trained, tmp_path / "a.hdf5", 1, progress=False).timesteps == 400  # policy.zip
    checkpoint = interrupted / json.loads((interrupted / "checkpoint.json").read_text())["folder"]
    played = save_rollouts(interrupted, tmp_path / "b.hdf5", 1, progress=False)  # killed: the checkpoint's
    assert (played.timesteps, played.policy) == (200, checkpoint / "policy.zip")
    assert read_robomimic(tmp_path / "b.hdf5").demos[0].attrs["timesteps"] == 200
    shutil.copy(checkpoint / "policy.zip", interrupted / "policy.zip")  # policy.zip at 200 steps ...
    shutil.copy(trained / "policy.zip", checkpoint / "policy.zip")  # ... and a checkpoint further along
    played = save_rollouts(interrupted, tmp_path / "c.hdf5", 1, progress=False)
    assert (played.timesteps, played.policy) == (400, checkpoint / "policy.zip")


@pytest.mark.parametrize("case", ["no run", "no policy", "bad env", "no episodes"])
def test_a_bad_run_or_option_is_one_line(case, trained, tmp_path, capsys):
    run = tmp_path / "run"
    if case != "no run":
        run.mkdir()
        config = json.loads((trained / "config.json").read_text())
        if case == "bad env":
            config["env"] = "cartpole"
        (run / "config.json").write_text(json.dumps(config))
    out = tmp_path / "r.hdf5"
    episodes = "0" if case == "no episodes" else "2"
    assert main(["rollouts", str(run), "--episodes", episodes, "--out", str(out), "--no-progress"]) == 2
    line = one_error_line(capsys)
    expected = {
        "no run": [str(run), "config.json"],
        "no policy": [str(run), "no policy.zip"],
        "bad env": [str(run / "config.json"), "env", "cartpole"],
        "no episodes": ["--episodes", "0"],
    }[case]
    assert all(word in line for word in expected), line
    assert not out.exists()


def test_labelled_rollouts_join_a_resumed_run_and_stay(
    tiny_data, interrupted, labelled, annotated_counts, capsys
):
    rollouts, labels = labelled
    pair = [str(rollouts), str(labels)]
    config_file = interrupted / "config.json"
    resume = ["train", "--resume", "--out", str(interrupted), "--config", str(config_file), "--no-progress"]
    assert main([*resume, "--online-demos", *pair, "--seed", "5"]) == 2  # other fields must still match
    assert (
        "refusing to resume" in one_error_line(capsys)
        and json.loads(config_file.read_text())["online"]["demos"] == []
    )
    dataset_demos = len(load_annotations(tiny_data[1]).demos)
    assert main([*resume, "--online-demos", *pair]) == 0
    assert annotated_counts == [dataset_demos + 3]
    assert json.loads(config_file.read_text())["online"]["demos"] == [pair]
    assert (interrupted / "policy.zip").exists()  # the run went on to its end
    train(run_config(tiny_data), interrupted, resume=True, progress=False)  # a plain resume keeps them
    assert annotated_counts == [dataset_demos + 3] * 2
    assert json.loads(config_file.read_text())["online"]["demos"] == [pair]
    train(
        run_config(tiny_data, online_demos=[pair]), interrupted, resume=True, progress=False
    )  # no duplicate
    assert annotated_counts == [dataset_demos + 3] * 3


def test_a_fresh_run_takes_labelled_rollouts_but_airl_refuses_them(
    tiny_data, labelled, annotated_counts, tmp_path, capsys
):
    data, ann = tiny_data
    common = ["train", "--env", "pointlift", "--dataset", str(data), "--annotations", str(ann)]
    common += ["--timesteps", "50", "--checkpoint-every", "0", "--eval-every", "0", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "p"), "--online-demos", *map(str, labelled)]) == 0
    assert annotated_counts == [len(load_annotations(ann).demos) + 3]
    out = tmp_path / "a"
    assert main([*common, "--method", "airl", "--out", str(out), "--online-demos", *map(str, labelled)]) == 2
    line = one_error_line(capsys)
    assert "online_demos" in line and "AIRL" in line and not out.exists()


def rewrite_obs(source: Path, target: Path, change) -> Path:
    """A copy of a dataset with ``change(obs group)`` applied to every demo's obs and next_obs."""
    shutil.copy(source, target)
    with h5py.File(target, "r+") as f:
        for demo in f["data"].values():
            for group in ("obs", "next_obs"):
                change(demo[group])
    return target


def widen(group: h5py.Group) -> None:
    values = group["robot0_gripper_qpos"][()]
    del group["robot0_gripper_qpos"]
    group["robot0_gripper_qpos"] = np.pad(values, ((0, 0), (0, 1)))


def test_online_demos_that_do_not_fit_the_run_are_one_line_errors(
    tiny_data, interrupted, labelled, tmp_path, capsys
):
    rollouts, labels = labelled
    renamed = rewrite_obs(rollouts, tmp_path / "renamed.hdf5", lambda g: g.move("robot0_eef_pos", "eef_pos"))
    wider = rewrite_obs(rollouts, tmp_path / "wider.hdf5", widen)
    cases = [
        ((renamed, labels), renamed, "robot0_eef_pos"),
        ((wider, labels), wider, "12 values"),
        ((tmp_path / "missing.hdf5", labels), tmp_path / "missing.hdf5", "missing.hdf5"),
        ((rollouts, tmp_path / "missing.json"), tmp_path / "missing.json", "missing.json"),
    ]
    config_file = interrupted / "config.json"
    for pair, named, word in cases:
        resume = [
            "train",
            "--resume",
            "--out",
            str(interrupted),
            "--config",
            str(config_file),
            "--no-progress",
        ]
        assert main([*resume, "--online-demos", *map(str, pair)]) == 2
        line = one_error_line(capsys)
        assert str(named) in line and word in line, line
        assert (
            json.loads(config_file.read_text())["online"]["demos"] == []
        )  # nothing kept from a failed resume
