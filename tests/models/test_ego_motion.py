"""The ego-motion baseline and the rigid motion of the ego-centred grid, against independent
references: per-cell loops over the data package's numpy geometry, the evidential world's own
grid carrying (``resample_masses``) and its own ego trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS
from ogm_lightning.data.dempster_shafer.fusion import resample_masses
from ogm_lightning.data.geometry import grid_to_metric, metric_to_grid, relative_pose, to_parent
from ogm_lightning.data.worlds.evidential.params import EvidentialWorldParams
from ogm_lightning.data.worlds.evidential.scene import sample_scene
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models.ego_motion import (
    _correlation,
    ego_box,
    ego_motion_baseline,
    estimate_shift,
    extrapolate_poses,
    free_fill,
    move_grid,
    pose_cell_map,
    splat,
    unknown_fill,
)

CS = 1 / 3


def _loop_reference(grid: np.ndarray, rel: np.ndarray, mode: str, fill: np.ndarray) -> np.ndarray:
    """Per-cell loop: every cell centre of the new frame, in metres, mapped into the old frame
    with the data package's ``to_parent``, read there (nearest cell or bilinear between centres)."""
    c, h, w = grid.shape
    out = np.empty_like(grid)
    for i in range(h):
        for j in range(w):
            xy = grid_to_metric(np.array([i + 0.5, j + 0.5]), (h, w), CS)
            r, q = metric_to_grid(to_parent(xy, rel), (h, w), CS)
            if mode == "nearest":
                ri, ci = int(np.floor(r)), int(np.floor(q))
                inside = 0 <= ri < h and 0 <= ci < w
                out[:, i, j] = grid[:, ri, ci] if inside else fill
                continue
            fr, fc = r - 0.5, q - 0.5
            r0, c0 = int(np.floor(fr)), int(np.floor(fc))
            acc = np.zeros(c)
            for dr in (0, 1):
                for dc in (0, 1):
                    wt = (fr - r0 if dr else 1 - (fr - r0)) * (fc - c0 if dc else 1 - (fc - c0))
                    rr, cc = r0 + dr, c0 + dc
                    v = grid[:, rr, cc] if 0 <= rr < h and 0 <= cc < w else fill
                    acc += wt * v
            out[:, i, j] = acc
    return out


def _move(grid: torch.Tensor, rel, mode: str, fill: torch.Tensor | None = None) -> torch.Tensor:
    rel_t = torch.as_tensor(rel, dtype=grid.dtype).view(1, 3).expand(grid.shape[0], 3)
    fill = torch.full((grid.shape[1],), 0.5, dtype=grid.dtype) if fill is None else fill
    return move_grid(grid, pose_cell_map(rel_t, CS), mode, fill)


@pytest.mark.parametrize("mode", ["nearest", "bilinear"])
def test_rigid_resampling_matches_a_per_cell_loop(mode):
    g = torch.Generator().manual_seed(0)
    grid = torch.rand(1, 2, 9, 12, generator=g, dtype=torch.float64)
    rel = np.array([0.7, -0.4, 0.35])  # metres, metres, radians
    fill = torch.tensor([0.5, 0.25], dtype=torch.float64)
    ref = _loop_reference(grid[0].numpy(), rel, mode, fill.numpy())
    out = _move(grid, rel, mode, fill)[0].numpy()
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-9)


