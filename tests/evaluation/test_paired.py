"""The paired table: per-sequence differences of the model against each baseline, against a
brute-force computation of every sequence's metrics, and the same table whatever the batches."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
import torch
from torchmetrics.classification import BinaryAveragePrecision

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.evaluation import (
    EvalSpec,
    PairedDifferences,
    TestEvaluator,
    beyond_the_spread,
    get_baseline,
    paired_label,
    paired_table,
)
from ogm_lightning.metrics import functional as MF
from ogm_lightning.metrics.object_precision import ObjectPrecision
from ogm_lightning.metrics.objects import ObjectRecall
from ogm_lightning.metrics.registry import METRICS

METRICS_USED = ["mse", "is", "ap", "accuracy", "soft_iou", "object_recall", "object_precision"]
HORIZONS = (2, 4)
TAU, FUTURE, B, HW = 3, 4, 7, 16
LOW, HIGH = 1 / 3, 2 / 3


def _data(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``target (B, τ + F, 1, H, W)`` in {0, 0.5, 1} with blobs, ``preds (B, τ + F − 1, 1, H,
    W)`` of the rollout convention. Sequence 0 predicts exactly Persistence (ties on every
    metric); sequence 1 has no occupied cell in its first two future frames (AP and object recall
    undefined at T = 2)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.randint(0, 3, (B, TAU + FUTURE, 1, HW // 4, HW // 4), generator=g)
    target = torch.tensor([0.0, 0.5, 1.0])[coarse].repeat_interleave(4, -1).repeat_interleave(4, -2)
    target[1, TAU : TAU + 2] = target[1, TAU : TAU + 2].clamp(max=0.5)
    noise = torch.rand(B, TAU + FUTURE - 1, 1, HW, HW, generator=g)
    mix = torch.linspace(0.2, 0.8, B).view(B, 1, 1, 1, 1)
    preds = (mix * target[:, 1:] + (1 - mix) * noise).clamp(0, 1)
    preds[0, TAU - 1 :] = target[0, TAU - 1 : TAU].expand(FUTURE, -1, -1, -1)
    return target, preds


def _evaluator() -> TestEvaluator:
    spec = EvalSpec(["occupancy"], metrics=METRICS_USED, horizons=HORIZONS)
    return TestEvaluator(
        spec, context=TAU, baselines=["persistence", "ego_motion"], sync_on_compute=False
    )


def _score(splits: list[int], seed: int = 0) -> TestEvaluator:
    target, preds = _data(seed)
    ev = _evaluator()
    start = 0
    for n in splits:
        rows = slice(start, start + n)
        ev.update(preds[rows], target[rows])
        start += n
    assert start == B
    return ev


def _sequence_value(metric: str, p: torch.Tensor, y: torch.Tensor) -> float:
    """One sequence's value of ``metric`` over its grids ``(h, H, W)``, computed directly."""
    pn, yn = p.double().numpy(), y.double().numpy()
    if metric == "mse":
        return float(((pn - yn) ** 2).mean())
    if metric == "accuracy":

        def cat(x: np.ndarray) -> np.ndarray:
            return np.where(x < LOW, 0, np.where(x < HIGH, 1, 2))

        return float((cat(pn) == cat(yn)).mean())
    if metric == "soft_iou":
        inter = (pn * yn).sum()
        return float(inter / (pn + yn - pn * yn).sum())
    if metric == "is":
        return float(np.mean([float(MF.image_similarity(a, b)) for a, b in zip(p, y)]))
    if metric == "ap":
        labels = (y >= HIGH).reshape(-1)
        if not bool(labels.any()):
            return math.nan
        ap = BinaryAveragePrecision(thresholds=100)
        ap.update(p.reshape(-1), labels.long())
        return float(ap.compute())
    single = ObjectRecall(("occupied",)) if metric == "object_recall" else ObjectPrecision()
    single.update(p[None], y[None])
    return float(single.compute()["mean"])


def _brute_force(baseline: str) -> dict[tuple[int, str, str], dict[str, float]]:
    """The paired statistics of the model against ``baseline``, sequence by sequence."""
    target, preds = _data()
    fut_t = target[:, TAU:, 0]
    fut_model = preds[:, TAU - 1 :, 0].clamp(0, 1)
    if baseline == "persistence":
        fut_base = target[:, TAU - 1 : TAU, 0].expand(-1, FUTURE, -1, -1)  # last frame repeated
    else:
        fut_base = get_baseline(baseline)(target[:, :TAU], FUTURE)[:, :, 0].clamp(0, 1)
    out = {}
    for h in HORIZONS:
        for m in METRICS_USED:
            sign = 1.0 if METRICS[m].higher_is_better else -1.0
            d = []
            for i in range(B):
                a = _sequence_value(m, fut_model[i, :h], fut_t[i, :h])
                b = _sequence_value(m, fut_base[i, :h], fut_t[i, :h])
                if math.isfinite(a) and math.isfinite(b):
                    d.append(sign * (a - b))
            arr = np.asarray(d)
            out[(h, "occupancy", m)] = {
                "mean": float(arr.mean()),
                "std": float(arr.std(ddof=1)),
                "n": len(arr),
                "wins": float((arr > 0).mean()),
                "ties": float((arr == 0).mean()),
            }
    return out


