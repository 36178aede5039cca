"""Shared test setup."""

import os
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True, scope="session")
def _sb3_logdir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Keeps SB3 from making a ``/tmp/SB3-<time>`` folder for every model that learns without a logger."""
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3"))
    yield
    if previous is None:
        del os.environ["SB3_LOGDIR"]
    else:
        os.environ["SB3_LOGDIR"] = previous


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 12-demo PointLift mh dataset and its annotations (a quarter of the demos): read, never changed."""
    from phirl_gym.data.annotate import annotate
    from phirl_gym.data.collect import collect

    root = tmp_path_factory.mktemp("tiny")
    data, ann = root / "d.hdf5", root / "a.json"
    collect("pointlift", "mh", data, n_demos=12, seed=0, progress=False)
    annotate(data, ann, fraction=0.25, seed=0, progress=False)
    return data, ann


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Print every ``summary`` a test recorded (``record_property``), also from pytest-xdist's workers."""
    for report in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get("failed", []):
        for name, value in getattr(report, "user_properties", []):
            if name == "summary":
                terminalreporter.write_line(str(value))
