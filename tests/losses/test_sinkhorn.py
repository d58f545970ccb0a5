"""The grid Sinkhorn against geomloss, its empty-frame convention, gradients and the study's
sliding-square behaviour.

geomloss' reference is ``SamplesLoss("sinkhorn", p=2, blur, scaling, debias=True,
backend="tensorized")`` on the cell centres with the normalised grids as weights; the tensorized
backend is plain torch and needs no pykeops.

Tolerances (relative error against geomloss):
- float64: 1e-8 (observed <= 1e-12: both run the same iterations, only rounding differs);
- float32: 1e-3 (observed <= 5e-4, at blur >= 0.5 where the debiasing subtracts O(1e-2) terms to
  leave O(1e-4) values; geomloss itself is as far from a float64 reference there).
"""

from __future__ import annotations

import pytest
import torch

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.losses import (
    EMPTY_MASS,
    build_loss,
    epsilon_schedule,
    grid_to_measure,
    l1_loss,
    sinkhorn_divergence_geomloss,
    sinkhorn_divergence_grid,
    sinkhorn_l1_loss,
    sinkhorn_loss,
)

BLURS = (0.01, 0.05, 0.1, 0.5, 1.0)
RTOL64 = 1e-8
RTOL32 = 1e-3


def _frames(n_frames, h, w, dtype, seed=0):
    """Sparse, blobby grids (like occupancy) so that the divergences are far from 0."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n_frames, h, w, generator=g, dtype=torch.float64) ** 4
    x[0, : h // 2] = 0.0  # empty rows: log-weights of -inf inside the solver
    return x.to(dtype)


def _rel(a, b):
    a, b = a.detach(), b.detach()
    return float(((a - b).abs() / b.abs()).max())


def sliding_square(size: int, side: int, shifts):
    """The study's toy (section 4.1.1): a fixed square and the same square slid right by ``shifts``.

    Returns ``pred, target`` of shape ``(1, len(shifts), 1, size, size)``.
    """
    shifts = list(shifts)
    top, left = (size - side) // 2, 1
    target = torch.zeros(1, len(shifts), 1, size, size)
    target[..., top : top + side, left : left + side] = 1.0
    pred = torch.zeros_like(target)
    for k, s in enumerate(shifts):
        pred[0, k, 0, top : top + side, left + s : left + s + side] = 1.0
    return pred, target


# ---------------------------------------------------------------- against geomloss


def test_epsilon_schedule_is_geomloss():
    from geomloss._legacy.sinkhorn_divergence import epsilon_schedule as ref

    for d, blur, scaling in [(1.3, 0.01, 0.5), (1.4, 1.0, 0.5), (1.4, 2.0, 0.7), (0.9, 0.05, 0.9)]:
        assert epsilon_schedule(2, d, blur, scaling) == pytest.approx(
            ref(2, d, blur, scaling), rel=1e-12
        )


@pytest.mark.parametrize("n", [8, 12, 16])
@pytest.mark.parametrize("blur", BLURS)
def test_grid_matches_geomloss_float64(n, blur):
    a, _ = grid_to_measure(_frames(3, n, n, torch.float64))
    b, _ = grid_to_measure(_frames(3, n, n, torch.float64, seed=1))
    ours = sinkhorn_divergence_grid(a, b, blur=blur)
    ref = sinkhorn_divergence_geomloss(a, b, blur=blur)
    assert (ref > 0).all()
    assert _rel(ours, ref) < RTOL64


@pytest.mark.parametrize("blur", BLURS)
def test_grid_matches_geomloss_float32(blur):
    for n in (8, 12, 16):
        a, _ = grid_to_measure(_frames(3, n, n, torch.float32))
        b, _ = grid_to_measure(_frames(3, n, n, torch.float32, seed=1))
        assert (
            _rel(
                sinkhorn_divergence_grid(a, b, blur=blur),
                sinkhorn_divergence_geomloss(a, b, blur=blur),
            )
            < RTOL32
        )


@pytest.mark.parametrize("scaling", [0.3, 0.7, 0.9])
def test_grid_matches_geomloss_other_scalings_and_rectangles(scaling):
    a, _ = grid_to_measure(_frames(2, 8, 12, torch.float64))
    b, _ = grid_to_measure(_frames(2, 8, 12, torch.float64, seed=2))
    for blur in (0.02, 0.3):
        ours = sinkhorn_divergence_grid(a, b, blur=blur, scaling=scaling)
        ref = sinkhorn_divergence_geomloss(a, b, blur=blur, scaling=scaling)
        assert _rel(ours, ref) < RTOL64


@pytest.mark.parametrize("blur", [0.01, 0.1, 1.0])
def test_gradients_match_geomloss(blur):
    t = _frames(2, 10, 10, torch.float64, seed=3).view(1, 2, 1, 10, 10)
    p1 = _frames(2, 10, 10, torch.float64, seed=4).view(1, 2, 1, 10, 10).requires_grad_()
    p2 = p1.detach().clone().requires_grad_()
    v1 = sinkhorn_loss(p1, t, blur=blur)
    v2 = sinkhorn_loss(p2, t, blur=blur, backend="geomloss")
    v1.backward()
    v2.backward()
    assert _rel(v1, v2) < RTOL64
    assert float((p1.grad - p2.grad).norm() / p2.grad.norm()) < RTOL64


def test_gradient_matches_finite_differences_when_converged():
    # the envelope-theorem gradient (geomloss' too) is exact at convergence, which one iteration
    # per temperature reaches at a large blur; at small blurs only geomloss' gradient is matched
    g = torch.Generator().manual_seed(5)
    p = torch.rand(1, 1, 1, 5, 5, generator=g, dtype=torch.float64)
    t = torch.rand(1, 1, 1, 5, 5, generator=g, dtype=torch.float64) ** 3
    pg = p.clone().requires_grad_()
    sinkhorn_loss(pg, t, blur=1.0, scaling=0.9).backward()
    fd = torch.zeros(25, dtype=torch.float64)
    h = 1e-6
    for k in range(25):
        e = torch.zeros(25, dtype=torch.float64)
        e[k] = h
        e = e.view_as(p)
        fd[k] = (
            sinkhorn_loss(p + e, t, blur=1.0, scaling=0.9)
            - sinkhorn_loss(p - e, t, blur=1.0, scaling=0.9)
        ) / (2 * h)
    assert float((pg.grad.flatten() - fd).norm() / fd.norm()) < 1e-2


def test_full_loss_backends_agree_over_batch_and_channels():
    g = torch.Generator().manual_seed(6)
    p = torch.rand(2, 3, 2, 8, 8, generator=g, dtype=torch.float64)
    t = (torch.rand(2, 3, 2, 8, 8, generator=g, dtype=torch.float64) > 0.7).double()
    grid = sinkhorn_loss(p, t, blur=0.05, reduction="none")
    ref = sinkhorn_loss(p, t, blur=0.05, reduction="none", backend="geomloss")
    assert grid.shape == (2, 3, 2)
    assert _rel(grid, ref) < RTOL64


def test_128_grid_small_blur_is_stable():
    # the study's setting: blur 0.01 (1.3 cells) on 128x128 -- out of reach of dense geomloss
    g = torch.Generator().manual_seed(7)
    t = torch.zeros(1, 1, 2, 128, 128, dtype=torch.float64)
    t[..., 40:50, 30:36] = 1.0
    t[..., 90:95, 100:120] = 0.5
    t[0, 0, 1] = 0.5
    t[0, 0, 1, 60:70, 60:70] = 1.0
    p = (t + 0.3 * torch.rand(t.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    p = p.roll(3, dims=-1).requires_grad_()
    v64 = sinkhorn_loss(p, t, blur=0.01, reduction="none")
    v64.sum().backward()
    v32 = sinkhorn_loss(p.detach().float(), t.float(), blur=0.01, reduction="none")
    assert torch.isfinite(v64).all() and (v64 > 0).all() and torch.isfinite(p.grad).all()
    assert _rel(v32.double(), v64.detach()) < 1e-3


def _lse_brute(h: torch.Tensor, alpha: float, dim: int) -> torch.Tensor:
    """float64 ``logsumexp_j(h_j - alpha (i - j)^2)`` along ``dim``, materialising every term."""
    x = h.double().movedim(dim, -1)
    t = torch.arange(x.shape[-1], dtype=torch.float64)
    out = torch.logsumexp(x[..., None, :] - alpha * (t[:, None] - t[None, :]).square(), dim=-1)
    return out.movedim(-1, dim)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_every_lse_method_matches_brute_force_rows_and_columns(dtype):
    # the four evaluations of the 1-D soft-min (GEMM in float32 / float64, tilted float64 tiles,
    # dense rows) against a float64 log-sum-exp over all terms, on potentials shaped like those of
    # the annealing (quadratic bowls of depth ~C/eps) with empty rows (-inf) and empty frames.
    # Tolerance: relative to the magnitude (at least 1); in float32 4 ulps times the length of
    # the sum, in float64 1e-12 (the tiles' tilt).
    from ogm_lightning.losses.sinkhorn_solver import _lse, _lse_method

    g = torch.Generator().manual_seed(11)
    n, length, width = 3, 128, 40
    seen = set()
    for blur in (1.0, 0.1, 0.03, 0.01, 0.005, 0.0003):
        alpha = 1.0 / (2 * length * length * blur**2)
        centre = torch.rand(n, 1, width, generator=g, dtype=torch.float64) * length
        pos = torch.arange(length, dtype=torch.float64)[None, :, None]
        depth = 0.3 * alpha * torch.rand(n, 1, width, generator=g, dtype=torch.float64)
        h = 3 * torch.randn(n, length, width, generator=g, dtype=torch.float64)
        h = (h - depth * (pos - centre).square()).to(dtype)
        h[0, :, :5] = -float("inf")  # empty columns
        h[1, :17] = -float("inf")  # empty rows
        for dim, x in ((1, h), (1, h.transpose(1, 2).reshape(-1, length))):
            x = x.contiguous()
            out = torch.empty_like(x)
            _lse(x, alpha, out, 2**14)
            ref = _lse_brute(x, alpha, dim)
            finite = torch.isfinite(ref)
            assert torch.equal(torch.isfinite(out), finite)
            err = (out.double() - ref)[finite].abs() / ref[finite].abs().clamp(min=1.0)
            # float32: a few ulps per term of the length-L sum (BLAS blocks it differently per CPU)
            tol = 4 * length * torch.finfo(torch.float32).eps if dtype == torch.float32 else 1e-12
            assert float(err.max()) < tol, (blur, dim)
            seen.add(_lse_method(alpha, length, dtype, x.device)[0])
    expected = {"gemm64", "tiles", "dense"} | ({"gemm32"} if dtype == torch.float32 else set())
    assert seen == expected


def test_tiles_path_matches_geomloss():
    # 32 x 32 at blur 0.02: the last soft-mins of the annealing run on 2 x 2 tilted tiles
    from ogm_lightning.losses.sinkhorn_solver import _lse_method

    assert _lse_method(1 / (2 * 32 * 32 * 0.02**2), 32, torch.float64, torch.device("cpu")) == (
        "tiles",
        16,
    )
    a, _ = grid_to_measure(_frames(2, 32, 32, torch.float64))
    b, _ = grid_to_measure(_frames(2, 32, 32, torch.float64, seed=1))
    ours = sinkhorn_divergence_grid(a, b, blur=0.02)
    ref = sinkhorn_divergence_geomloss(a, b, blur=0.02)
    assert _rel(ours, ref) < RTOL64


# ---------------------------------------------------------------- normalisation and empty frames


def test_scale_invariance_and_identity():
    p = _frames(2, 12, 12, torch.float64).view(1, 2, 1, 12, 12)
    t = _frames(2, 12, 12, torch.float64, seed=1).view(1, 2, 1, 12, 12)
    torch.testing.assert_close(sinkhorn_loss(3.7 * p, 0.2 * t), sinkhorn_loss(p, t))
    assert abs(float(sinkhorn_loss(p, p))) < 1e-8


def test_empty_frames_uniform_convention():
    shape = (1, 4, 1, 8, 8)
    p = torch.zeros(shape, dtype=torch.float64)
    t = torch.zeros(shape, dtype=torch.float64)
    p[0, 1, 0, 2, 3] = 1.0  # frame 1: a single cell vs empty
    t[0, 2, 0, 5, 5] = 1.0  # frame 2: empty vs a single cell
    p[0, 3] = torch.rand(8, 8, dtype=torch.float64)  # frame 3: both non-empty
    t[0, 3, 0, 1:4, 1:4] = 1.0
    pg = p.clone().requires_grad_()
    v = sinkhorn_loss(pg, t, blur=0.05, reduction="none").flatten()
    v.sum().backward()
    assert v[0] == 0.0  # two empty frames
    # an empty frame is the uniform distribution: same as a grid of ones
    ones = torch.ones(1, 1, 1, 8, 8, dtype=torch.float64)
    torch.testing.assert_close(v[1], sinkhorn_loss(p[:, 1:2], ones, blur=0.05))
    torch.testing.assert_close(v[2], sinkhorn_loss(ones, t[:, 2:3], blur=0.05))
    assert v[1] > 0 and v[2] > 0
    # frames are independent: the mixed batch equals frame-by-frame evaluation
    torch.testing.assert_close(v[3], sinkhorn_loss(p[:, 3:4], t[:, 3:4], blur=0.05))
    assert torch.isfinite(pg.grad).all()
    assert (pg.grad[0, 0] == 0).all() and (pg.grad[0, 2] == 0).all()  # empty predictions
    assert pg.grad[0, 1].abs().sum() > 0


def test_empty_frames_zero_convention():
    p = torch.zeros(1, 3, 1, 8, 8, dtype=torch.float64)
    t = torch.zeros_like(p)
    p[0, 1, 0, 2, 3] = 1.0
    p[0, 2, 0, 4:6, 4:6] = 1.0
    t[0, 2, 0, 1, 1] = 1.0
    pg = p.clone().requires_grad_()
    v = sinkhorn_loss(pg, t, blur=0.05, empty="zero", reduction="none").flatten()
    v.sum().backward()
    assert v[0] == 0.0 and v[1] == 0.0 and v[2] > 0
    assert (pg.grad[0, :2] == 0).all() and torch.isfinite(pg.grad).all()
    # with sinkhorn_l1 the L1 term still pulls a prediction towards an empty target
    pl = p.clone().requires_grad_()
    sinkhorn_l1_loss(pl, t, blur=0.05, empty="zero").backward()
    assert pl.grad[0, 1].abs().sum() > 0


def test_tiny_mass_counts_as_empty():
    p = torch.zeros(1, 1, 1, 8, 8)
    p[..., 3, 3] = EMPTY_MASS / 2
    a, empty = grid_to_measure(p[0, 0])
    assert empty.all()
    torch.testing.assert_close(a, torch.full_like(a, 1 / 64))


@pytest.mark.parametrize("name", ["sinkhorn", "sinkhorn_l1"])
@pytest.mark.parametrize("empty", ["uniform", "zero"])
def test_gradients_finite_on_degenerate_inputs(name, empty):
    shape = (1, 2, 1, 8, 8)
    single = torch.zeros(shape)
    single[..., 4, 2] = 1.0
    cases = {
        "zeros": torch.zeros(shape),
        "ones": torch.ones(shape),
        "constant": torch.full(shape, 0.5),
        "single": single,
        "binary": (torch.rand(shape, generator=torch.Generator().manual_seed(1)) > 0.5).float(),
    }
    loss = build_loss(name, blur=0.01, empty=empty)
    for pn, p0 in cases.items():
        for tn, t in cases.items():
            p = p0.clone().requires_grad_()
            v = loss(p, t)
            v.backward()
            assert torch.isfinite(v), (pn, tn)
            assert torch.isfinite(p.grad).all(), (pn, tn)


# ---------------------------------------------------------------- the study's sliding square


def test_sliding_square_l1_saturates_sinkhorn_keeps_growing():
    # 32x32, a 5x5 square slid 0..21 cells (section 4.1.1)
    pred, target = sliding_square(32, 5, range(0, 22))
    l1 = l1_loss(pred, target, reduction="none").flatten()
    assert (l1[1:6] > l1[:5]).all()  # overlap shrinks up to a shift of 5
    torch.testing.assert_close(l1[5:], l1[5].expand(len(l1) - 5))  # then flat: no distance signal
    for blur in (0.01, 0.1, 0.5):
        s = sinkhorn_loss(pred, target, blur=blur, reduction="none").flatten()
        assert (s[1:] > s[:-1]).all(), blur  # strictly increasing with the distance
        if blur <= 0.1:
            # close to W2^2 / 2 = (shift / 32)^2 / 2 of a pure translation
            shifts = torch.arange(22.0)
            torch.testing.assert_close(s[5:], ((shifts / 32) ** 2 / 2)[5:], rtol=0.05, atol=0)


# ---------------------------------------------------------------- options, weights, precision


def test_sinkhorn_l1_is_the_sum():
    p = _frames(2, 8, 8, torch.float64).view(1, 2, 1, 8, 8)
    t = _frames(2, 8, 8, torch.float64, seed=1).view(1, 2, 1, 8, 8)
    for lw in (1.0, 0.3):
        ref = sinkhorn_loss(p, t, blur=1.0) + lw * l1_loss(p, t)
        torch.testing.assert_close(sinkhorn_l1_loss(p, t, l1_weight=lw), ref)
        torch.testing.assert_close(build_loss("sinkhorn_l1", l1_weight=lw)(p, t), ref)


def test_per_channel_weights():
    g = torch.Generator().manual_seed(8)
    p = torch.rand(1, 2, 3, 8, 8, generator=g, dtype=torch.float64)
    t = torch.rand(1, 2, 3, 8, 8, generator=g, dtype=torch.float64) ** 4
    w = torch.tensor([0.5, 2.0, 0.0], dtype=torch.float64)
    per_frame = sinkhorn_loss(p, t, blur=0.1, reduction="none")
    torch.testing.assert_close(sinkhorn_loss(p, t, blur=0.1, weight=w), (per_frame * w).mean())
    with pytest.raises(ShapeError, match="not per cell"):
        sinkhorn_loss(p, t, weight=torch.ones(1, 2, 3, 8, 8))


def test_low_precision_inputs_are_solved_in_float32():
    p = _frames(2, 8, 8, torch.float32).view(1, 2, 1, 8, 8)
    t = _frames(2, 8, 8, torch.float32, seed=1).view(1, 2, 1, 8, 8)
    v = sinkhorn_loss(p.bfloat16(), t.bfloat16(), blur=0.05)
    assert v.dtype == torch.float32 and torch.isfinite(v)
    torch.testing.assert_close(
        v, sinkhorn_loss(p.bfloat16().float(), t.bfloat16().float(), blur=0.05)
    )


def test_geomloss_backend_limits_and_grad_mode():
    big = torch.rand(1, 1, 1, 65, 65)
    with pytest.raises(ShapeError, match="backend='grid'"):
        sinkhorn_loss(big, big, backend="geomloss")
    p = torch.rand(1, 1, 1, 6, 6)
    with torch.no_grad():
        sinkhorn_loss(p, p.flip(-1), backend="geomloss")
        assert not torch.is_grad_enabled()  # geomloss alone would switch it back on


def test_option_errors():
    p = torch.rand(1, 1, 1, 4, 4)
    with pytest.raises(ConfigError, match="blur must be > 0"):
        sinkhorn_loss(p, p, blur=0.0)
    with pytest.raises(ConfigError, match="empty must be one of"):
        sinkhorn_loss(p, p, empty="skip")
    with pytest.raises(ShapeError):
        sinkhorn_divergence_grid(torch.rand(2, 4, 4), torch.rand(2, 4, 5))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    p = _frames(6, 32, 32, torch.float32).view(2, 3, 1, 32, 32)
    t = _frames(6, 32, 32, torch.float32, seed=1).view(2, 3, 1, 32, 32)
    for blur in (0.01, 1.0):
        cpu = sinkhorn_loss(p, t, blur=blur, reduction="none")
        pc = p.cuda().requires_grad_()
        gpu = sinkhorn_loss(pc, t.cuda(), blur=blur, reduction="none")
        gpu.sum().backward()
        assert _rel(gpu.cpu(), cpu) < 1e-3
        assert torch.isfinite(pc.grad).all()


@pytest.mark.slow
@pytest.mark.parametrize("n", [32, 48])
def test_grid_matches_geomloss_larger(n):
    a, _ = grid_to_measure(_frames(1, n, n, torch.float64))
    b, _ = grid_to_measure(_frames(1, n, n, torch.float64, seed=1))
    for blur in (0.01, 0.1, 1.0):
        assert (
            _rel(
                sinkhorn_divergence_grid(a, b, blur=blur),
                sinkhorn_divergence_geomloss(a, b, blur=blur),
            )
            < RTOL64
        )


@pytest.mark.parametrize("name", ["sinkhorn", "sinkhorn_l1"])
def test_sinkhorn_under_bf16_autocast_runs_in_float32(name):
    g = torch.Generator().manual_seed(11)
    p = torch.rand(1, 2, 1, 16, 16, generator=g)
    t = torch.rand(1, 2, 1, 16, 16, generator=g)
    loss = build_loss(name, blur=0.05)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        pb = p.to(torch.bfloat16)  # what a network under autocast emits
        out = loss(pb, t)
    assert out.dtype == torch.float32
    # the solver itself sees float32: only the rounding of the prediction to bf16 differs
    torch.testing.assert_close(out, loss(pb.float(), t), rtol=1e-6, atol=1e-8)
    torch.testing.assert_close(out, loss(p, t), rtol=2e-2, atol=1e-4)
