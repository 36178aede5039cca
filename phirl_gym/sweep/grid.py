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

A variant's (or search configuration's) table replaces ``[config]``'s table of that name whole (a
``trainer`` there is the whole trainer table over the preset's); the run then merges it into the preset's
table, key by key.

Cells are datasets x variants x methods x seeds; without ``[variants]`` there is one unnamed variant.

**Tune, then test.** A grid with ``phase = "tune"`` chooses each method's settings on validation seeds:
every method gets the same number of configurations, written in the grid before it runs, and the grid
states how the winner is chosen::

    phase = "tune"
    seeds = [100, 101, 102]      # validation seeds
    eval_seed = 7100             # the final evaluations' start states
    select = ["success_at_end", "env_reward"]   # winner: the highest mean of the first, ties by the next

    [datasets.mh]
    preset = "mh"
    per_seed = true              # each seed its own data and annotation draw: data seed data_seed + seed
    heldout_demos = 40
    heldout_seed = 5100          # the held-out set's own draw

    [search.phirl.standard]      # one configuration of one method: cells mh/standard/phirl/seed<k>
    reward = "f"

A grid with ``phase = "test"`` runs the winners on test seeds. It names its tuning grid (``tune``), whose
seeds, data draws, held-out set and evaluation starts it must not share; ``phirl sweep`` runs it only
from a clean git checkout in which the grid file is committed, records that commit, and the report
refuses every cell whose config is not the grid's or that ran at another commit. A test variant that
repeats a tuning winner says so, and writes the winner's fields out; the grid is refused unless they are
the winner's in the tuning grid's ``report.json``::

    [variants.airl_tuned]
    methods = ["airl"]
    winner = "mh/airl"           # the tuning report's winner of dataset mh, method airl
    reward = "f_neg"             # ... every field of its configuration, with its value
    terminate_on_success = true

Its report compares every PHIRL group with every other group of its dataset; ``contrasts`` adds the
pairs of other variants the test states in advance (``contrasts = [["bc_ranked", "bc_shortest"]]``).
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
from phirl_gym.settings import RunConfig, choices

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Fields of a cell's run that the grid owns (a [config] or variant setting them is refused).
_GRID_OWNED = ("env", "dataset", "annotations", "method", "seed", "timesteps")
#: Keys of a ``[variants.NAME]`` table that are not RunConfig fields: the methods it runs, and (in a test
#: grid) the tuning winner whose configuration it repeats (:func:`check_winners`).
_VARIANT_KEYS = ("methods", "winner")
_MISSING = object()
#: Under a sweep's ``<out>/data``: every dataset's files, by :meth:`Grid.files_key`.
FILES_FILE = "files.json"
#: Data seed offset of a held-out set whose seed the grid does not give.
HELDOUT_SEED_OFFSET = 1000
#: A grid's phases: a probe (no phase), the tuning of each method's settings, the pre-registered test.
PHASES = ("", "tune", "test")
#: Per-seed figures a tuning grid can choose its winners by (``select``), higher is better.
SELECT_METRICS = ("success_at_end", "final_success", "env_reward")


