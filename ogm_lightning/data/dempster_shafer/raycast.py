"""Ray casting on the grid: the cells the LiDAR rays of one scan cross before their returns.

The union over all rays is computed per cell, not per ray, so the cost grows with the grid and
the scan's azimuth resolution, not with rays × their lengths. Seen from the origin, a cell that does
not hold the origin subtends an open azimuth interval; a ray crosses the cell exactly when its
azimuth lies in that interval and its length exceeds the distance at which its direction enters
the cell. With the rays sorted by azimuth, a range-maximum table gives each cell the longest ray of
its interval in one pass:

* longer than the cell's farthest corner: the cell is crossed;
* not longer than the cell's nearest point: no ray of the interval reaches it;
* otherwise that longest ray is tested exactly (slab entry distance), and only where it misses are
  the interval's other rays tested.

The result is the set of cells an exact traversal (Amanatides–Woo) of every ray gives; only rays
passing exactly through a cell corner or ending exactly on a grid line can differ (measure zero).
"""

from __future__ import annotations

import functools

import numpy as np

from ogm_lightning.errors import ShapeError


def _range_max(values: np.ndarray) -> np.ndarray:
    """Sparse table ``(levels, N)``: row ``k`` holds the maximum of ``values[i : i + 2**k]`` (``-inf``
    past the end)."""
    n = len(values)
    levels = max(1, int(np.floor(np.log2(max(n, 1)))) + 1)
    table = np.full((levels, n), -np.inf)
    table[0] = values
    for k in range(1, levels):
        half = 1 << (k - 1)
        table[k, : n - half] = np.maximum(table[k - 1, : n - half], table[k - 1, half:])
    return table


