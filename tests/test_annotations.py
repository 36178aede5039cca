"""Progress annotations: both file formats, validation against a dataset, bad input, simulated annotators."""

from __future__ import annotations

import copy
import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from phirl_gym import AnnotatedDemo
from phirl_gym.data import (
    AnnotationSet,
    DemoAnnotation,
    DemoRecord,
    Segment,
    load_annotations,
    read_robomimic,
    save_annotations,
    to_annotated_demos,
    write_robomimic,
)
from phirl_gym.data.annotations import FORMAT_NAME, FORMAT_VERSION
from phirl_gym.data.annotators import SimulatedAnnotator, annotate_demo, default_annotators
from phirl_gym.data.inspect import describe
from phirl_gym.errors import AnnotationError, PhirlError

# demo -> (boundaries, mean progress); demo_7's progress drops (the cube slipped) and that is allowed
TRUTH = {
    "demo_3": ([0, 10, 20, 30], [0.0, 35.0, 60.0, 100.0]),
    "demo_7": ([0, 5, 12, 20], [2.0, 30.0, 25.0, 55.5]),
}
LABELS = {
    "demo_3": {"a0": [0, 30, 58, 100], "a1": [0, 40, 62, 100]},
    "demo_7": {"a0": [1, 31, 24, 55], "a1": [3, 29, 26, 56]},
}


def segments_json(
    boundaries: list[int], progress: list[float], inclusive: bool = False
) -> list[dict[str, Any]]:
    return [
        {
            "start_step": boundaries[k],
            "end_step": boundaries[k + 1] - (1 if inclusive else 0),
            "start_progress": progress[k],
            "end_progress": progress[k + 1],
        }
        for k in range(len(boundaries) - 1)
    ]


def project_json(dataset: str | None = "demos.hdf5") -> dict[str, Any]:
    return copy.deepcopy(
        {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "dataset": dataset,
            "annotators": ["a0", "a1"],
            "demos": {
                name: {"segments": segments_json(b, p), "labels": LABELS[name]}
                for name, (b, p) in TRUTH.items()
            },
        }
    )


def write_json(path: Path, obj: Any) -> Path:
    path.write_text(json.dumps(obj, indent=1))
    return path


def authors_folder(root: Path, inclusive: bool) -> Path:
    root.mkdir()
    for name, (b, p) in TRUTH.items():
        write_json(root / f"{name}.json", segments_json(b, p, inclusive))
    (root / "README.txt").write_text("annotations by the authors\n")  # ignored
    return root


def make_demo(i: int, n: int) -> DemoRecord:
    rng = np.random.default_rng(i)
    traj = rng.normal(size=(n + 1, 5)).astype(np.float32)
    return DemoRecord(
        name=f"demo_{i}",
        obs={"object": traj[:-1]},
        next_obs={"object": traj[1:]},
        actions=rng.uniform(-1, 1, (n, 4)),
        rewards=np.zeros(n),
        dones=np.zeros(n, np.int64),
        states=rng.normal(size=(n, 3)),
    )


@pytest.fixture
def dataset_path(tmp_path: Path) -> Path:
    demos = [make_demo(3, 30), make_demo(5, 12), make_demo(7, 20)]
    return write_robomimic(
        tmp_path / "demos.hdf5",
        demos,
        {"env_name": "x", "env_type": 2, "env_kwargs": {}},
        {"few": ["demo_5"]},
    )


# ------------------------------------------------------------------------------------------ formats


def test_both_formats_load_into_the_same_object_and_agree(tmp_path: Path) -> None:
    project = load_annotations(write_json(tmp_path / "ann.json", project_json()))
    shared = load_annotations(authors_folder(tmp_path / "shared", inclusive=False))
    inclusive = load_annotations(authors_folder(tmp_path / "inclusive", inclusive=True))
    for aset in (project, shared, inclusive):
        assert isinstance(aset, AnnotationSet)
        assert list(aset.demos) == ["demo_3", "demo_7"]
        for name, (b, p) in TRUTH.items():
            assert aset.boundaries(name).dtype == np.int64
            np.testing.assert_array_equal(aset.boundaries(name), b)
            np.testing.assert_allclose(aset.progress(name), p)
            assert aset[name].boundaries().tolist() == b
    assert shared.demos == inclusive.demos  # same segments once inclusive ends are converted
    for name in TRUTH:
        assert project.demos[name].segments == shared.demos[name].segments
    assert project.dataset == "demos.hdf5" and shared.dataset is None
    assert project.annotator_ids == ["a0", "a1"] and shared.annotator_ids == []
    assert project.source == str(tmp_path / "ann.json")
    assert inclusive.source == str(tmp_path / "inclusive")