def test_nearest_matches_the_worlds_own_grid_carrying():
    """The evidential fuser carries its grid from frame to frame with ``resample_masses``: the
    same convention, so the same sign."""
    rng = np.random.default_rng(3)
    m = rng.dirichlet(np.ones(3), size=(16, 20))
    rel = np.array([1.3, 0.6, -0.2])
    ref, _ = resample_masses(m, rel, cell_size=CS, mode="nearest")
    grid = torch.from_numpy(m).permute(2, 0, 1).unsqueeze(0)
    out = _move(grid, rel, "nearest", torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    np.testing.assert_allclose(out[0].permute(1, 2, 0).numpy(), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["nearest", "bilinear", "splat"])
def test_an_integer_shift_is_exact(mode):
    g = torch.Generator().manual_seed(1)
    grid = torch.rand(2, 3, 12, 14, generator=g)
    # the ego 1 m (3 cells) ahead and 2/3 m (2 cells) to the left: the world moves 3 cells
    # towards column 0 and 2 cells towards the last row
    out = _move(grid, [1.0, 2 / 3, 0.0], mode)
    expected = torch.full_like(grid, 0.5)
    expected[..., 2:, :11] = grid[..., :10, 3:]
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("mode", ["nearest", "bilinear", "splat"])
def test_a_quarter_turn_is_exact(mode):
    g = torch.Generator().manual_seed(2)
    grid = torch.rand(1, 2, 10, 10, generator=g, dtype=torch.float64)
    out = _move(grid, [0.0, 0.0, math.pi / 2], mode)  # the ego turned left by 90°
    # the new frame's x axis is the old y axis: what was to the left is now ahead
    expected = torch.rot90(grid, k=-1, dims=(-2, -1))  # clockwise in the picture
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-9)


def test_a_fractional_shift_of_a_ramp_stays_a_ramp():
    h, w = 8, 16
    ramp = torch.arange(w, dtype=torch.float64).expand(1, 1, h, w) / w
    out = _move(ramp, [0.5 * CS, 0.0, 0.0], "bilinear")  # half a cell ahead
    torch.testing.assert_close(out[..., :-1], ramp[..., :-1] + 0.5 / w, rtol=0, atol=1e-9)
    splatted = _move(ramp, [0.5 * CS, 0.0, 0.0], "splat")
    torch.testing.assert_close(splatted[..., 1:-1], out[..., 1:-1], rtol=0, atol=1e-9)


def test_splatting_conserves_occupied_mass_and_fills_exposed_cells():
    g = torch.Generator().manual_seed(4)
    grid = torch.zeros(1, 1, 16, 16)
    grid[..., 5:11, 5:11] = torch.rand(6, 6, generator=g)
    target = torch.stack(
        torch.meshgrid(torch.arange(16.0), torch.arange(16.0), indexing="xy")
    ).unsqueeze(0) + torch.tensor([1.3, -0.6]).view(1, 2, 1, 1)
    out = splat(grid, target, torch.tensor([0.0]))
    torch.testing.assert_close(out.sum(), grid.sum(), rtol=1e-6, atol=0)
    unknown = splat(torch.zeros(1, 1, 16, 16), target, torch.tensor([0.5]))
    assert torch.equal(unknown[..., 0], torch.full((1, 1, 16), 0.5))  # no source reaches
    # the last row receives weight 0.4 from its own row: 0.6 of it is unknown
    torch.testing.assert_close(unknown[..., -1, 2:], torch.full((1, 1, 14), 0.3))
    assert float(unknown[..., 3:12, 3:12].abs().max()) < 1e-6  # fully reached cells: the values


def _canonical(occ: torch.Tensor) -> torch.Tensor:
    """Seven canonical channels of an occupancy grid ``(B, T, H, W)`` (0 / 0.5 / 1)."""
    out = torch.zeros(*occ.shape[:2], len(CHANNELS), *occ.shape[2:])
    out[:, :, 0] = occ
    out[:, :, CHANNEL_INDEX["free"]] = (occ == 0).float()
    out[:, :, CHANNEL_INDEX["unknown"]] = (occ == 0.5).float()
    out[:, :, CHANNEL_INDEX["static"]] = (occ == 1).float()
    return out


def _street(shift: int, frames: int = 5, size: int = 32, seed: int = 0) -> torch.Tensor:
    """Occupancy ``(1, frames, size, size)``: random obstacles moving ``shift`` cells towards
    column 0 per frame, free elsewhere, an ego box of occupied cells at the centre."""
    g = torch.Generator().manual_seed(seed)
    world = (torch.rand(size, size + shift * frames + 8, generator=g) > 0.9).float()
    occ = torch.stack([world[:, k * shift : k * shift + size] for k in range(frames)])
    c = size // 2
    occ[:, c - 2 : c + 2, c - 3 : c + 3] = 1.0
    return occ.unsqueeze(0)


