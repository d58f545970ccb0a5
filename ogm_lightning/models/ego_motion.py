"""The ego-motion baseline and the rigid motion of an ego-centred grid (pure torch, batched).

Conventions (those of :mod:`ogm_lightning.data.geometry`, which every world and importer uses):

* a **pose** is ``(x, y, yaw)`` in metres and radians in a fixed frame of the recording; the ego
  frame has ``x`` forward and ``y`` to the left;
* a grid ``(H, W)`` of ``cell_size`` metres is centred on the ego and aligned with its frame:
  column ``j`` grows with ``x`` (ahead), row ``i`` grows with ``−y`` (towards the ego's right);
  the centre of cell ``(i, j)`` is the ego-frame point
  ``x = (j + 0.5 − W/2)·cell_size``, ``y = (H/2 − i − 0.5)·cell_size``.

A **cell map** ``(lin, shift)`` is an affine map of cell positions written in centred cell
coordinates ``p = (col − (W − 1)/2, row − (H − 1)/2)``: ``p ↦ lin @ p + shift`` with ``lin``
``(..., 2, 2)`` a rotation and ``shift`` ``(..., 2)`` in cells. The motion of the grid from a
frame ``L`` to a later frame ``k`` is the map from the cells of ``k`` to the positions in ``L``
they show (a backward map): a static wall is at the same world point in both, so frame ``k``
shows at cell ``p`` what ``L`` shows at ``map(p)``.

The **ego-motion baseline** (:func:`ego_motion_baseline`) is the last observed grid moved by the
ego motion extrapolated from the context alone (constant velocity and yaw rate from the context
poses, else the constant shift estimated from the context grids by cross-correlation), resampled
once per horizon; cells with no source are unknown and the ego box stays in place.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from ogm_lightning.channels import CHANNELS, OCCUPANCY, OCCUPANCY_THRESHOLDS
from ogm_lightning.errors import ConfigError, ShapeError, unknown_name

__all__ = [
    "RESAMPLING_MODES",
    "apply_map",
    "compose_maps",
    "ego_box",
    "ego_motion_baseline",
    "ego_motion_flow",
    "estimate_shift",
    "extrapolate_poses",
    "future_motion",
    "identity_map",
    "invert_map",
    "keep_box",
    "map_points",
    "move_grid",
    "pose_cell_map",
    "relative_pose",
    "sample",
    "se2_compose",
    "se2_inverse",
    "splat",
    "unknown_fill",
]

RESAMPLING_MODES = ("bilinear", "nearest", "splat")
"""How a grid is moved: gather bilinearly, gather the nearest cell, or splat forward."""

CellMap = tuple[Tensor, Tensor]
"""``(lin (..., 2, 2), shift (..., 2))``: ``p ↦ lin @ p + shift`` in centred cell coordinates."""


# -------------------------------------------------------------------------------------- SE(2)
def wrap_angle(angle: Tensor) -> Tensor:
    """Angles (radians) wrapped to ``[−π, π)``."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def se2_compose(a: Tensor, b: Tensor) -> Tensor:
    """Pose of frame ``b`` (given in frame ``a``) in ``a``'s parent, ``a ∘ b``: ``(..., 3)``."""
    c, s = torch.cos(a[..., 2]), torch.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return torch.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], dim=-1)


def se2_inverse(p: Tensor) -> Tensor:
    """The parent frame expressed in the frame ``p``: ``(..., 3)``."""
    c, s = torch.cos(p[..., 2]), torch.sin(p[..., 2])
    x = -(c * p[..., 0] + s * p[..., 1])
    y = s * p[..., 0] - c * p[..., 1]
    return torch.stack([x, y, wrap_angle(-p[..., 2])], dim=-1)


def relative_pose(reference: Tensor, target: Tensor) -> Tensor:
    """Pose of ``target`` in the frame ``reference`` (both ``(..., 3)`` in one parent)."""
    return se2_compose(se2_inverse(reference), target)