def test_single_authors_file_and_one_segment(tmp_path: Path) -> None:
    path = write_json(
        tmp_path / "demo_4.json", [{"start_step": 0, "end_step": 9, "start_progress": 0, "end_progress": 50}]
    )
    aset = load_annotations(path)  # one segment: no evidence of inclusive ends, read as shared
    assert aset.boundaries("demo_4").tolist() == [0, 9]
    assert aset.progress("demo_4").tolist() == [0.0, 50.0]


def test_authors_folder_sorted_by_demo_number(tmp_path: Path) -> None:
    root = tmp_path / "a"
    root.mkdir()
    for i in (10, 2, 1):
        write_json(root / f"demo_{i}.json", segments_json([0, 4, 8], [0, 10, 20]))
    assert list(load_annotations(root).demos) == ["demo_1", "demo_2", "demo_10"]


def test_save_load_round_trip(tmp_path: Path) -> None:
    aset = AnnotationSet(
        dataset="demos.hdf5",
        demos={
            name: DemoAnnotation.from_boundaries(name, TRUTH[name][0], labels=LABELS[name]) for name in TRUTH
        },
        source="simulated",
    )
    np.testing.assert_allclose(aset.progress("demo_7"), TRUTH["demo_7"][1])
    path = save_annotations(tmp_path / "out" / "ann.json", aset)
    obj = json.loads(path.read_text())
    assert obj["format"] == "phirl_gym.annotations" and obj["version"] == 1
    assert obj["dataset"] == "demos.hdf5" and obj["annotators"] == ["a0", "a1"]
    assert obj["demos"]["demo_3"]["labels"]["a1"] == [0.0, 40.0, 62.0, 100.0]
    loaded = load_annotations(path)
    assert loaded.demos == aset.demos
    assert loaded.dataset == aset.dataset
    assert os.listdir(path.parent) == ["ann.json"]
    assert load_annotations(write_json(tmp_path / "p.json", project_json())).demos == aset.demos


def test_save_without_labels(tmp_path: Path) -> None:
    aset = AnnotationSet(None, {"demo_1": DemoAnnotation.from_boundaries("demo_1", [0, 3, 6], [0, 50, 100])})
    loaded = load_annotations(save_annotations(tmp_path / "a.json", aset))
    assert loaded.demos == aset.demos and loaded.dataset is None


def test_failed_save_leaves_no_file_and_no_temp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    aset = load_annotations(write_json(tmp_path / "src.json", project_json()))
    out = tmp_path / "out"
    out.mkdir()

    def boom(path: Path) -> None:
        assert path.name.startswith(".ann.json.tmp-") and path.exists()  # the temp file was written
        raise OSError("fsync failed")

    monkeypatch.setattr("phirl_gym.data._atomic._fsync_file", boom)
    with pytest.raises(OSError, match=r"fsync failed"):
        save_annotations(out / "ann.json", aset)
    assert os.listdir(out) == []


def test_in_memory_construction_is_validated() -> None:
    with pytest.raises(AnnotationError, match=r"segments\[1\].start_step: 4 leaves a gap"):
        DemoAnnotation("demo_1", [Segment(0, 3, 0, 10), Segment(4, 6, 10, 20)])
    with pytest.raises(AnnotationError, match=r"outside \[0, 100\]"):
        DemoAnnotation.from_boundaries("demo_1", [0, 3], [0, 101])
    with pytest.raises(AnnotationError, match=r"labels.a0: 2 values for 3 boundaries"):
        DemoAnnotation.from_boundaries("demo_1", [0, 3, 6], labels={"a0": [0, 1]})
    with pytest.raises(AnnotationError, match=r"mean label"):
        DemoAnnotation("demo_1", [Segment(0, 3, 0, 10)], ["a0"], {"a0": [0, 20]})


