"""The loop learns for real on PointLift, and a killed run resumes to the same result.

These run `phirl train` end to end (slow: minutes); `make test-quick` skips them, CI runs them.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from phirl_gym import RewardNet
from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.evaluate import evaluate_run

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def pointlift_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("pointlift")
    data, ann = root / "ph.hdf5", root / "ph_ann.json"
    collect("pointlift", "ph", data, n_demos=25, seed=0, progress=False)
    annotate(data, ann, fraction=0.1, segments=10, seed=0, progress=False)
    return data, ann


def phirl(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "phirl_gym.cli", *args], capture_output=True, text=True, check=check
    )


def train_args(data, ann, out, method="phirl", timesteps=30000, extra=()):
    return [
        "train",
        "--env",
        "pointlift",
        "--dataset",
        str(data),
        "--annotations",
        str(ann),
        "--method",
        method,
        "--algo",
        "sac",
        "--timesteps",
        str(timesteps),
        "--seed",
        "0",
        "--out",
        str(out),
        *extra,
    ]


def test_phirl_defaults_learn_pointlift_from_25_demos(pointlift_data, tmp_path, record_property):
    data, ann = pointlift_data
    rates, seconds, start = {}, {}, time.perf_counter()
    runs = {  # one per core: the two runs take as long as one
        method: subprocess.Popen(
            [sys.executable, "-m", "phirl_gym.cli", *train_args(data, ann, tmp_path / method, method=method)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for method in ("phirl", "airl")
    }
    for method, run in runs.items():
        _, err = run.communicate()
        assert run.returncode == 0, err
        seconds[method] = time.perf_counter() - start
        rates[method] = evaluate_run(tmp_path / method, episodes=50, seed=0)["success_rate"]
    record_property(  # both figures appear in every `make test` log (tests/conftest.py prints them)
        "summary",
        "PointLift, 25 demos (10% annotated), SAC 30k steps: "
        + ", ".join(f"{m.upper()} success {rates[m]:.2f} ({seconds[m]:.0f} s)" for m in rates),
    )
    # PHIRL's final policy (policy.zip), not the best evaluation during training. AIRL runs beside it for
    # the log: in whole-horizon episodes its curve swings between 0 and 1, so a single seed says little.
    assert rates["phirl"] >= 0.9
    curve = np.genfromtxt(tmp_path / "phirl" / "eval_curve.csv", delimiter=",", names=True)
    last_third = curve["success_rate"][curve["timesteps"] >= 20_000]
    # a run that holds may dip to 0.75 at one evaluation of 20 episodes (docs/experiments/level_reward.md);
    # a collapse may not
    assert last_third.mean() >= 0.9 and last_third.min() >= 0.5, f"PHIRL's policy collapsed: {last_third}"


def test_a_killed_run_resumes_to_the_uninterrupted_result(pointlift_data, tmp_path):
    data, ann = pointlift_data
    extra = ("--checkpoint-every", "2000", "--online-every", "1000")  # the online demos must resume too
    full = subprocess.Popen(  # the uninterrupted run, on the other core meanwhile
        [
            sys.executable,
            "-m",
            "phirl_gym.cli",
            *train_args(data, ann, tmp_path / "full", timesteps=5000, extra=extra),
        ],
        stdout=subprocess.DEVNULL,
    )

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "phirl_gym.cli", *train_args(data, ann, killed, timesteps=5000, extra=extra)]
    )
    pointer = killed / "checkpoint.json"
    deadline = time.time() + 600
    while not pointer.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert pointer.exists(), "no checkpoint appeared"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads(pointer.read_text())["num_timesteps"] < 5000
    assert not (killed / "reward.safetensors").exists()

    refused = phirl(*train_args(data, ann, killed, timesteps=6000, extra=(*extra, "--resume")), check=False)
    assert refused.returncode != 0 and "timesteps" in refused.stderr

    phirl(*train_args(data, ann, killed, timesteps=5000, extra=(*extra, "--resume")))
    assert full.wait() == 0
    a = RewardNet.load(tmp_path / "full" / "reward.safetensors").state_dict()
    b = RewardNet.load(killed / "reward.safetensors").state_dict()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert Path(killed / "policy.zip").exists()
    # every evaluation (0, 1000, ..., 5000), those from before the kill included (wall seconds aside)
    curves = [
        np.genfromtxt(run / "eval_curve.csv", delimiter=",", names=True)
        for run in (killed, tmp_path / "full")
    ]
    columns = ("timesteps", "success_rate", "success_at_end_rate", "env_reward_mean")
    assert curves[0].dtype.names == (*columns, "seconds")
    np.testing.assert_array_equal(curves[0]["timesteps"], [0, 1000, 2000, 3000, 4000, 5000])
    for column in columns:
        np.testing.assert_array_equal(curves[0][column], curves[1][column], err_msg=column)