def _check_poses(poses: Tensor, name: str) -> None:
    if poses.dim() != 3 or poses.shape[-1] != 3:
        raise ShapeError(f"{name} must be (B, T, 3) = (x, y, yaw), got {tuple(poses.shape)}")


def extrapolate_poses(context_poses: Tensor, horizon: int) -> Tensor:
    """Future ego poses at constant velocity and yaw rate, from the context poses only.

    The step is the mean over the context of the body-frame increments
    ``relative_pose(P[t − 1], P[t])`` (yaw increments wrapped to ``[−π, π)``, so a heading
    crossing ±π is a small turn), applied ``horizon`` times after the last pose: a straight line
    at constant speed, an arc at constant speed and yaw rate. One context pose gives a standing
    ego.

    Args:
        context_poses: ``(B, τ, 3)`` ``(x, y, yaw)`` in metres / radians, τ ≥ 1.
        horizon: number of future frames (≥ 0).

    Returns:
        ``(B, horizon, 3)``: the poses of the frames ``τ … τ + horizon − 1``, yaw in ``[−π, π)``.
    """
    _check_poses(context_poses, "context_poses")
    if horizon < 0:
        raise ConfigError(f"horizon must be >= 0, got {horizon}")
    last = context_poses[:, -1]
    if context_poses.shape[1] < 2:
        step = torch.zeros_like(last)
    else:
        step = relative_pose(context_poses[:, :-1], context_poses[:, 1:]).mean(dim=1)
    out, pose = [], last
    for _ in range(horizon):
        pose = se2_compose(pose, step)
        out.append(pose)
    if not out:
        return context_poses.new_zeros(context_poses.shape[0], 0, 3)
    return torch.stack(out, dim=1)


# ----------------------------------------------------------------------------------- cell maps
def identity_map(shape: Sequence[int], like: Tensor) -> CellMap:
    """The identity cell map of batch shape ``shape`` (dtype and device of ``like``)."""
    lin = torch.eye(2, dtype=like.dtype, device=like.device).expand(*shape, 2, 2).clone()
    return lin, like.new_zeros(*shape, 2)


def pose_cell_map(relative: Tensor, cell_size: float = 1 / 3) -> CellMap:
    """Cell map of a relative pose: cells of frame ``k`` → positions in frame ``L``.

    Args:
        relative: ``(..., 3)``, the pose of frame ``k`` in frame ``L`` (``relative_pose(P_L,
            P_k)``), metres / radians.
        cell_size: metres per cell.

    Returns:
        ``(lin (..., 2, 2), shift (..., 2))``. A point ``(x, y)`` of frame ``k`` is
        ``R(yaw)(x, y) + t`` in frame ``L``; with ``col ∝ x`` and ``row ∝ −y`` that is
        ``lin = [[cos, sin], [−sin, cos]]``, ``shift = (t_x, −t_y) / cell_size``.
    """
    c, s = torch.cos(relative[..., 2]), torch.sin(relative[..., 2])
    lin = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], dim=-2)
    shift = torch.stack([relative[..., 0], -relative[..., 1]], dim=-1) / cell_size
    return lin, shift


def compose_maps(outer: CellMap, inner: CellMap) -> CellMap:
    """``p ↦ outer(inner(p))``."""
    lo, so = outer
    li, si = inner
    return lo @ li, (lo @ si.unsqueeze(-1)).squeeze(-1) + so


def invert_map(m: CellMap) -> CellMap:
    """The inverse of a rigid cell map (``lin`` a rotation: its inverse is its transpose)."""
    lin, shift = m
    inv = lin.transpose(-1, -2)
    return inv, -(inv @ shift.unsqueeze(-1)).squeeze(-1)


def _centred(h: int, w: int, like: Tensor) -> Tensor:
    """``(2, H, W)`` centred cell coordinates ``(col − (W − 1)/2, row − (H − 1)/2)``."""
    rows = torch.arange(h, dtype=like.dtype, device=like.device) - (h - 1) / 2
    cols = torch.arange(w, dtype=like.dtype, device=like.device) - (w - 1) / 2
    return torch.stack([cols.view(1, w).expand(h, w), rows.view(h, 1).expand(h, w)])