def _query_max(table: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Maximum of ``values[lo:hi]`` per query (``hi > lo``), from :func:`_range_max`'s table."""
    k = np.log2(hi - lo).astype(np.int64)  # floor: the largest power of two not above the length
    return np.maximum(table[k, lo], table[k, hi - (1 << k)])


@functools.lru_cache(maxsize=8)
def _cell_geometry(
    r0: float, c0: float, h: int, w: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cell (flat index, cells touching the origin left out): the flat index, its box
    ``(row0, row1, col0, col1)`` relative to the origin, the azimuth interval ``(lo, hi)`` it
    subtends and the distances of its nearest point and farthest corner."""
    rows, cols = np.divmod(np.arange(h * w), w)
    box = np.stack([rows - r0, rows + 1 - r0, cols - c0, cols + 1 - c0], axis=-1).astype(np.float64)
    near = np.hypot(np.clip(0.0, box[:, 0], box[:, 1]), np.clip(0.0, box[:, 2], box[:, 3]))
    away = np.flatnonzero(near > 0)
    box, near = box[away], near[away]
    corner_r, corner_c = box[:, [0, 0, 1, 1]], box[:, [2, 3, 2, 3]]
    centre = np.arctan2(0.5 * (box[:, 2] + box[:, 3]), 0.5 * (box[:, 0] + box[:, 1]))
    # Corner azimuths unwrapped next to the centre's by whole turns (exact: a corner on a ray's
    # line gives that ray's azimuth, so the open interval leaves the ray out).
    corner = np.arctan2(corner_c, corner_r)
    corner = corner + 2 * np.pi * np.round((centre[:, None] - corner) / (2 * np.pi))
    far = np.hypot(corner_r, corner_c).max(axis=1)
    for a in (away, box, near, far):
        a.setflags(write=False)
    return away, box, corner.min(axis=1), corner.max(axis=1), near, far


def _entry(ux: np.ndarray, uy: np.ndarray, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances of unit directions ``(ux, uy)`` from the origin into boxes
    ``(..., 4)`` = ``(x0, x1, y0, y1)`` (slab method); ``inf`` entry where the line misses."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ix = np.where(ux != 0, 1.0 / ux, np.inf)
        iy = np.where(uy != 0, 1.0 / uy, np.inf)
        tx0, tx1 = box[:, 0] * ix, box[:, 1] * ix
        ty0, ty1 = box[:, 2] * iy, box[:, 3] * iy
        tx0 = np.where(ux != 0, tx0, np.where((box[:, 0] < 0) & (box[:, 1] > 0), -np.inf, np.inf))
        tx1 = np.where(ux != 0, tx1, np.where((box[:, 0] < 0) & (box[:, 1] > 0), np.inf, -np.inf))
        ty0 = np.where(uy != 0, ty0, np.where((box[:, 2] < 0) & (box[:, 3] > 0), -np.inf, np.inf))
        ty1 = np.where(uy != 0, ty1, np.where((box[:, 2] < 0) & (box[:, 3] > 0), np.inf, -np.inf))
    t_in = np.maximum(np.minimum(tx0, tx1), np.minimum(ty0, ty1))
    t_out = np.minimum(np.maximum(tx0, tx1), np.maximum(ty0, ty1))
    return t_in, t_out


def ray_cells(
    origin_rc: tuple[float, float],
    end_rc: np.ndarray,
    t_end: np.ndarray,
    grid_shape: tuple[int, int],
) -> np.ndarray:
    """Flat indices of every cell crossed by rays ``origin + t (end - origin)``, ``0 < t < t_end``.

    The cells of an exact grid traversal of every ray, united (module docstring), plus the cell
    holding the origin.

    Args:
        origin_rc: continuous ``(row, col)`` of the ray origin; must lie inside the grid.
        end_rc: ``(R, 2)`` continuous ``(row, col)`` of the ray ends (``t = 1``).
        t_end: ``(R,)`` where to stop each ray, in units of ``end - origin``.
        grid_shape: ``(H, W)``.

    Returns:
        1-D int64 flat indices into ``H × W``, unique and sorted, inside the grid only.
    """
    h, w = grid_shape
    r0, c0 = float(origin_rc[0]), float(origin_rc[1])
    if not (0 <= r0 < h and 0 <= c0 < w):
        raise ShapeError(f"ray origin {origin_rc} lies outside the {h}x{w} grid")
    end_rc = np.asarray(end_rc, dtype=np.float64).reshape(-1, 2)
    t_end = np.broadcast_to(np.asarray(t_end, dtype=np.float64), (len(end_rc),))
    dr, dc = end_rc[:, 0] - r0, end_rc[:, 1] - c0
    dr0, dc0 = dr, dc
    length = np.hypot(dr, dc) * t_end
    if len(end_rc) == 0:
        return np.zeros(0, dtype=np.int64)
    # The cells touching the origin that the rays start in: nudged along each ray, so that an
    # origin on a grid line or corner picks the cells the rays leave into (one per sign pattern).
    eps = 1e-6
    marked = np.zeros(h * w, dtype=bool)
    pattern = np.bincount(
        (np.sign(dr) + 1).astype(np.int64) * 3 + (np.sign(dc) + 1).astype(np.int64), minlength=9
    )
    for p in np.flatnonzero(pattern):
        sr, sc = p // 3 - 1, p % 3 - 1
        r = min(max(int(np.floor(r0 + eps * sr)), 0), h - 1)
        c = min(max(int(np.floor(c0 + eps * sc)), 0), w - 1)
        marked[r * w + c] = True
    keep = (length > 0) & np.isfinite(length)
    if not keep.any():
        return np.flatnonzero(marked).astype(np.int64)
    if not keep.all():
        dr, dc, length = dr[keep], dc[keep], length[keep]
    # A ray along a grid line through the origin lies on the border of its cells' intervals; it
    # belongs to the cells on the line's upper side (the floor convention of the traversal).
    for along, o_on, o_other, d_on, d_other, n_other in (
        (0, r0, c0, dr, dc, w),
        (1, c0, r0, dc, dr, h),
    ):
        if o_on != np.floor(o_on):
            continue
        for sign in (1.0, -1.0):
            sel = (d_on == 0) & (np.sign(d_other) == sign)
            if not sel.any():
                continue
            reach = float(length[sel].max())
            if sign > 0:
                k = np.arange(np.floor(o_other) + 1, np.ceil(o_other + reach))
                idx = k
            else:
                k = np.arange(np.ceil(o_other) - 1, np.floor(o_other - reach), -1)
                idx = k - 1
            idx = idx[(idx >= 0) & (idx < n_other)].astype(np.int64)
            line = int(o_on)
            marked[line * w + idx if along == 0 else idx * w + line] = True
    # The cell holding a ray's end is crossed (the ray ends inside it); no bound needed there.
    # An end on the lower grid line of its cell only touches that cell: left to the tests below.
    fl = np.floor(end_rc)
    on_line = ((fl[:, 0] == end_rc[:, 0]) & (dr0 > 0)) | ((fl[:, 1] == end_rc[:, 1]) & (dc0 > 0))
    reached = keep & (t_end >= 1.0) & ~on_line
    e = fl[reached].astype(np.int64)
    inside = (e[:, 0] >= 0) & (e[:, 0] < h) & (e[:, 1] >= 0) & (e[:, 1] < w)
    marked[e[inside, 0] * w + e[inside, 1]] = True
    # Cells beyond a ray's end are not crossed; those beyond the grid border are never asked.
    phi = np.arctan2(dc, dr)
    order = np.argsort(phi)
    phi, length = phi[order], length[order]
    dr, dc = dr[order], dc[order]
    # Rays of one azimuth: the longest crosses every cell the others cross.
    first = np.flatnonzero(np.concatenate([[True], phi[1:] != phi[:-1]]))
    if len(first) < len(phi):
        length = np.maximum.reduceat(length, first)
        phi, dr, dc = phi[first], dr[first], dc[first]
    norm = np.hypot(dr, dc)
    ur, uc = dr / norm, dc / norm
    # Azimuths extended by a half turn on each side, so that every cell's interval is one run.
    n_lo = int(np.searchsorted(phi, np.pi / 2, side="right"))
    n_hi = int(np.searchsorted(phi, -np.pi / 2, side="left"))
    src = np.concatenate([np.arange(n_lo, len(phi)), np.arange(len(phi)), np.arange(n_hi)])
    phi_x = np.concatenate([phi[n_lo:] - 2 * np.pi, phi, phi[:n_hi] + 2 * np.pi])
    len_x = length[src]
    table = _range_max(len_x)
    flat, box, a_lo, a_hi, d_near, d_far = _cell_geometry(r0, c0, h, w)
    lo = np.searchsorted(phi_x, a_lo, side="right")
    hi = np.searchsorted(phi_x, a_hi, side="left")
    cand = np.flatnonzero((hi > lo) & ~marked[flat])
    longest = _query_max(table, lo[cand], hi[cand])
    marked[flat[cand[longest > d_far[cand]]]] = True
    cells = cand[(longest > d_near[cand]) & (longest <= d_far[cand])]
    if len(cells):
        # Undecided by the bounds: every ray of the interval longer than the nearest point, exactly.
        n = hi[cells] - lo[cells]
        pair = np.repeat(cells, n)
        k = np.repeat(lo[cells] - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(n.sum())
        long_enough = len_x[k] > d_near[pair]
        pair, j = pair[long_enough], src[k[long_enough]]
        t_in, t_out = _entry(ur[j], uc[j], box[pair])
        # a ray ending on the cell's border does not enter it: its entry must lie before its end
        # by more than the rounding of the slab distances
        enters = (t_in < t_out) & (t_in < length[j] - 1e-9 * (1.0 + length[j]))
        marked[flat[pair[enters]]] = True
    return np.flatnonzero(marked).astype(np.int64)
