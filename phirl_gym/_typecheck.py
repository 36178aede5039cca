"""Check the values of a dict (parsed JSON) against a dataclass's field annotations.

Used on ``phirl train --config`` input before it becomes a ``RunConfig``/``TrainerConfig``, so that a
value of the wrong type is a :class:`~phirl_gym.errors.ConfigError` naming the field, not a
``TypeError`` deep inside the run. JSON lists stand for tuples, and an integer is a valid float; a bool
is not an integer.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any

from phirl_gym.errors import ConfigError

__all__ = ["check_types", "check_value", "describe_type"]


def describe_type(hint: Any) -> str:
    """A short name of an annotation: ``int``, ``int or None``, ``list of int``, ``dict``."""
    if hint is type(None):
        return "None"
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(describe_type(arg) for arg in args)
    if typing.get_origin(hint) is typing.Literal:
        return " or ".join(repr(arg) for arg in args)
    origin = typing.get_origin(hint) or hint
    if origin in (tuple, list) and args:
        if args[-1] is Ellipsis or origin is list:
            return f"list of {describe_type(args[0])}"
        return f"list of {len(args)} {' or '.join(sorted({describe_type(arg) for arg in args}))}"
    return getattr(origin, "__name__", str(hint))


def _fits(value: Any, hint: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if hint is type(None):
        return value is None
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, arg) for arg in args)
    if origin is typing.Literal:
        return value in args
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(map(_fits, value, args))
        return not args or all(_fits(item, args[0]) for item in value)
    if origin is dict:
        return isinstance(value, dict) and (
            not args or all(_fits(k, args[0]) and _fits(v, args[1]) for k, v in value.items())
        )
    return isinstance(value, origin or hint) if isinstance(origin or hint, type) else True


def check_types(cls: type, data: Mapping[str, Any], prefix: str = "") -> None:
    """Raise ConfigError on the first key of ``data`` that is no field of ``cls`` or has a wrong type.

    Args:
        cls: A dataclass.
        data: Field name -> value (parsed JSON).
        prefix: Put before field names in messages, e.g. ``"trainer."``.

    Raises:
        ConfigError: ``unknown <cls> field(s): ...`` or ``<prefix><field>: expected <type>, got <value>``.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} field(s): {', '.join(prefix + n for n in unknown)}")
    for name, value in data.items():
        check_value(prefix + name, value, hints[name])


def check_value(name: str, value: Any, hint: Any) -> None:
    """Raise ConfigError unless ``value`` fits ``hint``: ``<name>: expected <type>, got <value>``."""
    if not _fits(value, hint):
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
        raise ConfigError(f"{name}: expected {describe_type(hint)}, got {type(value).__name__} {shown}")
