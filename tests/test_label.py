"""`phirl label`'s server without a browser: what it serves, what it refuses, what it writes."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from phirl_gym import RewardNet
from phirl_gym.data import load_annotations, read_robomimic
from phirl_gym.data.annotate import equal_boundaries
from phirl_gym.label.curves import RunCurves
from phirl_gym.label.frames import FrameRenderer
from phirl_gym.label.server import LabelSession, create_app
from phirl_gym.label.store import LabelStore, choose_demos
from phirl_gym.run_files import CONFIG_FILE, REWARD_FILE

PORT = 8123


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from phirl_gym.data.collect import collect

    path = tmp_path_factory.mktemp("label") / "pl.hdf5"
    collect("pointlift", "mh", path, n_demos=12, seed=3, progress=False)
    return path


def make_client(dataset: Path, out: Path, demos=("demo_0", "demo_1"), segments=4, run=None, cache=None):
    data = read_robomimic(dataset)
    store = LabelStore(dataset, data, out, list(demos), segments)
    frames = FrameRenderer(dataset, data, cache_dir=cache)
    curves = None if run is None else RunCurves(run, data)
    app = create_app(LabelSession(store, frames, "alice", curves), PORT)
    return TestClient(app, base_url=f"http://127.0.0.1:{PORT}")


def post(client: TestClient, demo: str, annotator: str, values, **headers):
    body = json.dumps({"annotator": annotator, "values": values})
    return client.post(f"/api/demos/{demo}/labels", content=body, headers=headers)


def test_a_saved_label_lands_in_the_annotation_file_that_training_reads(dataset, tmp_path):
    out = tmp_path / "ann.json"
    client = make_client(dataset, out)
    info = client.get("/api/demos/demo_0").json()
    n = read_robomimic(dataset).demo("demo_0").num_samples
    assert info["boundaries"] == equal_boundaries(n, 4).tolist() and info["n_frames"] == n + 1
    assert client.get("/api/session").json()["demos"][0] == {
        "demo": "demo_0",
        "boundaries": info["boundaries"],
        "labelled_by": [],
    }
    reply = post(client, "demo_0", "alice", [0, 20, 45.5, 80, 100])
    assert reply.status_code == 200 and reply.json()["labelled_by"] == ["alice"]
    ann = load_annotations(out)
    assert ann.dataset == "pl.hdf5" and ann["demo_0"].labels == {"alice": [0, 20, 45.5, 80, 100]}
    assert ann["demo_0"].boundaries().tolist() == info["boundaries"]
    ann.validate_against(read_robomimic(dataset))


@pytest.mark.parametrize(
    ("values", "word"),
    [
        ([0, 20, 45, 80, 150], "[4]: 150.0 outside [0, 100]"),
        ([0, 20, 45, 80, -1], "[4]: -1.0 outside [0, 100]"),
        ([0, 20, 45, 80], "expected 5 values (one per boundary), got 4"),
        ([0, 20, None, 80, 100], "[2]: expected a number, got None"),
        ([0, 20, "x", 80, 100], "[2]: expected a number, got 'x'"),
        ("12", "expected 5 values"),
    ],
)
def test_bad_labels_are_refused_in_one_line_and_nothing_is_written(dataset, tmp_path, values, word):
    out = tmp_path / "ann.json"
    client = make_client(dataset, out)
    assert post(client, "demo_0", "alice", [0, 1, 2, 3, 4]).status_code == 200
    before = out.read_bytes()
    reply = post(client, "demo_0", "alice", values)
    assert reply.status_code == 400 and word in reply.json()["detail"]
    assert "\n" not in reply.json()["detail"] and out.read_bytes() == before


def test_nan_unknown_demos_bad_names_and_bad_bodies_are_refused(dataset, tmp_path):
    out = tmp_path / "ann.json"
    client = make_client(dataset, out)
    nan = '{"annotator": "alice", "values": [0, 1, NaN, 3, 4]}'
    refused = client.post("/api/demos/demo_0/labels", content=nan).json()["detail"]
    assert "nan is not a finite progress" in refused
    assert post(client, "demo_5", "alice", [0, 1, 2, 3, 4]).status_code == 404  # not in the session
    assert client.get("/api/demos/demo_5/frames/0").status_code == 404
    assert client.get("/api/demos/..%2F..%2Fetc/frames/0").status_code == 404
    assert "is not a name" in post(client, "demo_0", "a b/c", [0, 1, 2, 3, 4]).json()["detail"]
    assert client.post("/api/demos/demo_0/labels", content="{").status_code == 400
    assert client.post("/api/demos/demo_0/labels", content='{"values": []}').status_code == 400
    assert "frame 99" in client.get("/api/demos/demo_0/frames/99").json()["detail"]
    assert not out.exists()


def test_requests_for_another_host_or_from_another_origin_are_refused(dataset, tmp_path):
    client = make_client(dataset, tmp_path / "ann.json")
    assert client.get("/api/session").status_code == 200
    assert client.get("/api/session", headers={"host": "evil.example:8123"}).status_code == 403
    assert client.get("/api/session", headers={"host": "127.0.0.1:9999"}).status_code == 403
    origin = {"origin": "http://evil.example"}
    assert post(client, "demo_0", "alice", [0, 1, 2, 3, 4], **origin).status_code == 403
    assert not (tmp_path / "ann.json").exists()
    assert (
        post(client, "demo_0", "alice", [0, 1, 2, 3, 4], origin=f"http://localhost:{PORT}").status_code == 200
    )


def test_two_annotators_share_a_demo_and_their_agreement_is_reported(dataset, tmp_path):
    out = tmp_path / "ann.json"
    client = make_client(dataset, out)
    assert client.get("/api/agreement").json() == []
    post(client, "demo_0", "alice", [0, 20, 40, 80, 100])
    post(client, "demo_0", "bob", [0, 30, 40, 70, 90])
    ann = load_annotations(out)["demo_0"]
    assert ann.labels == {"alice": [0, 20, 40, 80, 100], "bob": [0, 30, 40, 70, 90]}
    assert ann.progress().tolist() == [0, 25, 40, 75, 95]
    row = client.get("/api/agreement").json()[0]
    assert row["per_boundary"] == [0, 10, 0, 10, 10] and row["mean"] == 6.0
    assert client.get("/api/session").json()["demos"][0]["labelled_by"] == ["alice", "bob"]


def test_reopening_resumes_with_the_stored_boundaries_and_labels(dataset, tmp_path):
    out = tmp_path / "ann.json"
    post(make_client(dataset, out, segments=4), "demo_0", "alice", [0, 20, 40, 80, 100])
    again = make_client(dataset, out, demos=("demo_1",), segments=7)  # other segments, other demos
    rows = {r["demo"]: r for r in again.get("/api/session").json()["demos"]}
    assert list(rows) == ["demo_1", "demo_0"] and rows["demo_0"]["labelled_by"] == ["alice"]
    assert len(rows["demo_0"]["boundaries"]) == 5 and len(rows["demo_1"]["boundaries"]) == 8
    assert again.get("/api/demos/demo_0").json()["labels"] == {"alice": [0, 20, 40, 80, 100]}


def test_a_file_of_another_dataset_is_refused_before_serving(dataset, tmp_path):
    out = tmp_path / "ann.json"
    out.write_text(
        json.dumps(
            {
                "format": "phirl_gym.annotations",
                "version": 1,
                "dataset": "other.hdf5",
                "annotators": [],
                "demos": {
                    "demo_0": {
                        "segments": [{"start_step": 0, "end_step": 3, "start_progress": 0, "end_progress": 5}]
                    }
                },
            }
        )
    )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "phirl_gym.cli",
            "label",
            "--dataset",
            str(dataset),
            "--out",
            str(out),
            "--no-browser",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == f"phirl label: error: {out}: dataset: annotates 'other.hdf5', not 'pl.hdf5'"


def test_demo_choice_follows_the_fraction_or_the_names(dataset):
    data = read_robomimic(dataset)
    assert len(choose_demos(data, None, None, 0, "pl.hdf5")) == 1  # 10% of 12, at least one
    assert len(choose_demos(data, 0.5, None, 0, "pl.hdf5")) == 6
    assert choose_demos(data, None, ["demo_3", "demo_1", "demo_3"], 0, "pl.hdf5") == ["demo_3", "demo_1"]
    with pytest.raises(ValueError, match="demo_77 not in the dataset"):
        choose_demos(data, None, ["demo_77"], 0, "pl.hdf5")
    with pytest.raises(ValueError, match="outside"):
        choose_demos(data, 1.5, None, 0, "pl.hdf5")


def test_frames_replay_the_stored_states_and_are_cached_on_disk(dataset, tmp_path):
    import gymnasium as gym

    client = make_client(dataset, tmp_path / "ann.json", cache=tmp_path / "cache")
    reply = client.get("/api/demos/demo_1/frames/5")
    assert reply.status_code == 200 and reply.headers["content-type"] == "image/png"
    shown = np.asarray(Image.open(io.BytesIO(reply.content)).convert("RGB"))
    env = gym.make("phirl_gym/PointLift-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.unwrapped.set_state(read_robomimic(dataset).demo("demo_1").states[5])
    np.testing.assert_array_equal(shown, env.render())
    cached = list((tmp_path / "cache").rglob("5"))
    assert len(cached) == 1 and cached[0].read_bytes() == reply.content
    data = read_robomimic(dataset)
    fresh = FrameRenderer(dataset, data, cache_dir=tmp_path / "cache")
    fresh.close()  # no renderer left to draw: the frame can only come from the disk cache
    assert fresh.frame("demo_1", 5) == reply.content


def test_with_a_run_the_page_gets_its_potential_and_reward_along_the_demo(dataset, tmp_path):
    data = read_robomimic(dataset)
    run = tmp_path / "run"
    run.mkdir()
    net = RewardNet(data.demo_states("demo_0").shape[1], hidden=(8,), obs_keys=data.obs_keys)
    net.save(run / REWARD_FILE)
    (run / CONFIG_FILE).write_text(json.dumps({"reward": "f"}))
    curves = make_client(dataset, tmp_path / "ann.json", run=run).get("/api/demos/demo_0/curves").json()
    states = data.demo_states("demo_0", net.obs_keys)
    np.testing.assert_allclose(curves["potential"], net.potential(states), atol=1e-3)
    steps = net.shaped(states[:-1], states[1:], np.zeros(len(states) - 1, np.float32))
    np.testing.assert_allclose(curves["cumulative_reward"], np.r_[0, np.cumsum(steps)], atol=1e-3)
    assert make_client(dataset, tmp_path / "ann.json").get("/api/demos/demo_0/curves").status_code == 404


def test_a_state_that_does_not_replay_its_observation_is_refused_not_shown(dataset, tmp_path):
    import shutil

    import h5py

    moved = tmp_path / "moved.hdf5"
    shutil.copy(dataset, moved)
    with h5py.File(moved, "r+") as f:
        f["data/demo_0/states"][3, :3] += 0.2  # the gripper elsewhere than the stored observation says
    client = make_client(moved, tmp_path / "ann.json")
    assert client.get("/api/demos/demo_0/frames/2").status_code == 200
    refused = client.get("/api/demos/demo_0/frames/3")
    assert refused.status_code == 400
    assert (
        "moved.hdf5: data/demo_0/states[3]: restoring it does not reproduce its obs"
        in refused.json()["detail"]
    )
