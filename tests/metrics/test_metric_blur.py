"""Blur share, certain-cell entropy and soft-IoU: known answers and brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import entropy as scipy_entropy

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics.blur import BlurShare, BlurShareStats, CertainEntropy
from ogm_lightning.metrics.functional_objects import binary_entropy_bits
from ogm_lightning.metrics.soft_iou import SoftIoU


def evidential_target(seed: int = 0, shape=(3, 4, 12, 12)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, shape, generator=g)]


def test_perfect_prediction_has_no_blur() -> None:
    t = evidential_target()
    for metric in (BlurShare(), CertainEntropy()):
        metric.update(t.clone(), t)
        r = metric.compute()
        assert r["value"] == 0 and r["mean"] == 0 and r["n"] == 3


def test_half_everywhere_is_blur_one() -> None:
    t = evidential_target()
    for metric in (BlurShare(), CertainEntropy()):
        metric.update(torch.full_like(t, 0.5), t)
        torch.testing.assert_close(
            metric.compute()["value"], torch.tensor(1.0, dtype=torch.float64)
        )


def test_blur_rises_as_the_prediction_washes_out() -> None:
    t = evidential_target()
    shares, ents = [], []
    for a in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0):
        pred = (1 - a) * t + a * 0.5
        b, e = BlurShare(), CertainEntropy()
        b.update(pred, t)
        e.update(pred, t)
        shares.append(float(b.compute()["value"]))
        ents.append(float(e.compute()["value"]))
    assert all(x <= y for x, y in zip(shares, shares[1:])) and shares[0] == 0 and shares[-1] == 1
    assert all(x < y for x, y in zip(ents, ents[1:])) and ents[0] == 0
    # a = 0.4: p in {0.2, 0.8}: still in the free / occupied categories, but entropy sees it.
    assert shares[2] == 0 and ents[2] > 0.7


def test_against_brute_force() -> None:
    g = torch.Generator().manual_seed(1)
    t = evidential_target(2)
    p = torch.rand(t.shape, generator=g)
    p[0, 0, 0, :3] = torch.tensor([0.0, 1.0, 1.0 / 3.0])  # edge values
    b, e = BlurShare(), CertainEntropy()
    b.update(p, t)
    e.update(p, t)
    pn, tn = p.double().numpy(), t.numpy()
    certain = (tn < 1 / 3) | (tn >= 2 / 3)
    blurred = certain & (pn >= np.float32(1 / 3)) & (pn < np.float32(2 / 3))
    assert float(b.compute()["value"]) == pytest.approx(blurred.sum() / certain.sum(), abs=1e-12)
    ent = np.array([scipy_entropy([q, 1 - q], base=2) for q in pn[certain]])
    assert float(e.compute()["value"]) == pytest.approx(ent.mean(), rel=1e-6)
    # per-sequence mean / std
    per_seq = [
        np.array([scipy_entropy([q, 1 - q], base=2) for q in pn[i][certain[i]]]).mean()
        for i in range(pn.shape[0])
    ]
    assert float(e.compute()["mean"]) == pytest.approx(np.mean(per_seq), rel=1e-6)
    assert float(e.compute()["std"]) == pytest.approx(np.std(per_seq, ddof=1), rel=1e-5)


def test_entropy_in_bits() -> None:
    p = torch.tensor([0.0, 0.5, 1.0, 0.11])
    h = binary_entropy_bits(p)
    torch.testing.assert_close(h[:3], torch.tensor([0.0, 1.0, 0.0]))
    assert float(h[3]) == pytest.approx(scipy_entropy([0.11, 0.89], base=2), rel=1e-6)


def test_unknown_ground_truth_gives_no_value() -> None:
    t = torch.full((2, 3, 8, 8), 0.5)
    t[1, 0, 0, 0] = 1.0  # only sequence 1 has a certain cell
    for metric in (BlurShare(), CertainEntropy()):
        metric.update(torch.full_like(t, 0.5), t)
        r = metric.compute()
        assert r["n"] == 1 and r["value"] == 1  # the unknown cells never count
    empty = BlurShare()
    empty.update(torch.rand(2, 8, 8), torch.full((2, 8, 8), 0.5))
    assert math.isnan(empty.compute()["value"]) and empty.compute()["n"] == 0


def test_kernel_is_stackable_per_step() -> None:
    t = evidential_target()
    p = torch.rand(t.shape, generator=torch.Generator().manual_seed(5))
    k = BlurShareStats()
    stats = k.grid_stats(p, t)
    assert stats.shape == (*t.shape[:2], 2) and stats.dtype == torch.float64
    m = BlurShare()
    m.update(p[:, 2], t[:, 2])
    torch.testing.assert_close(k.reduce(stats[:, 2].sum(0)), m.compute()["value"])


# ---- soft-IoU ----------------------------------------------------------------------------


def test_soft_iou_equals_iou_on_binary_maps() -> None:
    g = torch.Generator().manual_seed(7)
    t = (torch.rand(4, 3, 10, 10, generator=g) < 0.3).float()
    p = (torch.rand(4, 3, 10, 10, generator=g) < 0.3).float()
    m = SoftIoU()
    m.update(p, t)
    inter = union = 0
    per_seq = []
    for i in range(4):
        a = b = 0
        for pv, tv in zip(p[i].reshape(-1).tolist(), t[i].reshape(-1).tolist()):
            a += int(pv == 1 and tv == 1)
            b += int(pv == 1 or tv == 1)
        inter, union = inter + a, union + b
        per_seq.append(a / b)
    r = m.compute()
    assert float(r["value"]) == pytest.approx(inter / union, abs=1e-12)
    assert float(r["mean"]) == pytest.approx(np.mean(per_seq), abs=1e-12)


def test_soft_iou_soft_and_occupied_targets() -> None:
    g = torch.Generator().manual_seed(8)
    t = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (2, 6, 6), generator=g)]
    p = torch.rand(2, 6, 6, generator=g)
    soft, occ = SoftIoU(), SoftIoU("occupied")
    soft.update(p, t)
    occ.update(p, t)
    pn, tn = p.double().numpy(), t.double().numpy()
    ref_soft = (pn * tn).sum() / (pn + tn - pn * tn).sum()
    gn = (tn >= 2 / 3).astype(float)
    ref_occ = (pn * gn).sum() / (pn + gn - pn * gn).sum()
    assert float(soft.compute()["value"]) == pytest.approx(ref_soft, rel=1e-6)
    assert float(occ.compute()["value"]) == pytest.approx(ref_occ, rel=1e-6)
    # perfect binary prediction: 1; nothing predicted nor occupied: undefined (NaN, skipped)
    perfect = SoftIoU()
    binary = torch.from_numpy(gn).float()
    perfect.update(binary.clone(), binary)
    assert perfect.compute()["value"] == 1
    empty = SoftIoU()
    empty.update(torch.zeros(2, 4, 4), torch.zeros(2, 4, 4))
    assert math.isnan(empty.compute()["value"]) and empty.compute()["n"] == 0
    with pytest.raises(ConfigError, match="target"):
        SoftIoU("binary")  # type: ignore[arg-type]