@dataclass
class DatasetSpec:
    """One dataset of a sweep: a preset to collect, or existing files."""

    preset: str | None = None
    """``ph``, ``mh`` or ``lq`` (collected with the scripted operators), or None for files."""
    n_demos: int | None = None
    """Demos of the preset (default: the preset's)."""
    data_seed: int = 0
    """Seed of the collection and of the annotation (with ``per_seed``: added to each training seed)."""
    per_seed: bool = False
    """Each training seed gets its own draw of the data and of its annotation, data seed ``data_seed +
    seed``, so that no two seeds share a dataset and a rerun gets the same one."""
    fraction: float = 0.1
    """Share of demos annotated with simulated annotators."""
    heldout_demos: int = 0
    """Demos of a held-out set (same preset, data seed + 1000, all annotated) for ``phirl alignment``; 0:
    none."""
    heldout_seed: int | None = None
    """Data seed of the held-out set (default: ``data_seed + 1000``)."""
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

    def data_seed_of(self, seed: int) -> int:
        """The data seed of a training seed's draw."""
        return self.data_seed + seed if self.per_seed else self.data_seed

    @property
    def heldout_data_seed(self) -> int:
        """The held-out set's data seed."""
        return self.data_seed + HELDOUT_SEED_OFFSET if self.heldout_seed is None else self.heldout_seed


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
    phase: str = ""
    """``""`` (a probe), ``tune`` or ``test`` (module docstring)."""
    eval_seed: int = 0
    """Seed of the final-policy evaluations' start states."""
    search: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    """Tune: method -> configuration name -> RunConfig fields over ``[config]``; the same number each."""
    select: list[str] = field(default_factory=lambda: ["success_at_end", "env_reward"])
    """Tune: the winner has the highest mean over seeds of the first, ties broken by the next ones."""
    tune: str | None = None
    """Test: the tuning grid's file (relative to this one), whose draws this grid must not share."""
    contrasts: list[list[str]] = field(default_factory=list)
    """Pairs of variants (each of one method) the report compares on every dataset, beside every PHIRL
    group against the others: the comparisons a test states before it runs."""

    def cells(self) -> list[Cell]:
        """Every cell, datasets outermost, seeds innermost."""
        if self.search:  # the methods' i-th configurations side by side, so a partial tune is balanced
            names = [list(configs) for configs in self.search.values()]
            columns = [
                (row[i], method)
                for i in range(len(names[0]))
                for method, row in zip(self.search, names, strict=True)
            ]
        else:
            columns = [
                (variant, method)
                for variant, fields in (self.variants or {"": {}}).items()
                for method in fields.get("methods", self.methods)
            ]
        return [
            Cell(data, variant, method, seed)
            for data in self.datasets
            for variant, method in columns
            for seed in self.seeds
        ]

    def overrides(self, cell: Cell) -> dict[str, Any]:
        """The RunConfig fields a cell's variant or search configuration sets over ``[config]``."""
        if self.search:
            return dict(self.search[cell.method][cell.variant])
        return {k: v for k, v in (self.variants or {"": {}})[cell.variant].items() if k not in _VARIANT_KEYS}

    def files_key(self, cell: Cell) -> str:
        """The key of a cell's data files under ``<out>/data``: its dataset's, per seed if drawn so."""
        return f"{cell.dataset}@{cell.seed}" if self.datasets[cell.dataset].per_seed else cell.dataset

    def run_config(self, cell: Cell, dataset: str, annotations: str) -> RunConfig:
        """The RunConfig of a cell."""
        fields = {**self.config, **self.overrides(cell)}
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
        (f"variants.{k}", {f: x for f, x in v.items() if f not in _VARIANT_KEYS})
        for k, v in grid.variants.items()
    ]
    known = choices()["method"]
    for name, fields in grid.variants.items():
        methods = fields.get("methods", grid.methods)
        if not isinstance(methods, list) or not methods or not set(methods) <= set(known):
            raise ConfigError(
                f"variants.{name}.methods: a non-empty list of {', '.join(known)}, got {methods!r}"
            )
    _check_phase(grid)
    searched = [
        (f"search.{method}.{name}", fields)
        for method, configs in grid.search.items()
        for name, fields in configs.items()
    ]
    for where, fields in [("config", grid.config), *variants, *searched]:
        owned = sorted(set(fields) & set(_GRID_OWNED))
        if owned:
            raise ConfigError(f"{where}.{owned[0]}: set by the grid itself (use the grid's own field)")
        try:  # names and types only: a cell's whole config is validated below
            RunConfig.from_dict(fields)
        except ConfigError as err:  # "config.eval_every: expected int", "config: unknown ... field(s)"
            raise ConfigError(f"{where}{': ' if str(err).startswith('unknown') else '.'}{err}") from None
    seen = set()
    for cell in grid.cells():  # every column's settings: choices and ranges, by field name
        if (cell.variant, cell.method) not in seen:
            seen.add((cell.variant, cell.method))
            try:
                grid.run_config(cell, "d.hdf5", "a.json").validate()
            except ConfigError as err:
                where = f"search.{cell.method}.{cell.variant}" if grid.search else f"variants.{cell.variant}"
                raise ConfigError(f"{where}: {err}" if cell.variant else str(err)) from None


def _check_phase(grid: Grid) -> None:
    """The tune and test phases' own fields: a search space of equal budgets, a rule, a tuning grid."""
    if grid.phase not in PHASES:
        raise ConfigError(f"phase: must be one of {', '.join(repr(p) for p in PHASES)}, got {grid.phase!r}")
    if (grid.phase == "tune") != bool(grid.search):
        raise ConfigError('search: a tuning grid (phase "tune") and only it has a search space')
    if grid.search and grid.variants:
        raise ConfigError("variants: a tuning grid's columns are its search space")
    for method, configs in grid.search.items():
        if method not in choices()["method"]:
            raise ConfigError(f"search.{method}: not a method ({', '.join(choices()['method'])})")
        if (
            not isinstance(configs, dict)
            or not configs
            or not all(isinstance(c, dict) for c in configs.values())
        ):
            raise ConfigError(f"search.{method}: a table of named configurations, each a table")
    sizes = {method: len(configs) for method, configs in grid.search.items()}
    if len(set(sizes.values())) > 1:
        budget = ", ".join(f"{m} {n}" for m, n in sizes.items())
        raise ConfigError(f"search: every method gets the same number of configurations, got {budget}")
    if not grid.select or not set(grid.select) <= set(SELECT_METRICS):
        raise ConfigError(f"select: a list of {', '.join(SELECT_METRICS)}, got {grid.select!r}")
    if (grid.phase == "test") != (grid.tune is not None):
        raise ConfigError('tune: a test grid (phase "test") and only it names its tuning grid\'s file')
    _check_contrasts(grid)


