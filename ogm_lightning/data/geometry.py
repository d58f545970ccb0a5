"""SE(2) frame transforms and the grid ↔ metric coordinate convention of every ego-centred grid.

Frames and units
----------------
* A **pose** is ``(x, y, yaw)`` in metres and radians: the position and heading of a frame (e.g. the
  ego vehicle) expressed in a parent frame (the world). Arrays of poses have shape ``(..., 3)``.
* The **ego frame** has its origin at the ego's reference point (the LiDAR), ``x`` forward and
  ``y`` to the left.

Grid convention
---------------
A grid of ``(H, W)`` cells of ``cell_size`` metres is centred on the ego origin and aligned with the
ego frame. Image rows run from the ego's left (row 0, ``+y``) to its right, columns from behind
(column 0, ``-x``) to ahead, so a picture of the grid shows the ego driving to the right, as in
the study's figures. Continuous grid coordinates ``(row, col)`` have the cell ``(i, j)`` covering
``[i, i+1) × [j, j+1)``; the ego origin sits at ``(H/2, W/2)``, a cell corner for even sizes::

    col = x / cell_size + W / 2
    row = H / 2 - y / cell_size
"""

from __future__ import annotations

import numpy as np

from ogm_lightning.errors import ShapeError

ArrayLike = np.ndarray | list | tuple


def _as_pose(pose: ArrayLike) -> np.ndarray:
    p = np.asarray(pose, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ShapeError(f"pose must have shape (..., 3) = (x, y, yaw), got {p.shape}")
    return p


def _as_points(points: ArrayLike) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (2,):
        raise ShapeError(f"points must have shape (..., 2) = (x, y), got {p.shape}")
    return p


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles (radians) to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def se2_matrix(pose: ArrayLike) -> np.ndarray:
    """Homogeneous matrices ``(..., 3, 3)`` mapping points of the frame ``pose`` to its parent."""
    p = _as_pose(pose)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    m = np.zeros(p.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = c, -s, p[..., 0]
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = s, c, p[..., 1]
    m[..., 2, 2] = 1.0
    return m


def se2_compose(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Pose of frame ``b`` (given in frame ``a``) expressed in ``a``'s parent: ``a ∘ b``, ``(..., 3)``."""
    a, b = _as_pose(a), _as_pose(b)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def se2_inverse(pose: ArrayLike) -> np.ndarray:
    """Inverse pose ``(..., 3)``: the parent frame expressed in the frame ``pose``."""
    p = _as_pose(pose)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -(c * p[..., 0] + s * p[..., 1])
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def relative_pose(reference: ArrayLike, target: ArrayLike) -> np.ndarray:
    """Pose of ``target`` expressed in the frame ``reference`` (both given in the same parent)."""
    return se2_compose(se2_inverse(reference), target)


def to_parent(points: ArrayLike, pose: ArrayLike) -> np.ndarray:
    """Map points ``(..., 2)`` given in the frame ``pose`` (shape ``(3,)``) to the parent frame."""
    p, q = _as_points(points), _as_pose(pose)
    c, s = np.cos(q[2]), np.sin(q[2])
    x = c * p[..., 0] - s * p[..., 1] + q[0]
    y = s * p[..., 0] + c * p[..., 1] + q[1]
    return np.stack([x, y], axis=-1)


def to_local(points: ArrayLike, pose: ArrayLike) -> np.ndarray:
    """Map points ``(..., 2)`` of the parent frame into the frame ``pose`` (shape ``(3,)``)."""
    p, q = _as_points(points), _as_pose(pose)
    c, s = np.cos(q[2]), np.sin(q[2])
    dx, dy = p[..., 0] - q[0], p[..., 1] - q[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def grid_shape_of(grid_size: int | tuple[int, int]) -> tuple[int, int]:
    """``(H, W)`` from an int (square grid) or a pair."""
    if isinstance(grid_size, int | np.integer):
        h = w = int(grid_size)
    else:
        h, w = (int(v) for v in grid_size)
    if h < 1 or w < 1:
        raise ShapeError(f"grid_size must be positive, got {grid_size}")
    return h, w


def metric_to_grid(
    points: ArrayLike, grid_size: int | tuple[int, int] = 128, cell_size: float = 1 / 3
) -> np.ndarray:
    """Continuous grid coordinates ``(..., 2)`` = ``(row, col)`` of ego-frame points ``(..., 2)``.

    ``np.floor`` of the result is the cell index; cells outside ``[0, H) × [0, W)`` are off-grid.
    """
    h, w = grid_shape_of(grid_size)
    p = _as_points(points)
    return np.stack([h / 2 - p[..., 1] / cell_size, p[..., 0] / cell_size + w / 2], axis=-1)


def grid_to_metric(
    rc: ArrayLike, grid_size: int | tuple[int, int] = 128, cell_size: float = 1 / 3
) -> np.ndarray:
    """Ego-frame points ``(..., 2)`` of continuous grid coordinates ``(..., 2)`` = ``(row, col)``.

    Pass ``index + 0.5`` to get cell centres.
    """
    h, w = grid_shape_of(grid_size)
    q = np.asarray(rc, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise ShapeError(f"grid coordinates must have shape (..., 2) = (row, col), got {q.shape}")
    return np.stack([(q[..., 1] - w / 2) * cell_size, (h / 2 - q[..., 0]) * cell_size], axis=-1)


def cell_centres(grid_size: int | tuple[int, int] = 128, cell_size: float = 1 / 3) -> np.ndarray:
    """Ego-frame ``(x, y)`` of every cell centre, shape ``(H, W, 2)`` in metres."""
    h, w = grid_shape_of(grid_size)
    rows, cols = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    return grid_to_metric(np.stack([rows, cols], axis=-1), (h, w), cell_size)


def rectangle_mask(
    length: float,
    width: float,
    *,
    grid_size: int | tuple[int, int] = 128,
    cell_size: float = 1 / 3,
    pose: ArrayLike = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Boolean ``(H, W)`` mask of the cells whose centre lies in an oriented rectangle.

    The rectangle is ``length`` × ``width`` metres, centred at ``pose`` (ego frame) and aligned with
    its heading (used for the ego footprint).
    """
    local = to_local(cell_centres(grid_size, cell_size), pose)
    return (np.abs(local[..., 0]) <= length / 2) & (np.abs(local[..., 1]) <= width / 2)
