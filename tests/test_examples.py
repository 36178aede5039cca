"""Every example runs as a newcomer would run it, with a tiny budget."""

import os
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(scratch: Path, name: str, *args: str) -> str:
    """Runs an example with ``scratch`` as its temp dir, where it keeps the files it makes."""
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "TMPDIR": str(scratch)},
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_wrap_lift_with_a_saved_reward(tmp_path):
    out = run_example(tmp_path, "wrap_lift_with_saved_reward.py", "--steps", "5")
    assert "learned reward" in out and "env reward" in out
    assert (tmp_path / "phirl_example_reward.safetensors").exists()


def test_train_ppo_with_the_callback(tmp_path):
    out = run_example(tmp_path, "train_ppo_with_callback.py", "--timesteps", "600")
    assert "1 PHIRL rounds" in out
    assert (tmp_path / "phirl_example_ppo_reward.safetensors").exists()


def test_train_sac_with_the_relabelling_buffer(tmp_path):
    out = run_example(tmp_path, "train_sac_relabeling_buffer.py", "--timesteps", "700")
    assert "sampled rewards equal the current net's: True" in out


def test_load_robomimic_and_the_authors_annotations(tmp_path):
    out = run_example(tmp_path, "load_robomimic_and_authors_annotations.py")
    assert "1 annotated" in out and "shaping losses" in out
