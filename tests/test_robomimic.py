"""robomimic HDF5 datasets: round trip, files as robomimic's tools write them, bad input, atomic writes."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from phirl_gym.data import DemoRecord, RobomimicDataset, read_robomimic, write_robomimic
from phirl_gym.data.inspect import describe
from phirl_gym.errors import DatasetError, PhirlError

ENV_ARGS = {"env_name": "Lift", "env_type": 1, "env_kwargs": {"robots": ["Panda"], "control_freq": 20}}
KEYS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def make_demo(i: int, n: int, rng_seed: int | None = None, **attrs: object) -> DemoRecord:
    rng = np.random.default_rng(i if rng_seed is None else rng_seed)
    traj = {k: rng.normal(size=(n + 1, d)).astype(np.float32) for k, d in KEYS.items()}
    dones = np.zeros(n, np.int64)
    dones[-1] = 1
    return DemoRecord(
        name=f"demo_{i}",
        obs={k: v[:-1] for k, v in traj.items()},
        next_obs={k: v[1:] for k, v in traj.items()},
        actions=rng.uniform(-1, 1, (n, 7)).astype(np.float32),
        rewards=rng.normal(size=n),
        dones=dones,
        states=rng.normal(size=(n, 9)),
        model_file=f"<mujoco model='demo_{i}'/>",
        attrs=dict(attrs),
    )


@pytest.fixture
def demos() -> list[DemoRecord]:
    return [
        make_demo(0, 6, operator="better_1", skill="better", success=True, seed=0),
        make_demo(10, 4, operator="worse_1", skill="worse", success=False, seed=10),
        make_demo(2, 5, operator="okay_1", skill="okay", success=True, seed=2),
        make_demo(1, 7, operator="worse_1", skill="worse", success=True, seed=1),
    ]


@pytest.fixture
def ours(tmp_path: Path, demos: list[DemoRecord]) -> Path:
    masks = {"train": ["demo_0", "demo_10", "demo_2"], "valid": ["demo_1"], "worse": ["demo_10", "demo_1"]}
    return write_robomimic(tmp_path / "demos.hdf5", demos, ENV_ARGS, masks)


# ------------------------------------------------------------------------------------------ round trip


def test_round_trip_identical_arrays_and_attrs(ours: Path, demos: list[DemoRecord]) -> None:
    ds = read_robomimic(ours)
    assert isinstance(ds, RobomimicDataset)
    assert ds.path == ours
    assert ds.env_args == ENV_ARGS
    assert ds.names == ["demo_0", "demo_1", "demo_2", "demo_10"]  # robomimic order: by the integer
    assert ds.obs_keys == sorted(KEYS)
    assert ds.masks == {
        "train": ["demo_0", "demo_10", "demo_2"],
        "valid": ["demo_1"],
        "worse": ["demo_10", "demo_1"],
    }
    assert ds.total == sum(d.num_samples for d in demos)
    by_name = {d.name: d for d in demos}
    for got in ds.demos:
        want = by_name[got.name]
        assert got.num_samples == want.num_samples
        assert got.model_file == want.model_file
        assert got.attrs == want.attrs
        assert type(got.attrs["success"]) is bool and type(got.attrs["seed"]) is int
        assert not got.next_obs_derived
        for key in ("actions", "rewards", "dones", "states"):
            a, b = getattr(got, key), np.asarray(getattr(want, key))
            assert a.dtype == b.dtype and a.shape == b.shape, key
            np.testing.assert_array_equal(a, b)
        for group in ("obs", "next_obs"):
            g, w = getattr(got, group), getattr(want, group)
            assert set(g) == set(w)
            for k in w:
                assert g[k].dtype == w[k].dtype
                np.testing.assert_array_equal(g[k], w[k])


def test_written_layout_is_robomimics(ours: Path) -> None:
    with h5py.File(ours, "r") as f:
        assert f["data"].attrs["total"] == 22
        assert json.loads(f["data"].attrs["env_args"]) == ENV_ARGS
        demo = f["data/demo_2"]
        assert demo.attrs["num_samples"] == 5
        assert demo.attrs["model_file"] == "<mujoco model='demo_2'/>"
        assert demo["actions"].shape == (5, 7)
        assert demo["rewards"].dtype == np.float64 and demo["dones"].dtype == np.int64
        assert demo["states"].dtype == np.float64
        assert set(demo["obs"]) == set(KEYS) == set(demo["next_obs"])
        mask = f["mask/train"]
        assert mask.dtype.kind == "S"
        # exactly how robomimic decodes a filter key
        assert [e.decode("utf-8") for e in np.array(f["mask/train"][:])] == ["demo_0", "demo_10", "demo_2"]
    assert sorted(os.listdir(ours.parent)) == ["demos.hdf5"]


def test_filter_key_and_obs_keys(ours: Path) -> None:
    ds = read_robomimic(ours, obs_keys=["robot0_eef_pos", "object"], filter_key="worse")
    assert ds.names == ["demo_1", "demo_10"]
    assert ds.filter_key == "worse"
    assert ds.obs_keys == ["robot0_eef_pos", "object"]
    assert set(ds.demos[0].obs) == {"robot0_eef_pos", "object"}
    assert ds.obs_key_dims == {"robot0_eef_pos": 3, "object": 10}
    assert ds.total == 22  # the whole file, not only the filtered demos


def test_flat_obs_and_demo_states(ours: Path) -> None:
    ds = read_robomimic(ours)
    keys = ["object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]
    demo = ds.demo("demo_2")
    flat = ds.flat_obs("demo_2", keys)
    assert flat.shape == (5, 19) and flat.dtype == np.float32
    np.testing.assert_array_equal(flat[:, :10], demo.obs["object"])
    np.testing.assert_array_equal(flat[:, 10:13], demo.obs["robot0_eef_pos"])
    nxt = ds.flat_next_obs(demo, keys)
    np.testing.assert_array_equal(nxt[:-1], flat[1:])  # our fixture's next_obs is obs shifted
    states = ds.demo_states(2, keys)
    assert states.shape == (6, 19)
    np.testing.assert_array_equal(states[:5], flat)
    np.testing.assert_array_equal(states[5], nxt[-1])
    with pytest.raises(DatasetError, match="obs/nope"):
        ds.flat_obs("demo_2", ["nope"])
    with pytest.raises(DatasetError, match="data/demo_99"):
        ds.demo("demo_99")


def test_overwrite_replaces_existing_file(tmp_path: Path, demos: list[DemoRecord]) -> None:
    path = tmp_path / "d.hdf5"
    write_robomimic(path, demos, ENV_ARGS)
    write_robomimic(path, demos[:1], ENV_ARGS)
    assert read_robomimic(path).names == ["demo_0"]


def test_round_trip_without_states_and_with_images(tmp_path: Path) -> None:
    demo = make_demo(4, 3)
    demo.states = np.zeros((3, 0))
    img = np.random.default_rng(0).integers(0, 255, (4, 6, 6, 3), dtype=np.uint8)
    demo.obs["agentview_image"], demo.next_obs["agentview_image"] = img[:-1], img[1:]
    ds = read_robomimic(write_robomimic(tmp_path / "s.hdf5", [demo], ENV_ARGS, compression="gzip"))
    got = ds.demos[0]
    assert got.states.shape == (3, 0)
    assert got.obs["agentview_image"].dtype == np.uint8
    np.testing.assert_array_equal(got.next_obs["agentview_image"], img[1:])


def test_compression_option(tmp_path: Path, demos: list[DemoRecord]) -> None:
    path = write_robomimic(tmp_path / "c.hdf5", demos, ENV_ARGS, compression="gzip")
    with h5py.File(path, "r") as f:
        assert f["data/demo_0/obs/object"].compression == "gzip"
    np.testing.assert_array_equal(read_robomimic(path).demo("demo_0").actions, demos[0].actions)


# --------------------------------------------------- files written the way robomimic's own tools write them


def robomimic_file(path: Path, next_obs: bool = True, n_demos: int = 4) -> Path:
    """An HDF5 file laid out as robomimic's dataset_states_to_obs.py + split_train_val.py write it.

    Plain h5py calls mirroring those scripts: lists of python floats/ints turned into arrays with np.array
    (so rewards are float64, dones int64), obs in float64 as robosuite returns them, an image key stored with
    gzip (``--compress``), extra datasets robomimic writes (actions_abs, datagen_info/), an ep_info attr,
    demo groups created out of numeric order, env_args as json.dumps(indent=4), masks as
    np.array(names, dtype="S") including the empty "valid" split that ratio 0.1 gives for 4 demos.
    """
    rng = np.random.default_rng(7)
    lengths = {"demo_0": 5, "demo_10": 3, "demo_2": 4, "demo_1": 6}
    with h5py.File(path, "w") as f:
        data_grp = f.create_group("data")
        total = 0
        for ep, n in list(lengths.items())[:n_demos]:
            grp = data_grp.create_group(ep)
            traj_obs = {
                "object": rng.normal(size=(n + 1, 10)),
                "robot0_eef_pos": rng.normal(size=(n + 1, 3)),
                "robot0_eef_quat": rng.normal(size=(n + 1, 4)),
                "robot0_gripper_qpos": rng.normal(size=(n + 1, 2)),
                "robot0_joint_pos": rng.normal(size=(n + 1, 7)),
                "agentview_image": rng.integers(0, 255, size=(n + 1, 8, 8, 3), dtype=np.uint8),
            }
            rewards = [float(r) for r in rng.uniform(0, 1, n)]
            dones = [int(t == n - 1) for t in range(n)]
            grp.create_dataset("actions", data=np.array(rng.uniform(-1, 1, (n, 7))))
            grp.create_dataset("states", data=np.array(rng.normal(size=(n, 32))))
            grp.create_dataset("rewards", data=np.array(rewards))
            grp.create_dataset("dones", data=np.array(dones))
            grp.create_dataset("actions_abs", data=np.array(rng.normal(size=(n, 7))))
            for k, v in traj_obs.items():
                grp.create_dataset(f"obs/{k}", data=np.array(v[:-1]), compression="gzip")
                if next_obs:
                    grp.create_dataset(f"next_obs/{k}", data=np.array(v[1:]), compression="gzip")
            grp.create_dataset("datagen_info/eef_pose", data=rng.normal(size=(n, 4, 4)))
            grp.attrs["model_file"] = f"<mujoco model='{ep}'><worldbody/></mujoco>"
            grp.attrs["ep_info"] = json.dumps({"operator": "human"})
            grp.attrs["num_samples"] = np.array(rewards).shape[0]
            total += n
        data_grp.attrs["total"] = total
        data_grp.attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "env_version": "1.4.1", "type": 1, "env_kwargs": {"robots": ["Panda"]}},
            indent=4,
        )
    names = list(lengths)[:n_demos]
    with h5py.File(path, "a") as f:  # file_utils.create_hdf5_filter_key, called by split_train_val.py
        for key, keys in (("train", sorted(names)), ("valid", [])):
            k = f"mask/{key}"
            if k in f:
                del f[k]
            f[k] = np.array(keys, dtype="S")
    return path


def test_reads_robomimic_written_file(tmp_path: Path) -> None:
    path = robomimic_file(tmp_path / "low_dim.hdf5")
    ds = read_robomimic(path, obs_keys=list(KEYS))
    assert ds.names == ["demo_0", "demo_1", "demo_2", "demo_10"]
    assert ds.env_args["env_name"] == "Lift"
    assert ds.masks == {"train": ["demo_0", "demo_1", "demo_10", "demo_2"], "valid": []}
    assert ds.total == 18
    d = ds.demo("demo_1")
    assert d.num_samples == 6
    assert d.rewards.dtype == np.float64 and d.dones.dtype == np.int64
    assert d.actions.dtype == np.float64 and d.states.shape == (6, 32)
    assert d.model_file.startswith("<mujoco")
    assert d.attrs == {"ep_info": json.dumps({"operator": "human"})}
    assert set(d.obs) == set(KEYS)  # extra keys (image, joint_pos) not loaded
    assert ds.flat_obs(d).shape == (6, 19)
    assert ds.demo_states(d).shape == (7, 19)
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(d.obs["object"], f["data/demo_1/obs/object"][()])
        np.testing.assert_array_equal(d.next_obs["object"], f["data/demo_1/next_obs/object"][()])
    assert read_robomimic(path, filter_key="valid").demos == []


def test_reads_masks_stored_as_variable_length_strings(tmp_path: Path) -> None:
    path = robomimic_file(tmp_path / "vlen.hdf5")
    with h5py.File(path, "a") as f:
        f.create_dataset("mask/okay", data=["demo_2", "demo_10"], dtype=h5py.string_dtype())
    ds = read_robomimic(path, obs_keys=["object"], filter_key="okay")
    assert ds.masks["okay"] == ["demo_2", "demo_10"]
    assert ds.names == ["demo_2", "demo_10"]


def test_reads_robomimic_file_every_key_and_images(tmp_path: Path) -> None:
    path = robomimic_file(tmp_path / "image.hdf5")
    ds = read_robomimic(path)
    assert ds.obs_keys == sorted([*KEYS, "robot0_joint_pos", "agentview_image"])
    img = ds.demo("demo_0").obs["agentview_image"]
    assert img.dtype == np.uint8 and img.shape == (5, 8, 8, 3)
    assert ds.obs_key_dims["agentview_image"] == 192
    assert ds.flat_obs(0, ["agentview_image"]).shape == (5, 192)


def test_missing_next_obs_is_derived_by_shifting(tmp_path: Path) -> None:
    path = robomimic_file(tmp_path / "no_next.hdf5", next_obs=False)  # --exclude-next-obs
    ds = read_robomimic(path, obs_keys=list(KEYS))
    d = ds.demo("demo_2")
    assert d.next_obs_derived
    np.testing.assert_array_equal(d.next_obs["object"][:-1], d.obs["object"][1:])
    np.testing.assert_array_equal(d.next_obs["object"][-1], d.obs["object"][-1])
    states = ds.demo_states(d)
    np.testing.assert_array_equal(states[-1], states[-2])


def test_reads_gym_style_file_without_states_or_model_file(tmp_path: Path) -> None:
    """convert_d4rl.py-style: obs/flat and next_obs/flat, no states, no model_file, float dones."""
    path = tmp_path / "d4rl.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        grp = f.create_group("data")
        for i, n in enumerate((4, 3)):
            ep = grp.create_group(f"demo_{i}")
            obs = rng.normal(size=(n + 1, 11))
            ep.create_dataset("obs/flat", data=obs[:-1])
            ep.create_dataset("next_obs/flat", data=obs[1:])
            ep.create_dataset("actions", data=rng.normal(size=(n, 3)).astype(np.float32))
            ep.create_dataset("rewards", data=rng.normal(size=n))
            ep.create_dataset("dones", data=np.array([0.0] * (n - 1) + [1.0]))
            ep.attrs["num_samples"] = n
        grp.attrs["env_args"] = json.dumps({"env_name": "Hopper-v2", "type": 2, "env_kwargs": {}})
    ds = read_robomimic(path)
    d = ds.demos[0]
    assert d.states.shape == (4, 0) and d.states.dtype == np.float64
    assert d.model_file == ""
    assert d.dones.dtype == np.int64 and d.dones.tolist() == [0, 0, 0, 1]
    assert ds.obs_keys == ["flat"] and ds.flat_obs(d).shape == (4, 11)
    assert ds.total == 7


def test_describe_dataset(ours: Path) -> None:
    text = describe(ours)
    assert "demos: 4" in text and "Lift" in text
    assert "worse: 1/2 successful" in text
    assert "object: 10" in text
    assert "train: 3 demos" in text


# ------------------------------------------------------------------------------------------ bad input


def _good(tmp_path: Path) -> Path:
    return robomimic_file(tmp_path / "bad.hdf5")


def _edit(fn: Callable[[h5py.File], None]) -> Callable[[Path], Path]:
    def apply(tmp_path: Path) -> Path:
        path = _good(tmp_path)
        with h5py.File(path, "a") as f:
            fn(f)
        return path

    return apply


def _replace(key: str, value: np.ndarray) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        del f[key]
        f[key] = value

    return fn


def _with_nan(key: str, value: float = np.nan) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        arr = f[key][()]
        arr.flat[3] = value
        del f[key]
        f.create_dataset(key, data=arr, compression="gzip")

    return fn


def _truncated(tmp_path: Path) -> Path:
    path = _good(tmp_path)
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    return path


def _text(tmp_path: Path) -> Path:
    path = tmp_path / "bad.hdf5"
    path.write_text("this is not an HDF5 file\n" * 20)
    return path


def _empty(tmp_path: Path) -> Path:
    path = tmp_path / "bad.hdf5"
    path.write_bytes(b"")
    return path


def _no_data(tmp_path: Path) -> Path:
    path = tmp_path / "bad.hdf5"
    with h5py.File(path, "w") as f:
        f.create_group("stuff")
    return path


def _set_attr(key: str, name: str, value: object) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        f[key].attrs[name] = value

    return fn


def _del(key: str) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        del f[key]

    return fn


def _del_attr(key: str, name: str) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        del f[key].attrs[name]

    return fn


def _as_group(key: str) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        del f[key]
        f.create_group(key)

    return fn


def _empty_data(f: h5py.File) -> None:
    for name in list(f["data"]):
        del f["data"][name]
    del f["mask"]


BAD_FILES: list[tuple[str, Callable[[Path], Path], dict[str, object], str]] = [
    ("truncated", _truncated, {}, "file: cannot open HDF5 file: truncated"),
    ("not_hdf5", _text, {}, "file: not an HDF5 file"),
    ("empty_file", _empty, {}, "file: empty file"),
    ("missing_data_group", _no_data, {}, "data: missing group"),
    ("missing_actions", _edit(_del("data/demo_2/actions")), {}, "data/demo_2/actions: missing"),
    ("missing_rewards", _edit(_del("data/demo_2/rewards")), {}, "data/demo_2/rewards: missing"),
    ("missing_obs_group", _edit(_del("data/demo_2/obs")), {}, "data/demo_2/obs: missing"),
    ("missing_obs_key", _good, {"obs_keys": ["object", "nope"]}, "data/demo_0/obs/nope"),
    (
        "obs_shorter_than_actions",
        _edit(_replace("data/demo_1/obs/object", np.zeros((5, 10)))),
        {},
        "data/demo_1/obs/object: shape (5, 10)",
    ),
    (
        "next_obs_shape",
        _edit(_replace("data/demo_1/next_obs/object", np.zeros((6, 9)))),
        {},
        "data/demo_1/next_obs/object: shape (6, 9)",
    ),
    (
        "partial_next_obs",
        _edit(_del("data/demo_1/next_obs/object")),
        {},
        "data/demo_1/next_obs/object: missing",
    ),
    (
        "rewards_length",
        _edit(_replace("data/demo_1/rewards", np.zeros(5))),
        {},
        "data/demo_1/rewards: shape (5,)",
    ),
    (
        "dones_length",
        _edit(_replace("data/demo_1/dones", np.zeros(7, int))),
        {},
        "data/demo_1/dones: shape (7,)",
    ),
    ("dones_values", _edit(_replace("data/demo_1/dones", np.full(6, 2))), {}, "data/demo_1/dones: values"),
    (
        "states_length",
        _edit(_replace("data/demo_1/states", np.zeros((4, 32)))),
        {},
        "data/demo_1/states: shape",
    ),
    (
        "actions_1d",
        _edit(_replace("data/demo_1/actions", np.zeros(6))),
        {},
        "data/demo_1/actions: expected shape",
    ),
    (
        "actions_strings",
        _edit(_replace("data/demo_1/actions", np.array([b"a"] * 6))),
        {},
        "data/demo_1/actions",
    ),
    ("nan_actions", _edit(_with_nan("data/demo_2/actions")), {}, "data/demo_2/actions: non-finite value nan"),
    ("nan_obs", _edit(_with_nan("data/demo_10/obs/object")), {}, "data/demo_10/obs/object: non-finite"),
    (
        "inf_next_obs",
        _edit(_with_nan("data/demo_0/next_obs/robot0_eef_pos", np.inf)),
        {},
        "next_obs/robot0_eef_pos",
    ),
    ("nan_states", _edit(_with_nan("data/demo_0/states")), {}, "data/demo_0/states: non-finite"),
    ("nan_rewards", _edit(_with_nan("data/demo_0/rewards")), {}, "data/demo_0/rewards: non-finite"),
    (
        "unknown_filter_key",
        _good,
        {"filter_key": "bogus"},
        "mask/bogus: unknown filter key (available: train, valid)",
    ),
    (
        "mask_names_missing_demo",
        _edit(_replace("mask/train", np.array(["demo_0", "demo_57"], dtype="S"))),
        {},
        "mask/train: names demo 'demo_57'",
    ),
    ("mask_numbers", _edit(_replace("mask/train", np.arange(3))), {}, "mask/train: expected demo names"),
    (
        "num_samples_mismatch",
        _edit(_set_attr("data/demo_2", "num_samples", 9)),
        {},
        "data/demo_2.attrs[num_samples]",
    ),
    ("total_mismatch", _edit(_set_attr("data", "total", 5)), {}, "data.attrs[total]: 5"),
    ("env_args_missing", _edit(_del_attr("data", "env_args")), {}, "data.attrs[env_args]: missing"),
    (
        "env_args_bad_json",
        _edit(_set_attr("data", "env_args", "{nope")),
        {},
        "data.attrs[env_args]: not valid JSON",
    ),
    (
        "env_args_not_object",
        _edit(_set_attr("data", "env_args", "[1, 2]")),
        {},
        "data.attrs[env_args]: expected",
    ),
    ("no_demos", _edit(_empty_data), {}, "data: no demos"),
    ("stray_entry", _edit(lambda f: f["data"].create_group("extra")), {}, "data/extra: unexpected entry"),
    ("actions_empty", _edit(_replace("data/demo_2/actions", np.zeros((0, 7)))), {}, "data/demo_2/actions"),
    (
        "actions_is_group",
        _edit(_as_group("data/demo_2/actions")),
        {},
        "data/demo_2/actions: expected a dataset",
    ),
    (
        "obs_is_dataset",
        _edit(_replace("data/demo_2/obs", np.zeros(4))),
        {},
        "data/demo_2/obs: expected a group",
    ),
]


@pytest.mark.parametrize(("case", "make", "kwargs", "expect"), BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_files_raise_dataset_error(
    tmp_path: Path, case: str, make: Callable[[Path], Path], kwargs: dict[str, object], expect: str
) -> None:
    path = make(tmp_path)
    with pytest.raises(DatasetError) as info:
        read_robomimic(path, **kwargs)  # type: ignore[arg-type]
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, PhirlError)
    msg = str(err)
    assert msg.startswith(f"{path}: "), msg  # names the file first
    assert expect in msg, msg  # and the field
    assert "Traceback" not in msg and "\n" not in msg


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such file"):
        read_robomimic(tmp_path / "absent.hdf5")
    with pytest.raises(DatasetError, match="is a directory"):
        read_robomimic(tmp_path)


def _bad_demo(**changes: object) -> DemoRecord:
    demo = make_demo(3, 5)
    for key, value in changes.items():
        setattr(demo, key, value)
    return demo


def _nan_actions() -> DemoRecord:
    demo = make_demo(3, 5)
    demo.actions[2, 1] = np.nan
    return demo


BAD_WRITES: list[tuple[str, Callable[[], list[DemoRecord]], dict[str, object], str]] = [
    ("no_demos", lambda: [], {}, "data: no demos"),
    ("duplicate", lambda: [make_demo(3, 5), make_demo(3, 4)], {}, "data/demo_3: duplicate"),
    ("bad_name", lambda: [_bad_demo(name="episode_3")], {}, "data/episode_3: demo name"),
    ("nan_actions", lambda: [_nan_actions()], {}, "data/demo_3/actions: non-finite"),
    ("rewards_length", lambda: [_bad_demo(rewards=np.zeros(4))], {}, "data/demo_3/rewards: shape (4,)"),
    ("rewards_strings", lambda: [_bad_demo(rewards=["a"] * 5)], {}, "data/demo_3/rewards: expected numeric"),
    (
        "obs_key_slash",
        lambda: [_bad_demo(obs={"a/b": np.zeros((5, 1))}, next_obs={"a/b": np.zeros((5, 1))})],
        {},
        "data/demo_3/obs: invalid observation key 'a/b'",
    ),
    (
        "dones_fraction",
        lambda: [_bad_demo(dones=np.full(5, 0.5))],
        {},
        "data/demo_3/dones: values must be 0 or 1",
    ),
    (
        "next_obs_keys",
        lambda: [_bad_demo(next_obs={"object": np.zeros((5, 10))})],
        {},
        "data/demo_3/next_obs: keys",
    ),
    ("reserved_attr", lambda: [_bad_demo(attrs={"num_samples": 5})], {}, "attrs['num_samples']"),
    ("attr_type", lambda: [_bad_demo(attrs={"cfg": {"a": 1}})], {}, "data/demo_3.attrs['cfg']: unsupported"),
    (
        "mask_unknown",
        lambda: [make_demo(3, 5)],
        {"masks": {"train": ["demo_4"]}},
        "mask/train: names demo 'demo_4'",
    ),
    ("env_args_json", lambda: [make_demo(3, 5)], {"env_args": {"x": object()}}, "data.attrs[env_args]"),
]


@pytest.mark.parametrize(("case", "make", "kwargs", "expect"), BAD_WRITES, ids=[c[0] for c in BAD_WRITES])
def test_bad_writes_raise_and_leave_nothing(
    tmp_path: Path, case: str, make: Callable[[], list[DemoRecord]], kwargs: dict[str, object], expect: str
) -> None:
    path = tmp_path / "out.hdf5"
    args: dict[str, object] = {"env_args": ENV_ARGS, "masks": None, **kwargs}
    with pytest.raises(DatasetError) as info:
        write_robomimic(path, make(), **args)  # type: ignore[arg-type]
    assert str(info.value).startswith(f"{path}: ") and expect in str(info.value), str(info.value)
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------ atomic writes


@pytest.mark.parametrize("exc", [RuntimeError("disk on fire"), KeyboardInterrupt()])
def test_failed_write_leaves_no_file_and_no_temp(
    tmp_path: Path, demos: list[DemoRecord], monkeypatch: pytest.MonkeyPatch, exc: BaseException
) -> None:
    real = h5py.Group.create_dataset
    calls = {"n": 0}

    def flaky(self: h5py.Group, *args: object, **kwargs: object) -> h5py.Dataset:
        calls["n"] += 1
        if calls["n"] == 12:  # mid-way: some demos already written to the temp file
            assert any(name.startswith(".out.hdf5.tmp-") for name in os.listdir(tmp_path))
            raise exc
        return real(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(h5py.Group, "create_dataset", flaky)
    with pytest.raises(type(exc)):
        write_robomimic(tmp_path / "out.hdf5", demos, ENV_ARGS)
    assert calls["n"] == 12
    assert os.listdir(tmp_path) == []


def test_failed_overwrite_keeps_old_file(
    tmp_path: Path, demos: list[DemoRecord], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_robomimic(tmp_path / "out.hdf5", demos[:1], ENV_ARGS)
    before = path.read_bytes()

    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("no space left on device")

    monkeypatch.setattr("phirl_gym.data._atomic.os.replace", boom)
    with pytest.raises(OSError, match="no space"):
        write_robomimic(path, demos, ENV_ARGS)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.hdf5"]
