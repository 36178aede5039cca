"""The grids of the published results still describe the runs they hold.

A grid sets only what it varies, so a change of the defaults changes what it would run. The grids the
README and docs/experiments.md quote pin what later defaults changed; this checks, for every stored cell,
that its grid resolved today gives the config the cell ran with (its ``config.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from phirl_gym.settings import RunConfig
from phirl_gym.sweep.grid import load_grid
from phirl_gym.train import resolve

RESULTS = Path(__file__).resolve().parent.parent / "results"
#: Grids whose every cell ran from the grid as it stands; ``pointlift_decay``'s AIRL cells were copied
#: from ``pointlift_fast`` (AIRL runs no shaping step; docs/experiments.md, section 26), so only its PHIRL
#: cells are its own.
GRIDS = {
    "pointlift_fast": ("phirl", "airl"),
    "pointlift_decay": ("phirl",),
    "pointlift_kappa": ("phirl", "airl"),
    "pointlift_kappa30": ("phirl", "airl"),
    "pointlift_clip": ("phirl", "airl"),
    "pointlift_clip_ph": ("phirl", "airl"),
    "pointlift_online": ("phirl", "airl"),
    "pointlift_online6000": ("phirl", "airl"),
    "pointlift_online_decay": ("phirl", "airl"),
    "pointlift_whole": ("phirl", "airl"),
    "pointlift_whole_mh10": ("phirl", "airl"),
    "pointlift_top": ("phirl", "airl"),
    "pointlift_top_mh10": ("phirl", "airl"),
    "lift": ("phirl", "airl", "bc", "dense"),
    "lift_whole": ("phirl", "airl"),
    "lift_bc_ranked": ("bc",),
    "lift_hold": ("phirl", "airl"),
}
#: Set per machine: the data files.
NOT_COMPARED = {"dataset", "annotations"}


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_each_published_grid_resolves_to_the_configs_its_cells_ran_with(name):
    grid = load_grid(RESULTS / name / "grid.toml")
    checked = 0
    for cell in grid.cells():
        path = RESULTS / name / cell.path / "config.json"
        if cell.method not in GRIDS[name] or not path.exists():
            continue
        stored = resolve(RunConfig.from_stored(json.loads(path.read_text())))
        fresh = resolve(grid.run_config(cell, stored.dataset, stored.annotations))
        diff = stored.differences(fresh, ignore=NOT_COMPARED)
        assert not diff, f"{name}/{cell.path}: {diff}"
        checked += 1
    assert checked >= 5, f"{name}: only {checked} stored cells"