# ------------------------------------------------------------------------------------------ dataset


def test_validate_against_allows_the_final_state(tmp_path: Path, dataset_path: Path) -> None:
    ds = read_robomimic(dataset_path)
    aset = load_annotations(write_json(tmp_path / "ann.json", project_json()))
    aset.validate_against(ds)  # demo_3 ends at b_K = N = 30: the state after the last action
    aset.validate_against(ds, check_name=True)
    demos = to_annotated_demos(aset, ds)
    assert [type(d) for d in demos] == [AnnotatedDemo, AnnotatedDemo]
    assert demos[0].n_states == 31 and demos[0].n_segments == 3
    assert demos[0].final_progress == pytest.approx(100.0)
    assert demos[1].n_states == 21 and demos[1].final_progress == pytest.approx(55.5)


def _shift_end(obj: dict[str, Any], demo: str, end: int) -> dict[str, Any]:
    obj["demos"][demo]["segments"][-1]["end_step"] = end
    return obj


def test_validate_against_rejects(tmp_path: Path, dataset_path: Path) -> None:
    ds = read_robomimic(dataset_path)
    ann = tmp_path / "ann.json"
    beyond = load_annotations(write_json(ann, _shift_end(project_json(), "demo_3", 31)))
    with pytest.raises(AnnotationError) as info:
        beyond.validate_against(ds)
    msg = str(info.value)
    assert msg.startswith(f"{ann}: demos.demo_3.segments[2].end_step: 31 beyond the demo (30 steps"), msg

    obj = project_json()
    obj["demos"]["demo_9"] = obj["demos"].pop("demo_7")
    absent = load_annotations(write_json(ann, obj))
    with pytest.raises(AnnotationError, match=re.escape(f"{ann}: demos.demo_9: demo absent from dataset")):
        absent.validate_against(ds)
    with pytest.raises(AnnotationError, match=r"demos.demo_9: demo absent"):
        to_annotated_demos(absent, ds)

    filtered = read_robomimic(dataset_path, filter_key="few")
    with pytest.raises(AnnotationError, match=r"demos.demo_3: demo absent from dataset .* filter key 'few'"):
        load_annotations(write_json(ann, project_json())).validate_against(filtered)

    renamed = load_annotations(write_json(ann, project_json(dataset="other.hdf5")))
    renamed.validate_against(ds)
    with pytest.raises(AnnotationError, match=r"dataset: annotations are for 'other.hdf5'"):
        renamed.validate_against(ds, check_name=True)


def test_validate_against_derived_next_obs(tmp_path: Path, dataset_path: Path) -> None:
    import h5py

    with h5py.File(dataset_path, "a") as f:
        for name in f["data"]:
            del f[f"data/{name}/next_obs"]
    ds = read_robomimic(dataset_path)
    short = _shift_end(_shift_end(project_json(), "demo_3", 29), "demo_7", 19)
    ok = load_annotations(write_json(tmp_path / "ok.json", short))
    ok.validate_against(ds)
    full = load_annotations(write_json(tmp_path / "full.json", project_json()))
    with pytest.raises(
        AnnotationError, match=r"end_step: 30 is the state after the last action.*no next_obs"
    ):
        full.validate_against(ds)


# ------------------------------------------------------------------------------------------ bad input


def _project(edit: Callable[[dict[str, Any]], Any]) -> Callable[[Path], Path]:
    def make(tmp_path: Path) -> Path:
        obj = project_json()
        edit(obj)
        return write_json(tmp_path / "ann.json", obj)

    return make


def _raw(text: str, name: str = "ann.json") -> Callable[[Path], Path]:
    def make(tmp_path: Path) -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return make


def _raw_bytes(data: bytes) -> Callable[[Path], Path]:
    def make(tmp_path: Path) -> Path:
        path = tmp_path / "ann.json"
        path.write_bytes(data)
        return path

    return make


