"""The committed results: the benchmark's grids still describe their cells, and the probes stay small.

A grid sets only what it varies, so a change of the defaults changes what it would run. For every stored
cell of a benchmark grid (``results/benchmark/<env>/<phase>/grid.toml``), the grid resolved today must
give the config the cell ran with (its ``config.json``).

Every other folder of ``results/`` is a probe (docs/probes.md): it keeps its grid, its report and its
numbers (``cells.csv``, ``curves.csv``), not per-cell files, plots or weights; those are in git history.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from phirl_gym.settings import RunConfig
from phirl_gym.sweep.grid import load_grid
from phirl_gym.train import resolve

RESULTS = Path(__file__).resolve().parent.parent / "results"
BENCHMARK = RESULTS / "benchmark"
BENCHMARK_GRIDS = sorted(BENCHMARK.glob("*/*/grid.toml"))
#: Set per machine: the data files.
NOT_COMPARED = {"dataset", "annotations"}

PROBES = sorted(p for p in RESULTS.iterdir() if p.is_dir() and p.name != "benchmark")
PROBE_GRIDS = sorted(g.parent for probe in PROBES for g in probe.rglob("grid.toml"))
#: Probe grids without a report of their own: the Lift probes, described by ``lift_probes/README.md``,
#: and a PointLift probe whose last seeds were stopped before a report (docs/experiments/whole_horizon.md).
NO_REPORT = {f"lift_probes/l{i}" for i in range(1, 19)} | {"pointlift_probes/clip03"}
#: Probe grids committed before they run (docs/experiments/finetune.md, lift_alignment.md): a grid file
#: and nothing else yet.
NOT_RUN = {"finetune/sparse_probe", "lift_alignment/kappa"}
#: Probe folders of task-blind controls, run by experiments/constant_reward.py, not a sweep: summaries only.
SUMMARIES_ONLY = {"pointlift_control"}
#: What a probe keeps: grids, reports, summaries and the two tables.
KEPT_SUFFIXES = {".toml", ".md", ".json", ".csv"}
#: The files a cell of a sweep writes; none of them stays in a probe.
PER_CELL = {
    "config.json",
    "eval.json",
    "eval_clone.json",
    "cell.json",
    "eval_curve.csv",
    "metrics.csv",
    "bc_demos.json",
    "alignment.json",
}
#: Never committed (.gitignore): a sweep's data and unfinished cells' checkpoints.
IGNORED_DIRS = {"data"}
#: A benchmark cell keeps its logs, reward net and (test cells) its actor, so that its evaluation can be
#: replayed: a Lift cell holds about 380 KB, 300 KB of it the actor's float32 weights. Stored at lower
#: precision they would no longer replay the cell's evaluation, so the budget is per cell: results grow
#: with the number of cells a test needs, and each cell stays small.
CELL_MAX_BYTES = 512 * 1024
#: Everything else in results/: grids, reports, tables and the probes' summaries.
OTHER_MAX_BYTES = 20 * 1024 * 1024


def _name(folder: Path) -> str:
    return folder.relative_to(RESULTS).as_posix()


def test_the_benchmark_has_grids():
    assert BENCHMARK_GRIDS, f"no grid under {BENCHMARK}"


@pytest.mark.parametrize("path", BENCHMARK_GRIDS, ids=lambda p: _name(p.parent))
def test_each_benchmark_grid_resolves_to_the_configs_its_cells_ran_with(path):
    grid = load_grid(path)
    for cell in grid.cells():
        stored_path = path.parent / cell.path / "config.json"
        if not stored_path.exists():
            continue
        stored = resolve(RunConfig.from_stored(json.loads(stored_path.read_text())))
        fresh = resolve(grid.run_config(cell, stored.data.dataset, stored.data.annotations))
        diff = stored.differences(fresh, ignore=NOT_COMPARED)
        assert not diff, f"{_name(path.parent)}/{cell.path}: {diff}"


def test_every_stored_benchmark_cell_is_a_cell_of_its_grid():
    for path in BENCHMARK_GRIDS:
        cells = {cell.path for cell in load_grid(path).cells()}
        for config in path.parent.rglob("config.json"):
            cell = config.parent.relative_to(path.parent).as_posix()
            if cell.split("/")[0] in IGNORED_DIRS:
                continue
            assert cell in cells, f"{_name(path.parent)}/{cell} is not a cell of its grid"


def test_the_probes_are_there():
    assert len(PROBES) >= 25, [p.name for p in PROBES]
    assert len(PROBE_GRIDS) >= 70, len(PROBE_GRIDS)


@pytest.mark.parametrize("probe", PROBES, ids=lambda p: p.name)
def test_each_probe_folder_is_a_grid_or_holds_grids(probe):
    if probe.name in SUMMARIES_ONLY:
        files = [p for p in probe.rglob("*") if p.is_file()]
        assert files and all(p.suffix == ".json" for p in files), _name(probe)
        return
    inside = [g for g in PROBE_GRIDS if g == probe or probe in g.parents]
    assert inside, f"{_name(probe)} holds no grid"


@pytest.mark.parametrize("grid", PROBE_GRIDS, ids=_name)
def test_each_probe_grid_keeps_its_report_and_its_numbers(grid):
    name = _name(grid)
    if name in NOT_RUN:
        assert [p.name for p in grid.iterdir()] == ["grid.toml"], f"{name} has run: drop it from NOT_RUN"
        return
    if name in NO_REPORT:
        assert not (grid / "report.md").exists(), f"{name} has a report now: drop it from NO_REPORT"
    else:
        assert (grid / "report.md").is_file(), f"{name}: no report.md"
        report = (grid / "report.md").read_text()
        assert ".png)" not in report, f"{name}/report.md shows a plot that left the tree"
    for table in ("cells.csv", "curves.csv"):
        with (grid / table).open(newline="") as f:
            rows = list(csv.reader(f))
        assert rows and rows[0][0] == "cell", f"{name}/{table}: no header starting with 'cell'"
        assert len(rows) > 1, f"{name}/{table}: no rows"
    for sub in grid.iterdir():  # cells are rows of cells.csv, not folders
        if sub.is_dir():
            assert (sub / "grid.toml").exists(), f"{name}/{sub.name}: a folder that is not a grid"


@pytest.mark.parametrize("probe", PROBES, ids=lambda p: p.name)
def test_probes_keep_no_weights_plots_or_per_cell_files(probe):
    for path in probe.rglob("*"):
        if not path.is_file():
            continue
        name = _name(path)
        assert path.suffix in KEPT_SUFFIXES, f"{name}: a probe keeps no {path.suffix} files"
        assert path.name not in PER_CELL, f"{name}: a per-cell file (cells.csv, curves.csv hold the numbers)"


def _committed_files() -> list[Path]:
    """The files of results/ that are committed: a sweep's data and checkpoints aside."""
    files = []
    for path in RESULTS.rglob("*"):
        rel = path.relative_to(RESULTS).parts
        if rel[0] == "benchmark" and (
            any(part in IGNORED_DIRS for part in rel[:-1])
            or any(part.startswith("checkpoint") for part in rel)
        ):
            continue
        if path.is_file():
            files.append(path)
    return files


