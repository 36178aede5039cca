"""A test grid's pre-registration: run only as committed, and its cells checked against it.

:func:`preregistration` refuses to run a test grid from anything but a clean git checkout in which the
grid file is committed, and records the commits; :func:`refused_cells` names every finished cell whose
config is not the one the grid gives it, or that ran at another commit, so the report leaves it out.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError
from phirl_gym.sweep.grid import FILES_FILE, Cell, Grid

#: A test grid's record of the commits it runs at (:func:`preregistration`).
PREREGISTRATION_FILE = "preregistration.json"
#: Set per machine: the data files' folders (their names, which carry the draw's seed, are compared).
_PATHS = ("dataset", "annotations")


def git(where: Path, *args: str) -> str:
    """The output of ``git -C where args`` (stripped), or ConfigError naming the checkout."""
    try:
        done = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError) as err:
        detail = getattr(err, "stderr", "") or str(err)
        raise ConfigError(
            f"{where}: git {' '.join(args)} failed ({' '.join(detail.split())[:200]})"
        ) from None
    return done.stdout.strip()


def preregistration(grid_file: str | os.PathLike[str] | None, out: Path) -> str:
    """Check that a test grid runs pre-registered; returns the commit its cells run at.

    The grid file must be committed, unchanged, in a checkout with no uncommitted change to a tracked file
    (a ``git worktree`` at the grid's commit, so that code changes made meanwhile cannot reach the test).
    ``<out>/preregistration.json`` records the grid's commit and the checkout's; a later run (a resume)
    must be at the same commit.

    Raises:
        ConfigError: No grid file, not in git, not committed, a dirty checkout, or another commit than
            the one the sweep's first cells ran at.
    """
    if grid_file is None:
        raise ConfigError("phase: a test grid runs from its committed grid file, not from flags")
    path = Path(grid_file).resolve()
    where = path.parent
    git(where, "ls-files", "--error-unmatch", path.name)
    if git(where, "status", "--porcelain", "--untracked-files=no"):
        raise ConfigError(
            f"{grid_file}: the checkout has uncommitted changes; run a test grid from a clean git worktree "
            "at its commit"
        )
    head = git(where, "rev-parse", "HEAD")
    record = {"grid": path.name, "grid_commit": git(where, "log", "-1", "--format=%H", "--", path.name)}
    record["code_commit"] = head
    file = out / PREREGISTRATION_FILE
    if file.exists():
        before = json.loads(file.read_text())
        if before.get("code_commit") != head or before.get("grid_commit") != record["grid_commit"]:
            raise ConfigError(
                f"{file}: the sweep's cells ran at commit {before.get('code_commit')}; this checkout is at "
                f"{head}: continue it from a worktree at that commit, or start another --out"
            )
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(file, json.dumps(record, indent=2))
    return head


def refused_cells(grid: Grid, root: Path, cells: dict[Cell, dict[str, Any]]) -> dict[Cell, str]:
    """The finished cells of a test grid the report must leave out, each with the reason.

    A cell is refused when it ran at another commit than ``preregistration.json`` records, or when its
    stored ``config.json`` is not the config the grid resolves to for it (its data files compared by name).

    Args:
        grid: The test grid.
        root: The sweep's folder.
        cells: Each finished cell's ``cell.json``.
    """
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import resolve

    files = json.loads((root / "data" / FILES_FILE).read_text())
    record_file = root / PREREGISTRATION_FILE
    record = json.loads(record_file.read_text()) if record_file.exists() else {}
    refused, horizons = {}, {}
    for cell, result in cells.items():
        if result.get("commit") is None or result.get("commit") != record.get("code_commit"):
            refused[cell] = (
                f"ran at commit {result.get('commit')}, not the registered {record.get('code_commit')}"
            )
            continue
        stored = RunConfig.from_stored(json.loads((root / cell.path / "config.json").read_text())).resolved()
        given = grid.run_config(cell, stored.data.dataset, stored.data.annotations).resolved()
        if given.episodes.horizon is None:
            if grid.env not in horizons:
                horizons[grid.env] = resolve(given).episodes.horizon
            given = given.replace(horizon=horizons[grid.env])
        diff = stored.differences(given, ignore=_PATHS)
        for name in _PATHS:
            have, want = Path(stored.flat()[name]).name, Path(files[grid.files_key(cell)][name]).name
            if have != want:
                diff[name] = (have, want)
        if diff:
            name, (was, wanted) = next(iter(diff.items()))
            refused[cell] = f"config differs from the grid's: {name} is {was!r}, the grid gives {wanted!r}"
    return refused


__all__ = ["PREREGISTRATION_FILE", "git", "preregistration", "refused_cells"]