def _authors(rows: Any, inclusive: bool = False) -> Callable[[Path], Path]:
    def make(tmp_path: Path) -> Path:
        root = authors_folder(tmp_path / "ann", inclusive)
        write_json(root / "demo_12.json", rows)
        return root

    return make


def seg(d: dict[str, Any], demo: str = "demo_3", k: int = 1) -> dict[str, Any]:
    return d["demos"][demo]["segments"][k]


def _set(
    path: Callable[[dict[str, Any]], dict[str, Any]], key: str, value: Any
) -> Callable[[dict[str, Any]], None]:
    def edit(d: dict[str, Any]) -> None:
        path(d)[key] = value

    return edit


def _empty_folder(tmp_path: Path) -> Path:
    root = tmp_path / "ann"
    root.mkdir()
    (root / "notes.txt").write_text("nothing here")
    return root


def _labels_a0(d: dict[str, Any]) -> dict[str, Any]:
    return d["demos"]["demo_3"]["labels"]


S = [
    {"start_step": 0, "end_step": 5, "start_progress": 0, "end_progress": 10},
    {"start_step": 5, "end_step": 9, "start_progress": 10, "end_progress": 20},
]

BAD: list[tuple[str, Callable[[Path], Path], str]] = [
    # progress values
    (
        "progress_above_100",
        _project(_set(seg, "end_progress", 120.0)),
        "demos.demo_3.segments[1].end_progress: 120.0 outside [0, 100]",
    ),
    (
        "progress_negative",
        _project(_set(seg, "start_progress", -1)),
        "demos.demo_3.segments[1].start_progress: -1.0 outside",
    ),
    (
        "progress_nan",
        _project(_set(seg, "end_progress", float("nan"))),
        "demos.demo_3.segments[1].end_progress: nan is not a finite",
    ),
    (
        "progress_string",
        _project(_set(seg, "end_progress", "high")),
        "demos.demo_3.segments[1].end_progress: expected a number",
    ),
    (
        "label_above_100",
        _project(lambda d: _labels_a0(d)["a0"].__setitem__(2, 101)),
        "demos.demo_3.labels.a0[2]: 101.0 outside",
    ),
    (
        "label_nan",
        _project(lambda d: _labels_a0(d)["a1"].__setitem__(0, float("nan"))),
        "demos.demo_3.labels.a1[0]: nan",
    ),
    (
        "labels_not_mean",
        _project(lambda d: _labels_a0(d)["a0"].__setitem__(1, 0)),
        "demos.demo_3.labels: mean label 20",
    ),
    (
        "labels_length",
        _project(lambda d: _labels_a0(d)["a0"].pop()),
        "demos.demo_3.labels.a0: 3 values for 4 boundaries",
    ),
    (
        "labels_unlisted",
        _project(lambda d: d["annotators"].remove("a1")),
        "demos.demo_3.labels.a1: annotator not listed",
    ),
    (
        "discontinuous_progress",
        _project(_set(seg, "start_progress", 36.0)),
        "demos.demo_3.segments[1].start_progress: 36.0 differs",
    ),
    # segment steps
    (
        "overlap",
        _project(_set(seg, "start_step", 8)),
        "demos.demo_3.segments[1].start_step: 8 overlaps segment 0 ending at 10",
    ),
    ("gap", _project(_set(seg, "start_step", 11)), "demos.demo_3.segments[1].start_step: 11 leaves a gap"),
    (
        "not_increasing",
        _project(_set(seg, "end_step", 10)),
        "demos.demo_3.segments[1].end_step: 10 not after start_step 10",
    ),
    (
        "negative_step",
        _project(_set(lambda d: seg(d, k=0), "start_step", -2)),
        "demos.demo_3.segments[0].start_step: step -2",
    ),
    (
        "fractional_step",
        _project(_set(seg, "end_step", 19.5)),
        "demos.demo_3.segments[1].end_step: expected an integer",
    ),
    (
        "missing_key",
        _project(lambda d: seg(d).pop("end_progress")),
        "demos.demo_3.segments[1].end_progress: missing",
    ),
    (
        "no_segments",
        _project(_set(lambda d: d["demos"]["demo_7"], "segments", [])),
        "demos.demo_7.segments: expected a non-empty",
    ),
    (
        "segments_missing",
        _project(lambda d: d["demos"]["demo_7"].pop("segments")),
        "demos.demo_7.segments: missing",
    ),
    (
        "bad_demo_name",
        _project(lambda d: d["demos"].__setitem__("episode_1", d["demos"]["demo_7"])),
        "demos.episode_1: demo names",
    ),
    # file level
    ("unknown_version", _project(_set(lambda d: d, "version", 2)), "version: unknown format version 2"),
    ("wrong_format", _project(_set(lambda d: d, "format", "labels")), "format: 'labels'"),
    ("missing_format", _project(lambda d: d.pop("format")), "format: None"),
    ("missing_demos", _project(lambda d: d.pop("demos")), "demos: missing"),
    ("empty_demos", _project(_set(lambda d: d, "demos", {})), "demos: no annotated demos"),
    (
        "annotators_dup",
        _project(_set(lambda d: d, "annotators", ["a0", "a0", "a1"])),
        "annotators: duplicate",
    ),
    ("bad_json", _raw('{"format": "phirl_gym.annotations", "version": 1,'), "JSON: bad JSON at line 1"),
    ("empty_file", _raw(""), "file: empty file"),
    ("blank_file", _raw("  \n\n"), "file: empty file"),
    ("json_list_not_demo_file", _raw("[1, 2]"), "format: expected a 'phirl_gym.annotations' JSON object"),
    ("json_number", _raw("3"), "format: expected"),
    ("not_utf8", _raw_bytes(b"\xff\xfe{"), "file: not UTF-8 text"),
    # authors' folder
    ("empty_folder", _empty_folder, "folder: no demo_<i>.json annotation files"),
    (
        "authors_overlap",
        _authors([S[0], {**S[1], "start_step": 4}]),
        "demo_12.json: segments[1].start_step: 4 overlaps",
    ),
    (
        "authors_gap",
        _authors([S[0], {**S[1], "start_step": 7}]),
        "demo_12.json: segments[1].start_step: 7 leaves a gap",
    ),
    (
        "authors_mixed_ends",
        _authors(
            [
                S[0],
                {**S[1], "end_step": 8},
                {"start_step": 9, "end_step": 12, "start_progress": 20, "end_progress": 30},
            ]
        ),
        "demo_12.json: segments[2].start_step: 9 leaves a gap after segment 1 ending at 8 (mixes shared and "
        "inclusive",
    ),
    (
        "authors_nan",
        _authors([S[0], {**S[1], "end_progress": float("nan")}]),
        "demo_12.json: segments[1].end_progress: nan",
    ),
    (
        "authors_above_100",
        _authors([S[0], {**S[1], "end_progress": 100.5}]),
        "demo_12.json: segments[1].end_progress: 100.5",
    ),
    ("authors_empty_list", _authors([]), "demo_12.json: segments: empty list"),
    ("authors_not_list", _authors({"segments": S}), "demo_12.json: segments: expected a JSON list"),
    (
        "authors_missing_key",
        _authors([S[0], {"start_step": 5, "end_step": 9}]),
        "demo_12.json: segments[1].start_progress: missing",
    ),
    (
        "authors_inclusive_backwards",
        _authors([{**S[0], "end_step": 4}, {**S[1], "start_step": 5, "end_step": 3}]),
        "demo_12.json",
    ),
]