def test_baseline_exposed_cells_are_unknown_and_the_ego_box_stays():
    occ = _street(shift=2)
    ctx = _canonical(occ)
    out = ego_motion_baseline(ctx, 3, mode="nearest")
    # the shift is recovered: frame k is the last frame moved 2k cells towards column 0
    last = ctx[0, -1]
    for k in range(1, 4):
        pred = out[0, k - 1]
        c = 16
        box = torch.zeros(32, 32, dtype=torch.bool)
        box[c - 2 : c + 2, c - 3 : c + 3] = True
        assert torch.equal(pred[:, box], last[:, box])  # the ego box kept
        exposed = pred[:, :, 32 - 2 * k :]
        assert torch.equal(exposed, unknown_fill(CHANNELS, pred).view(-1, 1, 1).expand_as(exposed))
        inner = ~box[:, : 32 - 2 * k]
        moved = last[:, :, 2 * k :]
        vacated = box[:, 2 * k :] & inner  # the cells whose source is the ego's footprint
        kept = inner & ~vacated
        assert torch.equal(pred[:, :, : 32 - 2 * k][:, kept], moved[:, kept])
        free = free_fill(CHANNELS, pred).view(-1, 1)
        assert vacated.any() and torch.equal(
            pred[:, :, : 32 - 2 * k][:, vacated], free.expand(-1, int(vacated.sum()))
        )  # no copy of the ego left behind: the ground it drove off is free
    torch.testing.assert_close(out[:, :, 1:].sum(dim=2), torch.ones(1, 3, 32, 32))


def test_ego_box_is_found_in_the_context_grids():
    occ = _street(shift=2)
    box = ego_box(occ)
    expected = torch.zeros(1, 32, 32, dtype=torch.bool)
    expected[:, 14:18, 13:19] = True
    # obstacles moving through never stay put, so only the painted footprint remains
    assert torch.equal(box, expected)
    assert not ego_box(torch.zeros(2, 3, 16, 16)).any()


