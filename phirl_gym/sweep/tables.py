"""A sweep's numbers as two tables, and a probe's folder compacted to them.

:func:`write_tables` writes, beside the report, ``cells.csv`` (one row per finished cell: the scalar
fields of its final evaluation, its ``seconds`` and ``note``, its clone's evaluation as ``clone_*`` and
its held-out alignment as ``alignment_*``) and ``curves.csv`` (every cell's ``eval_curve.csv``, one row
per evaluation, the cell first). :func:`compact` then keeps only those, the grid and the report: a probe
is committed that way (docs/probes.md), its per-cell files and plots staying in git history only.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path
from typing import Any

from phirl_gym.data import write_atomic
from phirl_gym.errors import ConfigError
from phirl_gym.sweep.grid import Grid
from phirl_gym.sweep.runner import CELL_FILE

CELLS_FILE, CURVES_FILE = "cells.csv", "curves.csv"


def _flat(prefix: str, values: dict[str, Any]) -> dict[str, Any]:
    """The scalar fields of ``values`` (nested dicts joined by ``_``), each name after ``prefix``."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flat(f"{prefix}{key}_", value))
        elif not isinstance(value, list):
            out[prefix + key] = value
    return out


def _csv(rows: list[dict[str, Any]]) -> str:
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _cell_row(path: str, run: Path) -> dict[str, Any]:
    cell = json.loads((run / CELL_FILE).read_text())
    evaluation = run / "eval.json"
    final = json.loads(evaluation.read_text()) if evaluation.exists() else cell["final"]
    row = {"cell": path, **_flat("", final)}
    row.update({k: cell[k] for k in ("seconds", "note") if k in cell})
    row.update(_flat("clone_", cell.get("clone") or {}))
    row.update(_flat("alignment_", cell.get("alignment") or {}))
    return row


def _curve_rows(path: str, run: Path) -> list[dict[str, Any]]:
    curve = run / "eval_curve.csv"
    if not curve.exists():
        return []
    with open(curve, newline="") as f:
        return [{"cell": path, **row} for row in csv.DictReader(f)]


def write_tables(grid: Grid, out: str | Path) -> list[str]:
    """Write ``cells.csv`` and ``curves.csv`` of the grid's finished cells into ``out``; their names."""
    root = Path(out)
    finished = [(c.path, root / c.path) for c in grid.cells() if (root / c.path / CELL_FILE).exists()]
    cells = [_cell_row(path, run) for path, run in finished]
    curves = [row for path, run in finished for row in _curve_rows(path, run)]
    if not cells:
        return []
    write_atomic(root / CELLS_FILE, _csv(cells))
    written = [CELLS_FILE]
    if curves:
        write_atomic(root / CURVES_FILE, _csv(curves))
        written.append(CURVES_FILE)
    return written


def check_compactable(grid: Grid, out: str | Path, finished: bool = True) -> None:
    """Refuse to compact a test grid's folder (its cells are its record) or (``finished``) an unfinished one.

    Raises:
        ConfigError: Either, in one line.
    """
    if grid.phase == "test":
        raise ConfigError("--compact: a test grid keeps every cell's files (its report checks them)")
    if not finished:
        return
    missing = [c.path for c in grid.cells() if not (Path(out) / c.path / CELL_FILE).exists()]
    if missing:
        raise ConfigError(f"--compact: {len(missing)} cells have not finished (first: {missing[0]})")


def compact(grid: Grid, out: str | Path) -> list[Path]:
    """Delete a finished probe sweep's cell folders, its data and its plots; the removed paths.

    Call it after :func:`write_tables` and a report written without plots.

    Raises:
        ConfigError: What :func:`check_compactable` refuses, or no ``cells.csv`` yet.
    """
    root = Path(out)
    check_compactable(grid, root)
    if not (root / CELLS_FILE).exists():
        raise ConfigError(f"--compact: {root / CELLS_FILE} is missing; write the tables first")
    removed = [root / name for name in grid.datasets if (root / name).is_dir()]
    removed += [root / "data"] if (root / "data").is_dir() else []
    for folder in removed:
        shutil.rmtree(folder)
    for plot in sorted(root.glob("*.png")):
        plot.unlink()
        removed.append(plot)
    return removed


__all__ = ["CELLS_FILE", "CURVES_FILE", "check_compactable", "compact", "write_tables"]