@pytest.mark.parametrize(("case", "make", "expect"), BAD, ids=[c[0] for c in BAD])
def test_bad_annotations_raise_annotation_error(
    tmp_path: Path, case: str, make: Callable[[Path], Path], expect: str
) -> None:
    path = make(tmp_path)
    with pytest.raises(AnnotationError) as info:
        load_annotations(path)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, PhirlError)
    msg = str(err)
    assert msg.startswith(str(path)), msg  # names the file (for a folder: the folder, then the file)
    assert expect in msg, msg  # and the field
    assert "\n" not in msg


def test_bad_json_file_inside_authors_folder_is_named(tmp_path: Path) -> None:
    root = authors_folder(tmp_path / "ann", inclusive=True)
    (root / "demo_7.json").write_text("[{")
    with pytest.raises(AnnotationError) as info:
        load_annotations(root)
    assert str(info.value).startswith(f"{root / 'demo_7.json'}: JSON: bad JSON")


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(AnnotationError, match=r"no such file or directory"):
        load_annotations(tmp_path / "nope.json")


def test_save_rejects_empty_and_mismatched(tmp_path: Path) -> None:
    with pytest.raises(AnnotationError, match=r"demos: no annotated demos"):
        save_annotations(tmp_path / "a.json", AnnotationSet(None, {}))
    ann = DemoAnnotation.from_boundaries("demo_1", [0, 3], [0, 10])
    with pytest.raises(AnnotationError, match=r"demos.demo_2: holds the annotation of 'demo_1'"):
        save_annotations(tmp_path / "a.json", AnnotationSet(None, {"demo_2": ann}))
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------ annotators


