"""Exceptions a user can cause (bad config, bad data, wrong shapes).

The CLI catches :class:`OGMError` and prints its message without a traceback, exiting non-zero.
Messages name the file / field / index and what was expected.
"""

from __future__ import annotations


class OGMError(Exception):
    """Base class of every error a user of ogm_lightning can cause."""


class ConfigError(OGMError, ValueError):
    """A configuration value is invalid (unknown name, out-of-range option, inconsistent settings)."""


class DataError(OGMError, ValueError):
    """A data set on disk or an imported file is missing, malformed or inconsistent."""


class ShapeError(OGMError, ValueError):
    """Tensors passed to a model, loss or metric have incompatible shapes or invalid values."""


def unknown_name(kind: str, name: object, valid: list[str] | tuple[str, ...]) -> ConfigError:
    """Build the standard error for an unknown registry name, listing the valid ones."""
    return ConfigError(f"unknown {kind} {name!r}; valid names: {', '.join(sorted(valid))}")
