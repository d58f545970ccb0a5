"""The matrix-product SSIM against kornia (values and gradients), and its mixed-precision behaviour."""

from __future__ import annotations

import kornia
import pytest
import torch
from helpers import assert_float_close

from ogm_lightning.errors import ConfigError
from ogm_lightning.losses import build_loss, ssim_loss
from ogm_lightning.losses.ssim import filter_matrix, ssim_map


@pytest.mark.parametrize(
    ("shape", "window"),
    [
        ((3, 16, 16), 3),
        ((2, 16, 24), 5),
        ((2, 20, 17), 7),
        ((4, 32, 32), 9),
        ((2, 15, 15), 15),
        ((1, 128, 128), 11),
        ((1, 128, 128), 127),
    ],
)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ssim_map_and_gradient_match_kornia(shape, window, dtype):
    g = torch.Generator().manual_seed(window)
    x = torch.rand(shape, generator=g, dtype=dtype).requires_grad_()
    # a target correlated with x so SSIM is far from 0 and the gradient is not tiny
    y = (0.7 * x.detach() + 0.3 * torch.rand(shape, generator=g, dtype=dtype)).requires_grad_()
    ref = kornia.metrics.ssim(x[:, None], y[:, None], window)[:, 0]
    out = ssim_map(x, y, window)
    cot = torch.randn(shape, generator=g, dtype=dtype)
    g_ref = torch.autograd.grad(ref, (x, y), cot)
    g_out = torch.autograd.grad(out, (x, y), cot)
    if dtype == torch.float64:
        torch.testing.assert_close(out, ref, rtol=1e-10, atol=1e-10)
        for a, b in zip(g_out, g_ref):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)
        return
    # float32: both round sigma^2 = E[x^2] - mu^2, a cancellation, in different orders (GEMM vs
    # convolution); against the float64 truth both stay within 3e-5 in every cell, and they agree
    # with each other to 1e-5 in every cell but a few (1e-6 on average)
    x64, y64 = x.detach().double().requires_grad_(), y.detach().double().requires_grad_()
    truth = kornia.metrics.ssim(x64[:, None], y64[:, None], window)[:, 0]
    g_truth = torch.autograd.grad(truth, (x64, y64), cot.double())
    assert (out.double() - truth).abs().max() < 3e-5
    assert ((out - ref).abs() > 1e-5).float().mean() < 0.01
    assert (out - ref).abs().mean() < 1e-6
    for a, b, t in zip(g_out, g_ref, g_truth):
        scale = t.abs().max().item()
        assert (a.double() - t).abs().max() < 3e-5 * max(1.0, scale)
        assert (a - b).abs().mean() < 1e-6 * max(1.0, scale)


def test_ssim_loss_gradient_matches_kornia_loss():
    g = torch.Generator().manual_seed(3)
    p = torch.rand(2, 3, 2, 32, 32, generator=g, dtype=torch.float64, requires_grad=True)
    t = torch.rand(2, 3, 2, 32, 32, generator=g, dtype=torch.float64)
    ours = ssim_loss(p, t, window_size=9)
    ref = kornia.losses.ssim_loss(p.reshape(12, 1, 32, 32), t.reshape(12, 1, 32, 32), 9)
    torch.testing.assert_close(ours, ref, rtol=1e-12, atol=1e-12)
    (ga,) = torch.autograd.grad(ours, p)
    (gb,) = torch.autograd.grad(ref, p)
    torch.testing.assert_close(ga, gb, rtol=1e-10, atol=1e-12)


