"""True backward flow and instance ids of the evidential world's objects in the ego-centred
grids (the ``flow`` / ``instances`` arrays of :mod:`ogm_lightning.data.format`)."""

from __future__ import annotations

import numpy as np

from ogm_lightning.data.geometry import cell_centres, metric_to_grid, to_local, to_parent

# (x, y, yaw, length, width, is_disc) of an object at two times: at t - 1 and at t.
_Object = tuple[np.ndarray, np.ndarray, float, float, bool]


def objects_flow(
    ego_prev: np.ndarray,
    ego: np.ndarray,
    objects: list[_Object],
    *,
    grid_size: int,
    cell_size: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The backward flow and instance grid of frame ``t``.

    Args:
        ego_prev, ego: ``(3,)`` poses of the grid at ``t - 1`` and ``t`` (world frame).
        objects: per object ``(pose_prev (3,), pose (3,), length, width, is_disc)``, its pose at
            ``t - 1`` and ``t`` (world frame) and its footprint (a disc has diameter
            ``length``); object ``i`` gets the id ``i + 1``.
        grid_size: grid side ``N``.
        cell_size: metres per cell.

    Returns:
        ``flow (2, N, N)`` float32 ``(flow_x, flow_y)`` in cells: a cell of frame ``t`` whose
        centre lies in an object's footprint follows that object back to ``t - 1``, every other
        cell the static world (the ego's motion alone), both in the grid of ``t - 1`` (the
        format's convention); ``instances (N, N)`` uint16, the id of the object whose footprint
        holds the cell centre (a later object wins an overlap), ``0`` elsewhere.
    """
    n = int(grid_size)
    centres = cell_centres(n, cell_size)  # (N, N, 2) ego frame of t
    world = to_parent(centres, ego)  # (N, N, 2)
    before = world.copy()  # world point at t - 1 of each cell's content
    instances = np.zeros((n, n), np.uint16)
    for i, (prev, now, length, width, disc) in enumerate(objects):
        # only the cells of the object's bounding square can hold its footprint
        r0, c0 = metric_to_grid(to_local(now[:2], ego), n, cell_size)
        half = np.hypot(length, width) / 2 / cell_size + 1
        rows = slice(max(0, int(r0 - half)), max(0, min(n, int(r0 + half) + 1)))
        cols = slice(max(0, int(c0 - half)), max(0, min(n, int(c0 + half) + 1)))
        if rows.start >= rows.stop or cols.start >= cols.stop:
            continue
        local = to_local(world[rows, cols], now)
        if disc:
            inside = np.hypot(local[..., 0], local[..., 1]) <= length / 2
        else:
            inside = (np.abs(local[..., 0]) <= length / 2) & (np.abs(local[..., 1]) <= width / 2)
        if not inside.any():
            continue
        instances[rows, cols][inside] = i + 1
        before[rows, cols][inside] = to_parent(local[inside], prev)
    rc_before = metric_to_grid(to_local(before, ego_prev), n, cell_size)
    rc_now = metric_to_grid(centres, n, cell_size)
    d = rc_now - rc_before  # (N, N, 2) = (d_row, d_col)
    return np.stack([d[..., 1], d[..., 0]]).astype(np.float32), instances