def apply_map(m: CellMap, h: int, w: int) -> Tensor:
    """Absolute positions ``(col, row)`` ``(N, 2, H, W)`` (cell index units) that the cells of an
    ``H × W`` grid are mapped to by ``m`` (``lin (N, 2, 2)``, ``shift (N, 2)``)."""
    lin, shift = m
    p = _centred(h, w, shift)
    q = torch.einsum("nij,jhw->nihw", lin, p) + shift[:, :, None, None]
    offset = torch.tensor([(w - 1) / 2, (h - 1) / 2], dtype=q.dtype, device=q.device)
    return q + offset.view(1, 2, 1, 1)


def map_points(m: CellMap, points: Tensor, h: int, w: int) -> Tensor:
    """Apply ``m`` (``(N, 2, 2)``, ``(N, 2)``) to absolute positions ``points (N, 2, H', W')``."""
    lin, shift = m
    offset = torch.tensor([(w - 1) / 2, (h - 1) / 2], dtype=points.dtype, device=points.device)
    p = points - offset.view(1, 2, 1, 1)
    q = torch.einsum("nij,njhw->nihw", lin, p) + shift[:, :, None, None]
    return q + offset.view(1, 2, 1, 1)


# ---------------------------------------------------------------------------------- resampling
def unknown_fill(channels: Sequence[str], like: Tensor) -> Tensor:
    """``(C,)`` value of an exposed (unobserved) cell per channel: occupancy 0.5, the
    ``unknown`` class 1, every other class 0."""
    values = [0.5 if c == OCCUPANCY else 1.0 if c == "unknown" else 0.0 for c in channels]
    return torch.tensor(values, dtype=like.dtype, device=like.device)


def _gather(grid: Tensor, xi: Tensor, yi: Tensor, fill: Tensor) -> Tensor:
    """``grid (N, C, H, W)`` at integer positions ``(xi, yi) (N, H', W')``; ``fill`` outside."""
    n, c, h, w = grid.shape
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    index = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).reshape(n, 1, -1)
    value = grid.reshape(n, c, h * w).gather(2, index.expand(n, c, index.shape[-1]))
    value = value.view(n, c, *xi.shape[1:])
    return torch.where(inside.unsqueeze(1), value, fill.view(1, c, 1, 1).to(value))


def sample(grid: Tensor, source: Tensor, mode: str, fill: Tensor) -> Tensor:
    """Gather ``grid`` at ``source``: ``out[:, :, y, x] = grid[:, :, source_y, source_x]``.

    Args:
        grid: ``(N, C, H, W)``.
        source: ``(N, 2, H, W)`` absolute positions ``(col, row)`` in cell index units (the cell
            ``(i, j)`` sits at ``(j, i)``).
        mode: ``bilinear`` (the interpolation of ``grid_sample(..., align_corners=True)``; weights
            exactly 1 and 0 at integer positions) or ``nearest`` (the cell whose centre is
            nearest, ties to the larger index).
        fill: ``(C,)`` value of positions outside the grid (for ``bilinear``: of each outside
            corner).

    Returns:
        ``(N, C, H, W)``.
    """
    sx, sy = source[:, 0], source[:, 1]
    if mode == "nearest":
        return _gather(grid, torch.floor(sx + 0.5).long(), torch.floor(sy + 0.5).long(), fill)
    if mode != "bilinear":
        raise unknown_name("gather mode", mode, ["bilinear", "nearest"])
    x0, y0 = sx.floor(), sy.floor()
    fx, fy = sx - x0, sy - y0
    out = grid.new_zeros(grid.shape[0], grid.shape[1], *sx.shape[1:])
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            value = _gather(grid, (x0 + dx).long(), (y0 + dy).long(), fill)
            out = out + (wx * wy).unsqueeze(1) * value
    return out


