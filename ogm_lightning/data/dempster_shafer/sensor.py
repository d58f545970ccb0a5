"""The per-scan sensor model: one 2-D LiDAR scan → evidential masses (free along rays, occupied at
returns), optionally fused with a prior grid."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ogm_lightning.data.dempster_shafer.labels import _FROM_PRIORITY, _PRIORITY, STATIC, label_codes
from ogm_lightning.data.dempster_shafer.masses import (
    FREE,
    OCC,
    OMEGA,
    _check_masses,
    dempster_combine,
    discount,
    vacuous,
)
from ogm_lightning.data.dempster_shafer.raycast import ray_cells
from ogm_lightning.data.geometry import (
    grid_shape_of,
    metric_to_grid,
)
from ogm_lightning.errors import ConfigError, ShapeError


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
        # The highest priority per cell: the levels written in increasing order, each over the
        # lower ones (one scatter per class instead of an unbuffered maximum per return).
        prio = np.zeros(h * w, dtype=np.int8)
        p = _PRIORITY[codes[inside]]
        for level in np.unique(p):
            prio[flat[p == level]] = level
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
