"""The grid of ``phirl sweep``'s flags: a grid file, the built-in default, or flags on top of either."""

from __future__ import annotations

import json
from typing import Any

from phirl_gym.errors import ConfigError
from phirl_gym.sweep.grid import Grid, grid_from_dict, load_grid

#: ``phirl sweep`` without a grid (and ``make demo``): PH- and MH-like PointLift data, 10% annotated,
#: PHIRL and AIRL, two seeds, 30k SAC steps, a held-out set of 30 demos for alignment.
DEFAULT_GRID: dict[str, Any] = {
    "env": "pointlift",
    "timesteps": 30_000,
    "episodes": 50,
    "seeds": [0, 1],
    "methods": ["phirl", "airl"],
    "datasets": {
        "ph": {"preset": "ph", "n_demos": 25, "heldout_demos": 30},
        "mh": {"preset": "mh", "n_demos": 60, "heldout_demos": 30},
    },
}


def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` or ``0-4`` (inclusive) as a list of seeds."""
    try:
        if "-" in text.strip("-"):
            first, last = (int(x) for x in text.split("-", 1))
            return list(range(first, last + 1))
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--seeds: expected a list like 0,1,2 or a range like 0-4, got {text!r}") from None


def parse_datasets(text: str, heldout: int) -> dict[str, dict[str, Any]]:
    """``ph:25,mh:60`` (preset:demos, named after the preset) as dataset tables."""
    out = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        preset, _, demos = item.partition(":")
        try:
            spec: dict[str, Any] = {"preset": preset, "heldout_demos": heldout}
            if demos:
                spec["n_demos"] = int(demos)
        except ValueError:
            raise ConfigError(f"--datasets: expected preset:demos like ph:25, got {item!r}") from None
        out[preset] = spec
    return out


def grid_from_options(
    grid_file: str | None,
    datasets: str | None = None,
    methods: str | None = None,
    seeds: str | None = None,
    timesteps: int | None = None,
    episodes: int | None = None,
    config: str | None = None,
    heldout: int = 30,
) -> Grid:
    """The grid file (or :data:`DEFAULT_GRID`) with the given flags on top."""
    given: dict[str, Any] = {}
    if datasets is not None:
        given["datasets"] = parse_datasets(datasets, heldout)
    if methods is not None:
        given["methods"] = [m.strip() for m in methods.split(",") if m.strip()]
    if seeds is not None:
        given["seeds"] = parse_seeds(seeds)
    given.update({k: v for k, v in (("timesteps", timesteps), ("episodes", episodes)) if v is not None})
    if config is not None:
        try:
            given["config"] = json.loads(config)
        except ValueError as err:
            raise ConfigError(f"--config: not valid JSON ({err})") from None
    if grid_file is not None:
        grid = load_grid(grid_file, given)
        if grid.phase == "test" and given:
            flags = ", ".join(f"--{name}" for name in given)
            raise ConfigError(f"{flags}: a test grid runs as it was committed ({grid_file}); flags change it")
        return grid
    return grid_from_dict({**DEFAULT_GRID, **given}, source="the built-in grid")


__all__ = ["DEFAULT_GRID", "grid_from_options", "parse_datasets", "parse_seeds"]
