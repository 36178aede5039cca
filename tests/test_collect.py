"""Data collection with scripted operators, and simulated annotation of the collected demos."""

from __future__ import annotations

import json
from collections import Counter

import gymnasium as gym
import h5py
import numpy as np
import pytest

import phirl_gym  # noqa: F401 - registers the environments
from phirl_gym.data.annotate import annotate, equal_boundaries, pick_demos
from phirl_gym.data.annotations import load_annotations, to_annotated_demos
from phirl_gym.data.collect import PRESET_OPERATORS, collect, plan_jobs
from phirl_gym.data.robomimic import read_robomimic, write_robomimic
from phirl_gym.errors import ConfigError, DatasetError

ATTRS = {
    "operator",
    "skill",
    "success",
    "failure",
    "first_success",
    "seed",
    "operator_seed",
    "persona_seed",
    "attempt",
    "misses",
    "drops",
    "pauses",
}


@pytest.fixture(scope="module")
def pointlift_mh(tmp_path_factory):
    path = tmp_path_factory.mktemp("mh") / "pointlift_mh.hdf5"
    summary = collect("pointlift", "mh", path, n_demos=60, seed=5, workers=1, progress=False)
    return path, summary


@pytest.fixture(scope="module")
def pointlift_ph(tmp_path_factory):
    path = tmp_path_factory.mktemp("ph") / "pointlift_ph.hdf5"
    summary = collect("pointlift", "ph", path, n_demos=20, seed=1, progress=False)
    return path, summary


# -- planning ----------------------------------------------------------------------------------------


def test_presets_scale_keeping_proportions():
    full = Counter(j.operator_id for j in plan_jobs("lift", "mh"))
    assert full == {op: 50 for op, _ in PRESET_OPERATORS["mh"]}
    assert len(plan_jobs("lift", "ph")) == 200
    scaled = Counter(j.operator_id for j in plan_jobs("pointlift", "mh", n_demos=32))
    assert sorted(scaled.values()) == [5, 5, 5, 5, 6, 6]
    assert [j.index for j in plan_jobs("pointlift", "mh", n_demos=32)] == list(range(32))
    with pytest.raises(ConfigError, match="n_demos"):
        plan_jobs("pointlift", "mh", n_demos=5)
    with pytest.raises(ConfigError, match="preset"):
        plan_jobs("pointlift", "xx")  # type: ignore[arg-type]


# -- pointlift datasets ------------------------------------------------------------------------------


def test_ph_dataset_holds_only_successful_proficient_demos(pointlift_ph):
    path, summary = pointlift_ph
    data = read_robomimic(path)
    assert len(data) == 20 and summary.n_demos == 20
    assert {d.attrs["operator"] for d in data} == {"better_1"}
    assert all(d.attrs["success"] and d.attrs["failure"] == "" for d in data)
    assert set(data.masks) == {"train", "valid"}
    assert len(data.masks["valid"]) == 2 and len(data.masks["train"]) == 18
    assert set(data.masks["train"]).isdisjoint(data.masks["valid"])
    assert data.env_name == "phirl_gym/PointLift-v0"


def test_mh_dataset_masks_proportions_and_attrs(pointlift_mh):
    path, summary = pointlift_mh
    assert summary.n_demos == 60 and summary.by_operator["better_1"] == (10, 10)
    data = read_robomimic(path)
    assert len(data) == 60
    assert Counter(d.attrs["operator"] for d in data) == {op: 10 for op, _ in PRESET_OPERATORS["mh"]}
    by_skill = {s: {d.name for d in data if d.attrs["skill"] == s} for s in ("worse", "okay", "better")}
    for skill, names in by_skill.items():
        assert set(data.masks[skill]) == names and len(names) == 20
    for a, b in (("worse", "okay"), ("worse", "better"), ("okay", "better")):
        assert set(data.masks[f"{a}_{b}"]) == by_skill[a] | by_skill[b]
    assert len(data.masks["valid"]) == 6
    assert set(data.masks["train"]) | set(data.masks["valid"]) == set(data.names)
    assert set(data.masks["train"]).isdisjoint(data.masks["valid"])
    for d in data:
        assert set(d.attrs) >= ATTRS
        assert d.dones[-1] == 1 and set(np.unique(d.dones)) <= {0, 1}
        assert 1 <= d.num_samples <= 50
        # success attr = the success condition (block above 0.2) holds in the last state
        assert bool(d.attrs["success"]) == bool(d.next_obs["object"][-1, 2] > 0.2)
        assert (d.attrs["failure"] == "") == bool(d.attrs["success"])
    failures = Counter(d.attrs["failure"] for d in data if not d.attrs["success"])
    assert failures and set(failures) <= {"missed_grasp", "dropped", "timeout"}
    rates = {s: np.mean([d.attrs["success"] for d in data if d.attrs["skill"] == s]) for s in by_skill}
    assert rates["better"] == 1.0 and rates["worse"] < rates["okay"] < 1.0


