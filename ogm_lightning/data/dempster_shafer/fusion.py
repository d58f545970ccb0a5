"""Fusion over time: carrying a grid between ego frames, rendering the 7 canonical channels, and
:class:`EvidentialFuser` / :func:`fuse_sequence` (discount + Dempster's rule per scan)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, DEFAULT_EGO_FOOTPRINT_M, STORAGE_SCALE
from ogm_lightning.data.dempster_shafer.labels import STATIC, VEHICLE
from ogm_lightning.data.dempster_shafer.masses import _check_masses, decide, pignistic, vacuous
from ogm_lightning.data.dempster_shafer.sensor import evidential_grid
from ogm_lightning.data.geometry import (
    cell_centres,
    grid_shape_of,
    metric_to_grid,
    rectangle_mask,
    relative_pose,
    to_parent,
)
from ogm_lightning.errors import ConfigError, ShapeError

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
    out[1:] = cls[None] == np.arange(1, len(CHANNELS))[:, None, None]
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
        ego_footprint: tuple[float, float] | None = DEFAULT_EGO_FOOTPRINT_M,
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