def test_simulated_annotator_formula() -> None:
    oracle = np.array([0.0, 12.4, 50.0, 97.0, 100.0])
    exact = SimulatedAnnotator("x", scale=1.1, offset=-5.0, noise_std=0.0, seed=0).label(oracle)
    np.testing.assert_array_equal(exact, [0.0, 9.0, 50.0, 100.0, 100.0])  # clip(round(1.1 p - 5), 0, 100)
    noisy = SimulatedAnnotator("y", scale=1.0, offset=0.0, noise_std=4.0, seed=3)
    labels = noisy(np.linspace(0, 100, 200))
    assert np.all(labels == np.round(labels)) and labels.min() >= 0 and labels.max() <= 100
    assert 0 < np.abs(labels - np.linspace(0, 100, 200)).mean() < 8
    again = SimulatedAnnotator("y", scale=1.0, offset=0.0, noise_std=4.0, seed=3)
    np.testing.assert_array_equal(again(np.linspace(0, 100, 200)), labels)


def test_default_annotators_and_annotate_demo() -> None:
    anns = default_annotators(3, seed=1)
    assert [a.annotator_id for a in anns] == ["a0", "a1", "a2"]
    assert len({(a.scale, a.offset) for a in anns}) == 3
    assert all(3 <= a.noise_std <= 5 for a in anns)
    oracle = np.array([0.0, 20.0, 45.0, 70.0, 100.0])
    labels = annotate_demo(oracle, anns)
    assert list(labels) == ["a0", "a1", "a2"] and all(len(v) == 5 for v in labels.values())
    assert labels == annotate_demo(oracle, default_annotators(3, seed=1))
    assert labels != annotate_demo(oracle, default_annotators(3, seed=2))
    mean = np.mean(list(labels.values()), axis=0)
    assert mean[-1] >= 90  # a successful demo stays successful under the default biases
    ann = DemoAnnotation.from_boundaries("demo_0", [0, 5, 10, 15, 20], labels=labels)
    np.testing.assert_allclose(ann.progress(), mean)
    assert len({a.annotator_id for a in default_annotators(7)}) == 7
    assert len({(a.scale, a.offset) for a in default_annotators(7)}) == 7


def test_annotators_reject_bad_input() -> None:
    with pytest.raises(AnnotationError, match=r"oracle_progress"):
        annotate_demo([0.0, float("nan")], default_annotators())
    with pytest.raises(AnnotationError, match=r"oracle_progress"):
        annotate_demo([0.0, 120.0], default_annotators())
    with pytest.raises(AnnotationError, match=r"noise_std"):
        SimulatedAnnotator("a", noise_std=-1)
    with pytest.raises(AnnotationError, match=r"duplicate"):
        annotate_demo([0.0, 1.0], [SimulatedAnnotator("a"), SimulatedAnnotator("a")])
    with pytest.raises(AnnotationError, match=r"at least 1"):
        default_annotators(0)


def test_describe_annotations(tmp_path: Path) -> None:
    text = describe(write_json(tmp_path / "ann.json", project_json()))
    assert "demos: 2" in text and "annotators: a0, a1" in text
    assert "successful (final progress >= 90): 1/2" in text
    assert "demos: 2" in describe(authors_folder(tmp_path / "f", inclusive=True))