def test_collection_is_deterministic_whatever_the_workers(tmp_path):
    one = tmp_path / "one.hdf5"
    two = tmp_path / "two.hdf5"
    collect("pointlift", "mh", one, n_demos=12, seed=9, workers=1, progress=False)
    collect("pointlift", "mh", two, n_demos=12, seed=9, workers=2, progress=False)
    a, b = read_robomimic(one), read_robomimic(two)
    assert a.names == b.names and a.masks == b.masks
    for da, db in zip(a, b, strict=True):
        assert da.attrs == db.attrs
        for field in ("actions", "rewards", "dones", "states"):
            np.testing.assert_array_equal(getattr(da, field), getattr(db, field))
        for key in da.obs:
            np.testing.assert_array_equal(da.obs[key], db.obs[key])
            np.testing.assert_array_equal(da.next_obs[key], db.next_obs[key])
    other = tmp_path / "other.hdf5"
    collect("pointlift", "mh", other, n_demos=12, seed=10, progress=False)
    assert not np.array_equal(read_robomimic(other).demos[0].actions, a.demos[0].actions)


def _assert_states_reproduce_obs(path, env_id):
    data = read_robomimic(path)
    env = gym.make(env_id, disable_env_checker=True)
    try:
        env.reset(seed=0)
        keys = env.unwrapped.obs_keys
        for demo in data:
            flat = data.flat_obs(demo, keys)
            for t in range(demo.num_samples):
                restored = env.unwrapped.set_state(demo.states[t])
                np.testing.assert_allclose(restored, flat[t], atol=1e-6, err_msg=f"{demo.name} step {t}")
            # next_obs[t] is obs[t + 1]
            np.testing.assert_array_equal(data.flat_next_obs(demo, keys)[:-1], flat[1:])
    finally:
        env.close()
    return data


def test_pointlift_states_reproduce_obs(pointlift_mh):
    _assert_states_reproduce_obs(pointlift_mh[0], "phirl_gym/PointLift-v0")


def test_collect_refuses_a_directory_as_out(tmp_path):
    with pytest.raises(ConfigError, match="directory"):
        collect("pointlift", "ph", tmp_path, n_demos=2, progress=False)


# -- lift --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lift_ph(tmp_path_factory):
    path = tmp_path_factory.mktemp("lift") / "lift_ph.hdf5"
    collect("lift", "ph", path, n_demos=2, seed=0, progress=False)
    return path


@pytest.mark.slow
def test_lift_collection_state_playback(lift_ph):
    data = _assert_states_reproduce_obs(lift_ph, "phirl_gym/Lift-v0")
    assert len(data) == 2
    assert data.env_name == "Lift" and data.env_args["env_type"] == 1
    for demo in data:
        assert demo.attrs["success"] and demo.attrs["operator"] == "better_1"
        assert demo.model_file.startswith("<mujoco")
        assert 30 <= demo.num_samples <= 120
        assert 5 <= demo.num_samples - demo.attrs["first_success"] <= 10
        assert demo.actions.shape == (demo.num_samples, 7)
        assert {"object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"} <= set(demo.obs)


@pytest.mark.slow
def test_lift_collection_does_not_depend_on_workers(lift_ph, tmp_path):
    two = tmp_path / "lift_two.hdf5"
    collect("lift", "ph", two, n_demos=2, seed=0, workers=2, progress=False)
    a, b = read_robomimic(lift_ph), read_robomimic(two)
    for da, db in zip(a, b, strict=True):
        assert da.attrs == db.attrs
        np.testing.assert_array_equal(da.states, db.states)
        np.testing.assert_array_equal(da.actions, db.actions)


@pytest.mark.slow
def test_lift_annotation_restores_states(lift_ph, tmp_path):
    out = tmp_path / "lift_ann.json"
    annotations = annotate(lift_ph, out, fraction=1.0, segments=5, annotators=2, seed=0, progress=False)
    assert len(annotations) == 2
    for ann in annotations:
        p = ann.progress()
        assert p[0] < 40 and p[-1] >= 90  # reach stage at the start, lifted at the end
        assert np.all((p >= 0) & (p <= 100))


# -- annotation --------------------------------------------------------------------------------------


def test_annotate_picks_a_balanced_fraction_with_equal_segments(pointlift_mh, tmp_path):
    path, _ = pointlift_mh
    out = tmp_path / "ann.json"
    annotations = annotate(path, out, fraction=0.25, segments=10, annotators=3, seed=2, progress=False)
    data = read_robomimic(path)
    skills = Counter(data.demo(a.demo).attrs["skill"] for a in annotations)
    assert len(annotations) == 15 and skills == {"worse": 5, "okay": 5, "better": 5}
    for ann in annotations:
        demo = data.demo(ann.demo)
        b = ann.boundaries()
        assert b[0] == 0 and b[-1] == demo.num_samples and len(b) == min(11, demo.num_samples + 1)
        assert np.ptp(np.diff(b)) <= 1  # equal segments, up to rounding
        assert ann.annotator_ids == ["a0", "a1", "a2"]
        for labels in ann.labels.values():
            values = np.array(labels)
            assert np.all((values >= 0) & (values <= 100)) and np.all(values == np.round(values))
        # successful demos end at full progress; an operator who gave up has released the block
        # (reach stage, oracle < 40). A timeout mid-lift can end just below the success height (~99).
        if demo.attrs["success"]:
            assert ann.final_progress >= 90, ann.demo
        elif demo.attrs["failure"] in ("missed_grasp", "dropped"):
            assert ann.final_progress < 50, ann.demo

    loaded = load_annotations(out)  # engineer B's loader reads the project format back
    assert list(loaded.demos) == list(annotations.demos)
    assert loaded.dataset == path.name
    loaded.validate_against(data)
    demos = to_annotated_demos(loaded, data)
    assert len(demos) == 15
    raw = json.loads(out.read_text())
    assert raw["format"] == "phirl_gym.annotations" and raw["version"] == 1


