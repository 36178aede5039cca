"""``phirl train --print-config``: the resolved config, for new configs and every stored one alike."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from phirl_gym.cli import main
from phirl_gym.presets import preset
from phirl_gym.setting_groups import GROUPS, flatten

ROOT = Path(__file__).resolve().parent.parent
#: Stored configs of earlier versions (from git history) and every config.json the results hold.
STORED = sorted((ROOT / "tests" / "golden" / "old_configs").glob("*/config.json")) + sorted(
    (ROOT / "results").rglob("config.json")
)


def printed(capsys: pytest.CaptureFixture[str], args: list[str]) -> dict:
    assert main(["train", *args, "--print-config"]) == 0
    return json.loads(capsys.readouterr().out)


def by_flat_name(config: dict) -> dict:
    """A stored config (grouped, or flat as written before the groups) by flat names, the reward's
    weights taken out of a flat config's trainer table."""
    flat = flatten(config)
    trainer = dict(flat.get("trainer", {}))
    for name in ("level_weight", "level_from"):
        if name in trainer:
            flat.setdefault(name, trainer.pop(name))
    return {**flat, "trainer": trainer}


def test_print_config_shows_every_value_of_a_new_run_with_its_preset_applied(capsys):
    config = printed(
        capsys, ["--env", "lift", "--dataset", "d.hdf5", "--annotations", "a.json", "--n-envs", "1"]
    )
    assert set(GROUPS) < set(config) and len(config) <= 20  # grouped, with few top-level names
    assert config["loop"]["n_envs"] == 1 and config["episodes"]["horizon"] == 300  # flag, env's own horizon
    assert config["rounds"]["update_every"] == preset("lift").run["update_every"]
    assert config["trainer"]["n_disc"] == preset("lift").trainer["n_disc"]
    assert config["reward"]["level_weight"] == 0.25 and "level_weight" not in config["trainer"]
    assert config["demos"]["bc_demos"] == "ranked" and config["demos"]["bc_keep"] == 0.5  # Lift's clone


@pytest.mark.parametrize("path", STORED, ids=lambda p: str(p.relative_to(ROOT)))
def test_print_config_of_a_stored_config_gives_back_every_value_it_holds(capsys, path):
    old = by_flat_name(json.loads(path.read_text()))
    shown = printed(capsys, ["--config", str(path)])
    assert shown == printed(capsys, ["--config", json.dumps(shown)])  # what it prints, it runs
    config = flatten(shown)
    for k, v in old.items():  # every value it holds, nested ones too; what it lacks, as it ran then
        assert config[k] == ({**config[k], **v} if isinstance(v, dict) else v), f"{path}: {k}"
    assert config["trainer"] == {**config["trainer"], **old["trainer"]} and len(config) >= len(old)


def test_training_without_out_is_refused_but_print_config_needs_none(capsys):
    assert main(["train", "--env", "pointlift", "--dataset", "d.hdf5"]) == 2
    assert "--out: required" in capsys.readouterr().err
