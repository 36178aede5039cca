"""The files of a training run's directory: their names and the reader of its stored config."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from phirl_gym.errors import ConfigError
from phirl_gym.setting_groups import flatten

#: The run's resolved :class:`~phirl_gym.settings.RunConfig` as JSON.
CONFIG_FILE = "config.json"
#: The final learned reward (a :class:`~phirl_gym.RewardNet` file).
REWARD_FILE = "reward.safetensors"
#: SAC's final actor alone (its weights, no critic or optimiser state: ~1/10 of ``policy.zip``), which
#: ``phirl evaluate`` plays when ``policy.zip`` is not there (published results keep only this).
ACTOR_FILE = "actor.safetensors"
#: The actor a SAC run starts from, saved right after its behaviour cloning (``bc_steps``) as
#: ``actor.safetensors`` is, so that the clone can be evaluated as the final policy is
#: (``phirl evaluate RUN --clone``, and every sweep cell that clones).
CLONE_FILE = "clone.safetensors"
#: ``phirl evaluate RUN --clone``'s result, beside the final policy's ``eval.json``.
CLONE_EVAL_FILE = "eval_clone.json"
#: The demos a run's behaviour cloning uses when ``bc_keep`` < 1: every demo's name and score under the
#: warmed-up reward, best first, and which were kept (a resumed run reads its choice back from here).
BC_DEMOS_FILE = "bc_demos.json"


def read_run_config(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The stored config of a run directory, as a dict of settings by their flat names.

    Both forms load: grouped (``reward.kind``) and the flat one of runs written before the groups.

    Raises:
        ConfigError: No ``config.json`` there, or it is not a JSON object (one line naming the file).
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        raise ConfigError(f"{run_dir}: not a training run (no {CONFIG_FILE})")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path}: unreadable ({err})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return flatten(data)


def run_choice(
    config: dict[str, Any],
    run_dir: str | os.PathLike[str],
    name: str,
    choices: tuple[str, ...],
    default: str | None = None,
) -> str:
    """Field ``name`` of a run's stored config, which must be one of ``choices`` (``default`` when absent).

    Raises:
        ConfigError: The field is missing without a default, or not one of ``choices`` (naming the file).
    """
    value = config.get(name, default)
    if value not in choices:
        got = "missing" if name not in config else f"got {value!r}"
        raise ConfigError(f"{Path(run_dir) / CONFIG_FILE}: {name} must be one of {list(choices)}, {got}")
    return value


__all__ = ["ACTOR_FILE", "BC_DEMOS_FILE", "CONFIG_FILE", "REWARD_FILE", "read_run_config", "run_choice"]
