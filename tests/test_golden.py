"""Golden runs: short fixed-seed runs must reproduce, value for value, the curves committed in tests/golden.

They pin a run's behaviour across refactors: the same config gives the same run. ``PHIRL_WRITE_GOLDEN=1``
rewrites the files (only when a change of behaviour is intended, and said so in its commit).

The same run differs in its last bits between kinds of CPU (their BLAS and SIMD kernels sum in other
orders), and RL amplifies that, so a kind whose runs differ keeps its own files:
``tests/golden/NAME@VENDOR-ISA`` (``vendor_id`` of ``/proc/cpuinfo`` and torch's CPU capability, e.g.
``AuthenticAMD-AVX512``) is read where it exists, ``tests/golden/NAME`` elsewhere.
``PHIRL_WRITE_GOLDEN=cpu`` writes this kind's own files.
"""

from __future__ import annotations

import csv
import functools
import os
import platform
from pathlib import Path
from typing import Any

import pytest
import torch

from phirl_gym.data.annotate import annotate
from phirl_gym.data.collect import collect
from phirl_gym.settings import RunConfig
from phirl_gym.train import train

GOLDEN = Path(__file__).parent / "golden"
#: Columns that measure the machine, not the run.
_TIMING = {"seconds"}
#: Each golden run: its env, the dataset drawn for it, and the run's fields.
RUNS: dict[str, dict[str, Any]] = {
    "pointlift_phirl": {
        "env": "pointlift",
        "data": ("mh", 12, 0.25),
        "fields": {"method": "phirl", "timesteps": 1500, "eval_every": 500, "eval_episodes": 4},
    },
    "pointlift_airl": {
        "env": "pointlift",
        "data": ("mh", 12, 0.25),
        "fields": {"method": "airl", "timesteps": 1000, "eval_every": 500, "eval_episodes": 4},
    },
    # Lift's defaults (the ranked clone, its BC term, demos in half of every batch, two envs in their own
    # processes with overlapped updates) on a short horizon
    "lift_phirl": {
        "env": "lift",
        "data": ("mh", 6, 0.5),
        "fields": {
            "method": "phirl",
            "timesteps": 1400,
            "horizon": 100,
            "bc_steps": 200,
            "eval_every": 700,
            "eval_episodes": 1,
            "update_every": 200,
            "algo_kwargs": {"learning_starts": 800},
        },
    },
}
for _method in ("dense", "gail"):
    RUNS[f"lift_{_method}"] = {
        **RUNS["lift_phirl"],
        "fields": {**RUNS["lift_phirl"]["fields"], "method": _method},
    }
#: The curves a golden run is compared on.
CURVES = ("eval_curve.csv", "metrics.csv")


@functools.cache
def _cpu() -> str:
    """This CPU's kind: its vendor (else the machine's architecture) and torch's SIMD capability."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    ids = [line.split(":", 1)[1].strip() for line in lines if line.startswith("vendor_id")]
    return f"{ids[0] if ids else platform.machine()}-{torch.backends.cpu.get_cpu_capability()}"


def _golden(name: str) -> Path:
    """The committed curves of a golden run for this CPU: its kind's own if it has them."""
    own = GOLDEN / f"{name}@{_cpu()}"
    return own if own.is_dir() or os.environ.get("PHIRL_WRITE_GOLDEN") == "cpu" else GOLDEN / name


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k not in _TIMING} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[Any, ...], tuple[Path, Path]]:
    """Each golden run's dataset and annotations, drawn once per (env, preset, demos, fraction)."""
    out = {}
    for spec in RUNS.values():
        key = (spec["env"], *spec["data"])
        if key not in out:
            env, preset, n_demos, fraction = key
            folder = tmp_path_factory.mktemp(f"{env}_{preset}")
            data, ann = folder / "d.hdf5", folder / "a.json"
            collect(env, preset, data, n_demos=n_demos, seed=0, progress=False)
            annotate(data, ann, fraction=fraction, seed=0, progress=False)
            out[key] = (data, ann)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RUNS))
def test_a_golden_run_reproduces_its_committed_curves(name, datasets, tmp_path):
    spec = RUNS[name]
    data, ann = datasets[(spec["env"], *spec["data"])]
    config = RunConfig.of(env=spec["env"], dataset=str(data), annotations=str(ann), seed=0, **spec["fields"])
    run = train(config, tmp_path / "run", progress=False)
    golden = _golden(name)
    if os.environ.get("PHIRL_WRITE_GOLDEN") in ("1", "cpu"):
        golden.mkdir(parents=True, exist_ok=True)
        for file in CURVES:
            if (run / file).exists():
                (golden / file).write_text((run / file).read_text())
    written = [file for file in CURVES if (run / file).exists()]
    assert written == [file for file in CURVES if (golden / file).exists()], name
    for file in written:
        assert _rows(run / file) == _rows(golden / file), f"{name}/{file} differs from {golden}"