def test_correlation_matches_brute_force():
    g = torch.Generator().manual_seed(5)
    a = (torch.rand(3, 11, 13, generator=g) > 0.7).double()
    b = (torch.rand(3, 11, 13, generator=g) > 0.7).double()
    m = 3
    corr = _correlation(a, b, m)
    ref = torch.zeros(3, 2 * m + 1, 2 * m + 1, dtype=torch.float64)
    for dy in range(-m, m + 1):
        for dx in range(-m, m + 1):
            for y in range(11):
                for x in range(13):
                    ys, xs = y - dy, x - dx
                    if 0 <= ys < 11 and 0 <= xs < 13:
                        ref[:, dy + m, dx + m] += a[:, ys, xs] * b[:, y, x]
    torch.testing.assert_close(corr, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("shift", [(-3, 1), (2, 0), (0, -2)])
def test_shift_estimation_recovers_a_planted_shift(shift):
    g = torch.Generator().manual_seed(6)
    base = (torch.rand(2, 40, 48, generator=g) > 0.9).float()
    seq = torch.stack([torch.roll(base, (k * shift[1], k * shift[0]), (1, 2)) for k in range(5)], 1)
    est = estimate_shift(seq, subcell=False)
    assert torch.equal(est, torch.tensor([shift, shift], dtype=torch.float32))
    torch.testing.assert_close(estimate_shift(seq), est, rtol=0, atol=0.05)


def test_subcell_refinement_reads_a_half_cell_shift():
    # a smooth blob sampled at half-cell steps: the parabola's vertex is near 1.5 cells per frame
    ys, xs = torch.meshgrid(torch.arange(40.0), torch.arange(60.0), indexing="ij")
    frames = [
        (((xs - 20 - 1.5 * k) ** 2 + (ys - 20) ** 2) < 30).float() * 0.7 + 0.3 for k in range(5)
    ]
    est = estimate_shift(torch.stack(frames).unsqueeze(0), subcell=True)
    assert abs(float(est[0, 0]) - 1.5) < 0.3 and abs(float(est[0, 1])) < 0.1


def test_constant_velocity_and_yaw_rate_extrapolation():
    # an arc: speed 2 m per frame, yaw rate 0.3 rad per frame, heading crossing ±π
    yaw0, v, r = 2.8, 2.0, 0.3
    poses = []
    x = y = 0.0
    yaw = yaw0
    for _ in range(8):
        poses.append([x, y, (yaw + math.pi) % (2 * math.pi) - math.pi])
        # exact constant body-frame increment (chord of the arc)
        dx, dy = v * math.sin(r) / r, v * (1 - math.cos(r)) / r
        x, y = (
            x + math.cos(yaw) * dx - math.sin(yaw) * dy,
            y + math.sin(yaw) * dx + math.cos(yaw) * dy,
        )
        yaw += r
    p = torch.tensor(poses, dtype=torch.float64).unsqueeze(0)
    out = extrapolate_poses(p[:, :4], 4)
    diff = out - p[:, 4:]
    diff[..., 2] = (diff[..., 2] + math.pi) % (2 * math.pi) - math.pi
    torch.testing.assert_close(diff, torch.zeros_like(diff), rtol=0, atol=1e-9)
    assert extrapolate_poses(p[:, :1], 2).allclose(p[:, :1].expand(1, 2, 3))
    with pytest.raises(ShapeError):
        extrapolate_poses(p[0], 2)


def test_a_static_wall_stays_put_in_the_world_along_a_world_trajectory():
    """Parked cars of an evidential scene, rasterised in every ego frame of the world's own
    ego trajectory: the baseline moved by the (extrapolated) poses puts them where they are."""
    p = EvidentialWorldParams()
    t = np.arange(20) * 0.1
    scene = sample_scene(np.random.default_rng(11), t, p)
    ego, parked = scene.ego, scene.parked[:, :2]
    assert len(parked) > 0 and np.ptp(ego[:, 0]) > 1.0  # the ego moves past parked cars
    n = 96

    def raster(k: int) -> torch.Tensor:
        grid = torch.zeros(n, n)
        local = relative_pose(ego[k], np.column_stack([parked, np.zeros(len(parked))]))[:, :2]
        rc = np.floor(metric_to_grid(local, (n, n), CS)).astype(int)
        ok = (rc >= 0).all(1) & (rc < n).all(1)
        grid[rc[ok, 0], rc[ok, 1]] = 1.0
        return grid

    tau, horizon = 5, 10
    occ = torch.stack([raster(k) for k in range(tau + horizon)]).unsqueeze(0)
    poses = torch.from_numpy(ego[: tau + horizon]).unsqueeze(0)
    pred = ego_motion_baseline(occ[:, :tau].unsqueeze(2), horizon, poses=poses, mode="nearest")
    truth = extrapolate_poses(poses[:, :tau], horizon)
    drift = (truth[0, :, :2] - poses[0, tau:, :2]).norm(dim=-1).max()
    tol = int(math.ceil(float(drift) / CS)) + 1  # the world's speed is not quite constant
    hit = torch.nn.functional.max_pool2d(pred[0, :, 0].unsqueeze(1), 2 * tol + 1, 1, tol)
    for k in range(horizon):
        true_cells = occ[0, tau + k] > 0
        interior = true_cells.clone()
        interior[:tol + 1], interior[-tol - 1 :], interior[:, : tol + 1], interior[:, -tol - 1 :] = (
            False, False, False, False,
        )  # fmt: skip
        assert bool((hit[k, 0][interior] > 0).all()), k


def test_bad_inputs_raise_the_projects_errors():
    with pytest.raises(ShapeError, match="channels"):
        ego_motion_baseline(torch.zeros(1, 3, 4, 8, 8), 2)
    with pytest.raises(ConfigError, match="bilinear, nearest, splat"):
        ego_motion_baseline(torch.zeros(1, 3, 1, 8, 8), 2, mode="cubic")
    with pytest.raises(ShapeError, match="poses"):
        ego_motion_baseline(torch.zeros(1, 3, 1, 8, 8), 2, poses=torch.zeros(1, 2, 3))