def _cell_of(path: Path) -> Path | None:
    """The benchmark cell folder ``path`` is in (the folder holding its ``cell.json``), if any."""
    if BENCHMARK not in path.parents:
        return None
    for folder in path.parents:
        if folder == BENCHMARK:
            return None
        if (folder / "cell.json").exists():
            return folder
    return None


def _sizes() -> tuple[dict[Path, int], int]:
    cells: dict[Path, int] = {}
    other = 0
    for path in _committed_files():
        cell = _cell_of(path)
        if cell is None:
            other += path.stat().st_size
        else:
            cells[cell] = cells.get(cell, 0) + path.stat().st_size
    return cells, other


def test_each_benchmark_cell_stays_small():
    cells, _ = _sizes()
    for cell, size in cells.items():
        assert size < CELL_MAX_BYTES, f"{_name(cell)} holds {size / 2**10:.0f} KB, over {CELL_MAX_BYTES} B"


def test_results_outside_the_cells_stay_small():
    _, other = _sizes()
    assert other < OTHER_MAX_BYTES, (
        f"results/ holds {other / 2**20:.1f} MB outside the benchmark cells (data/ aside), "
        f"over {OTHER_MAX_BYTES} bytes"
    )


DRAFTS = sorted(BENCHMARK.glob("*/test/grid.draft.toml"))


def _write_test_grid() -> object:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "write_test_grid", RESULTS.parent / "experiments" / "write_test_grid.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("draft", DRAFTS, ids=lambda p: _name(p.parent))
def test_each_test_grid_draft_is_a_valid_test_grid_once_its_winners_are_written(draft, tmp_path):
    """A draft fixed before its tune finished becomes a grid ``phirl sweep`` accepts, whatever wins."""
    import tomllib

    writer = _write_test_grid()
    for grid in BENCHMARK.glob("*/*/grid.toml"):  # the tuning grids, where the draft's paths expect them
        (tmp_path / grid.relative_to(BENCHMARK)).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / grid.relative_to(BENCHMARK)).write_text(grid.read_text())
    out = tmp_path / draft.relative_to(BENCHMARK).parent / "grid.toml"
    out.parent.mkdir(parents=True, exist_ok=True)
    tune = (out.parent / tomllib.loads(draft.read_text())["tune"]).resolve()
    search = tomllib.loads(tune.read_text())["search"]
    winners = {  # the last configuration of each method wins, say
        f"{dataset}/{method}": {"winner": name, "winner_fields": configs[name]}
        for dataset in tomllib.loads(tune.read_text())["datasets"]
        for method, configs in search.items()
        for name in [list(configs)[-1]]
    }
    (tune.parent / "report.json").write_text(json.dumps({"tuning": winners}))
    out.write_text(writer.fill(draft.read_text(), winners))  # type: ignore[attr-defined]
    grid = load_grid(out)
    rows = [line.split()[1] for line in draft.read_text().splitlines() if line.startswith("#@ ")]
    assert rows and set(rows) <= set(grid.variants)
    assert all(grid.variants[row]["winner"] in winners for row in rows)


README = RESULTS.parent / "README.md"


def _readme_rows() -> dict[str, list[str]]:
    """The README's headline table: each row's cells, keyed by the test row it names (`` `bc_ranked` ``)."""
    rows = {}
    for line in README.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[1].startswith("`") and cells[1].endswith("`"):
            rows[cells[1].strip("`")] = cells[2:]
    return rows


def test_the_readme_headline_table_is_the_lift_mh_test_report():
    """Every figure of the README's table is the committed test report's, rounded as shown."""
    groups = json.loads((BENCHMARK / "lift_mh/test/report.json").read_text())["groups"]
    rows = _readme_rows()
    assert sorted(rows) == sorted(key.split("/")[1] for key in groups)  # every row, none twice
    for key, group in groups.items():
        ci = group["ci95"]
        fig = [("success_at_end", ".2f"), ("final_success", ".2f"), ("env_reward", ".0f")]
        want = [f"{group[f]:{spec}} [{ci[f][0]:{spec}}, {ci[f][1]:{spec}}]" for f, spec in fig]
        want[0] = "**{}** {}".format(*want[0].split(" ", 1))
        assert rows[key.split("/")[1]] == want, key