def test_ssim_gradcheck():
    g = torch.Generator().manual_seed(4)
    x = torch.rand(2, 9, 8, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.rand(2, 9, 8, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: ssim_map(a, b, 5), (x, y))


def test_filter_matrix_is_reflect_padded_gaussian_convolution():
    n, ws = 12, 7
    v = torch.rand(3, n, dtype=torch.float64)
    r = ws // 2
    k = torch.arange(ws, dtype=torch.float64) - r
    w = torch.exp(-(k**2) / (2 * 1.5**2))
    w = w / w.sum()
    padded = torch.nn.functional.pad(v[:, None], (r, r), mode="reflect")[:, 0]
    brute = torch.stack([(padded[:, i : i + ws] * w).sum(-1) for i in range(n)], dim=1)
    torch.testing.assert_close(v @ filter_matrix(n, ws, dtype=torch.float64).T, brute)
    with pytest.raises(ConfigError, match="window_size 25"):
        filter_matrix(12, 25)


def test_ssim_under_bf16_autocast_stays_float32():
    g = torch.Generator().manual_seed(5)
    p = torch.rand(2, 3, 1, 32, 32, generator=g)
    t = torch.rand(2, 3, 1, 32, 32, generator=g)
    ref = ssim_loss(p, t, window_size=9)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        # a bf16 prediction, as a network under autocast emits it
        pb = p.to(torch.bfloat16)
        out = build_loss("ssim", window_size=9)(pb, t)
    assert out.dtype == torch.float32
    # only the rounding of the prediction to bf16 (8 bits) differs, not the arithmetic
    torch.testing.assert_close(out, ssim_loss(pb.float(), t, window_size=9), rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(out, ref, rtol=0, atol=5e-3)


def test_ssim_compile_option_is_validated():
    with pytest.raises(ConfigError, match="compile must be true or false"):
        build_loss("ssim", compile="yes")


@pytest.mark.slow
def test_ssim_compiled_matches_eager():
    g = torch.Generator().manual_seed(6)
    p = torch.rand(2, 2, 1, 16, 16, generator=g, requires_grad=True)
    t = torch.rand(2, 2, 1, 16, 16, generator=g)
    eager = ssim_loss(p, t, window_size=5)
    fused = ssim_loss(p, t, window_size=5, compile=True)
    # generated kernels sum in another order: ulps per term of the mean over the cells (plus the
    # two 5-tap passes of the window); each gradient element sums over the 5x5 window
    assert_float_close(fused, eager, terms=p.numel() + 2 * 5)
    (ge,) = torch.autograd.grad(eager, p)
    (gf,) = torch.autograd.grad(fused, p)
    assert_float_close(gf, ge, terms=5 * 5)


def _torchgeometry_ssim_loss(x: torch.Tensor, y: torch.Tensor, window: int) -> torch.Tensor:
    """torchgeometry's ``losses.SSIM`` written out with ``conv2d``: a zero-padded Gaussian window
    (sigma 1.5), ``loss = clamp(1 - SSIM, 0, 1) / 2`` per cell, mean over cells; ``(N, H, W)``."""
    k = torch.arange(window, dtype=x.dtype) - window // 2
    g = torch.exp(-(k**2) / (2 * 1.5**2))
    g = g / g.sum()
    kernel = (g[:, None] * g[None, :])[None, None]

    def filt(v: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.conv2d(v[:, None], kernel, padding=window // 2)[:, 0]

    mu1, mu2 = filt(x), filt(y)
    s11 = filt(x * x) - mu1 * mu1
    s22 = filt(y * y) - mu2 * mu2
    s12 = filt(x * y) - mu1 * mu2
    c1, c2 = 0.01**2, 0.03**2
    smap = ((2 * mu1 * mu2 + c1) * (2 * s12 + c2)) / (
        (mu1 * mu1 + mu2 * mu2 + c1) * (s11 + s22 + c2)
    )
    return torch.clamp(1.0 - smap, min=0.0, max=1.0) / 2, smap


@pytest.mark.parametrize(
    ("shape", "window"), [((3, 16, 16), 5), ((2, 20, 17), 11), ((1, 32, 32), 9)]
)
def test_zero_padded_torchgeometry_form_matches_conv2d_reference(shape, window):
    """Values and gradients of the study's form, with a target anti-correlated with the
    prediction in half of each grid, so that SSIM < 0 (the clamped, gradient-free region) covers
    a sizeable share of the cells."""
    g = torch.Generator().manual_seed(window)
    x = torch.rand(shape, generator=g, dtype=torch.float64)
    noise = torch.rand(shape, generator=g, dtype=torch.float64)
    y = 0.7 * x + 0.3 * noise
    half = shape[-1] // 2
    y[..., half:] = 1.0 - x[..., half:]  # anti-correlated: SSIM < 0 there
    x.requires_grad_()
    ref_cells, ref_map = _torchgeometry_ssim_loss(x, y, window)
    negative = (ref_map < 0).double().mean().item()
    assert negative > 0.2  # the clamp really bites
    ours = ssim_loss(
        x[None, :, None], y[None, :, None], window_size=window, padding="zeros", reduction="none"
    )
    torch.testing.assert_close(ours[0, :, 0], ref_cells.mean(dim=(-2, -1)), rtol=1e-10, atol=1e-12)
    cot = torch.randn(shape[0], generator=g, dtype=torch.float64)
    (g_ours,) = torch.autograd.grad(ours[0, :, 0], x, cot)
    (g_ref,) = torch.autograd.grad(ref_cells.mean(dim=(-2, -1)), x, cot, retain_graph=True)
    torch.testing.assert_close(g_ours, g_ref, rtol=1e-9, atol=1e-12)
    # the map itself matches the zero-padded reference everywhere (the clamp is the loss's)
    torch.testing.assert_close(
        ssim_map(x, y, window, padding="zeros"), ref_map, rtol=1e-10, atol=1e-10
    )
    # without the clamp the gradient would differ: the clamped cells contribute nothing
    (g_free,) = torch.autograd.grad(((1 - ref_map) / 2).mean(dim=(-2, -1)), x, cot)
    assert (g_free - g_ref).abs().max() > 1e-4


def test_zero_padded_form_in_float32_matches_the_float64_reference():
    g = torch.Generator().manual_seed(2)
    x = torch.rand(2, 3, 1, 32, 32, generator=g)
    y = torch.rand(2, 3, 1, 32, 32, generator=g)
    ours = ssim_loss(x, y, window_size=11, padding="zeros")
    ref, _ = _torchgeometry_ssim_loss(
        x.double().reshape(6, 32, 32), y.double().reshape(6, 32, 32), 11
    )
    assert abs(ours.item() - ref.mean().item()) < 1e-5


def test_padding_picks_the_library_rule_and_options_are_validated():
    g = torch.Generator().manual_seed(8)
    p, t = torch.rand(1, 2, 1, 16, 16, generator=g), torch.rand(1, 2, 1, 16, 16, generator=g)
    zeros = build_loss("ssim", window_size=7, padding="zeros")
    assert zeros.options()["form"] == "torchgeometry" and zeros.options()["padding"] == "zeros"
    assert build_loss("ssim", window_size=7).options()["form"] == "half"
    explicit = ssim_loss(p, t, window_size=7, padding="zeros", form="torchgeometry")
    torch.testing.assert_close(zeros(p, t), explicit)
    # kornia's rule on the zero-padded map: (1 - S) / 2 without the clamp at S = 0
    kornia_rule = ssim_loss(p, t, window_size=7, padding="zeros", form="half")
    assert kornia_rule >= explicit
    with pytest.raises(ConfigError, match="padding must be one of"):
        build_loss("ssim", padding="same")
    with pytest.raises(ConfigError, match="form must be one of"):
        ssim_loss(p, t, window_size=7, form="torch")


def test_filter_matrix_zero_padded_is_a_truncated_band():
    n, ws = 12, 7
    v = torch.rand(3, n, dtype=torch.float64)
    r = ws // 2
    k = torch.arange(ws, dtype=torch.float64) - r
    w = torch.exp(-(k**2) / (2 * 1.5**2))
    w = w / w.sum()
    ref = torch.nn.functional.conv1d(v[:, None], w.flip(0)[None, None], padding=r)[:, 0]
    got = v @ filter_matrix(n, ws, dtype=torch.float64, padding="zeros").T
    torch.testing.assert_close(got, ref)