def _check_contrasts(grid: Grid) -> None:
    """Each contrast is two different variants of the grid, each running one method."""
    for i, pair in enumerate(grid.contrasts):
        if len(pair) != 2 or pair[0] == pair[1]:
            raise ConfigError(f"contrasts[{i}]: a pair of two different variants, got {pair!r}")
        for name in pair:
            if name not in grid.variants:
                raise ConfigError(f"contrasts[{i}]: {name!r} is not a variant of the grid")
            if len(grid.variants[name].get("methods", grid.methods)) != 1:
                raise ConfigError(f"contrasts[{i}]: variant {name!r} runs more than one method")


def check_apart(test: Grid, tune: Grid, where: str = "tune") -> None:
    """Refuse a test grid that shares a draw with its tuning grid.

    Raises:
        ConfigError: A training seed, a dataset's data seed, a held-out set's seed or the evaluation seed
            is the other grid's too, or a held-out set is drawn with a seed some training data uses.
    """
    if shared := sorted(set(test.seeds) & set(tune.seeds)):
        raise ConfigError(f"seeds: {shared[0]} is also a seed of the tuning grid {where}")
    data_test, data_tune = (_data_seeds(g) for g in (test, tune))
    held_test, held_tune = (_heldout_seeds(g) for g in (test, tune))
    if shared := sorted(data_test & data_tune):
        raise ConfigError(f"datasets: data seed {shared[0]} is also drawn by the tuning grid {where}")
    if shared := sorted(held_test & (held_tune | data_tune | data_test)):
        raise ConfigError(f"datasets: held-out seed {shared[0]} is also drawn by the tuning grid {where}")
    if test.eval_seed == tune.eval_seed:
        raise ConfigError(f"eval_seed: {test.eval_seed} is also the tuning grid's ({where})")


def _data_seeds(grid: Grid) -> set[int]:
    return {spec.data_seed_of(seed) for spec in grid.datasets.values() for seed in grid.seeds}


def _heldout_seeds(grid: Grid) -> set[int]:
    return {spec.heldout_data_seed for spec in grid.datasets.values() if spec.heldout_demos}


def load_grid(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Grid:
    """A grid file with ``overrides`` (e.g. from flags) on top; a test grid checked against its tuning grid.

    Raises:
        ConfigError: The grid is invalid (:func:`grid_from_dict`), or a test grid shares a draw with the
            tuning grid it names (:func:`check_apart`).
    """
    data = _read(Path(path))
    grid = grid_from_dict({**data, **(overrides or {})}, source=str(path))
    if grid.tune is not None:
        tune_path = Path(path).parent / grid.tune
        tune = load_grid(tune_path)
        try:
            check_apart(grid, tune, str(grid.tune))
            check_winners(grid, tune_path.parent / "report.json")
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None
    return grid


def check_winners(test: Grid, report: Path) -> None:
    """Refuse a test variant whose fields are not the tuning winner it names (``winner = "mh/airl"``).

    The variant must write out every field of that winner's configuration, with the winner's value, and
    run only the winner's method; it may set more (a clone for the clone x reward square, say).

    Raises:
        ConfigError: The tuning report is missing or names no winner for it yet, or a field differs.
    """
    named = {name: v["winner"] for name, v in test.variants.items() if "winner" in v}
    if not named:
        return
    try:
        tuning = json.loads(report.read_text()).get("tuning", {})
    except (OSError, ValueError) as err:
        raise ConfigError(
            f"variants: winners are named, but the tuning report {report} is unreadable ({err})"
        ) from None
    for name, key in named.items():
        where, won = f"variants.{name}.winner", tuning.get(key) if isinstance(key, str) else None
        if won is None or won.get("winner_fields") is None:
            raise ConfigError(
                f"{where}: {report} names no winner for {key!r} (finished tunes: {sorted(tuning)})"
            )
        method = key.split("/")[-1]
        if test.variants[name].get("methods") != [method]:
            raise ConfigError(f"variants.{name}.methods: must be [{method!r}], the winner's method")
        for field_name, value in won["winner_fields"].items():
            if test.variants[name].get(field_name, _MISSING) != value:
                raise ConfigError(
                    f"variants.{name}.{field_name}: the winner {won['winner']!r} of {key} sets {value!r}, "
                    f"the variant {test.variants[name].get(field_name, 'nothing')!r}"
                )


__all__ = [
    "PHASES",
    "SELECT_METRICS",
    "Cell",
    "DatasetSpec",
    "Grid",
    "check_apart",
    "check_winners",
    "grid_from_dict",
    "load_grid",
]
