"""The data subcommands of ``phirl``: happy paths and bad input, in-process and as a subprocess."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from phirl_gym.cli import main
from phirl_gym.data.annotations import load_annotations
from phirl_gym.data.robomimic import read_robomimic

PHIRL = [sys.executable, "-m", "phirl_gym.cli"]


def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*PHIRL, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def dataset(workdir):
    path = workdir / "pl_mh.hdf5"
    assert (
        main(["collect", "--env", "pointlift", "--preset", "mh", "--n-demos", "30", "--out", str(path)]) == 0
    )
    return path


@pytest.fixture(scope="module")
def annotation_file(workdir, dataset):
    out = workdir / "ann.json"
    args = ["annotate", "--dataset", str(dataset), "--fraction", "0.2", "--segments", "5", "--out", str(out)]
    assert main(args) == 0
    return out


def test_collect_happy_path(dataset, capsys):
    data = read_robomimic(dataset)
    assert len(data) == 30 and "okay_better" in data.masks


def test_collect_subprocess_prints_a_summary(workdir):
    out = workdir / "ph.hdf5"
    result = run(
        "collect",
        "--env",
        "pointlift",
        "--preset",
        "ph",
        "--n-demos",
        "4",
        "--workers",
        "2",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert f"wrote {out}: 4 demos" in result.stdout and "better_1 4/4" in result.stdout
    assert len(read_robomimic(out)) == 4


def test_annotate_happy_path(annotation_file, dataset):
    annotations = load_annotations(annotation_file)
    assert len(annotations) == 6 and annotations.dataset == dataset.name
    assert all(a.n_segments == 5 for a in annotations)


def test_inspect_dataset_and_annotations(dataset, annotation_file, capsys):
    assert main(["inspect", str(dataset)]) == 0
    text = capsys.readouterr().out
    assert "phirl_gym/PointLift-v0" in text and "worse_okay" in text
    assert main(["inspect", str(annotation_file)]) == 0
    assert "annotators: a0, a1, a2" in capsys.readouterr().out


def _drop_obs_key(source: Path, out: Path, key: str, demos: list[str]) -> Path:
    """A copy of ``source`` whose ``demos`` lack the obs key ``key`` (in obs and next_obs)."""
    import shutil

    import h5py

    shutil.copy(source, out)
    with h5py.File(out, "r+") as f:
        for demo in demos:
            for group in ("obs", "next_obs"):
                del f[f"data/{demo}/{group}/{key}"]
    return out


def test_inspect_reports_a_key_the_first_demo_lacks(dataset, workdir, capsys):
    bad = _drop_obs_key(dataset, workdir / "first_lacks.hdf5", "robot0_eef_pos", ["demo_0"])
    assert main(["inspect", str(bad)]) == 0
    text = capsys.readouterr().out
    every = text.split("obs keys in every demo")[1].split("obs keys missing from some demos")[0]
    assert "object" in every and "robot0_eef_pos" not in every
    assert "robot0_eef_pos: 3 (3,) float64; in 29 of 30 demos, missing from demo_0" in text


def test_inspect_reports_keys_later_demos_lack(dataset, workdir, capsys):
    lacking = [f"demo_{i}" for i in (3, 7, 11, 12, 20, 25, 29)]
    bad = _drop_obs_key(dataset, workdir / "later_lack.hdf5", "robot0_gripper_qpos", lacking)
    assert main(["inspect", str(bad)]) == 0
    text = capsys.readouterr().out
    assert "obs keys in every demo (9 values):" in text
    assert (
        "robot0_gripper_qpos: 2 (2,) float64; in 23 of 30 demos, missing from demo_3, demo_7, demo_11, "
        "demo_12, demo_20 and 2 more" in text
    )
    assert main(["inspect", str(dataset)]) == 0
    complete = capsys.readouterr().out
    assert "obs keys (11 values):" in complete and "missing" not in complete


def test_inspect_with_no_common_obs_key_is_one_line(dataset, workdir):
    bad = _drop_obs_key(dataset, workdir / "none_common.hdf5", "object", ["demo_1"])
    for key, demo in (("robot0_eef_pos", "demo_2"), ("robot0_gripper_qpos", "demo_3")):
        _drop_obs_key(bad, workdir / "tmp.hdf5", key, [demo]).replace(bad)
    _one_line_error(run("inspect", str(bad)), "none_common.hdf5", "no observation key is in every demo")


def _one_line_error(result: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def test_missing_dataset_is_one_line(workdir):
    missing = workdir / "missing.hdf5"
    _one_line_error(
        run("annotate", "--dataset", str(missing), "--out", str(workdir / "x.json")), "missing.hdf5"
    )
    _one_line_error(run("inspect", str(missing)), "missing.hdf5")
    assert not (workdir / "x.json").exists()


def test_non_hdf5_dataset_is_one_line(workdir):
    junk = workdir / "junk.hdf5"
    junk.write_text("this is not HDF5\n")
    _one_line_error(
        run("annotate", "--dataset", str(junk), "--out", str(workdir / "x.json")), "junk.hdf5", "HDF5"
    )
    _one_line_error(run("inspect", str(junk)), "junk.hdf5")


def exit_code(args: list[str]) -> int:
    """``main(args)``, with argparse's usage errors (SystemExit) turned into their exit code."""
    try:
        return main(args)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize("fraction", ["0", "1.5", "-0.2", "abc"])
def test_bad_fraction_is_one_line(dataset, workdir, fraction, capsys):
    out = workdir / "bad_fraction.json"
    assert exit_code(["annotate", "--dataset", str(dataset), "--fraction", fraction, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--fraction" in err and "Traceback" not in err
    assert not out.exists()


def test_out_of_range_progress_is_one_line(annotation_file, workdir):
    raw = json.loads(annotation_file.read_text())
    demo = next(iter(raw["demos"]))
    raw["demos"][demo]["segments"][2]["end_progress"] = 130.0
    bad = workdir / "bad_progress.json"
    bad.write_text(json.dumps(raw))
    line = _one_line_error(
        run("inspect", str(bad)), "bad_progress.json", f"{demo}.segments[2].end_progress", "130"
    )
    assert "[0, 100]" in line


def test_bad_collect_options_are_one_line(workdir):
    out = workdir / "never.hdf5"
    base = ["collect", "--env", "pointlift", "--out", str(out)]
    _one_line_error(run(*base, "--preset", "mh", "--n-demos", "3"), "n_demos", "mh")
    _one_line_error(run(*base, "--preset", "ph", "--workers", "0"), "--workers")
    _one_line_error(run(*base, "--preset", "zz"), "--preset")
    _one_line_error(
        run("collect", "--env", "pointlift", "--preset", "ph", "--out", str(workdir)), str(workdir)
    )
    assert not out.exists()


def _wait_for(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return False


@pytest.mark.parametrize("moment", ["simulating", "writing"])
def test_killed_collect_leaves_no_file(workdir, moment):
    out = workdir / f"killed_{moment}.hdf5"
    proc = subprocess.Popen(
        [*PHIRL, "collect", "--env", "pointlift", "--preset", "mh", "--n-demos", "1500", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    tmp = out.with_name(f".{out.name}.tmp-{proc.pid}")
    try:
        if moment == "simulating":
            time.sleep(2.0)
            assert proc.poll() is None, "collection finished before it could be interrupted"
            assert not tmp.exists()
        else:
            assert _wait_for(tmp.exists, timeout=120), "the temporary file never appeared"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()
    for stale in Path(workdir).glob(f".{out.name}.tmp-*"):
        stale.unlink()  # a SIGKILLed writer cannot clean its temporary file; the target is what matters