def splat(grid: Tensor, target: Tensor, fill: Tensor) -> Tensor:
    """Forward bilinear splatting: each cell of ``grid`` sends its values to ``target``.

    Cell ``(i, j)`` adds ``w · grid[:, :, i, j]`` to the four cells around ``target[:, :, i, j]``
    with its bilinear weights ``w`` (summing to 1). A cell receiving the total weight ``s`` gets
    ``(Σ w·v + max(1 − s, 0)·fill) / max(s, 1)``: where every cell receives weight 1 (a
    translation, inside the grid) the sum of the values is kept exactly (the occupied mass is
    conserved); cells reached by nothing are ``fill`` (unknown); where sources collide
    (``s > 1``) their values are averaged, so the output stays in [0, 1] and one-hot channels keep
    summing to 1. Differentiable in ``grid`` and ``target``.

    Args:
        grid: ``(N, C, H, W)``.
        target: ``(N, 2, H, W)`` absolute positions ``(col, row)`` where each cell goes.
        fill: ``(C,)`` value of a cell no source reaches.

    Returns:
        ``(N, C, H, W)``.
    """
    n, c, h, w = grid.shape
    tx, ty = target[:, 0].reshape(n, -1), target[:, 1].reshape(n, -1)
    x0, y0 = tx.floor(), ty.floor()
    fx, fy = tx - x0, ty - y0
    values = torch.cat([grid.reshape(n, c, h * w), grid.new_ones(n, 1, h * w)], dim=1)
    acc = grid.new_zeros(n, c + 1, h * w + 1)  # the extra slot receives what leaves the grid
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            xi, yi = (x0 + dx).long(), (y0 + dy).long()
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            index = torch.where(inside, yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1), h * w)
            acc = acc.scatter_add(
                2, index.unsqueeze(1).expand(n, c + 1, h * w), (wx * wy).unsqueeze(1) * values
            )
    acc = acc[:, :, : h * w].view(n, c + 1, h, w)
    total, weight = acc[:, :c], acc[:, c:]
    rest = (1 - weight).clamp(min=0)
    return (total + rest * fill.view(1, c, 1, 1).to(total)) / weight.clamp(min=1)


def move_grid(grid: Tensor, motion: CellMap, mode: str, fill: Tensor) -> Tensor:
    """``grid (N, C, H, W)`` moved by the rigid backward ``motion`` (``(N, 2, 2)``, ``(N, 2)``:
    the cells of the new frame → positions in ``grid``), once, by ``mode`` of
    :data:`RESAMPLING_MODES` (``splat`` sends every cell along the inverse map)."""
    h, w = grid.shape[-2:]
    if mode == "splat":
        return splat(grid, apply_map(invert_map(motion), h, w), fill)
    if mode not in RESAMPLING_MODES:
        raise unknown_name("resampling mode", mode, list(RESAMPLING_MODES))
    return sample(grid, apply_map(motion, h, w), mode, fill)