def test_annotate_is_seeded_and_defaults_to_a_tenth(pointlift_mh, tmp_path):
    path, _ = pointlift_mh
    a = annotate(path, tmp_path / "a.json", seed=4, progress=False)
    b = annotate(path, tmp_path / "b.json", seed=4, progress=False)
    assert len(a) == 6  # 10% of 60, two per skill group
    assert (tmp_path / "a.json").read_text() == (tmp_path / "b.json").read_text()
    c = annotate(path, tmp_path / "c.json", seed=5, progress=False)
    assert (tmp_path / "c.json").read_text() != (tmp_path / "a.json").read_text() or list(c.demos) != list(
        b.demos
    )


def test_annotate_without_skill_masks_picks_at_random(pointlift_ph, tmp_path):
    annotations = annotate(pointlift_ph[0], tmp_path / "ph.json", fraction=0.5, progress=False)
    assert len(annotations) == 10
    assert all(a.final_progress >= 90 for a in annotations)


def test_pick_demos_moves_the_share_of_small_groups():
    names = [f"demo_{i}" for i in range(12)]
    masks = {"worse": names[:1], "okay": names[1:6], "better": names[6:]}
    picked, counts = pick_demos(names, masks, fraction=0.75, seed=0)
    assert len(picked) == 9 and counts["worse"] == 1 and counts["okay"] + counts["better"] == 8
    assert pick_demos(names, {}, fraction=0.01, seed=0)[1] == {"all": 1}


def test_equal_boundaries():
    np.testing.assert_array_equal(equal_boundaries(20, 4), [0, 5, 10, 15, 20])
    np.testing.assert_array_equal(equal_boundaries(3, 10), [0, 1, 2, 3])


@pytest.mark.parametrize("fraction", [0.0, -0.1, 1.5, float("nan")])
def test_annotate_refuses_a_bad_fraction(pointlift_mh, tmp_path, fraction):
    with pytest.raises(ConfigError, match="fraction"):
        annotate(pointlift_mh[0], tmp_path / "x.json", fraction=fraction, progress=False)
    assert not (tmp_path / "x.json").exists()


def test_annotate_refuses_states_that_do_not_reproduce_obs(pointlift_mh, tmp_path):
    data = read_robomimic(pointlift_mh[0])
    demos = data.demos[:3]
    for demo in demos:
        demo.obs["robot0_eef_pos"] = demo.obs["robot0_eef_pos"] + 0.5  # obs from "another simulator"
    bad = tmp_path / "bad.hdf5"
    write_robomimic(bad, demos, data.env_args)
    with pytest.raises(DatasetError, match=r"bad\.hdf5: data/demo_\d+/states"):
        annotate(bad, tmp_path / "x.json", fraction=1.0, progress=False)
    with h5py.File(bad, "r+") as f:
        del f["data/demo_0/states"]
        f["data/demo_0/states"] = np.zeros((demos[0].num_samples, 3))
    with pytest.raises(DatasetError, match=r"demo_0/states: width 3"):
        annotate(bad, tmp_path / "x.json", fraction=1.0, progress=False)
    assert not (tmp_path / "x.json").exists()


def test_annotate_without_final_states_stops_at_the_last_stored_state(pointlift_mh, tmp_path):
    data = read_robomimic(pointlift_mh[0])
    plain = tmp_path / "plain.hdf5"  # as robomimic's tools write it: no final_state datasets
    write_robomimic(plain, data.demos[:4], data.env_args)
    annotations = annotate(plain, tmp_path / "plain.json", fraction=1.0, segments=5, progress=False)
    for ann in annotations:
        n = data.demo(ann.demo).num_samples
        assert ann.boundaries()[-1] == n - 1 and ann.boundaries()[0] == 0


def test_collected_final_state_reproduces_the_last_next_obs(pointlift_mh):
    path, _ = pointlift_mh
    data = read_robomimic(path)
    with h5py.File(path, "r") as f:
        finals = {d.name: f[f"data/{d.name}/final_state"][()] for d in data}
    env = gym.make("phirl_gym/PointLift-v0", disable_env_checker=True)
    env.reset(seed=0)
    for demo in data:
        restored = env.unwrapped.set_state(finals[demo.name])
        np.testing.assert_allclose(restored, data.flat_next_obs(demo, env.unwrapped.obs_keys)[-1], atol=1e-6)
