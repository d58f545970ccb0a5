"""Dempster–Shafer evidential occupancy grids: masses, combination, ageing, and LiDAR fusion.

Everything is numpy, vectorised over cells, and usable on real data (see :func:`evidential_grid`
and :class:`EvidentialFuser`).

Mass representation
-------------------
The frame of discernment is ``Ω = {F, O}`` (free / empty ``E`` in the study, occupied). A mass
function per cell is stored as the last axis of a float array ``(..., 3)``::

    m[..., FREE]  = m(F)      m[..., OCC] = m(O)      m[..., OMEGA] = m(Ω)

with ``m(∅) = 0`` and ``m(F) + m(O) + m(Ω) = 1`` (a BBA). The vacuous mass ``m(Ω) = 1`` means "no
evidence". Helpers :func:`masses` / :func:`vacuous` build such arrays.

Per-scan sensor model (the field's public code, Itkina et al.)
---------------------------------------------------------------
Each ray marks the cells it crosses before its return with ``m(F) = free_mass`` and the return's
cell with ``m(O) = occupied_mass`` (0.95 by default for both); every other cell is vacuous. When a
cell is both crossed by one ray and holds another ray's return, the return wins (an obstacle was
seen there). Rays with no return within range (``no_hit_angles``) give free mass up to
``max_range``.

Fusion over time
----------------
The previous fused grid is carried into the current ego frame (rotation + translation, nearest-cell
resampling by default, see :func:`resample_masses`), aged by :func:`discount` (mass moves to Ω) and
combined with the new scan by :func:`dempster_combine`.

Decision rule (semantic channels)
---------------------------------
Per cell, the largest of the three fused masses decides (:func:`decide`):
``free`` if ``m(F) > m(O)`` and ``m(F) > m(Ω)``; occupied if ``m(O) > m(F)`` and ``m(O) > m(Ω)``;
otherwise ``unknown`` (ties included, so no evidence → unknown). Occupied cells take the class of
the LiDAR returns that fell in them, carried with the grid over time (cells whose returns carried
no class are ``static``: occupied by something that is not a road user).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, STORAGE_SCALE
from ogm_lightning.data.geometry import (
    cell_centres,
    grid_shape_of,
    metric_to_grid,
    rectangle_mask,
    relative_pose,
    to_parent,
)
from ogm_lightning.errors import ConfigError, DataError, ShapeError

FREE, OCC, OMEGA = 0, 1, 2
"""Indices of ``m(F)``, ``m(O)``, ``m(Ω)`` on the last axis of a mass array."""

# Class codes of LiDAR returns. They equal the channel index of the class in CHANNELS, so a label
# grid indexes the one-hot output directly; 0 means "no return in this cell".
NO_LABEL = 0
VEHICLE = CHANNEL_INDEX["vehicle"]
PEDESTRIAN = CHANNEL_INDEX["pedestrian"]
CYCLIST = CHANNEL_INDEX["cyclist"]
STATIC = CHANNEL_INDEX["static"]
LABEL_CODES: dict[str, int] = {
    "vehicle": VEHICLE,
    "pedestrian": PEDESTRIAN,
    "cyclist": CYCLIST,
    "static": STATIC,
}
"""Class name → code of a LiDAR return (the class's channel index)."""

# When returns of several classes fall into one cell, the rarer road users win: a pedestrian next
# to a pole must not vanish from the pedestrian channel.
_PRIORITY = np.zeros(len(CHANNELS), dtype=np.int8)
_PRIORITY[[STATIC, VEHICLE, CYCLIST, PEDESTRIAN]] = [1, 2, 3, 4]
_FROM_PRIORITY = np.array([NO_LABEL, STATIC, VEHICLE, CYCLIST, PEDESTRIAN], dtype=np.int8)

_EPS = 1e-12
_HYPOTHESES = {
    "F": FREE,
    "E": FREE,
    "free": FREE,
    "O": OCC,
    "occupied": OCC,
    "Ω": OMEGA,
    "omega": OMEGA,
}


# --------------------------------------------------------------------------------------------
# Mass functions
# --------------------------------------------------------------------------------------------


def masses(free: np.ndarray | float, occupied: np.ndarray | float) -> np.ndarray:
    """Stack ``m(F)``, ``m(O)`` and ``m(Ω) = 1 - m(F) - m(O)`` into ``(..., 3)`` float64.

    Raises:
        ShapeError: negative masses or ``m(F) + m(O) > 1``.
    """
    f, o = np.broadcast_arrays(
        np.asarray(free, dtype=np.float64), np.asarray(occupied, dtype=np.float64)
    )
    omega = 1.0 - f - o
    if (f < 0).any() or (o < 0).any() or (omega < -1e-9).any():
        raise ShapeError("masses must be >= 0 with m(F) + m(O) <= 1")
    return np.stack([f, o, np.clip(omega, 0.0, 1.0)], axis=-1)


def vacuous(shape: int | tuple[int, ...], dtype: np.dtype | type = np.float64) -> np.ndarray:
    """Vacuous masses (``m(Ω) = 1``, no evidence) of shape ``(*shape, 3)``."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    m = np.zeros((*shape, 3), dtype=dtype)
    m[..., OMEGA] = 1.0
    return m


def _check_masses(m: np.ndarray, name: str = "m") -> np.ndarray:
    m = np.asarray(m)
    if m.shape[-1:] != (3,):
        raise ShapeError(f"{name} must have shape (..., 3) = (m(F), m(O), m(Ω)), got {m.shape}")
    return m


def dempster_combine(
    m1: np.ndarray, m2: np.ndarray, *, return_conflict: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Dempster's rule of combination ``m1 ⊕ m2`` on ``Ω = {F, O}`` (study eqs. 1.4–1.5).

    With the conflict ``K = m1(F) m2(O) + m1(O) m2(F)`` (the mass the conjunctive rule puts on ∅)::

        m(F) = [m1(F) m2(F) + m1(F) m2(Ω) + m1(Ω) m2(F)] / (1 - K)
        m(O) = [m1(O) m2(O) + m1(O) m2(Ω) + m1(Ω) m2(O)] / (1 - K)
        m(Ω) =  m1(Ω) m2(Ω) / (1 - K)

    Total conflict (``K = 1``, e.g. ``m1(F) = 1`` and ``m2(O) = 1``) leaves Dempster's rule
    undefined; those cells get the vacuous mass ``m(Ω) = 1`` (fully contradicting certain sources
    carry no usable evidence; this is also the limit of Yager's rule).

    Args:
        m1, m2: masses ``(..., 3)``, broadcastable.
        return_conflict: also return ``K`` of shape ``(...)``.

    Returns:
        combined masses ``(..., 3)`` (float64 unless both inputs are float32), and ``K`` if asked.
    """
    m1, m2 = _check_masses(m1, "m1"), _check_masses(m2, "m2")
    f1, o1, u1 = m1[..., FREE], m1[..., OCC], m1[..., OMEGA]
    f2, o2, u2 = m2[..., FREE], m2[..., OCC], m2[..., OMEGA]
    conflict = f1 * o2 + o1 * f2
    norm = 1.0 - conflict
    total = norm <= _EPS
    inv = 1.0 / np.where(total, 1.0, norm)
    out = np.empty(
        np.broadcast_shapes(m1.shape, m2.shape), dtype=np.result_type(m1, m2, np.float32)
    )
    out[..., FREE] = (f1 * (f2 + u2) + u1 * f2) * inv
    out[..., OCC] = (o1 * (o2 + u2) + u1 * o2) * inv
    out[..., OMEGA] = u1 * u2 * inv
    if total.any():
        out[total] = (0.0, 0.0, 1.0)
    return (out, conflict) if return_conflict else out


def discount(m: np.ndarray, factor: float) -> np.ndarray:
    """Shafer discounting (information ageing): keep ``factor`` of the evidence, move the rest to Ω.

    ``m'(F) = α m(F)``, ``m'(O) = α m(O)``, ``m'(Ω) = 1 - α (m(F) + m(O))`` with ``α = factor`` in
    ``[0, 1]`` (1: no ageing, 0: forget everything).
    """
    if not 0.0 <= factor <= 1.0:
        raise ConfigError(f"discount factor must be in [0, 1], got {factor}")
    m = _check_masses(m)
    out = np.empty_like(m, dtype=np.result_type(m, np.float32))
    out[..., FREE] = factor * m[..., FREE]
    out[..., OCC] = factor * m[..., OCC]
    out[..., OMEGA] = 1.0 - out[..., FREE] - out[..., OCC]
    return out


def pignistic(m: np.ndarray) -> np.ndarray:
    """Pignistic probability of occupancy ``P(O) = m(O) + m(Ω) / 2`` (study eq. 1.6), ``(...)``.

    0 is free, 0.5 unknown, 1 occupied.
    """
    m = _check_masses(m)
    return m[..., OCC] + 0.5 * m[..., OMEGA]


def _hypothesis(h: str) -> int | None:
    if h in ("∅", "empty_set", "none"):
        return None
    if h not in _HYPOTHESES:
        raise ConfigError(f"unknown hypothesis {h!r}; valid: F (or E), O, Ω (or omega), ∅")
    return _HYPOTHESES[h]


def belief(m: np.ndarray, hypothesis: str) -> np.ndarray:
    """``Bel(A)``: total mass of the subsets of ``A`` (study eq. 1.2), shape ``(...)``.

    ``hypothesis`` is ``"F"`` (alias ``"E"``), ``"O"``, ``"Ω"`` (alias ``"omega"``) or ``"∅"``.
    """
    m = _check_masses(m)
    h = _hypothesis(hypothesis)
    if h is None:
        return np.zeros(m.shape[:-1])
    if h == OMEGA:
        return m.sum(axis=-1)
    return m[..., h].copy()


def plausibility(m: np.ndarray, hypothesis: str) -> np.ndarray:
    """``Pl(A) = 1 - Bel(complement of A)``: mass not contradicting ``A`` (study eq. 1.3), ``(...)``."""
    m = _check_masses(m)
    h = _hypothesis(hypothesis)
    if h is None:
        return np.zeros(m.shape[:-1])
    if h == OMEGA:
        return m.sum(axis=-1)
    other = OCC if h == FREE else FREE
    return m.sum(axis=-1) - m[..., other]


def decide(m: np.ndarray) -> np.ndarray:
    """Per-cell decision ``(...)`` int8: 0 free, 1 occupied, 2 unknown (largest mass; ties → unknown)."""
    m = _check_masses(m)
    f, o, u = m[..., FREE], m[..., OCC], m[..., OMEGA]
    out = np.full(m.shape[:-1], 2, dtype=np.int8)
    out[(f > o) & (f > u)] = 0
    out[(o > f) & (o > u)] = 1
    return out


# --------------------------------------------------------------------------------------------
# One scan → masses
# --------------------------------------------------------------------------------------------


def _line_crossings(
    o: float,
    d: np.ndarray,
    t_stop: np.ndarray,
    o_other: float,
    d_other: np.ndarray,
    size: int,
    size_other: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells entered where rays cross the grid lines of one axis (Amanatides–Woo, vectorised).

    Along this axis a ray starts at ``o`` and moves by ``d`` per unit of the ray parameter ``t``;
    grid lines sit at integer coordinates. The k-th line crossed is at ``t = t_first + k / |d|``.
    Returns the (this axis, other axis) indices of the cells entered at every crossing with
    ``0 < t < t_stop`` (``t_stop`` never goes past the grid border).
    """
    steps = np.abs(d) * t_stop
    k_max = int(np.ceil(steps.max())) + 1 if steps.size else 1
    k = np.arange(k_max, dtype=np.float32)
    pos = d > 0
    moving = d != 0
    safe_d = np.where(moving, d, 1.0)
    # First line strictly after the start: floor(o) + 1 going up, ceil(o) - 1 going down.
    first = np.where(pos, np.floor(o) + 1.0, np.ceil(o) - 1.0)
    t_first = ((first - o) / safe_d).astype(np.float32)
    dt = (1.0 / np.abs(safe_d)).astype(np.float32)
    t = t_first[:, None] + k[None, :] * dt[:, None]  # (R, K)
    stop = np.where(moving, t_stop, -1.0).astype(np.float32)[:, None]
    valid = t < stop
    # Clamp so that the crossings past the stop (masked out below) cannot overflow the int cast.
    t = np.minimum(t, np.maximum(stop, 0.0))
    # Entered index on this axis: the line coordinate going up, one less going down.
    base = np.where(pos, first, first - 1.0).astype(np.int32)
    sign = np.where(pos, 1, -1).astype(np.int32)
    entered = base[:, None] + sign[:, None] * k.astype(np.int32)[None, :]
    other = np.floor(np.float32(o_other) + t * d_other.astype(np.float32)[:, None]).astype(np.int32)
    # Rounding can put a crossing right at the border on the outside; drop those.
    valid &= (other >= 0) & (other < size_other) & (entered >= 0) & (entered < size)
    return entered[valid], other[valid]


def ray_cells(
    origin_rc: tuple[float, float],
    end_rc: np.ndarray,
    t_end: np.ndarray,
    grid_shape: tuple[int, int],
) -> np.ndarray:
    """Flat indices of every cell crossed by rays ``origin + t (end - origin)``, ``0 < t < t_end``.

    Exact grid traversal: a ray enters a new cell exactly where it crosses a grid line, so the
    cells a ray crosses are its start cell plus the cells entered at each line crossing; those are
    computed for all rays at once (no per-step Python loop).

    Args:
        origin_rc: continuous ``(row, col)`` of the ray origin; must lie inside the grid.
        end_rc: ``(R, 2)`` continuous ``(row, col)`` of the ray ends (``t = 1``).
        t_end: ``(R,)`` where to stop each ray, in units of ``end - origin``.
        grid_shape: ``(H, W)``.

    Returns:
        1-D int64 flat indices into ``H × W`` (with repetitions), inside the grid only.
    """
    h, w = grid_shape
    r0, c0 = float(origin_rc[0]), float(origin_rc[1])
    if not (0 <= r0 < h and 0 <= c0 < w):
        raise ShapeError(f"ray origin {origin_rc} lies outside the {h}x{w} grid")
    end_rc = np.asarray(end_rc, dtype=np.float64).reshape(-1, 2)
    if end_rc.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    dr, dc = end_rc[:, 0] - r0, end_rc[:, 1] - c0
    # Stop at the grid border: cells beyond it do not exist.
    with np.errstate(divide="ignore", invalid="ignore"):
        tr = np.where(dr > 0, (h - r0) / dr, np.where(dr < 0, -r0 / dr, np.inf))
        tc = np.where(dc > 0, (w - c0) / dc, np.where(dc < 0, -c0 / dc, np.inf))
    t_stop = np.minimum(np.asarray(t_end, dtype=np.float64), np.minimum(tr, tc))
    col_e, row_o = _line_crossings(c0, dc, t_stop, r0, dr, w, h)
    row_e, col_o = _line_crossings(r0, dr, t_stop, c0, dc, h, w)
    # Start cell, nudged along each ray so that an origin on a cell corner picks the right cell.
    eps = 1e-6
    start = np.stack([np.floor(r0 + eps * np.sign(dr)), np.floor(c0 + eps * np.sign(dc))], axis=-1)
    start = np.clip(start, 0, [h - 1, w - 1]).astype(np.int64)
    idx_s = np.unique(start[:, 0] * w + start[:, 1])
    return np.concatenate(
        [idx_s, row_o.astype(np.int64) * w + col_e, row_e.astype(np.int64) * w + col_o]
    )


class ScanGrid(NamedTuple):
    """Result of :func:`evidential_grid`.

    Attributes:
        masses: ``(H, W, 3)`` float64 (after combination with ``prior`` when one was given).
        labels: ``(H, W)`` int8 class code of this scan's returns per cell (:data:`LABEL_CODES`,
            ``0`` where no return fell).
        hit: ``(H, W)`` bool, a return fell in the cell.
        free: ``(H, W)`` bool, the cell was crossed by a ray and holds no return.
    """

    masses: np.ndarray
    labels: np.ndarray
    hit: np.ndarray
    free: np.ndarray


def scan_masses(
    free: np.ndarray, hit: np.ndarray, *, occupied_mass: float = 0.95, free_mass: float = 0.95
) -> np.ndarray:
    """Sensor-model masses ``(H, W, 3)`` of one scan from its free / hit cell masks ``(H, W)``.

    Hit cells get ``m(O) = occupied_mass``, crossed cells without a return ``m(F) = free_mass``,
    the rest (and the remainder of each) ``m(Ω)``.
    """
    for name, v in (("occupied_mass", occupied_mass), ("free_mass", free_mass)):
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"{name} must be in [0, 1], got {v}")
    m = vacuous(hit.shape)
    f = free & ~hit
    m[f, FREE] = free_mass
    m[f, OMEGA] = 1.0 - free_mass
    m[hit, OCC] = occupied_mass
    m[hit, OMEGA] = 1.0 - occupied_mass
    return m


def label_codes(labels: np.ndarray | Sequence, *, where: str = "labels") -> np.ndarray:
    """Class codes (int8) of return labels given as class names or as codes.

    Names: ``vehicle``, ``pedestrian``, ``cyclist``, ``static`` (see :data:`LABEL_ALIASES` for
    accepted synonyms, e.g. ``car``, ``truck``, ``person``, ``bicycle``, ``pole``, ``unlabelled``).
    Integers must be codes of :data:`LABEL_CODES` (2 vehicle, 3 pedestrian, 4 cyclist, 5 static);
    ``0`` and negative values mean "unlabelled" and become ``static``.

    Raises:
        DataError: unknown name or code, naming ``where`` and the first bad index.
    """
    arr = np.asarray(labels)
    if arr.dtype.kind in "USO":
        names = np.char.lower(np.char.strip(arr.astype(str)))
        out = np.full(arr.shape, STATIC, dtype=np.int8)
        uniq = np.unique(names)
        for name in uniq:
            if name not in LABEL_ALIASES:
                bad = int(np.flatnonzero(names.ravel() == name)[0])
                raise DataError(
                    f"{where}[{bad}]: unknown class name {str(name)!r}; expected one of "
                    f"{sorted(LABEL_ALIASES)}"
                )
            out[names == name] = LABEL_CODES[LABEL_ALIASES[name]]
        return out
    if arr.dtype.kind not in "iub":
        raise DataError(
            f"{where}: labels must be class names or integer codes, got dtype {arr.dtype}"
        )
    arr = arr.astype(np.int64)
    valid = (arr <= 0) | np.isin(arr, list(LABEL_CODES.values()))
    if not valid.all():
        bad = int(np.flatnonzero(~valid.ravel())[0])
        raise DataError(
            f"{where}[{bad}]: unknown class code {int(arr.ravel()[bad])}; expected "
            f"{LABEL_CODES} or <= 0 for unlabelled"
        )
    return np.where(arr <= 0, STATIC, arr).astype(np.int8)


LABEL_ALIASES: dict[str, str] = {
    **{n: n for n in LABEL_CODES},
    **dict.fromkeys(("car", "truck", "bus", "van", "vehicles", "type_vehicle"), "vehicle"),
    **dict.fromkeys(("person", "pedestrians", "walker", "type_pedestrian"), "pedestrian"),
    **dict.fromkeys(("bicycle", "bicyclist", "bike", "cyclists", "type_cyclist"), "cyclist"),
    **dict.fromkeys(
        (
            "pole",
            "wall",
            "building",
            "sign",
            "type_sign",
            "vegetation",
            "unknown",
            "unlabelled",
            "unlabeled",
            "other",
            "type_unknown",
            "",
        ),
        "static",
    ),
}
"""Accepted label names (lower case) → class."""


def evidential_grid(
    points_xy: np.ndarray,
    labels: np.ndarray | Sequence | None = None,
    *,
    no_hit_angles: np.ndarray | None = None,
    max_range: float = 40.0,
    sensor_xy: tuple[float, float] = (0.0, 0.0),
    grid_size: int | tuple[int, int] = 128,
    cell_size: float = 1 / 3,
    occupied_mass: float = 0.95,
    free_mass: float = 0.95,
    prior: np.ndarray | None = None,
    discount_factor: float = 0.9,
) -> ScanGrid:
    """Evidential grid of one 2-D LiDAR scan (optionally fused with a prior grid).

    Args:
        points_xy: ``(N, 2)`` (or ``(N, 3)``, z ignored) LiDAR returns in metres in the ego frame
            (x forward, y left). They should be obstacle returns (ground removed). Returns farther
            than ``max_range`` are ignored.
        labels: optional ``(N,)`` class of each return (names or codes, see :func:`label_codes`);
            ``None`` labels every return ``static``.
        no_hit_angles: optional ``(M,)`` azimuths (radians, ego frame) of rays that returned
            nothing within ``max_range``: they mark free space up to ``max_range``.
        max_range: sensor range in metres.
        sensor_xy: position of the sensor in the ego frame (rays start there); inside the grid.
        grid_size: ``H = W`` or ``(H, W)`` cells, centred on the ego origin (see
            :mod:`ogm_lightning.data.geometry` for the orientation).
        cell_size: metres per cell.
        occupied_mass, free_mass: sensor-model masses (0.95 each, as in the field's public code).
        prior: optional ``(H, W, 3)`` masses already in the current ego frame; it is discounted by
            ``discount_factor`` and combined with the scan by Dempster's rule.
        discount_factor: ageing of ``prior`` in ``[0, 1]``.

    Returns:
        :class:`ScanGrid` with masses ``(H, W, 3)``, per-cell return labels, hit and free masks.
    """
    h, w = grid_shape_of(grid_size)
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ShapeError(f"points_xy must have shape (N, 2) or (N, 3), got {pts.shape}")
    pts = pts[:, :2]
    codes = (
        np.full(len(pts), STATIC, dtype=np.int8)
        if labels is None
        else label_codes(labels, where="labels")
    )
    if codes.shape != (len(pts),):
        raise ShapeError(f"labels must have shape ({len(pts)},), got {codes.shape}")
    finite = np.isfinite(pts).all(axis=1)
    sensor = np.asarray(sensor_xy, dtype=np.float64)
    rel = pts - sensor
    keep = finite & (np.hypot(rel[:, 0], rel[:, 1]) <= max_range)
    pts, codes = pts[keep], codes[keep]
    ends = [pts]
    t_ends = [np.ones(len(pts))]
    if no_hit_angles is not None:
        a = np.asarray(no_hit_angles, dtype=np.float64).ravel()
        ends.append(sensor + max_range * np.stack([np.cos(a), np.sin(a)], axis=-1))
        t_ends.append(np.ones(len(a)))
    origin = metric_to_grid(sensor, (h, w), cell_size)
    end_rc = metric_to_grid(np.concatenate(ends), (h, w), cell_size)
    crossed = ray_cells((origin[0], origin[1]), end_rc, np.concatenate(t_ends), (h, w))
    free = np.zeros(h * w, dtype=bool)
    free[crossed] = True
    hit = np.zeros(h * w, dtype=bool)
    labels_flat = np.zeros(h * w, dtype=np.int8)
    if len(pts):
        rc = np.floor(end_rc[: len(pts)]).astype(np.int64)
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
        flat = rc[inside, 0] * w + rc[inside, 1]
        hit[flat] = True
        prio = np.zeros(h * w, dtype=np.int8)
        np.maximum.at(prio, flat, _PRIORITY[codes[inside]])
        labels_flat = _FROM_PRIORITY[prio]
    hit = hit.reshape(h, w)
    free = free.reshape(h, w) & ~hit
    m = scan_masses(free, hit, occupied_mass=occupied_mass, free_mass=free_mass)
    if prior is not None:
        prior = _check_masses(prior, "prior")
        if prior.shape != (h, w, 3):
            raise ShapeError(f"prior must have shape {(h, w, 3)}, got {prior.shape}")
        m = dempster_combine(discount(prior, discount_factor), m)
    return ScanGrid(m, labels_flat.reshape(h, w), hit, free)


# --------------------------------------------------------------------------------------------
# Carrying a grid between ego frames
# --------------------------------------------------------------------------------------------


def _source_coords(
    relative: np.ndarray, grid_shape: tuple[int, int], cell_size: float, centres: np.ndarray | None
) -> np.ndarray:
    if centres is None:
        centres = cell_centres(grid_shape, cell_size)
    return metric_to_grid(to_parent(centres, relative), grid_shape, cell_size)


def resample_masses(
    m: np.ndarray,
    relative: np.ndarray,
    *,
    cell_size: float = 1 / 3,
    mode: Literal["nearest", "bilinear"] = "nearest",
    labels: np.ndarray | None = None,
    centres: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Carry a grid ``(H, W, 3)`` from the previous ego frame into the current one.

    Args:
        m: masses in the previous ego frame.
        relative: ``(3,)`` pose of the current ego frame expressed in the previous one
            (:func:`~ogm_lightning.data.geometry.relative_pose` ``(previous, current)``).
        cell_size: metres per cell.
        mode: ``"nearest"`` copies the mass function of the source cell under each new cell centre
            (keeps edges sharp and masses exact); ``"bilinear"`` blends the four nearest source
            cells (a convex combination of BBAs is a BBA). Cells whose source lies off the previous
            grid become vacuous.
        labels: optional ``(H, W)`` int label grid, always carried by nearest cell (0 off-grid).
        centres: optional precomputed :func:`~ogm_lightning.data.geometry.cell_centres`.

    Returns:
        ``(masses, labels)`` in the current frame (``labels`` is ``None`` if not given).
    """
    m = _check_masses(m)
    h, w = m.shape[:2]
    rc = _source_coords(np.asarray(relative, dtype=np.float64), (h, w), cell_size, centres)
    out_labels = None
    ri, ci = np.floor(rc[..., 0]).astype(np.int64), np.floor(rc[..., 1]).astype(np.int64)
    inside = (ri >= 0) & (ri < h) & (ci >= 0) & (ci < w)
    # One gather from a flat table whose extra last row is vacuous (or label 0): off-grid sources
    # point at it, so no masked assignment is needed.
    flat = np.where(inside, ri * w + ci, h * w)
    if labels is not None:
        out_labels = np.concatenate([labels.reshape(-1), np.zeros(1, labels.dtype)])[flat]
    if mode == "nearest":
        table = np.concatenate([m.reshape(-1, 3), vacuous(1, m.dtype)])
        return table[flat], out_labels
    if mode != "bilinear":
        raise ConfigError(f"unknown resampling mode {mode!r}; valid: nearest, bilinear")
    # Bilinear on cell centres: sample coordinates are shifted by half a cell.
    fr, fc = rc[..., 0] - 0.5, rc[..., 1] - 0.5
    r0, c0 = np.floor(fr).astype(np.int64), np.floor(fc).astype(np.int64)
    wr, wc = fr - r0, fc - c0
    table = np.concatenate([m.reshape(-1, 3), vacuous(1, m.dtype)])
    out = np.zeros((h, w, 3), dtype=m.dtype)
    for dr, dc, wt in (
        (0, 0, (1 - wr) * (1 - wc)),
        (0, 1, (1 - wr) * wc),
        (1, 0, wr * (1 - wc)),
        (1, 1, wr * wc),
    ):
        rr, cc = r0 + dr, c0 + dc
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        out += wt[..., None] * table[np.where(ok, rr * w + cc, h * w)]
    return out, out_labels


# --------------------------------------------------------------------------------------------
# Output channels
# --------------------------------------------------------------------------------------------


def to_channels(
    m: np.ndarray, labels: np.ndarray, *, footprint: np.ndarray | None = None
) -> np.ndarray:
    """The 7 canonical channels ``(7, H, W)`` float32 in [0, 1] of fused masses and labels.

    Channel 0 is the pignistic ``P(O)``; channels 1–6 are one-hot by :func:`decide`: free /
    unknown, or for occupied cells the carried class code (``static`` where none). ``footprint``
    (``(H, W)`` bool) is painted occupied (``P(O) = 1``) and ``vehicle``: the ego itself.
    """
    m = _check_masses(m)
    h, w = m.shape[:2]
    out = np.zeros((len(CHANNELS), h, w), dtype=np.float32)
    occ = pignistic(m)
    dec = decide(m)
    cls = np.where(labels > 0, labels, STATIC).astype(np.int64)
    cls = np.where(
        dec == 0, CHANNEL_INDEX["free"], np.where(dec == 2, CHANNEL_INDEX["unknown"], cls)
    )
    if footprint is not None:
        occ = np.where(footprint, 1.0, occ)
        cls = np.where(footprint, VEHICLE, cls)
    out[0] = occ
    rows, cols = np.indices((h, w))
    out[cls, rows, cols] = 1.0
    return out


def to_storage(channels: np.ndarray) -> np.ndarray:
    """Quantise floats in [0, 1] to the on-disk uint8 ``round(value * STORAGE_SCALE)``."""
    return np.rint(np.clip(channels, 0.0, 1.0) * STORAGE_SCALE).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Fusion over a sequence
# --------------------------------------------------------------------------------------------


class Scan(NamedTuple):
    """One LiDAR scan in the ego frame (see :func:`evidential_grid` for the meaning of fields)."""

    points: np.ndarray
    labels: np.ndarray | Sequence | None = None
    no_hit_angles: np.ndarray | None = None


@dataclass
class FusedFrame:
    """State after one fusion step: masses ``(H, W, 3)`` and carried labels ``(H, W)`` int8."""

    masses: np.ndarray
    labels: np.ndarray

    @property
    def occupancy(self) -> np.ndarray:
        """Pignistic ``P(O)`` ``(H, W)``."""
        return pignistic(self.masses)


class EvidentialFuser:
    """Fuse successive LiDAR scans into an ego-centred evidential grid (Dempster's rule + ageing).

    Each :meth:`update` carries the previous grid into the current ego frame (:func:`resample_masses`),
    discounts it by ``discount_factor``, builds the scan's masses (:func:`evidential_grid`) and
    combines both with :func:`dempster_combine`. :meth:`channels` renders the 7 canonical channels.

    Args:
        grid_size, cell_size, occupied_mass, free_mass, max_range, sensor_xy: as in
            :func:`evidential_grid`.
        discount_factor: ageing per update (0.9 by default, as in the field's public code).
        resample: ``"nearest"`` (default) or ``"bilinear"``, see :func:`resample_masses`.
        ego_footprint: ``(length, width)`` metres of the ego vehicle centred on the ego origin,
            painted occupied / ``vehicle`` in :meth:`channels` (not fused, so it never smears);
            ``None`` to leave it out.
    """

    def __init__(
        self,
        *,
        grid_size: int | tuple[int, int] = 128,
        cell_size: float = 1 / 3,
        discount_factor: float = 0.9,
        occupied_mass: float = 0.95,
        free_mass: float = 0.95,
        max_range: float = 40.0,
        sensor_xy: tuple[float, float] = (0.0, 0.0),
        resample: Literal["nearest", "bilinear"] = "nearest",
        ego_footprint: tuple[float, float] | None = (4.6, 1.9),
    ) -> None:
        if not 0.0 <= discount_factor <= 1.0:
            raise ConfigError(f"discount_factor must be in [0, 1], got {discount_factor}")
        if resample not in ("nearest", "bilinear"):
            raise ConfigError(f"unknown resampling mode {resample!r}; valid: nearest, bilinear")
        if cell_size <= 0:
            raise ConfigError(f"cell_size must be > 0, got {cell_size}")
        self.grid_shape = grid_shape_of(grid_size)
        self.cell_size = float(cell_size)
        self.discount_factor = float(discount_factor)
        self.occupied_mass = float(occupied_mass)
        self.free_mass = float(free_mass)
        self.max_range = float(max_range)
        self.sensor_xy = (float(sensor_xy[0]), float(sensor_xy[1]))
        self.resample = resample
        self._centres = cell_centres(self.grid_shape, self.cell_size)
        self.footprint = (
            None
            if ego_footprint is None
            else rectangle_mask(*ego_footprint, grid_size=self.grid_shape, cell_size=self.cell_size)
        )
        self.reset()

    def reset(self) -> None:
        """Forget everything (vacuous grid, no pose)."""
        self.state: FusedFrame | None = None
        self.pose: np.ndarray | None = None

    def update(
        self,
        points_xy: np.ndarray,
        labels: np.ndarray | Sequence | None = None,
        *,
        pose: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        no_hit_angles: np.ndarray | None = None,
    ) -> FusedFrame:
        """Fuse one scan taken at ego ``pose`` ``(x, y, yaw)`` (world frame, metres / radians).

        ``points_xy`` / ``labels`` / ``no_hit_angles`` are in the ego frame at ``pose`` (see
        :func:`evidential_grid`). Returns the new :class:`FusedFrame`.
        """
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ShapeError(f"pose must be a finite (x, y, yaw), got {pose!r}")
        prior = prior_labels = None
        if self.state is not None and self.pose is not None:
            rel = relative_pose(self.pose, pose)
            if np.allclose(rel, 0.0):
                prior, prior_labels = self.state.masses, self.state.labels
            else:
                prior, prior_labels = resample_masses(
                    self.state.masses,
                    rel,
                    cell_size=self.cell_size,
                    mode=self.resample,
                    labels=self.state.labels,
                    centres=self._centres,
                )
        scan = evidential_grid(
            points_xy,
            labels,
            no_hit_angles=no_hit_angles,
            max_range=self.max_range,
            sensor_xy=self.sensor_xy,
            grid_size=self.grid_shape,
            cell_size=self.cell_size,
            occupied_mass=self.occupied_mass,
            free_mass=self.free_mass,
            prior=prior,
            discount_factor=self.discount_factor,
        )
        new_labels = (
            scan.labels if prior_labels is None else np.where(scan.hit, scan.labels, prior_labels)
        )
        self.state = FusedFrame(scan.masses, new_labels.astype(np.int8))
        self.pose = pose
        return self.state

    def channels(self) -> np.ndarray:
        """The current grid as the 7 canonical channels ``(7, H, W)`` float32 (:func:`to_channels`)."""
        if self.state is None:
            h, w = self.grid_shape
            return to_channels(vacuous((h, w)), np.zeros((h, w), np.int8), footprint=self.footprint)
        return to_channels(self.state.masses, self.state.labels, footprint=self.footprint)


def fuse_sequence(
    scans: Iterable[Scan | tuple | np.ndarray],
    poses: np.ndarray | Sequence[Sequence[float]],
    *,
    warmup: int = 0,
    **fuser_kwargs,
) -> np.ndarray:
    """Fuse a sequence of scans and render every frame: ``(T - warmup, 7, H, W)`` float32 in [0, 1].

    Args:
        scans: per frame a :class:`Scan`, a tuple ``(points, labels[, no_hit_angles])`` or an
            ``(N, 2|3)`` points array, in the ego frame at that frame's pose.
        poses: ``(T, 3)`` ego poses ``(x, y, yaw)`` in a common world frame (metres, radians).
        warmup: leading frames fused but not returned (so the first returned frame has history).
        **fuser_kwargs: options of :class:`EvidentialFuser`.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ShapeError(f"poses must have shape (T, 3) = (x, y, yaw), got {poses.shape}")
    fuser = EvidentialFuser(**fuser_kwargs)
    frames = []
    n = 0
    for t, scan in enumerate(scans):
        if t >= len(poses):
            raise ShapeError(f"more scans than poses ({len(poses)})")
        if isinstance(scan, np.ndarray):
            scan = Scan(scan)
        elif not isinstance(scan, Scan):
            scan = Scan(*scan)
        fuser.update(scan.points, scan.labels, pose=poses[t], no_hit_angles=scan.no_hit_angles)
        if t >= warmup:
            frames.append(fuser.channels())
        n += 1
    if n != len(poses):
        raise ShapeError(f"got {n} scans for {len(poses)} poses")
    h, w = fuser.grid_shape
    return np.stack(frames) if frames else np.zeros((0, len(CHANNELS), h, w), np.float32)
