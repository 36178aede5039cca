"""The grid of a sweep, from a TOML or JSON file (and flags), checked field by field.

A grid file::

    env = "pointlift"            # every cell's env
    timesteps = 30000            # env steps per run
    episodes = 50                # final-policy evaluation episodes
    seeds = [0, 1, 2, 3, 4]      # training seeds (each cell: one seed)
    methods = ["phirl", "airl"]

    [datasets.ph]                # a preset collected by the scripted operators ...
    preset = "ph"
    n_demos = 25
    data_seed = 0
    fraction = 0.1               # share of demos annotated
    heldout_demos = 30           # held-out set (another data seed, every demo annotated) for alignment
    heldout_preset = "mh"        # optional: the held-out set's preset, if not the dataset's own

    [datasets.mine]              # ... or files
    dataset = "data/lift_mh.hdf5"
    annotations = "data/lift_mh_ann.json"

    [config]                     # RunConfig fields for every cell
    trainer = { n_disc = 8 }

    [variants.no_log_pi]         # named RunConfig overrides: each is a column of cells
    disc_log_pi = "none"
    methods = ["phirl"]          # optional: only these methods for this variant

Cells are datasets x variants x methods x seeds; without ``[variants]`` there is one unnamed variant.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phirl_gym._typecheck import check_types
from phirl_gym.data.collect import PRESETS
from phirl_gym.errors import ConfigError
from phirl_gym.settings import RunConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Fields of a cell's run that the grid owns (a [config] or variant setting them is refused).
_GRID_OWNED = ("env", "dataset", "annotations", "method", "seed", "timesteps")


@dataclass
class DatasetSpec:
    """One dataset of a sweep: a preset to collect, or existing files."""

    preset: str | None = None
    """``ph``, ``mh`` or ``lq`` (collected with the scripted operators), or None for files."""
    n_demos: int | None = None
    """Demos of the preset (default: the preset's)."""
    data_seed: int = 0
    """Seed of the collection and of the annotation."""
    fraction: float = 0.1
    """Share of demos annotated with simulated annotators."""
    heldout_demos: int = 0
    """Demos of a held-out set (same preset, data seed + 1000, all annotated) for ``phirl alignment``; 0:
    none."""
    heldout_preset: str | None = None
    """The held-out set's preset, if not the dataset's own: e.g. ``mh`` for a PH dataset, so that every
    reward is ranked on the same MH-like set of successes and failures. Datasets that name the same
    held-out preset, size and data seed share its files."""
    dataset: str | None = None
    """An existing robomimic file (instead of a preset)."""
    annotations: str | None = None
    """Its annotations."""
    heldout_dataset: str | None = None
    """An existing held-out file for alignment (with ``heldout_annotations``)."""
    heldout_annotations: str | None = None
    """Its annotations."""


@dataclass
class Grid:
    """A sweep: datasets, methods, variants, seeds and the settings every cell shares."""

    datasets: dict[str, DatasetSpec]
    env: str = "pointlift"
    timesteps: int = 30_000
    episodes: int = 50
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    methods: list[str] = field(default_factory=lambda: ["phirl", "airl"])
    config: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)

    def cells(self) -> list[Cell]:
        """Every cell, datasets outermost, seeds innermost."""
        variants = self.variants or {"": {}}
        return [
            Cell(data, variant, method, seed)
            for data in self.datasets
            for variant, fields in variants.items()
            for method in fields.get("methods", self.methods)
            for seed in self.seeds
        ]

    def run_config(self, cell: Cell, dataset: str, annotations: str) -> RunConfig:
        """The RunConfig of a cell."""
        variant = {k: v for k, v in (self.variants or {"": {}})[cell.variant].items() if k != "methods"}
        fields = {**self.config, **variant}
        fields.update(env=self.env, dataset=dataset, annotations=annotations, method=cell.method)
        return RunConfig.from_dict({**fields, "seed": cell.seed, "timesteps": self.timesteps})