@pytest.mark.parametrize("baseline", ["persistence", "ego_motion"])
def test_paired_statistics_equal_a_brute_force_per_sequence_computation(baseline: str) -> None:
    got = _score([3, 4]).paired_results()[baseline]
    want = _brute_force(baseline)
    assert set(got) == set(want)
    for key, w in want.items():
        g = {k: float(v) for k, v in got[key].items()}
        assert g["n"] == w["n"], key
        for stat in ("mean", "std"):
            assert g[stat] == pytest.approx(w[stat], rel=1e-4, abs=1e-6), (key, stat, g, w)
        assert g["wins"] == pytest.approx(w["wins"]) and g["ties"] == pytest.approx(w["ties"])
        assert g["se"] == pytest.approx(w["std"] / math.sqrt(w["n"]), rel=1e-4, abs=1e-9)
    if baseline == "persistence":
        # sequence 0 is Persistence itself: a tie on every metric where it is defined
        assert all(float(s["ties"]) > 0 for s in got.values())
    # sequence 1 has no occupied cell at T = 2: AP and object recall leave it out there only
    assert int(got[(2, "occupancy", "ap")]["n"]) == B - 1
    assert int(got[(4, "occupancy", "ap")]["n"]) == B


def test_the_paired_table_does_not_depend_on_the_batches() -> None:
    one = _score([B])
    tables = [paired_table(_score(s).paired_results()) for s in ([2, 3, 2], [1] * B)]
    ref = paired_table(one.paired_results())
    assert ref is not None
    ref_rows = ref.rows()
    assert [r[:3] for r in ref_rows] == [
        [paired_label(b), h, "occupancy"] for h in HORIZONS for b in ("persistence", "ego_motion")
    ]
    for table in tables:
        assert table is not None and table.columns() == ref.columns()
        for a, b in zip(ref_rows, table.rows()):
            assert a[:3] == b[:3]
            np.testing.assert_allclose(
                np.asarray(a[3:], dtype=float),
                np.asarray(b[3:], dtype=float),
                rtol=1e-9,
                atol=1e-12,
            )


def test_the_table_renders_signs_wins_and_the_rule(tmp_path) -> None:
    table = paired_table(_score([B]).paired_results())
    assert table is not None
    paths = table.write(tmp_path)
    assert [p.name for p in paths] == ["metrics_paired.csv", "metrics_paired.md"]
    rows = list(csv.DictReader(io.StringIO(paths[0].read_text())))
    assert {r["run"] for r in rows} == {"paired/persistence", "paired/ego_motion"}
    for m in METRICS_USED:
        for part in ("diff_mean", "diff_std", "diff_se", "n", "win_share", "tie_share"):
            assert f"{m}_{part}" in rows[0]
    md = paths[1].read_text()
    assert md.startswith("| Horizon | Channel | Run |") and "positive = model better" in md
    assert "|mean| > std" in md
    # a cell: signed mean ± std in the display scale, the wins in per cent, * beyond the spread
    r = table.entries[0]
    mean, std, _, _, wins, _ = r.stats["mse"]
    cell = table.cells()[0][3 + table.metrics.index("mse")]
    assert cell.startswith("+" if mean > 0 else "\u2212") and f"({100 * wins:.0f} %)" in cell
    assert cell.endswith(" *") == beyond_the_spread(mean, std)
    assert beyond_the_spread(-2.0, 1.0) and not beyond_the_spread(0.5, 1.0)
    assert not beyond_the_spread(1.0, math.nan)


def test_paired_differences_reject_wrong_input() -> None:
    key = (2, "occupancy", "mse")
    with pytest.raises(ConfigError, match="unknown metric"):
        PairedDifferences([(2, "occupancy", "nope")], ["persistence"])
    with pytest.raises(ConfigError, match="repeat"):
        PairedDifferences([key, key], ["persistence"])
    acc = PairedDifferences([key], ["persistence"])
    with pytest.raises(ConfigError, match="unknown baseline"):
        acc.update("other", {key: torch.zeros(2)}, {key: torch.zeros(2)})
    with pytest.raises(ShapeError, match="missing"):
        acc.update("persistence", {key: torch.zeros(2)}, {})
    with pytest.raises(ShapeError, match="same sequences"):
        acc.update("persistence", {key: torch.zeros(2)}, {key: torch.zeros(3)})
    # lower is better: the model's smaller MSE is a positive difference and a win
    acc.update("persistence", {key: torch.tensor([0.1, 0.2])}, {key: torch.tensor([0.3, 0.2])})
    s = acc.compute()["persistence"][key]
    assert float(s["mean"]) == pytest.approx(0.1) and float(s["wins"]) == 0.5
    assert float(s["ties"]) == 0.5 and int(s["n"]) == 2