# ------------------------------------------------------------------------------------ ego box
def ego_box(occupancy: Tensor, *, certain: float = 1 - 1e-3, window: float = 0.25) -> Tensor:
    """The ego's own footprint, ``(B, H, W)`` bool, found in the context grids.

    The cells occupied (``≥ certain``) in every context frame that are 4-connected to the
    centre of the grid (where the ego's reference point sits, a cell corner for even sizes),
    within a centred window of ``window`` times the grid's sides: the footprint the worlds and
    importers paint into every frame. A sequence whose component reaches the window's edge (a
    large region that stays occupied, not an ego) or whose centre is not occupied throughout (a
    world without an ego footprint) gets no box.

    Args:
        occupancy: ``(B, τ, H, W)`` in [0, 1].
        certain: occupancy from which a cell counts as occupied.
        window: side of the search window as a fraction of the grid's sides.
    """
    if occupancy.dim() != 4:
        raise ShapeError(f"occupancy must be (B, τ, H, W), got {tuple(occupancy.shape)}")
    h, w = occupancy.shape[-2:]
    hh, hw = max(int(h * window / 2), 1), max(int(w * window / 2), 1)
    r0, r1, c0, c1 = (
        max(h // 2 - hh, 0),
        min(h // 2 + hh, h),
        max(w // 2 - hw, 0),
        min(w // 2 + hw, w),
    )
    inside = torch.zeros(h, w, dtype=torch.bool, device=occupancy.device)
    inside[r0:r1, c0:c1] = True
    candidate = (occupancy >= certain).all(dim=1) & inside
    box = torch.zeros_like(candidate)
    box[:, (h - 1) // 2 : h // 2 + 1, (w - 1) // 2 : w // 2 + 1] = True
    box = box & candidate
    kernel = torch.tensor([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=occupancy.dtype)
    kernel = kernel.to(occupancy.device).view(1, 1, 3, 3)
    for _ in range(h + w):
        grown = (F.conv2d(box.unsqueeze(1).to(occupancy.dtype), kernel, padding=1) > 0).squeeze(1)
        grown = grown & candidate
        if torch.equal(grown, box):
            break
        box = grown
    edge = inside.clone()
    edge[r0 + 1 : r1 - 1, c0 + 1 : c1 - 1] = False
    touches = (box & edge).flatten(1).any(dim=1)
    return box & ~touches.view(-1, 1, 1)


def free_fill(channels: Sequence[str], like: Tensor) -> Tensor:
    """``(C,)`` value of observed free space per channel: occupancy 0, the ``free`` class 1,
    every other class 0."""
    values = [1.0 if c == "free" else 0.0 for c in channels]
    return torch.tensor(values, dtype=like.dtype, device=like.device)


def vacate_box(last: Tensor, box: Tensor | None, free: Tensor) -> Tensor:
    """``last (N, C, H, W)`` with the cells of ``box`` (``(N, H, W)`` bool) set to ``free``
    ``(C,)``: the ground the ego stands on is road it drives off, so moving the frame carries
    free space there instead of a copy of the ego (which :func:`keep_box` puts back in place)."""
    if box is None:
        return last
    return torch.where(box.unsqueeze(1), free.view(1, -1, 1, 1).to(last), last)


def keep_box(moved: Tensor, last: Tensor, box: Tensor | None) -> Tensor:
    """``moved (N, C, H, W)`` with the cells of ``box`` (``(N, H, W)`` bool) taken from
    ``last``: the ego stays where it is in its own grid."""
    if box is None:
        return moved
    return torch.where(box.unsqueeze(1), last, moved)


# ----------------------------------------------------------------------- motion from the grids
def _correlation(a: Tensor, b: Tensor, max_shift: int) -> Tensor:
    """``C[n, dy, dx] = Σ_x a[n, x − d] b[n, x]`` for ``|dx|, |dy| ≤ max_shift`` (zero outside
    the grid), by FFT: ``(N, 2m + 1, 2m + 1)`` indexed ``[dy + m, dx + m]``."""
    n, h, w = a.shape
    ph, pw = h + max_shift, w + max_shift
    fa = torch.fft.rfft2(a, s=(ph, pw))
    fb = torch.fft.rfft2(b, s=(ph, pw))
    corr = torch.fft.irfft2(fb * fa.conj(), s=(ph, pw))  # corr[d] = Σ b[x] a[x − d], d mod size
    m = max_shift
    idx_y = torch.arange(-m, m + 1, device=a.device) % ph
    idx_x = torch.arange(-m, m + 1, device=a.device) % pw
    return corr[:, idx_y][:, :, idx_x]


def estimate_shift(
    occupancy: Tensor,
    *,
    max_shift: int = 6,
    pairs: int = 4,
    subcell: bool = True,
    exclude: Tensor | None = None,
) -> Tensor:
    """The constant per-frame shift of the grid content, estimated from the context grids.

    For each of the last ``pairs`` pairs of consecutive context frames, the shift ``d`` maximising
    the cross-correlation ``Σ_x a(x − d) b(x)`` of their occupied cells (``≥ 2/3``, the cells of
    ``exclude`` left out), over ``|d_x|, |d_y| ≤ max_shift``; with ``subcell`` refined per axis
    by the vertex of the parabola through the peak and its two neighbours (within ±0.5 cell).
    The result is the per-component median over the pairs (the mean of the two middle values for
    an even count). A pair with no occupied cells counts as no shift.

    Args:
        occupancy: ``(B, τ, H, W)`` in [0, 1], τ ≥ 2 (τ = 1 gives zero).
        max_shift: search radius in cells per frame.
        pairs: number of last frame pairs used.
        subcell: refine the integer peak to a fraction of a cell.
        exclude: optional ``(B, H, W)`` bool cells left out (the ego box).

    Returns:
        ``(B, 2)`` shift ``(d_col, d_row)`` in cells per frame: frame ``t + 1`` shows at cell
        ``x`` what frame ``t`` shows at ``x − d``.
    """
    if occupancy.dim() != 4:
        raise ShapeError(f"occupancy must be (B, τ, H, W), got {tuple(occupancy.shape)}")
    if max_shift < 0 or pairs < 1:
        raise ConfigError(f"need max_shift >= 0 and pairs >= 1, got {max_shift}, {pairs}")
    b, tau, h, w = occupancy.shape
    if tau < 2:
        return occupancy.new_zeros(b, 2)
    occ = (occupancy >= OCCUPANCY_THRESHOLDS[1]).to(occupancy.dtype)
    if exclude is not None:
        occ = occ * (~exclude).unsqueeze(1).to(occ.dtype)
    k = min(pairs, tau - 1)
    a = occ[:, -k - 1 : -1].reshape(b * k, h, w)
    bb = occ[:, -k:].reshape(b * k, h, w)
    m = max_shift
    corr = _correlation(a, bb, m)  # (B·k, 2m + 1, 2m + 1)
    flat = corr.reshape(b * k, -1).argmax(dim=1)
    iy, ix = flat // (2 * m + 1), flat % (2 * m + 1)
    shift = torch.stack([ix, iy], dim=-1).to(occupancy.dtype) - m
    if subcell and m > 0:
        rows = torch.arange(b * k, device=occupancy.device)

        def vertex(cm: Tensor, c0: Tensor, cp: Tensor) -> Tensor:
            den = cm - 2 * c0 + cp
            off = torch.where(den < 0, 0.5 * (cm - cp) / den.where(den < 0, -1.0), 0.0)
            return off.clamp(-0.5, 0.5)

        ixm, ixp = (ix - 1).clamp(0, 2 * m), (ix + 1).clamp(0, 2 * m)
        iym, iyp = (iy - 1).clamp(0, 2 * m), (iy + 1).clamp(0, 2 * m)
        c0 = corr[rows, iy, ix]
        dx = vertex(corr[rows, iy, ixm], c0, corr[rows, iy, ixp])
        dy = vertex(corr[rows, iym, ix], c0, corr[rows, iyp, ix])
        inner_x = (ix > 0) & (ix < 2 * m)
        inner_y = (iy > 0) & (iy < 2 * m)
        shift = shift + torch.stack([dx * inner_x, dy * inner_y], dim=-1)
    empty = occ[:, -k:].flatten(2).sum(-1).reshape(b * k) == 0
    shift = torch.where(empty.unsqueeze(-1), 0.0, shift)
    return torch.quantile(shift.view(b, k, 2), 0.5, dim=1)


# ------------------------------------------------------------------------------- the baseline
def _resolve_channels(c: int, channels: Sequence[str] | None) -> list[str]:
    if channels is not None:
        names = list(channels)
        if len(names) != c:
            raise ShapeError(f"{len(names)} channel names given for {c} channels")
        return names
    if c == len(CHANNELS):
        return list(CHANNELS)
    if c == 1:
        return [OCCUPANCY]
    raise ShapeError(
        f"context has {c} channels; pass channels=... (the canonical {len(CHANNELS)} or "
        f"occupancy alone are recognised)"
    )


def future_motion(
    context: Tensor,
    horizon: int,
    *,
    poses: Tensor | None = None,
    cell_size: float = 1 / 3,
    occupancy_index: int = 0,
    exclude: Tensor | None = None,
    max_shift: int = 6,
    subcell: bool = True,
) -> CellMap:
    """Backward cell maps ``(B, horizon, 2, 2)``, ``(B, horizon, 2)`` from each future frame
    ``k = 1 … horizon`` after the last context frame to that frame: from the poses extrapolated at
    constant velocity and yaw rate (:func:`extrapolate_poses`), or without poses ``k`` times the
    shift estimated from the context grids (:func:`estimate_shift`, yaw 0).

    Args:
        context: ``(B, τ, C, H, W)``.
        poses: optional ``(B, T_p, 3)`` with ``T_p ≥ τ``; only the first τ (the context's) are read.
    """
    b, tau = context.shape[:2]
    steps = torch.arange(1, horizon + 1, dtype=context.dtype, device=context.device)
    if poses is not None:
        _check_poses(poses, "poses")
        if poses.shape[0] != b or poses.shape[1] < tau:
            raise ShapeError(
                f"poses must be (B={b}, T >= {tau}, 3) for a context of {tau} frames, got "
                f"{tuple(poses.shape)}"
            )
        ctx = poses[:, :tau].to(context.dtype)
        future = extrapolate_poses(ctx, horizon)
        rel = relative_pose(ctx[:, -1:].expand_as(future), future)
        return pose_cell_map(rel, cell_size)
    occ = context[:, :, occupancy_index]
    d = estimate_shift(occ, max_shift=max_shift, subcell=subcell, exclude=exclude)
    lin = torch.eye(2, dtype=context.dtype, device=context.device).expand(b, horizon, 2, 2)
    return lin.clone(), -steps.view(1, -1, 1) * d.unsqueeze(1)


def _baseline_motion(
    context: Tensor,
    horizon: int,
    poses: Tensor | None,
    channels: Sequence[str] | None,
    cell_size: float,
    ego_mask: Tensor | None,
    max_shift: int,
    subcell: bool,
) -> tuple[list[str], Tensor, Tensor, Tensor]:
    """What :func:`ego_motion_baseline` and :func:`ego_motion_flow` share: the channel names, the
    ego box ``(B, H, W)`` and the maps ``(lin, shift)`` of :func:`future_motion` from each future
    frame's cells to the last context frame."""
    if context.dim() != 5:
        raise ShapeError(f"context must be (B, τ, C, H, W), got {tuple(context.shape)}")
    b, _, c, h, w = context.shape
    names = list(_resolve_channels(c, channels))
    if OCCUPANCY not in names:
        raise ShapeError(f"the ego-motion baseline needs an {OCCUPANCY!r} channel, got {names}")
    occ_index = names.index(OCCUPANCY)
    if ego_mask is None:
        box = ego_box(context[:, :, occ_index])
    else:
        box = ego_mask.to(device=context.device, dtype=torch.bool).expand(b, h, w)
    lin, shift = future_motion(
        context, horizon, poses=poses, cell_size=cell_size, occupancy_index=occ_index,
        exclude=box, max_shift=max_shift, subcell=subcell,
    )  # fmt: skip
    return names, box, lin, shift


def ego_motion_baseline(
    context: Tensor,
    horizon: int,
    *,
    poses: Tensor | None = None,
    mode: str = "nearest",
    channels: Sequence[str] | None = None,
    cell_size: float = 1 / 3,
    ego_mask: Tensor | None = None,
    max_shift: int = 6,
    subcell: bool = True,
) -> Tensor:
    """The last observed grid moved by the ego motion extrapolated from the context.

    Every future frame is one resampling of the last context frame by the motion from it
    (:func:`future_motion`: the context poses at constant velocity and yaw rate, or the shift
    estimated from the context grids); cells with no source are unknown (occupancy 0.5, class
    ``unknown``), the ego box stays in place, and the cells it leaves are free (the frame is
    moved with its ego footprint read as free road, :func:`vacate_box`).

    Args:
        context: ``(B, τ, C, H, W)`` in [0, 1], the observed frames.
        horizon: frames to predict.
        poses: optional ``(B, T_p ≥ τ, 3)`` ego poses ``(x, y, yaw)`` (metres, radians); only the
            context's are read.
        mode: a key of :data:`RESAMPLING_MODES`.
        channels: names of the ``C`` channels (default: the canonical seven for ``C = 7``,
            occupancy for ``C = 1``).
        cell_size: metres per cell (the poses' unit to cells).
        ego_mask: ``(H, W)`` or ``(B, H, W)`` bool ego footprint (default: :func:`ego_box` of the
            context's occupancy).
        max_shift, subcell: of :func:`estimate_shift` (without poses).

    Returns:
        ``(B, horizon, C, H, W)``.
    """
    if mode not in RESAMPLING_MODES:
        raise unknown_name("resampling mode", mode, list(RESAMPLING_MODES))
    names, box, lin, shift = _baseline_motion(
        context, horizon, poses, channels, cell_size, ego_mask, max_shift, subcell
    )
    b, _, c, h, w = context.shape
    last = context[:, -1]
    fill = unknown_fill(names, context)
    rep = last.unsqueeze(1).expand(b, horizon, c, h, w).reshape(b * horizon, c, h, w)
    box_rep = box.unsqueeze(1).expand(b, horizon, h, w).reshape(b * horizon, h, w)
    source = vacate_box(rep, box_rep, free_fill(names, context))
    moved = move_grid(source, (lin.reshape(-1, 2, 2), shift.reshape(-1, 2)), mode, fill)
    return keep_box(moved, rep, box_rep).view(b, horizon, c, h, w)


def ego_motion_flow(
    context: Tensor,
    horizon: int,
    *,
    poses: Tensor | None = None,
    channels: Sequence[str] | None = None,
    cell_size: float = 1 / 3,
    ego_mask: Tensor | None = None,
    max_shift: int = 6,
    subcell: bool = True,
) -> Tensor:
    """The backward flow of :func:`ego_motion_baseline`: ``(B, horizon, 2, H, W)`` in cells,
    channels ``(col, row)``, the content of cell ``x`` at future step ``k`` came from
    ``x + f_k(x)`` at step ``k − 1`` (the last context frame for ``k = 1``), the convention of the
    occupancy-flow metrics (:mod:`ogm_lightning.metrics.functional_flow`).

    With ``M_k`` the baseline's map from frame ``k``'s cells to the last context frame
    (:func:`future_motion`, ``M_0`` the identity), ``f_k(x) = M_{k−1}^{−1}(M_k(x)) − x``; the
    cells of the ego box, which the baseline keeps in place, have zero flow. The arguments are
    those of :func:`ego_motion_baseline`.
    """
    _, box, lin, shift = _baseline_motion(
        context, horizon, poses, channels, cell_size, ego_mask, max_shift, subcell
    )
    b, _, _, h, w = context.shape
    eye = identity_map((b, 1), context)
    prev = (torch.cat((eye[0], lin[:, :-1]), dim=1), torch.cat((eye[1], shift[:, :-1]), dim=1))
    step = compose_maps(invert_map(prev), (lin, shift))  # frame k cells -> frame k-1 positions
    flat = (step[0].reshape(-1, 2, 2), step[1].reshape(-1, 2))
    grid = torch.zeros(1, dtype=context.dtype, device=context.device)
    back = apply_map(flat, h, w) - apply_map(identity_map((b * horizon,), grid), h, w)
    flow = back.view(b, horizon, 2, h, w)
    return flow.masked_fill(box.view(b, 1, 1, h, w), 0.0)
