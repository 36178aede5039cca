"""`phirl train`'s options: built from RunConfig's fields, merged with --config, bad input in one line."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import types
import typing
from pathlib import Path

import pytest

import phirl_gym.train
from phirl_gym.cli import build_parser, main
from phirl_gym.setting_groups import TOP_LEVEL, settings
from phirl_gym.settings import RunConfig

BASE = ["train", "--env", "pointlift", "--dataset", "d.hdf5", "--annotations", "a.json"]


@pytest.fixture
def captured(monkeypatch, tmp_path):
    """Replace the training run by recording the config `phirl train` built."""
    configs: list[RunConfig] = []

    def fake_train(config, out, resume=False, progress=True):
        configs.append(config)
        Path(out).mkdir(parents=True, exist_ok=True)
        return Path(out)

    monkeypatch.setattr(phirl_gym.train, "train", fake_train)
    return configs


def train_config(captured, tmp_path, *args: str) -> RunConfig:
    assert main([*args, "--out", str(tmp_path / "run")]) == 0
    return captured[-1]


def write(tmp_path: Path, data: object, name: str = "run.json") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_config_file_values_win_over_flags_not_given(captured, tmp_path):
    fields = {
        "method": "airl",
        "algo": "ppo",
        "timesteps": 1_000_000,
        "seed": 3,
        "n_envs": 2,
        "annotations": "a.json",
        "checkpoint_every": 500,
    }
    config = train_config(captured, tmp_path, *BASE, "--config", str(write(tmp_path, fields)))
    assert {name: config.flat()[name] for name in fields} == fields


def test_given_flags_win_over_the_config_file(captured, tmp_path):
    path = write(tmp_path, {"timesteps": 1_000_000, "seed": 3, "method": "airl"})
    config = train_config(captured, tmp_path, *BASE, "--config", str(path), "--timesteps", "5", "--seed", "0")
    assert (config.timesteps, config.seed, config.method) == (5, 0, "airl")


def test_unset_flags_leave_the_run_config_defaults(captured, tmp_path):
    config = train_config(captured, tmp_path, *BASE)
    assert config == RunConfig.of(env="pointlift", dataset="d.hdf5", annotations="a.json")


def sample(name: str, field: dataclasses.Field, hint: object) -> tuple[list[str], object] | None:
    """Command-line words setting a scalar setting, and the value they must give; None for lists."""
    flag = "--" + name.replace("_", "-")
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    options = [a for a in typing.get_args(hint) if a is not type(None)] if union else [hint]
    if options == [bool]:
        return ([flag] if field.default is not True else ["--no-" + flag[2:]]), field.default is not True
    value = {int: 7, float: 0.25, str: "x.json"}.get(options[0])
    return None if value is None else ([flag, str(value)], value)


def test_every_scalar_run_config_setting_is_a_flag(captured, tmp_path):
    hints = typing.get_type_hints(RunConfig)
    top = [(name, RunConfig.__dataclass_fields__[name], hints[name]) for name in TOP_LEVEL]
    words: list[str] = []
    expected: dict[str, object] = {}
    for name, field, hint in [*top, *((s.name, s.field, s.hint) for s in settings().values())]:
        found = sample(name, field, hint)
        if found is None:
            assert name == "online_demos"  # a list: its own repeatable flag
            continue
        words += found[0]
        expected[name] = found[1]
    config = train_config(captured, tmp_path, "train", *words)
    assert {name: config.flat()[name] for name in expected} == expected
    assert len(expected) == len(TOP_LEVEL) + len(settings()) - 1


def test_online_demos_flags_add_pairs_to_the_config_file(captured, tmp_path):
    flags = ["--online-demos", "r2.hdf5", "r2.json", "--online-demos", "r1.hdf5", "r1.json"]
    assert train_config(captured, tmp_path, *BASE, *flags).online.demos == [
        ["r2.hdf5", "r2.json"],
        ["r1.hdf5", "r1.json"],
    ]
    path = write(tmp_path, {"online_demos": [["r1.hdf5", "r1.json"]]})
    config = train_config(captured, tmp_path, *BASE, "--config", str(path), *flags)
    assert config.online.demos == [["r1.hdf5", "r1.json"], ["r2.hdf5", "r2.json"]]  # none twice
    assert train_config(captured, tmp_path, *BASE, "--config", str(path)).online.demos == [
        ["r1.hdf5", "r1.json"]
    ]


def test_help_shows_each_fields_docstring():
    text = build_parser()._subparsers._group_actions[0].choices["train"].format_help()
    for flag, words in (
        ("--eval-episodes", "Episodes of each evaluation"),
        ("--torch-threads", "Threads of torch"),
        ("--no-expert-in-replay", "as in DAC"),
        ("--timesteps", "default: 30000"),
    ):
        assert flag in text and words in " ".join(text.split()), flag


def test_inline_json_and_a_file_can_give_env_and_dataset(captured, tmp_path):
    inline = ' {"env": "pointlift", "dataset": "d.hdf5", "trainer": {"n_disc": 2}}'
    config = train_config(captured, tmp_path, "train", "--config", inline)
    assert (config.env, config.data.dataset, config.trainer) == ("pointlift", "d.hdf5", {"n_disc": 2})
    path = write(tmp_path, {"env": "lift", "dataset": "e.hdf5", "horizon": None})
    config = train_config(captured, tmp_path, "train", "--config", str(path), "--env", "pointlift")
    assert (config.env, config.data.dataset, config.episodes.horizon) == ("pointlift", "e.hdf5", None)


def one_line_error(capsys, args: list[str], *needles: str) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("phirl train: error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize(
    ("content", "needles"),
    [
        ('{"timesteps": 1000,', ["not valid JSON", "line 1"]),
        ("[1, 2]", ["JSON object"]),
        ({"timesteps": "many"}, ["timesteps", "expected int", "'many'"]),
        ({"timesteps": 1e6}, ["timesteps", "expected int"]),
        ({"seed": True}, ["seed", "expected int"]),
        ({"horizon": 2.5}, ["horizon", "expected int or None"]),
        ({"filter_key": 3}, ["filter_key", "expected str or None"]),
        ({"expert_in_replay": 1}, ["expert_in_replay", "expected bool"]),
        ({"trainer": [1]}, ["trainer", "expected dict"]),
        ({"trainer": {"n_disc": "two"}}, ["trainer.n_disc", "expected int"]),
        ({"trainer": {"hidden": "abc"}}, ["trainer.hidden", "expected list of int"]),
        ({"trainer": {"disc_lr": None}}, ["trainer.disc_lr", "expected float"]),
        ({"trainer": {"adam_betas": [0.9]}}, ["trainer.adam_betas", "expected list of 2 float"]),
        ({"trainer": {"n_dsic": 2}}, ["n_dsic"]),
        ({"algo_kwargs": {1: 2}, "x": 1}, ["unknown RunConfig field", "x"]),
    ],
)
def test_a_bad_config_file_is_one_line_naming_the_file_and_field(capsys, tmp_path, content, needles):
    path = write(tmp_path, content)
    out = tmp_path / "run"
    one_line_error(capsys, [*BASE, "--config", str(path), "--out", str(out)], f"{path}: ", *needles)
    assert not out.exists()


def test_bad_inline_json_is_one_line(capsys, tmp_path):
    one_line_error(
        capsys, [*BASE, "--config", '{"seed": }', "--out", str(tmp_path)], "--config", "not valid JSON"
    )
    missing = tmp_path / "missing.json"
    one_line_error(capsys, [*BASE, "--config", str(missing), "--out", str(tmp_path)], str(missing))


def test_missing_env_or_dataset_is_one_line(capsys, tmp_path):
    out = str(tmp_path / "run")
    one_line_error(capsys, ["train", "--dataset", "d.hdf5", "--out", out], "--env")
    one_line_error(
        capsys, ["train", "--env", "pointlift", "--method", "airl", "--out", out], "dataset is required"
    )
    one_line_error(capsys, [*BASE, "--method", "nope", "--out", out], "method", "nope")


def test_a_malformed_config_is_one_line_in_a_subprocess(tmp_path):
    path = write(tmp_path, '{"trainer": {"n_disc": 2}')
    done = subprocess.run(
        [sys.executable, "-m", "phirl_gym.cli", *BASE, "--config", str(path), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and str(path) in done.stderr


def test_phirl_train_runs_the_torch_backend(tmp_path):
    from phirl_gym import Trainer
    from phirl_gym.data.annotate import annotate
    from phirl_gym.data.collect import collect
    from phirl_gym.torch_backend import TorchTrainer

    data, ann, out = tmp_path / "d.hdf5", tmp_path / "a.json", tmp_path / "run"
    collect("pointlift", "ph", data, n_demos=10, seed=0, progress=False)
    annotate(data, ann, fraction=0.2, seed=0, progress=False)
    args = ["--env", "pointlift", "--dataset", str(data), "--annotations", str(ann), "--out", str(out)]
    extra = ["--timesteps", "1200", "--no-progress", "--config", '{"trainer": {"backend": "torch"}}']
    assert main(["train", *args, *extra]) == 0
    stored = json.loads((out / "config.json").read_text())
    assert stored["trainer"]["backend"] == "torch" and stored["trainer"]["n_disc"] == 8  # resolved
    trainer = Trainer.load(out / "trainer.safetensors")
    assert isinstance(trainer, TorchTrainer) and trainer.n_rounds > 0
