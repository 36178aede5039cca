"""A run's settings in groups: few top-level names, one flat name per setting, both forms load alike."""

from __future__ import annotations

import dataclasses
import json

import pytest

from phirl_gym.errors import ConfigError
from phirl_gym.setting_groups import GROUPS, TABLES, TOP_LEVEL, flatten, nest, settings
from phirl_gym.settings import RunConfig

BASE = {"env": "lift", "dataset": "d.hdf5", "annotations": "a.json"}


def test_the_run_config_has_at_most_twenty_top_level_names_and_every_setting_one_home():
    names = [f.name for f in dataclasses.fields(RunConfig)]
    assert names == [*TOP_LEVEL, *GROUPS, *TABLES] and len(names) <= 20
    paths = [s.path for s in settings().values()]
    assert len(paths) == len(set(paths)) == sum(len(dataclasses.fields(cls)) for cls in GROUPS.values())
    assert not set(settings()) & {*TOP_LEVEL, *TABLES}  # a flat name says one thing


def test_flat_names_and_grouped_tables_give_the_same_config_and_flat_names_win():
    flat = RunConfig.of(**BASE, bc_steps=5, online_every=7, reward="f", eval_episodes=3)
    grouped = RunConfig.from_dict(
        {
            "env": "lift",
            "data": {"dataset": "d.hdf5", "annotations": "a.json"},
            "demos": {"bc_steps": 5},
            "online": {"every": 7},
            "reward": {"kind": "f"},
            "eval": {"episodes": 3},
        }
    )
    assert flat == grouped
    assert (flat.demos.bc_steps, flat.online.every, flat.reward.kind, flat.eval.episodes) == (5, 7, "f", 3)
    both = RunConfig.from_dict({**BASE, "demos": {"bc_steps": 5}, "bc_steps": 6})
    assert both.demos.bc_steps == 6


def test_flatten_undoes_nest_for_every_setting():
    values = {name: f"v{i}" for i, name in enumerate(settings())}
    assert flatten(nest(values)) == values
    resolved = RunConfig.of(**BASE).resolved()
    assert (
        RunConfig.from_dict(resolved.flat())
        == resolved
        == RunConfig.from_dict(json.loads(resolved.to_json()))
    )


@pytest.mark.parametrize(
    ("data", "word"),
    [
        ({"bc_stepz": 1}, "unknown RunConfig field(s): bc_stepz"),
        ({"demos": {"steps": 1}}, "unknown RunConfig field(s): demos.steps"),
        ({"demos": 3}, "demos: expected a table of demos settings"),
        ({"online": {"every": "often"}}, "online_every: expected int or None, got str"),
        ({"reward": 3}, "reward: expected str or None, got int"),
        ({"trainer": {"level_weight": 0.5}}, "trainer.level_weight: a reward setting; set level_weight"),
    ],
)
def test_bad_settings_are_one_error_naming_the_setting(data, word):
    with pytest.raises(ConfigError, match=word.replace("(", r"\(").replace(")", r"\)")):
        RunConfig.from_dict({**BASE, **data})


def test_a_config_stored_before_the_groups_loads_as_its_grouped_form():
    resolved = RunConfig.of(**BASE, method="airl", level_weight=0.5).resolved()
    flat = resolved.flat()  # as written before the groups: flat, the reward's weights in the trainer table
    flat["trainer"] = {
        **flat["trainer"],
        "level_weight": flat.pop("level_weight"),
        "level_from": flat.pop("level_from"),
    }
    assert RunConfig.from_stored(flat) == resolved
    assert RunConfig.from_stored(json.loads(resolved.to_json())) == resolved
    assert resolved.trainer_config().level_weight == 0.5  # the reward's weight reaches the trainer


def test_replace_takes_flat_names_and_differences_name_them():
    config = RunConfig.of(**BASE)
    changed = config.replace(bc_steps=3, reward="f")
    assert (changed.demos.bc_steps, changed.reward.kind) == (3, "f")
    assert config.differences(changed) == {"bc_steps": (None, 3), "reward": (None, "f")}


def test_a_run_s_policy_kwargs_merge_into_the_preset_s_key_by_key():
    from phirl_gym.presets import preset
    from phirl_gym.settings import RunConfig

    preset_kwargs = preset("lift").algo_kwargs("sac")["policy_kwargs"]
    run = RunConfig.of(env="lift", dataset="d.hdf5", algo_kwargs={"policy_kwargs": {"n_critics": 5}})
    resolved = run.resolved().algo_kwargs
    assert resolved["policy_kwargs"] == {**preset_kwargs, "n_critics": 5}
    assert resolved["policy_kwargs"]["net_arch"] == [256, 256]
    assert resolved["learning_starts"] == preset("lift").algo_kwargs("sac")["learning_starts"]
    replaced = RunConfig.of(env="lift", dataset="d.hdf5", algo_kwargs={"policy_kwargs": {"net_arch": [64]}})
    assert replaced.resolved().algo_kwargs["policy_kwargs"]["net_arch"] == [64]  # a list replaces
