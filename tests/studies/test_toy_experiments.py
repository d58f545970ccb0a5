"""The study's toy experiments (§4.1.1-4.1.3) at --quick sizes, and the exact Wasserstein curve
against independent references (closed form for a pure shift, an assignment problem otherwise)."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import run_cli

from ogm_lightning.errors import ConfigError

ot = pytest.importorskip("ot")

from ogm_lightning.studies.toy import run_toy  # noqa: E402
from ogm_lightning.studies.toy.noise_to_gaussian import gaussian_target, kl_divergence  # noqa: E402
from ogm_lightning.studies.toy.pdf_to_cdf import PdfToCdfConfig, make_pair  # noqa: E402
from ogm_lightning.studies.toy.sliding_square import (  # noqa: E402
    compute_curves,
    scenario,
    wasserstein2_squared,
)


@pytest.fixture(scope="module")
def curves():
    return {n: compute_curves(n) for n in (1, 2)}


def _overlap(shifts: np.ndarray) -> np.ndarray:
    # the moving square (columns s..s+4) overlaps the centre square (columns 14..18)
    return (shifts + 4 >= 14) & (shifts <= 18)


def test_scenarios_geometry() -> None:
    t1, p1, s1 = scenario(1)
    t2, p2, s2 = scenario(2)
    assert t1.shape == (32, 32) and t1.sum() == 25 and t2.sum() == 75
    assert list(s1) == list(range(28)) and p1.shape == (28, 32, 32)
    assert np.array_equal(p1[0], t1) and np.array_equal(p2[0], t2)
    assert p1[-1][:, -1].sum() == 5  # the last prediction touches the right edge
    # during the overlap the prediction has fewer occupied cells than the ground truth
    assert p2[12].sum() == 75 - 15 and p2[9].sum() == 75


def test_l1_flat_once_squares_stop_overlapping(curves) -> None:
    res = curves[1]
    l1 = res.norm["l1"]
    assert np.all(np.diff(l1[:6]) > 0)  # rises while the squares overlap (shift 0..5)
    assert np.allclose(l1[5:], 1.0)  # flat from shift 5 on: no more overlap
    for n in ("l2", "l1l2", "smooth_l1", "bce"):  # the per-pixel losses of the paper's fig 1
        assert np.allclose(res.norm[n][5:], 1.0), n


@pytest.mark.parametrize("name", ["sinkhorn_0.1", "sinkhorn_0.5", "sinkhorn_1", "wasserstein"])
def test_transport_curves_rise_monotonically_in_scenario_1(curves, name: str) -> None:
    v = curves[1].raw[name]
    assert np.all(np.diff(v) > 0), v
    n = curves[1].norm[name]
    assert n[0] == 0.0 and n[-1] == 1.0


def test_scenario_2_l1_and_ssim_drop_during_overlap(curves) -> None:
    res = curves[2]
    ov = _overlap(res.shifts)
    first = int(np.flatnonzero(ov)[0])
    for name in ("l1", "ssim_7", "ssim_9", "ssim_11"):
        v = res.raw[name]
        assert v[ov].min() < v[first - 1], name  # lower during the overlap than just before
    deepest = int(np.argmin(np.where(ov, res.raw["l1"], np.inf)))
    assert res.shifts[deepest] == 14  # full overlap: 25 more correct cells
    # the transport curves instead rise faster during the overlap than before it
    for name in ("wasserstein", "sinkhorn_0.1"):
        v = res.raw[name]
        assert v[first + 3] - v[first - 1] > v[first - 1] - v[first - 5], name


def test_wasserstein_pure_shift_closed_form(curves) -> None:
    s = curves[1].shifts
    np.testing.assert_allclose(curves[1].raw["wasserstein"], (s / 32.0) ** 2, rtol=1e-9, atol=1e-15)


def test_sinkhorn_small_blur_tends_to_half_w2(curves) -> None:
    # cost |x - y|^2 / 2: S_eps -> W2^2 / 2 as blur -> 0 (blur 0.1 is ~3 cells: close already)
    s = curves[1].raw["sinkhorn_0.1"]
    w = curves[1].raw["wasserstein"]
    np.testing.assert_allclose(s[1:], w[1:] / 2, rtol=0.05)


def test_wasserstein_scenario_2_against_assignment() -> None:
    from scipy.optimize import linear_sum_assignment

    target, preds, shifts = scenario(2)
    for k in (3, 9, 22, 27):  # no overlap: equal cell counts, OT is an assignment problem
        a, b = np.argwhere(preds[k] > 0), np.argwhere(target > 0)
        assert len(a) == len(b)
        cost = (((a[:, None, :] - b[None, :, :]) / 32.0) ** 2).sum(-1)
        r, c = linear_sum_assignment(cost)
        assert wasserstein2_squared(preds[k], target) == pytest.approx(cost[r, c].mean(), rel=1e-9)


def test_wasserstein_overlap_against_replicated_assignment() -> None:
    # unequal masses 1/60 vs 1/75: replicate cells (x5 and x4, 300 atoms each) -> assignment
    from scipy.optimize import linear_sum_assignment

    target, preds, _ = scenario(2)
    p = preds[12]
    a, b = np.argwhere(p > 0), np.argwhere(target > 0)
    assert (len(a), len(b)) == (60, 75)
    a, b = np.repeat(a, 5, axis=0), np.repeat(b, 4, axis=0)
    cost = (((a[:, None, :] - b[None, :, :]) / 32.0) ** 2).sum(-1)
    r, c = linear_sum_assignment(cost)
    assert wasserstein2_squared(p, target) == pytest.approx(cost[r, c].mean(), rel=1e-9)


def test_pdf_to_cdf_pair() -> None:
    g = torch.Generator().manual_seed(0)
    pdf, cdf = make_pair(16, 1600, g)
    assert pdf.shape == cdf.shape == (16,)
    assert float(pdf.sum()) == pytest.approx(1.0) and float(cdf.sum()) == pytest.approx(1.0)
    c = np.cumsum(pdf.double().numpy())
    np.testing.assert_allclose(cdf.numpy(), c / c.sum(), rtol=1e-5)
    # mean m/2: the histogram over [0, m) is symmetric about the middle on average
    assert abs(float((torch.arange(16) + 0.5) @ pdf) - 8.0) < 0.5


def test_pdf_to_cdf_sizes_and_errors() -> None:
    assert PdfToCdfConfig().sizes() == [2**k for k in range(3, 14)]
    with pytest.raises(ConfigError, match="max_m"):
        PdfToCdfConfig(max_m=4).sizes()
    with pytest.raises(ConfigError, match="repeats"):
        PdfToCdfConfig(repeats=0).sizes()


def test_kl_divergence_reference() -> None:
    from scipy.stats import entropy

    t = gaussian_target(16)
    assert float(t.max()) == 1.0 and t[8, 8] == 1.0
    q = torch.rand(16, 16, generator=torch.Generator().manual_seed(1))
    p_ = t.double().numpy() + 1e-8
    q_ = q.double().numpy() + 1e-8
    assert kl_divergence(t, q) == pytest.approx(float(entropy(p_.ravel(), q_.ravel())), rel=1e-9)
    assert kl_divergence(t, t) == pytest.approx(0.0, abs=1e-12)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_run_pdf_to_cdf_quick(tmp_path: Path) -> None:
    from ogm_lightning.studies.toy.pdf_to_cdf import LOSSES, ROWS

    paths = run_toy("pdf-to-cdf", tmp_path, quick=True, max_m=16, repeats=2)
    names = {p.name for p in paths}
    assert {"pdf-to-cdf.csv", "pdf-to-cdf-summary.csv", "pdf-to-cdf-mse.png"} <= names
    rows = _rows(tmp_path / "pdf-to-cdf.csv")
    assert len(rows) == 2 * len(ROWS) * 2  # m in {8, 16} x the readings x 2 repeats
    summary = _rows(tmp_path / "pdf-to-cdf-summary.csv")
    assert [(r["m"], r["loss"]) for r in summary] == [(m, x) for m in ("8", "16") for x in ROWS]
    assert set(LOSSES) < set(ROWS)
    for r in summary:
        assert float(r["log10_mse_mean"]) == pytest.approx(np.log10(float(r["mse_mean"])))
        assert np.isfinite(float(r["mse_mean"])) and np.isfinite(float(r["untrained_mse_mean"]))
        assert r["trained"] in ("True", "False")
    # L1 trains: far below its own untrained score
    l1 = [r for r in summary if r["loss"] == "l1"]
    assert all(r["trained"] == "True" for r in l1)
    assert all(float(r["mse_mean"]) < 0.5 * float(r["untrained_mse_mean"]) for r in l1)


def test_noise_to_gaussian_options_are_checked(tmp_path: Path) -> None:
    from ogm_lightning.errors import ConfigError

    with pytest.raises(ConfigError, match="normalise must be some of"):
        run_toy("noise-to-gaussian", tmp_path, quick=True, normalise=["max"])
    with pytest.raises(ConfigError, match="loss_scale must be some of"):
        run_toy("noise-to-gaussian", tmp_path, quick=True, loss_scales=[])


def test_trained_labels() -> None:
    from ogm_lightning.studies.toy import noise_to_gaussian, pdf_to_cdf

    for label in (pdf_to_cdf.trained_label, noise_to_gaussian.trained_label):
        assert label(np.array([1.0, 1.1]), np.array([5.0, 5.2]))
        assert not label(np.array([4.9, 5.1]), np.array([5.0, 5.2]))  # inside the spread
        assert not label(np.array([6.0, 6.0]), np.array([5.0, 5.0]))
    assert not noise_to_gaussian.trained_label(np.array([np.nan]), np.array([5.0]))


@pytest.mark.slow
def test_noise_to_gaussian_quick_learns(tmp_path: Path) -> None:
    run_toy("noise-to-gaussian", tmp_path, quick=True, normalise=["peak"])
    rows = _rows(tmp_path / "noise-to-gaussian.csv")
    assert {(r["normalise"], r["loss_scale"]) for r in rows} == {
        ("peak", "mean"),
        ("peak", "cells"),
    }
    assert {r["loss"] for r in rows} == {"l1", "ssim", "sinkhorn"}
    assert (tmp_path / "noise-to-gaussian.png").stat().st_size > 1000
    # the untrained score is the network before training, recomputed here independently
    torch.manual_seed(0)
    from ogm_lightning.studies.toy.noise_to_gaussian import NoiseToGaussianConfig, _network

    cfg = NoiseToGaussianConfig.quick()
    net = _network(cfg.size**2, cfg.hidden)
    gen = torch.Generator().manual_seed(cfg.seed + 2)
    target = gaussian_target(cfg.size)
    kl0 = np.mean(
        [
            kl_divergence(
                target,
                net(torch.rand(cfg.size**2, generator=gen)).detach().view(cfg.size, cfg.size),
            )
            for _ in range(cfg.eval_samples)
        ]
    )
    peak_cells = {
        r["loss"]: r for r in rows if (r["normalise"], r["loss_scale"]) == ("peak", "cells")
    }
    assert float(peak_cells["l1"]["untrained_kl"]) == pytest.approx(kl0, rel=1e-9)
    # summed L1 on peak-scaled images gets much closer; its label says so
    assert float(peak_cells["l1"]["kl"]) < 0.5 * kl0 and peak_cells["l1"]["trained"] == "True"


def test_cli_sliding_square(tmp_path: Path) -> None:
    run_cli("toy", "sliding-square", "o", "--quick", "true", cwd=tmp_path)
    rows = _rows(tmp_path / "o" / "sliding-square.csv")
    assert len(rows) == 2 * 28
    assert rows[5]["shift"] == "5" and rows[0]["scenario"] == "1"
    for col in ("l1", "ssim_7", "ssim_9", "ssim_11", "sinkhorn_0.1", "wasserstein", "bce"):
        v = [float(r[col]) for r in rows]
        assert min(v) == 0.0 and max(v) == 1.0, col
    for f in ("sliding-square-scenario1.png", "sliding-square-curves2.png"):
        assert (tmp_path / "o" / f).stat().st_size > 1000
    bad = run_cli("toy", "nope", "o", cwd=tmp_path, check=False)
    assert bad.returncode == 2 and "sliding-square" in bad.stderr and "Traceback" not in bad.stderr


def test_missing_pot_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from ogm_lightning.studies.toy import _common

    monkeypatch.setitem(sys.modules, "ot", None)  # import ot -> ImportError
    with pytest.raises(_common.MissingDependencyError, match="pip install"):
        _common.require_pot()