@dataclass(frozen=True)
class Cell:
    """One run of a sweep."""

    dataset: str
    variant: str
    method: str
    seed: int

    @property
    def group(self) -> str:
        """Every seed of one dataset, variant and method: ``ph/phirl``, or ``ph/VARIANT/phirl``."""
        return "/".join(p for p in (self.dataset, self.variant, self.method) if p)

    @property
    def path(self) -> str:
        """Run directory relative to the sweep's folder."""
        return f"{self.group}/seed{self.seed}"


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the grid file ({err.strerror or err})") from None
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except ValueError as err:  # JSONDecodeError and TOMLDecodeError
        raise ConfigError(
            f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'} ({err})"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must hold an object of grid fields")
    return data


def grid_from_dict(data: Mapping[str, Any], source: str = "grid") -> Grid:
    """Build and check a grid; errors name ``source`` and the field.

    Raises:
        ConfigError: An unknown or mistyped field, an empty list, a dataset that is neither a preset nor
            files, or a [config]/variant field that the grid itself owns or RunConfig does not have.
    """
    try:
        raw = dict(data)
        raw_sets = raw.pop("datasets", None)
        if not isinstance(raw_sets, dict) or not raw_sets:
            raise ConfigError("datasets: at least one [datasets.NAME] table is required")
        check_types(Grid, {**raw, "datasets": {}})
        datasets = {name: _dataset(name, spec) for name, spec in raw_sets.items()}
        grid = Grid(datasets=datasets, **raw)
        _check(grid)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    return grid


def _dataset(name: str, spec: Any) -> DatasetSpec:
    if not isinstance(spec, dict):
        raise ConfigError(f"datasets.{name}: must be a table")
    check_types(DatasetSpec, spec, prefix=f"datasets.{name}.")
    out = DatasetSpec(**spec)
    if (out.preset is None) == (out.dataset is None):
        raise ConfigError(f"datasets.{name}: give either preset or dataset (with annotations)")
    for key in ("preset", "heldout_preset"):
        value = getattr(out, key)
        if value is not None and value not in PRESETS:
            raise ConfigError(f"datasets.{name}.{key}: must be ph, mh or lq, got {value!r}")
    if out.heldout_preset is not None and (out.preset is None or not out.heldout_demos):
        raise ConfigError(f"datasets.{name}.heldout_preset: needs a preset dataset and heldout_demos")
    if not 0.0 < out.fraction <= 1.0:
        raise ConfigError(f"datasets.{name}.fraction: must lie in (0, 1], got {out.fraction}")
    return out


def _check(grid: Grid) -> None:
    for name in ("seeds", "methods"):
        if not getattr(grid, name):
            raise ConfigError(f"{name}: must not be empty")
    if grid.timesteps < 1 or grid.episodes < 1:
        raise ConfigError("timesteps and episodes must be >= 1")
    variants = [
        (f"variants.{k}", {f: x for f, x in v.items() if f != "methods"}) for k, v in grid.variants.items()
    ]
    for name, fields in grid.variants.items():
        methods = fields.get("methods", grid.methods)
        if not isinstance(methods, list) or not methods or not set(methods) <= {"phirl", "airl"}:
            raise ConfigError(f"variants.{name}.methods: a non-empty list of phirl and airl, got {methods!r}")
    for where, fields in [("config", grid.config), *variants]:
        owned = sorted(set(fields) & set(_GRID_OWNED))
        if owned:
            raise ConfigError(f"{where}.{owned[0]}: set by the grid itself (use the grid's own field)")
        check_types(RunConfig, fields, prefix=f"{where}.")
    probe = grid.cells()[0]
    grid.run_config(probe, "d.hdf5", "a.json").validate()  # choices and ranges, by field name


def load_grid(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Grid:
    """A grid file with ``overrides`` (e.g. from flags) on top."""
    data = _read(Path(path))
    return grid_from_dict({**data, **(overrides or {})}, source=str(path))


__all__ = ["Cell", "DatasetSpec", "Grid", "grid_from_dict", "load_grid"]
