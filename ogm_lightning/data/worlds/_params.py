"""Checks shared by the worlds' parameter dataclasses."""

from __future__ import annotations

import dataclasses
from typing import Any

from ogm_lightning.errors import ConfigError


def param_error(params: Any, world: str, name: str, expected: str) -> ConfigError:
    """``ConfigError`` naming the world, the field, its value and what was expected."""
    return ConfigError(
        f"{world} world parameter {name}={getattr(params, name)!r}: expected {expected}"
    )


def coerce_ranges(params: Any, world: str) -> None:
    """Turn list values into tuples (JSON / YAML give lists; the frozen dataclass stays hashable)
    and check every ``(lo, hi)`` range field (one whose default is a tuple): ``0 <= lo <= hi``,
    integers where the default holds integers."""
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if isinstance(v, list):
            object.__setattr__(params, f.name, tuple(v))
            v = tuple(v)
        if not isinstance(f.default, tuple):
            continue
        try:
            ok = isinstance(v, tuple) and len(v) == 2 and 0 <= v[0] <= v[1]
        except TypeError:
            ok = False
        if not ok:
            raise param_error(params, world, f.name, "a range (lo, hi) with 0 <= lo <= hi")
        if isinstance(f.default[0], int) and not all(float(x).is_integer() for x in v):
            raise param_error(params, world, f.name, "an integer range (lo, hi)")
