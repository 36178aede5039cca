"""``phirl train``'s run settings on the command line: a flag per scalar setting and ``--config``.

Each scalar setting of :class:`~phirl_gym.settings.RunConfig` (:mod:`phirl_gym.setting_groups`, by its
flat name) is a ``--kebab-case`` flag whose help is the setting's docstring; ``--config`` (a JSON file,
or an inline object starting with ``{``) sets any setting, and a flag wins over it only when given.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import textwrap
import types
import typing
from pathlib import Path
from typing import Any

from phirl_gym.errors import ConfigError
from phirl_gym.run_files import CONFIG_FILE
from phirl_gym.setting_groups import GROUPS, TOP_LEVEL, flatten, settings
from phirl_gym.settings import RunConfig

#: RunConfig fields that ``phirl train`` needs from a flag or ``--config``.
_REQUIRED_FIELDS = ("env", "dataset")
#: Metavars of the RunConfig flags that name files; numbers show ``N``, other text the field's name.
_METAVARS = {"dataset": "FILE", "annotations": "FILE|DIR", "filter_key": "KEY"}


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal under each field), by field name."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):  # no source (frozen app): flags without help text
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _scalar_type(hint: Any) -> type | None:
    """``str``/``int``/``float``/``bool`` for a field annotated so (or optional so), else None."""
    options = [arg for arg in typing.get_args(hint) if arg is not type(None)] or [hint]
    if typing.get_origin(hint) not in (None, typing.Union, types.UnionType) or len(options) != 1:
        return None
    return options[0] if options[0] in (str, int, float, bool) else None


def _field_help(name: str, field: dataclasses.Field[Any], doc: str) -> str:
    text = doc.replace("``", "")
    if name in _REQUIRED_FIELDS:
        text = text.rstrip(".") + " (required: here or in --config)."
    elif field.default not in (dataclasses.MISSING, None, ""):
        text = text.rstrip(".") + f" (default: {field.default})."
    return text.replace("%", "%%")


def _run_config_settings() -> list[tuple[str, Any, dataclasses.Field[Any], str]]:
    """Every RunConfig setting with a flag: its flat name, type, field and docstring."""
    hints, docs = typing.get_type_hints(RunConfig), _field_docs(RunConfig)
    fields = RunConfig.__dataclass_fields__
    out = [(name, hints[name], fields[name], docs.get(name, "")) for name in TOP_LEVEL]
    group_docs = {group: _field_docs(cls) for group, cls in GROUPS.items()}
    for s in settings().values():
        out.append((s.name, s.hint, s.field, group_docs[s.group].get(s.local, "")))
    return out


def add_run_config_flags(parser: argparse.ArgumentParser) -> None:
    """One ``--kebab-case`` flag per scalar RunConfig setting, default None meaning "not given"."""
    group = parser.add_argument_group(
        "run config",
        "the scalar settings of phirl_gym.settings.RunConfig, by their flat names; every setting (trainer "
        "and algo_kwargs too) can also be set with --config, and a flag wins only when it is given",
    )
    online_demos = None
    for name, hint, field, doc in _run_config_settings():
        kind = _scalar_type(hint)
        if name == "online_demos":
            online_demos = _field_help(name, field, doc)
        if kind is None:
            continue
        flag = "--" + name.replace("_", "-")
        text = _field_help(name, field, doc)
        if kind is bool:
            group.add_argument(
                flag, dest=name, action=argparse.BooleanOptionalAction, default=None, help=text
            )
        else:
            metavar = _METAVARS.get(name, "N" if kind in (int, float) else name.upper())
            group.add_argument(flag, dest=name, type=kind, default=None, metavar=metavar, help=text)
    group.add_argument(  # the one list setting with a flag: each use adds a pair
        "--online-demos",
        dest="online_demos",
        nargs=2,
        action="append",
        default=None,
        metavar=("DATASET", "ANNOTATIONS"),
        help=f"{online_demos} Repeatable; the pairs are added to those of --config.",
    )


def config_fields(value: str | None) -> dict[str, Any]:
    """The fields given by ``--config`` (a JSON object, inline or in a file), their types checked.

    Raises:
        ConfigError: Unreadable file, invalid JSON, not an object, unknown field or wrong type, naming the
            file (or ``--config`` for inline JSON) and the field.
    """
    if value is None:
        return {}
    inline = value.lstrip().startswith("{")
    source = "--config" if inline else value
    try:
        data = json.loads(value if inline else Path(value).read_text())
    except OSError as err:
        raise ConfigError(f"{source}: cannot read the config file ({err.strerror or err})") from None
    except ValueError as err:  # JSONDecodeError, or bytes that are not UTF-8
        raise ConfigError(f"{source}: not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: must hold a JSON object of run config fields, got {type(data).__name__}"
        )
    try:  # a run's own config.json as stored (written before a setting or the groups existed, maybe)
        (RunConfig.from_stored if Path(value).name == CONFIG_FILE else RunConfig.from_dict)(data)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    return data


def run_config(args: argparse.Namespace) -> RunConfig:
    """The run config of parsed ``phirl train`` arguments: ``--config``'s fields, then the flags given.

    A given flag replaces the field, except ``--online-demos``, whose pairs are added to ``--config``'s.
    A run's stored ``config.json`` is read as stored: a field it lacks takes the value that applied before
    the field existed (:meth:`RunConfig.from_stored`), so the config is the one that run used.

    Raises:
        ConfigError: A bad ``--config`` (see :func:`config_fields`), or no env given anywhere.
    """
    fields = flatten(config_fields(args.config))
    configured = list(fields.get("online_demos", []))
    for name, *_ in _run_config_settings():
        if getattr(args, name, None) is not None:
            fields[name] = getattr(args, name)
    if getattr(args, "online_demos", None) is not None:  # a list: the flags' pairs add to --config's
        fields["online_demos"] = configured + [pair for pair in args.online_demos if pair not in configured]
    if "env" not in fields:  # a missing dataset is refused by RunConfig.validate()
        raise ConfigError('--env: required (give the flag or "env" in --config)')
    stored = args.config is not None and Path(args.config).name == CONFIG_FILE
    return RunConfig.from_stored(fields) if stored else RunConfig.from_dict(fields)


__all__ = ["add_run_config_flags", "config_fields", "run_config"]
