"""Exception classes of phirl_gym.

Every error the package raises on purpose derives from :class:`PhirlError`, and also from the builtin
that fits (``ValueError`` for bad arrays and values, ``OSError`` for unreadable files), so callers can
catch either. The Rust core maps its error enum onto these classes in one place (``rust/python.rs``).
"""

from __future__ import annotations


class PhirlError(Exception):
    """Base class of every error raised by phirl_gym."""


class ShapeError(PhirlError, ValueError):
    """An array has the wrong number of dimensions, the wrong width, or a mismatched batch size."""


class InvalidValueError(PhirlError, ValueError):
    """Values are out of their domain: NaN/Inf, progress outside [0, 100], bad segment boundaries."""


class ConfigError(PhirlError, ValueError):
    """A configuration field is out of range or inconsistent with another."""


class ModelFileError(PhirlError, OSError):
    """A model file is missing, truncated, corrupt, lacks tensors, or has an unknown format version."""


class DatasetError(PhirlError, ValueError):
    """A demonstration file is unreadable or inconsistent; the message names the file and the field."""


class AnnotationError(PhirlError, ValueError):
    """A progress-annotation file is unreadable or inconsistent with its dataset."""
