"""3-D rigid transforms of the driving-data readers, with the checks that catch a wrong
quaternion order, a left-handed frame or wrong units before they silently corrupt a data set.

Conventions
-----------
* A pose is a ``(4, 4)`` homogeneous matrix ``parent_from_child``: it maps points of the child
  frame (a sensor, the ego vehicle) into the parent frame (the ego vehicle, the world / city).
* Quaternions are ``(w, x, y, z)`` (scalar first: nuScenes, Argoverse 2). They must be unit
  quaternions (norm within :data:`QUATERNION_TOLERANCE` of 1).
* Frames are right-handed with ``z`` up; ego frames have ``x`` forward and ``y`` left.
* Lengths are metres.

Quaternion algebra is :class:`scipy.spatial.transform.Rotation`'s; this module adds the checks.

The SE(2) pose of a 3-D ego pose, used by the grid fusion
(:mod:`ogm_lightning.data.geometry`), is its ``(x, y)`` translation and the yaw of its ``x`` axis
projected on the world's ``xy`` plane (:func:`se2_of`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ogm_lightning.errors import DataError

__all__ = [
    "MAX_TILT_DEG",
    "QUATERNION_TOLERANCE",
    "check_ego_rotation",
    "check_rotation",
    "invert",
    "quaternion_matrices",
    "quaternion_matrix",
    "rigid",
    "se2_of",
    "slerp",
    "transform_points",
    "yaw_matrix",
]

QUATERNION_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of a stored quaternion (they are stored as float32 or JSON)."""

MAX_TILT_DEG = 30.0
"""Largest accepted angle between an ego vehicle's ``z`` axis and the world's ``z`` axis. Roads are
far flatter; a larger tilt means a quaternion read in the wrong order (``xyzw`` as ``wxyz`` turns a
yaw into a half-turn roll) or a frame with ``z`` down."""


def quaternion_matrix(q: np.ndarray | list | tuple, *, where: str) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a unit quaternion ``(w, x, y, z)``.

    Raises:
        DataError: not 4 finite numbers, or not a unit quaternion (names ``where``).
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise DataError(
            f"{where}: expected a quaternion of 4 finite numbers (w, x, y, z), got {q!r}"
        )
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUATERNION_TOLERANCE:
        raise DataError(
            f"{where}: quaternion {q.tolist()} has norm {n:.6g}; expected a unit quaternion "
            "(w, x, y, z)"
        )
    return _rotations(q[None]).as_matrix()[0]


def quaternion_matrices(q: np.ndarray, *, where: str) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` of unit quaternions ``(N, 4)`` ``(w, x, y, z)``, built at
    once for a whole table (the matrices of :func:`quaternion_matrix`).

    Raises:
        DataError: not ``(N, 4)`` finite numbers, or a row that is not a unit quaternion (names
            ``where`` and the first bad row).
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise DataError(f"{where}: expected quaternions (N, 4) = (w, x, y, z), got {q.shape}")
    n = np.linalg.norm(q, axis=1)
    bad = ~np.isfinite(q).all(axis=1) | (np.abs(n - 1.0) > QUATERNION_TOLERANCE)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(
            f"{where} row {i}: quaternion {q[i].tolist()} has norm {n[i]:.6g}; expected a unit "
            "quaternion (w, x, y, z)"
        )
    return _rotations(q).as_matrix()


def slerp(q0: np.ndarray, q1: np.ndarray, t: float | np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions ``(..., 4)`` ``(w, x, y, z)`` at ``t``
    (``(...)``, in ``[0, 1]``), along the shorter arc; rows broadcast. Each result has the sign
    of ``q0`` (non-negative dot product with it), so ``t = 0`` gives ``q0`` normalised."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], t.shape)
    a = np.broadcast_to(q0, (*shape, 4)).reshape(-1, 4)
    b = np.broadcast_to(q1, (*shape, 4)).reshape(-1, 4)
    r0 = _rotations(a)
    # the relative rotation's rotation vector is the shorter arc (angle <= pi)
    step = (r0.inv() * _rotations(b)).as_rotvec() * np.broadcast_to(t, shape).reshape(-1, 1)
    q = _wxyz(r0 * Rotation.from_rotvec(step))
    q = np.where(((q * a).sum(axis=1) < 0.0)[:, None], -q, q)
    return q.reshape(*shape, 4)


def _rotations(q: np.ndarray) -> Rotation:
    """scipy rotations of quaternions ``(N, 4)`` ``(w, x, y, z)`` (scipy orders them x, y, z, w)."""
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def _wxyz(r: Rotation) -> np.ndarray:
    """Quaternions ``(N, 4)`` ``(w, x, y, z)`` of scipy rotations."""
    return r.as_quat()[:, [3, 0, 1, 2]]


def check_rotation(r: np.ndarray, *, where: str) -> np.ndarray:
    """Check that ``r`` ``(3, 3)`` is a proper rotation: orthonormal (to 1e-3) with determinant +1.

    Raises:
        DataError: not orthonormal (a scaled matrix: wrong units?) or determinant -1 (a
            left-handed frame).
    """
    r = np.asarray(r, dtype=np.float64)
    if r.shape != (3, 3) or not np.isfinite(r).all():
        raise DataError(f"{where}: expected a finite 3x3 rotation, got shape {r.shape}")
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > 1e-3:
        raise DataError(
            f"{where}: rotation is not orthonormal (|R R^T - I| = {err:.3g}); expected a rigid "
            "transform in metres"
        )
    det = float(np.linalg.det(r))
    if det < 0:
        raise DataError(
            f"{where}: rotation has determinant {det:.3g}: a left-handed frame; expected a "
            "right-handed frame (x forward, y left, z up)"
        )
    return r


def check_ego_rotation(r: np.ndarray, *, where: str) -> np.ndarray:
    """:func:`check_rotation`, plus: the ego's ``z`` axis points up (tilt <= :data:`MAX_TILT_DEG`)."""
    r = check_rotation(r, where=where)
    tilt = float(np.degrees(np.arccos(np.clip(r[2, 2], -1.0, 1.0))))
    if tilt > MAX_TILT_DEG:
        raise DataError(
            f"{where}: the ego vehicle's z axis is tilted {tilt:.0f} deg from the world's z axis "
            f"(at most {MAX_TILT_DEG:.0f} expected): quaternion order (w, x, y, z) expected, or "
            "a frame with z down"
        )
    return r


def rigid(r: np.ndarray, t: np.ndarray | list | tuple) -> np.ndarray:
    """Homogeneous ``(4, 4)`` transform of a rotation ``(3, 3)`` and a translation ``(3,)``."""
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = np.asarray(t, dtype=np.float64)
    return m


def invert(m: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform ``(4, 4)``."""
    out = np.eye(4)
    r = m[:3, :3]
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ m[:3, 3]
    return out


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid transform ``(4, 4)`` to points ``(N, 3)``; returns ``(N, 3)`` float64."""
    p = np.asarray(points, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation ``(3, 3)`` about ``z`` by ``yaw`` radians (counter-clockwise seen from above)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def se2_of(m: np.ndarray) -> np.ndarray:
    """``(x, y, yaw)`` of a pose ``(4, 4)``: its translation and the heading of its ``x`` axis."""
    return np.array([m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])])
