"""Property-based tests (hypothesis) of every loss and metric on adversarial grids.

Grids: all zero, all one, a constant, a single occupied cell, exact 0/1 patterns and uniform
noise, on small ``H, W`` in 8..16; options at their extremes (SSIM window 1 … the whole grid,
Sinkhorn blur 1e-8 … its maximum 10; above it a ConfigError). Properties: values and gradients are finite; values lie in their
documented range and agree with a brute-force reference where one is cheap; NaN input is a
clear error (``ShapeError`` naming the NaN/inf counts); a blur above ``MAX_BLUR`` is a ConfigError.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ogm_lightning.errors import ConfigError, OGMError, ShapeError
from ogm_lightning.losses import COMPOSITE, LOSSES, build_loss
from ogm_lightning.losses.sinkhorn_solver import MAX_BLUR, sinkhorn_divergence_grid
from ogm_lightning.metrics import MSE, Accuracy, AveragePrecision, ImageSimilarity

SETTINGS = settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
KINDS = ("zeros", "ones", "constant", "single", "binary", "uniform")


@st.composite
def grids(draw, *, lead: tuple[int, ...] | None = None, hw: tuple[int, int] | None = None):
    """``(shape, pred, target)`` float32 in [0, 1]; ``shape`` is ``lead + (H, W)``."""
    if hw is None:
        hw = (draw(st.integers(8, 16)), draw(st.integers(8, 16)))
    if lead is None:
        lead = (draw(st.integers(1, 2)), draw(st.integers(1, 2)), 1)
    shape = (*lead, *hw)
    return shape, draw(_grid(shape)), draw(_grid(shape))


@st.composite
def _grid(draw, shape):
    kind = draw(st.sampled_from(KINDS))
    if kind == "zeros":
        return torch.zeros(shape)
    if kind == "ones":
        return torch.ones(shape)
    if kind == "constant":
        return torch.full(shape, draw(st.floats(0.0, 1.0, allow_nan=False, width=32)))
    if kind == "single":
        x = torch.zeros(shape)
        x[..., draw(st.integers(0, shape[-2] - 1)), draw(st.integers(0, shape[-1] - 1))] = 1.0
        return x
    g = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    u = torch.rand(shape, generator=g)
    return (u > 0.5).float() if kind == "binary" else u


def _odd_windows(h: int, w: int) -> list[int]:
    top = min(h, w) if min(h, w) % 2 else min(h, w) - 1
    return sorted({1, 3, top})


@st.composite
def loss_cases(draw, name: str, blurs=(1e-8, 1e-4, 1e-2, 1.0, 10.0)):
    """``(loss module, pred, target)`` for the loss ``name`` with options at their extremes."""
    shape, pred, target = draw(grids())
    h, w = shape[-2:]
    if name == "ssim":
        opts = {"window_size": draw(st.sampled_from(_odd_windows(h, w)))}
    elif name in ("sinkhorn", "sinkhorn_l1"):
        opts = {"blur": draw(st.sampled_from(blurs))}
        opts["empty"] = draw(st.sampled_from(("uniform", "zero")))
    elif name == "smooth_l1":
        opts = {"delta": draw(st.sampled_from((1e-6, 1.0, 1e6)))}
    elif name == "l1l2":
        opts = {"lam": draw(st.sampled_from((0.0, 1.0, 1e3)))}
    elif name == "bce":
        opts = {"eps": draw(st.sampled_from((1e-12, 1e-6, 0.1)))}
    elif name == COMPOSITE:
        return build_loss({"l1": 0.5, "ssim": {"weight": 1.0, "window_size": 3}}), pred, target
    else:
        opts = {}
    return build_loss(name, **opts), pred, target


LOSS_NAMES = [*LOSSES, COMPOSITE]


def _value_and_grad(loss, pred, target):
    p = pred.clone().requires_grad_(True)
    value = loss(p, target)
    value.backward()
    return value.detach(), p.grad


# --------------------------------------------------------------------------- losses
@pytest.mark.parametrize("name", LOSS_NAMES)
def test_loss_values_and_gradients_are_finite(name):
    @SETTINGS
    @given(case=loss_cases(name))
    def check(case):
        loss, pred, target = case
        value, grad = _value_and_grad(loss, pred, target)
        assert value.shape == () and torch.isfinite(value), (loss, value)
        assert grad is not None and torch.isfinite(grad).all(), loss

    check()


@pytest.mark.parametrize("name", [n for n in LOSS_NAMES if n != "bce"])
def test_loss_of_a_grid_with_itself_is_zero(name):
    @SETTINGS
    @given(case=loss_cases(name, blurs=(1e-4, 1.0, 10.0)))
    def check(case):
        loss, pred, _ = case
        value = loss(pred, pred.clone())
        # SSIM's stabilising constants leave ~6e-6 on constant grids
        assert abs(float(value)) <= 1e-4, (loss, float(value))

    check()


@SETTINGS
@given(case=grids())
def test_pixel_losses_match_a_brute_force_reference(case):
    _, pred, target = case
    p, t = pred.double(), target.double()
    d = (p - t).abs()
    torch.testing.assert_close(build_loss("l1")(p, t), d.mean())
    torch.testing.assert_close(build_loss("l2")(p, t), (d**2).mean())
    torch.testing.assert_close(build_loss("l1l2", lam=0.5)(p, t), d.mean() + 0.5 * (d**2).mean())
    huber = torch.where(d < 0.3, 0.5 * d**2 / 0.3, d - 0.15)
    torch.testing.assert_close(build_loss("smooth_l1", delta=0.3)(p, t), huber.mean())
    q = p.clamp(1e-6, 1 - 1e-6)
    bce = -(t * q.log() + (1 - t) * (1 - q).log())
    torch.testing.assert_close(build_loss("bce", eps=1e-6)(p, t), bce.mean())


@pytest.mark.parametrize("name", ["sinkhorn", "sinkhorn_l1"])
def test_sinkhorn_stays_within_its_bounds(name):
    """0 <= S <= the largest cost (<= 1 on the unit square) for blurs from 1e-6 to 10."""

    @SETTINGS
    @given(case=loss_cases(name, blurs=(1e-6, 1e-2, 1.0, 10.0)))
    def check(case):
        loss, pred, target = case
        s = float(loss(pred, target))
        l1 = float((pred - target).abs().mean()) if name == "sinkhorn_l1" else 0.0
        h, w = pred.shape[-2:]
        max_cost = (((h - 1) / h) ** 2 + ((w - 1) / w) ** 2) / 2
        assert -1e-4 <= s - l1 <= max_cost + 1e-4, (loss, s)

    check()


@pytest.mark.parametrize("blur", [1e-6, 1.0, MAX_BLUR])
def test_sinkhorn_bounds_up_to_the_largest_blur(blur):
    g = torch.Generator().manual_seed(1)
    pred = (torch.rand(2, 2, 1, 16, 16, generator=g) > 0.5).float()
    target = (torch.rand(2, 2, 1, 16, 16, generator=g) > 0.5).float()
    s = float(build_loss("sinkhorn", blur=blur)(pred, target))
    assert math.isfinite(s)
    assert -1e-4 <= s <= 1.0, s


@pytest.mark.parametrize("name", ["sinkhorn", "sinkhorn_l1"])
@pytest.mark.parametrize("blur", [MAX_BLUR * 1.01, 1e3, 1e9])
def test_sinkhorn_rejects_a_blur_above_the_maximum(name, blur):
    # part-1 finding: blur 1e3 gave -3e-4 and blur 1e9 gave 4096 (above the max cost 1)
    with pytest.raises(ConfigError, match=f"blur must be <= {MAX_BLUR:g}"):
        build_loss(name, blur=blur)(torch.rand(1, 1, 1, 8, 8), torch.rand(1, 1, 1, 8, 8))
    with pytest.raises(ConfigError, match="blur"):
        sinkhorn_divergence_grid(torch.ones(1, 4, 4) / 16, torch.ones(1, 4, 4) / 16, blur=blur)


@SETTINGS
@given(case=grids(), extra=st.integers(1, 8))
def test_ssim_window_larger_than_the_grid_is_a_config_error(case, extra):
    _, pred, target = case
    h, w = pred.shape[-2:]
    size = min(h, w) + extra
    size += 1 - size % 2  # odd
    with pytest.raises(ConfigError, match=f"window_size {size} is larger than the {h}x{w} grid"):
        build_loss("ssim", window_size=size)(pred, target)


@pytest.mark.parametrize("option", [{"blur": 0.0}, {"blur": -1.0}, {"blur": float("nan")}])
def test_sinkhorn_rejects_non_positive_or_nan_blur(option):
    with pytest.raises(ConfigError, match="blur"):
        build_loss("sinkhorn", **option)


@pytest.mark.parametrize("name", LOSS_NAMES)
def test_loss_nan_input_is_a_clear_error(name):
    # deterministic (not hypothesis): a failing property would be shrunk at length
    loss = loss_for(name)
    for where in ("pred", "target"):
        g = torch.Generator().manual_seed(0)
        pred, target = torch.rand(2, 2, 1, 12, 12, generator=g), torch.rand(2, 2, 1, 12, 12)
        (pred if where == "pred" else target)[1, 0, 0, 5, 7] = float("nan")
        with pytest.raises(OGMError, match=rf"{where} must be finite, got 1 NaN and 0 inf"):
            loss(pred, target)
        (pred if where == "pred" else target)[1, 0, 0, 5, 7] = float("-inf")
        with pytest.raises(OGMError, match=rf"{where} must be finite, got 0 NaN and 1 inf"):
            loss(pred, target)


def loss_for(name):
    if name == COMPOSITE:
        return build_loss({"l1": 0.5, "ssim": {"weight": 1.0, "window_size": 3}})
    return build_loss(name, **({"window_size": 3} if name == "ssim" else {}))


# --------------------------------------------------------------------------- metrics
METRICS = {
    "MSE": lambda: MSE(),
    "ImageSimilarity": lambda: ImageSimilarity(),
    "ImageSimilarity-penalty": lambda: ImageSimilarity(empty_source="penalty"),
    "AveragePrecision": lambda: AveragePrecision(thresholds=200),
    "AveragePrecision-exact": lambda: AveragePrecision(thresholds=None),
    "AveragePrecision-zero": lambda: AveragePrecision(no_positive="zero"),
    "Accuracy": lambda: Accuracy(),
}


def _categories(x: torch.Tensor, low: float = 1 / 3, high: float = 2 / 3) -> np.ndarray:
    a = x.double().numpy()
    return np.where(a < low, 0, np.where(a < high, 1, 2))


@pytest.mark.parametrize("key", list(METRICS))
def test_metric_values_are_finite_and_in_range(key):
    @SETTINGS
    @given(case=grids(lead=None))
    def check(case):
        shape, pred, target = case
        pred, target = pred.flatten(1, 2), target.flatten(1, 2)  # (B, T, H, W)
        m = METRICS[key]()
        m.update(pred, target)
        out = m.compute()
        value, mean, n = float(out["value"]), float(out["mean"]), int(out["n"])
        h, w = shape[-2:]
        if key.startswith("AveragePrecision"):
            positives = (target >= 2 / 3).flatten(1).any(1)
            if key.endswith("zero"):
                assert 0.0 <= value <= 1.0 and n == shape[0]
            else:
                # undefined exactly when no cell is positive: NaN, and such sequences not counted
                assert math.isnan(value) == (not bool(positives.any()))
                assert n == int(positives.sum())
                assert math.isnan(value) or 0.0 <= value <= 1.0 + 1e-9
        else:
            assert math.isfinite(value) and math.isfinite(mean) and n == shape[0]
        if key == "MSE":
            ref = ((pred.double() - target.double()) ** 2).mean()
            assert value == pytest.approx(float(ref), abs=1e-9)
        elif key == "Accuracy":
            ref = (_categories(pred) == _categories(target)).mean()
            assert value == pytest.approx(float(ref), abs=1e-9)
        elif key.startswith("ImageSimilarity"):
            # three categories, each at most H + W apart per direction (the empty-map penalty)
            assert 0.0 <= value <= 6 * (h + w)

    check()


@pytest.mark.parametrize("key", list(METRICS))
def test_metric_nan_input_is_a_clear_error(key):
    @settings(max_examples=10, deadline=None, derandomize=True)
    @given(case=grids(lead=(2, 3)), where=st.sampled_from(("preds", "target")))
    def check(case, where):
        _, pred, target = case
        x = pred if where == "preds" else target
        x[1, 2, 0, 0] = float("nan")
        with pytest.raises(ShapeError, match=rf"values of {where} .* \(1 NaN\)"):
            METRICS[key]().update(pred, target)

    check()
