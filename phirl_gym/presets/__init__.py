"""Per-task defaults from preset files: a task is a TOML file, and adding one takes no Python.

A preset (``phirl_gym/presets/<name>.toml``, or ``<name>.toml`` in a folder that ``PHIRL_PRESETS`` lists,
separated by ``:``) holds::

    env_id = "phirl_gym/Lift-v0"   # the gymnasium id the task's runs make (registered by whoever owns it)
    extends = "_shared"            # optional: a preset whose tables this one starts from

    [run]                          # grouped settings whose default is None, by their flat names
    update_every = 100
    [trainer]                      # TrainerConfig fields
    n_disc = 1
    [algo.sac]                     # SB3 keyword arguments, per algorithm
    learning_starts = 1000

A preset's name is its file's stem; a name starting with ``_`` is a base to extend, not a task. A
folder of ``PHIRL_PRESETS`` may add tasks, not replace the built-in ones.
"""

from __future__ import annotations

import copy
import functools
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phirl_gym.errors import ConfigError
from phirl_gym.setting_groups import settings

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: The built-in presets' folder.
BUILT_IN = Path(__file__).resolve().parent
#: The environment variable naming more preset folders.
PATH_VARIABLE = "PHIRL_PRESETS"
_TABLES = ("run", "trainer", "algo")


@dataclass(frozen=True)
class Preset:
    """One task's defaults: its env id and the run, trainer and algorithm tables of its file."""

    name: str
    env_id: str
    run: dict[str, Any] = field(default_factory=dict)
    trainer: dict[str, Any] = field(default_factory=dict)
    algo: dict[str, dict[str, Any]] = field(default_factory=dict)

    def algo_kwargs(self, algo: str) -> dict[str, Any]:
        """The SB3 keyword arguments of ``algo`` (none if the preset names none)."""
        return dict(self.algo.get(algo, {}))


def _folders() -> list[Path]:
    extra = [Path(p) for p in os.environ.get(PATH_VARIABLE, "").split(os.pathsep) if p]
    return [BUILT_IN, *extra]


def _files() -> dict[str, Path]:
    files: dict[str, Path] = {}
    for folder in _folders():
        for path in sorted(folder.glob("*.toml")):
            if path.stem in files:
                raise ConfigError(f"{path}: preset {path.stem!r} is already defined by {files[path.stem]}")
            files[path.stem] = path
    return files


def _read(path: Path) -> dict[str, Any]:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{path}: not a readable preset file ({e})") from None
    unknown = sorted(set(data) - {"env_id", "extends", *_TABLES})
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: not a preset field (env_id, extends, run, trainer, algo)")
    for table in _TABLES:
        if not isinstance(data.get(table, {}), dict):
            raise ConfigError(f"{path}: {table}: must be a table")
    return data


def _merged(name: str, files: dict[str, Path], seen: tuple[str, ...] = ()) -> dict[str, Any]:
    if name in seen:
        raise ConfigError(f"{files[seen[0]]}: extends: presets extend each other in a loop ({name})")
    data = _read(files[name])
    base_name = data.get("extends")
    if base_name is None:
        return data
    if base_name not in files:
        raise ConfigError(f"{files[name]}: extends: no preset {base_name!r}")
    base = _merged(base_name, files, (*seen, name))
    merged = {table: {**base.get(table, {}), **data.get(table, {})} for table in ("run", "trainer")}
    algos = {**base.get("algo", {}), **data.get("algo", {})}
    return {**base, **data, **merged, "algo": algos}


def presets() -> dict[str, Preset]:
    """Every task's preset, by name: the built-in ones and those of the folders ``PHIRL_PRESETS`` lists.

    Files are read once and again only when one changes (a run resolves its preset several times).

    Raises:
        ConfigError: A preset file is unreadable, names an unknown field or base, or lacks ``env_id``.
    """
    files = _files()
    stamps = tuple((name, path, path.stat().st_mtime_ns) for name, path in files.items())
    return copy.deepcopy(_read_presets(stamps))  # callers may change what they get


@functools.lru_cache(maxsize=8)
def _read_presets(files: tuple[tuple[str, Path, int], ...]) -> dict[str, Preset]:
    paths = {name: path for name, path, _ in files}
    out = {}
    for name, path in paths.items():
        if name.startswith("_"):
            continue
        data = _merged(name, paths)
        if not isinstance(data.get("env_id"), str):
            raise ConfigError(f"{path}: env_id: a gymnasium env id is required")
        tables = {table: data.get(table, {}) for table in _TABLES}
        _check_names(path, tables)
        out[name] = Preset(name, data["env_id"], **tables)
    return out


def _check_names(path: Path, tables: dict[str, Any]) -> None:
    """Refuse a ``[run]`` name that is no grouped setting, and a reward setting in ``[trainer]``."""
    unknown = sorted(set(tables["run"]) - set(settings()))
    if unknown:
        raise ConfigError(f"{path}: run.{unknown[0]}: not a run setting (phirl_gym.setting_groups)")
    moved = sorted(set(tables["trainer"]) & {"level_weight", "level_from"})
    if moved:
        raise ConfigError(f"{path}: trainer.{moved[0]}: a reward setting; set it in [run]")


def preset(name: str) -> Preset:
    """The preset of task ``name``.

    Raises:
        ConfigError: No preset has that name (the known ones are listed).
    """
    known = presets()
    if name not in known:
        raise ConfigError(f"env must be one of {', '.join(sorted(known))}, got {name!r}")
    return known[name]


__all__ = ["BUILT_IN", "PATH_VARIABLE", "Preset", "preset", "presets"]
