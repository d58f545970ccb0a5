"""Average precision: exact mode against a brute-force sorted-scores AP, binned mode against
torchmetrics' binned AP (identical) and the exact AP (within a stated tolerance)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchmetrics.classification import BinaryAveragePrecision

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics import AveragePrecision, average_precision_exact

# Binned AP with 200 thresholds differs from the exact AP by the quantisation of the scores to a
# grid of width 1/199; on the smooth random data below the gap stays under this bound.
BINNED_TOLERANCE = 0.01


def ap_bruteforce(scores: np.ndarray, labels: np.ndarray) -> float:
    """sum_n (R_n - R_{n-1}) P_n over every distinct score, highest first (no library)."""
    scores, labels = scores.ravel(), labels.ravel().astype(bool)
    n_pos = labels.sum()
    ap, prev_recall = 0.0, 0.0
    for s in np.unique(scores)[::-1]:
        chosen = scores >= s
        tp = np.sum(chosen & labels)
        precision, recall = tp / chosen.sum(), tp / n_pos
        ap += (recall - prev_recall) * precision
        prev_recall = recall
    return float(ap)


def make_data(n_seq: int, t: int, h: int, w: int, seed: int, *, quantised: bool = False):
    g = torch.Generator().manual_seed(seed)
    target = (torch.rand(n_seq, t, h, w, generator=g) < 0.3).float()
    noise = torch.rand(n_seq, t, h, w, generator=g)
    preds = (0.45 * target + 0.55 * noise).clamp(0, 1)
    if quantised:  # many tied scores, as in evidential grids
        preds = (preds * 8).round() / 8
    return preds, target


@pytest.mark.parametrize("quantised", [False, True])
def test_exact_matches_bruteforce(quantised: bool) -> None:
    preds, target = make_data(4, 2, 6, 7, seed=1, quantised=quantised)
    metric = AveragePrecision(thresholds=None, ddof=0)
    metric.update(preds[:1], target[:1])
    metric.update(preds[1:], target[1:])
    out = metric.compute()
    labels = target.numpy() >= 2 / 3
    ref = ap_bruteforce(preds.numpy(), labels)
    assert out["value"].item() == pytest.approx(ref, rel=1e-12)
    per_seq = np.array([ap_bruteforce(preds[i].numpy(), labels[i]) for i in range(4)])
    assert out["mean"].item() == pytest.approx(per_seq.mean(), rel=1e-12)
    assert out["std"].item() == pytest.approx(per_seq.std(ddof=0), rel=1e-9)
    tm = BinaryAveragePrecision(thresholds=None)
    tm.update(preds.flatten(), torch.from_numpy(labels).long().flatten())
    assert out["value"].item() == pytest.approx(tm.compute().item(), abs=1e-6)


def test_functional_exact_ties_and_perfect() -> None:
    scores = torch.tensor([0.9, 0.9, 0.1, 0.5])
    labels = torch.tensor([True, False, False, True])
    ref = ap_bruteforce(scores.numpy(), labels.numpy())
    assert average_precision_exact(scores, labels).item() == pytest.approx(ref)
    perfect = average_precision_exact(torch.tensor([0.2, 0.8]), torch.tensor([False, True]))
    assert perfect.item() == 1.0


@pytest.mark.parametrize("n_thresholds", [200, 17])
def test_binned_matches_torchmetrics_binned(n_thresholds: int) -> None:
    preds, target = make_data(3, 2, 16, 16, seed=2)
    metric = AveragePrecision(thresholds=n_thresholds)
    for i in range(3):
        metric.update(preds[i : i + 1], target[i : i + 1])
    tm = BinaryAveragePrecision(thresholds=n_thresholds)
    tm.update(preds.flatten(), (target >= 2 / 3).long().flatten())
    assert metric.compute()["value"].item() == pytest.approx(tm.compute().item(), abs=1e-6)


def test_binned_close_to_exact() -> None:
    preds, target = make_data(5, 3, 20, 20, seed=3)
    binned = AveragePrecision(thresholds=200)
    exact = AveragePrecision(thresholds=None)
    binned.update(preds, target)
    exact.update(preds, target)
    b, e = binned.compute(), exact.compute()
    assert abs(b["value"].item() - e["value"].item()) < BINNED_TOLERANCE
    assert abs(b["mean"].item() - e["mean"].item()) < BINNED_TOLERANCE


def test_positive_threshold_for_semantic_channel() -> None:
    preds, target = make_data(2, 1, 8, 8, seed=4)
    target = target * 0.6  # positives at 0.6: occupied only with positive_threshold 0.5
    metric = AveragePrecision(thresholds=None, positive_threshold=0.5)
    metric.update(preds, target)
    ref = ap_bruteforce(preds.numpy(), target.numpy() >= 0.5)
    assert metric.compute()["value"].item() == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("thresholds", [None, 50])
def test_sequences_without_positives(thresholds) -> None:
    preds, target = make_data(3, 2, 6, 6, seed=5)
    target[1] = 0.0  # sequence 1 has no occupied cell
    skip = AveragePrecision(thresholds=thresholds, ddof=0)
    zero = AveragePrecision(thresholds=thresholds, ddof=0, no_positive="zero")
    skip.update(preds, target)
    zero.update(preds, target)
    s, z = skip.compute(), zero.compute()
    assert s["n"].item() == 2 and z["n"].item() == 3
    assert z["mean"].item() == pytest.approx(s["mean"].item() * 2 / 3, rel=1e-12)
    empty = AveragePrecision(thresholds=thresholds)
    empty.update(preds[1:2], target[1:2])
    assert torch.isnan(empty.compute()["value"])


def test_bad_options() -> None:
    with pytest.raises(ConfigError, match="thresholds"):
        AveragePrecision(thresholds=1)
    with pytest.raises(ConfigError, match="positive_threshold"):
        AveragePrecision(positive_threshold=1.5)
    with pytest.raises(ConfigError, match="no_positive"):
        AveragePrecision(no_positive="nan")  # type: ignore[arg-type]
    assert AveragePrecision.higher_is_better is True
