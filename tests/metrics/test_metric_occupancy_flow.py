"""The occupancy-flow metrics against a brute force written here from the published definitions
(Waymo Open Dataset occupancy-flow metrics; the PR-AUC of ``tf.keras.metrics.AUC(curve="PR",
summation_method="interpolation")`` with 100 thresholds), their accumulation and DDP exactness,
their step gating, the registry table, and the interpolated AUC against the step-wise AP."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from ddp_harness import on_two_ranks

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics import (
    METRICS,
    FlowEPE,
    FlowGroundedAUC,
    FlowGroundedSoftIoU,
    OccupancyAUC,
    OccupancyFlowMetrics,
    PooledSoftIoU,
    build_metric_collection,
    metric_names,
    register_metric,
)
from ogm_lightning.metrics import functional as MF

FLOW_TABLE = (
    "occupancy_auc",
    "occupancy_auc_observed",
    "occupancy_auc_occluded",
    "pooled_soft_iou",
    "pooled_soft_iou_observed",
    "pooled_soft_iou_occluded",
    "flow_epe",
    "flow_grounded_auc",
    "flow_grounded_soft_iou",
)

# ----------------------------------------------------------------------------- brute force
EPS = 1e-7  # Keras' backend epsilon: the end thresholds are -eps and 1 + eps


def brute_thresholds(n: int = 100) -> list[float]:
    return [-EPS] + [(i + 1) / (n - 1) for i in range(n - 2)] + [1.0 + EPS]


def brute_pr_auc(scores: np.ndarray, labels: np.ndarray, n: int = 100) -> float:
    """Confusion counts at every threshold (predicted positive: score > threshold), then the
    Davis-Goadrich interpolation between consecutive thresholds, in plain Python."""
    s, y = scores.reshape(-1).astype(float), labels.reshape(-1).astype(bool)
    tp, fp, fn = [], [], []
    for u in brute_thresholds(n):
        tp.append(float(np.sum((s > u) & y)))
        fp.append(float(np.sum((s > u) & ~y)))
        fn.append(float(np.sum((s <= u) & y)))
    if tp[0] + fn[0] == 0:
        return math.nan
    total = 0.0
    for i in range(n - 1):
        d_tp = tp[i] - tp[i + 1]
        p_a, p_b = tp[i] + fp[i], tp[i + 1] + fp[i + 1]
        d_p = p_a - p_b
        slope = d_tp / d_p if d_p > 0 else 0.0
        intercept = tp[i + 1] - slope * p_b
        ratio = p_a / p_b if p_a > 0 and p_b > 0 else 1.0
        positives = tp[i + 1] + fn[i + 1]
        if positives > 0:
            total += slope * (d_tp + intercept * math.log(ratio)) / positives
    return total


def brute_stepwise_ap(scores: np.ndarray, labels: np.ndarray) -> float:
    """scikit-learn's ``average_precision_score``: sum over the distinct scores, from high to low,
    of (recall gain) x (precision at that score)."""
    s, y = scores.reshape(-1).astype(float), labels.reshape(-1).astype(bool)
    positives = y.sum()
    ap, last_recall = 0.0, 0.0
    for u in sorted(set(s.tolist()), reverse=True):
        sel = s >= u
        tp = float(np.sum(sel & y))
        recall, precision = tp / positives, tp / float(np.sum(sel))
        ap += (recall - last_recall) * precision
        last_recall = recall
    return ap


def brute_soft_iou(p: np.ndarray, g: np.ndarray) -> float:
    inter = union = 0.0
    for a, b in zip(p.reshape(-1).tolist(), g.reshape(-1).tolist()):
        inter += a * b
        union += a + b - a * b
    return inter / union


def brute_step_mean(values: list[float]) -> float:
    kept = [v for v in values if not math.isnan(v)]
    return sum(kept) / len(kept) if kept else math.nan


def brute_auc(preds: np.ndarray, target: np.ndarray, above: float = 0.0) -> float:
    """Per step over the batch, steps without a positive ground-truth cell left out, mean."""
    vals = []
    for t in range(preds.shape[1]):
        y = target[:, t] > above
        vals.append(brute_pr_auc(preds[:, t], y) if y.any() else math.nan)
    return brute_step_mean(vals)


def brute_iou(preds: np.ndarray, target: np.ndarray, above: float = 0.0) -> float:
    vals = []
    for t in range(preds.shape[1]):
        has = (target[:, t] > above).any()
        vals.append(brute_soft_iou(preds[:, t], target[:, t]) if has else math.nan)
    return brute_step_mean(vals)


def brute_epe(pred: np.ndarray, true: np.ndarray) -> float:
    vals = []
    b, t, _, h, w = true.shape
    for k in range(t):
        err, n = 0.0, 0
        for i in range(b):
            for y in range(h):
                for x in range(w):
                    if true[i, k, 0, y, x] != 0 or true[i, k, 1, y, x] != 0:
                        dx = pred[i, k, 0, y, x] - true[i, k, 0, y, x]
                        dy = pred[i, k, 1, y, x] - true[i, k, 1, y, x]
                        err += math.hypot(dx, dy)
                        n += 1
        vals.append(err / n if n else math.nan)
    return brute_step_mean(vals)


def brute_warp(origin: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Bilinear sample of each (b, t) origin at (x + flow_x, y + flow_y), 0 outside the grid."""
    b, t, h, w = origin.shape
    out = np.zeros_like(origin, dtype=float)

    def at(i: int, k: int, yy: int, xx: int) -> float:
        return float(origin[i, k, yy, xx]) if 0 <= yy < h and 0 <= xx < w else 0.0

    for i in range(b):
        for k in range(t):
            for y in range(h):
                for x in range(w):
                    sx, sy = x + flow[i, k, 0, y, x], y + flow[i, k, 1, y, x]
                    x0, y0 = math.floor(sx), math.floor(sy)
                    fx, fy = sx - x0, sy - y0
                    out[i, k, y, x] = (
                        (1 - fy) * (1 - fx) * at(i, k, y0, x0)
                        + (1 - fy) * fx * at(i, k, y0, x0 + 1)
                        + fy * (1 - fx) * at(i, k, y0 + 1, x0)
                        + fy * fx * at(i, k, y0 + 1, x0 + 1)
                    )
    return out


def brute_grounded(pred, flow, origin, true, metric) -> float:
    grounded = pred * brute_warp(origin, flow)
    vals = []
    for t in range(pred.shape[1]):
        if not ((true[:, t] > 0).any() and (origin[:, t] > 0).any()):
            vals.append(math.nan)
        elif metric == "auc":
            vals.append(brute_pr_auc(grounded[:, t], true[:, t] > 0))
        else:
            vals.append(brute_soft_iou(grounded[:, t], true[:, t]))
    return brute_step_mean(vals)


# ----------------------------------------------------------------------------- data
def scene(seed: int, b: int = 3, t: int = 4, h: int = 9, w: int = 8):
    """Blobby soft ground truth (zeros, fractions, ones), correlated predictions, flows, mask."""
    g = torch.Generator().manual_seed(seed)
    target = (torch.rand(b, t, h, w, generator=g) > 0.75).float()
    target[torch.rand(b, t, h, w, generator=g) > 0.9] = 0.5
    preds = (0.6 * target + 0.4 * torch.rand(b, t, h, w, generator=g)).clamp(0, 1)
    preds[torch.rand(b, t, h, w, generator=g) > 0.95] = 0.0
    preds[torch.rand(b, t, h, w, generator=g) > 0.95] = 1.0
    true_flow = torch.randn(b, t, 2, h, w, generator=g) * (target > 0)[:, :, None]
    pred_flow = true_flow + 0.7 * torch.randn(b, t, 2, h, w, generator=g)
    observed = torch.rand(b, t, h, w, generator=g) > 0.4
    last = (torch.rand(b, h, w, generator=g) > 0.7).float()
    origin = MF.flow_origins(last, target)
    return preds, target, pred_flow, true_flow, observed, origin


def np_(x: torch.Tensor) -> np.ndarray:
    return x.double().numpy()


# ----------------------------------------------------------------------------- functional forms
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_functional_forms_equal_the_brute_force(seed: int) -> None:
    preds, target, pred_flow, true_flow, observed, origin = scene(seed)
    p, y = np_(preds), np_(target)
    obs = observed.numpy()
    close = dict(rel=1e-6, abs=1e-6)  # float32 sums per grid
    assert float(MF.occupancy_auc(preds, target)) == pytest.approx(brute_auc(p, y), **close)
    assert float(MF.pooled_soft_iou(preds, target)) == pytest.approx(brute_iou(p, y), **close)
    for group, keep in (("observed", obs), ("occluded", ~obs)):
        yr = np.where(keep, y, 0.0)
        got = MF.occupancy_auc(preds, target, observed=observed, group=group)
        assert float(got) == pytest.approx(brute_auc(p, yr), **close)
        got = MF.pooled_soft_iou(preds, target, observed=observed, group=group)
        assert float(got) == pytest.approx(brute_iou(p, yr), **close)
    assert float(MF.occupancy_auc(preds, target, positive_above=0.5)) == pytest.approx(
        brute_auc(p, y, 0.5), **close
    )
    assert float(MF.flow_epe(pred_flow, true_flow)) == pytest.approx(
        brute_epe(np_(pred_flow), np_(true_flow)), rel=1e-6
    )
    args = (np_(preds), np_(pred_flow), np_(origin), y)
    assert float(MF.flow_grounded_auc(preds, pred_flow, origin, target)) == pytest.approx(
        brute_grounded(*args, "auc"), rel=1e-6, abs=1e-6
    )
    assert float(MF.flow_grounded_soft_iou(preds, pred_flow, origin, target)) == pytest.approx(
        brute_grounded(*args, "iou"), rel=1e-6
    )


def test_auc_end_points_and_ties() -> None:
    y = torch.zeros(1, 1, 4, 4)
    y[0, 0, :2] = 1.0
    assert float(MF.occupancy_auc(y.clone(), y)) == pytest.approx(1.0)  # perfect ranking
    flat = torch.full_like(y, 0.3)  # one tied score: precision = prevalence everywhere
    assert float(MF.occupancy_auc(flat, y)) == pytest.approx(0.5)
    assert float(MF.occupancy_auc(flat, y)) == pytest.approx(brute_pr_auc(np_(flat), np_(y) > 0))
    inverted = 1.0 - y  # every positive below every negative
    assert float(MF.occupancy_auc(inverted, y)) == pytest.approx(
        brute_pr_auc(np_(inverted), np_(y) > 0)
    )
    assert float(MF.occupancy_auc(inverted, y)) < 0.5


def test_warp_moves_integer_flows_and_matches_bilinear() -> None:
    g = torch.Generator().manual_seed(3)
    origin = torch.rand(2, 3, 6, 7, generator=g)
    flow = torch.zeros(2, 3, 2, 6, 7)
    flow[:, :, 0] = 1.0  # content of cell (y, x) came from (y, x + 1)
    flow[:, :, 1] = -2.0  # ... and from two rows up
    out = MF.warp_origin(origin, flow)
    torch.testing.assert_close(out[..., 2:, :-1], origin[..., :-2, 1:], rtol=1e-6, atol=1e-6)
    assert float(out[..., :2, :].abs().max()) < 1e-6 and float(out[..., -1].abs().max()) < 1e-6
    frac = torch.randn(2, 3, 2, 6, 7, generator=g) * 2.5
    torch.testing.assert_close(
        MF.warp_origin(origin.double(), frac.double()).numpy(),
        brute_warp(np_(origin), np_(frac)),
        rtol=1e-9,
        atol=1e-9,
    )


def test_flow_origins_are_the_previous_true_frame() -> None:
    target = torch.rand(2, 3, 4, 5)
    last = torch.rand(2, 4, 5)
    origin = MF.flow_origins(last, target)
    torch.testing.assert_close(origin[:, 0], last)
    torch.testing.assert_close(origin[:, 1:], target[:, :-1])
    with pytest.raises(ShapeError, match="last_context"):
        MF.flow_origins(last[:, :2], target)


def test_empty_steps_are_left_out() -> None:
    preds, target, pred_flow, true_flow, observed, origin = scene(4)
    target[:, 1] = 0.0
    true_flow[:, 2] = 0.0
    origin[:, 3] = 0.0
    per_step = MF.occupancy_auc(preds, target, per_step=True)
    assert math.isnan(float(per_step[1])) and torch.isfinite(per_step[[0, 2, 3]]).all()
    full = MF.occupancy_auc(preds, target)
    assert float(full) == pytest.approx(float(per_step[[0, 2, 3]].mean()))
    assert float(full) == pytest.approx(brute_auc(np_(preds), np_(target)))
    iou = MF.pooled_soft_iou(preds, target, per_step=True)
    assert math.isnan(float(iou[1])) and torch.isfinite(iou[[0, 2, 3]]).all()
    epe = MF.flow_epe(pred_flow, true_flow, per_step=True)
    assert math.isnan(float(epe[2])) and torch.isfinite(epe[[0, 1, 3]]).all()
    grounded = MF.flow_grounded_auc(preds, pred_flow, origin, target, per_step=True)
    assert torch.isnan(grounded[[1, 3]]).all() and torch.isfinite(grounded[[0, 2]]).all()
    assert math.isnan(float(MF.occupancy_auc(preds, torch.zeros_like(target))))
    assert math.isnan(float(MF.flow_epe(pred_flow, torch.zeros_like(true_flow))))


def test_bad_inputs_raise_the_projects_errors() -> None:
    preds, target, pred_flow, _, observed, _ = scene(5)
    with pytest.raises(ShapeError, match="observed mask"):
        MF.occupancy_auc(preds, target, group="observed")
    with pytest.raises(ConfigError, match="group must be one of"):
        MF.pooled_soft_iou(preds, target, observed=observed, group="visible")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"\(B, T, H, W\)"):
        MF.occupancy_auc(preds[0], target[0])
    with pytest.raises(ShapeError, match="outside"):
        MF.occupancy_auc(preds * 2, target)
    with pytest.raises(ShapeError, match="pred_flow"):
        MF.flow_epe(pred_flow[:, :, :1], pred_flow)
    bad = pred_flow.clone()
    bad[0, 0, 0, 0, 0] = math.nan
    with pytest.raises(ShapeError, match="NaN or infinite"):
        MF.flow_grounded_auc(preds, bad, target, target)
    with pytest.raises(ConfigError, match="n_thresholds"):
        MF.occupancy_auc(preds, target, n_thresholds=2)


# ----------------------------------------------------------------------------- torchmetrics
def _single_metrics(steps: int):
    return {
        "auc": OccupancyAUC(steps),
        "auc_obs": OccupancyAUC(steps, group="observed"),
        "iou_occ": PooledSoftIoU(steps, group="occluded"),
        "epe": FlowEPE(steps),
        "gauc": FlowGroundedAUC(steps),
        "giou": FlowGroundedSoftIoU(steps),
    }


def _feed(metrics, batch) -> None:
    preds, target, pred_flow, true_flow, observed, origin = batch
    metrics["auc"].update(preds, target)
    metrics["auc_obs"].update(preds, target, observed)
    metrics["iou_occ"].update(preds, target, observed)
    metrics["epe"].update(pred_flow, true_flow)
    metrics["gauc"].update(preds, pred_flow, origin, target)
    metrics["giou"].update(preds, pred_flow, origin, target)


def _cat(batches):
    return tuple(torch.cat(parts) for parts in zip(*batches))


def test_per_batch_accumulation_equals_one_pass_and_the_functional_form() -> None:
    batches = [scene(s, b=2) for s in (10, 11, 12)]
    whole = _cat(batches)
    acc, one = _single_metrics(4), _single_metrics(4)
    for b in batches:
        _feed(acc, b)
    _feed(one, whole)
    for key in acc:
        a, o = acc[key].compute(), one[key].compute()
        torch.testing.assert_close(a["value"], o["value"], rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(a["steps"], o["steps"], rtol=1e-12, atol=1e-12, equal_nan=True)
    preds, target, pred_flow, true_flow, observed, origin = whole
    expected = {
        "auc": MF.occupancy_auc(preds, target),
        "auc_obs": MF.occupancy_auc(preds, target, observed=observed, group="observed"),
        "iou_occ": MF.pooled_soft_iou(preds, target, observed=observed, group="occluded"),
        "epe": MF.flow_epe(pred_flow, true_flow),
        "gauc": MF.flow_grounded_auc(preds, pred_flow, origin, target),
        "giou": MF.flow_grounded_soft_iou(preds, pred_flow, origin, target),
    }
    for key, value in expected.items():
        torch.testing.assert_close(acc[key].compute()["value"], value, rtol=1e-6, atol=1e-6)
    assert float(acc["auc"].compute()["n"]) == 4
    assert all(m.higher_is_better for k, m in acc.items() if k != "epe")
    assert acc["epe"].higher_is_better is False
    assert all(not m.is_differentiable and not m.full_state_update for m in acc.values())


@pytest.mark.filterwarnings("ignore:The ``compute`` method:UserWarning")  # the merged copy
def test_summed_states_of_two_halves_equal_one_pass() -> None:
    """What the DDP reduction does (every state has ``dist_reduce_fx="sum"``)."""
    first, second = scene(20), scene(21)
    halves = [OccupancyFlowMetrics(horizons=(2, 4)) for _ in range(2)]
    one = OccupancyFlowMetrics(horizons=(2, 4))
    for coll, batch in zip(halves, (first, second)):
        p, y, pf, tf, obs, org = batch
        coll.update(p, y, origin=org, pred_flow=pf, true_flow=tf, observed=obs)
    p, y, pf, tf, obs, org = _cat([first, second])
    one.update(p, y, origin=org, pred_flow=pf, true_flow=tf, observed=obs)
    from torchmetrics.utilities.data import dim_zero_sum

    assert set(one._reductions.values()) == {dim_zero_sum}
    merged = OccupancyFlowMetrics(horizons=(2, 4))
    for state in merged._defaults:
        setattr(merged, state, getattr(halves[0], state) + getattr(halves[1], state))
    got, want = merged.compute(), one.compute()
    assert list(want["horizons"]) == [(h, "occupancy", m) for m in FLOW_TABLE for h in (2, 4)]
    for key, s in want["horizons"].items():
        torch.testing.assert_close(got["horizons"][key]["value"], s["value"], equal_nan=True)
        assert int(got["horizons"][key]["n"]) == int(s["n"])


def _two_rank_collection(rank: int):
    batch = scene(30 + rank)
    coll = OccupancyFlowMetrics(horizons=(3,))
    p, y, pf, tf, obs, org = batch
    coll.update(p, y, origin=org, pred_flow=pf, true_flow=tf, observed=obs)
    return {k: v["value"] for k, v in coll.compute()["horizons"].items()}


def test_two_processes_equal_one(tmp_path: Path) -> None:
    got = on_two_ranks(_two_rank_collection, tmp_path)
    one = OccupancyFlowMetrics(horizons=(3,))
    p, y, pf, tf, obs, org = _cat([scene(30), scene(31)])
    one.update(p, y, origin=org, pred_flow=pf, true_flow=tf, observed=obs)
    for key, s in one.compute()["horizons"].items():
        torch.testing.assert_close(got[key], s["value"], rtol=1e-12, atol=1e-12)


def test_collection_horizons_steps_and_skipping() -> None:
    preds, target, pred_flow, true_flow, observed, origin = scene(40)
    coll = OccupancyFlowMetrics(horizons=(2, 4))
    coll.update(
        preds, target, origin=origin, pred_flow=pred_flow, true_flow=true_flow, observed=observed
    )
    out = coll.compute()
    steps = MF.occupancy_auc(preds, target, per_step=True)
    torch.testing.assert_close(out["steps"][("occupancy", "occupancy_auc")]["value"], steps)
    torch.testing.assert_close(
        out["horizons"][(2, "occupancy", "occupancy_auc")]["value"], steps[:2].mean()
    )
    assert math.isnan(float(out["horizons"][(2, "occupancy", "flow_epe")]["std"]))
    # a backbone without a flow, a data set without flow or mask: only the occupancy pair
    plain = OccupancyFlowMetrics(horizons=(4,), available=())
    assert plain.metric_names == ("occupancy_auc", "pooled_soft_iou")
    assert plain.skipped["flow_epe"] == ("pred_flow", "true_flow")
    plain.update(preds, target)  # nothing else needed
    torch.testing.assert_close(
        plain.compute()["horizons"][(4, "occupancy", "occupancy_auc")]["value"],
        MF.occupancy_auc(preds, target),
    )
    flow_only = OccupancyFlowMetrics(horizons=(4,), available=("pred_flow",))
    assert (
        "flow_grounded_auc" in flow_only.metric_names and "flow_epe" not in flow_only.metric_names
    )
    with pytest.raises(ShapeError, match="origin occupancy"):
        flow_only.update(preds, target, pred_flow=pred_flow)
    with pytest.raises(ShapeError, match="holds 2 steps"):
        plain.update(preds[:, :2], target[:, :2])
    with pytest.raises(ConfigError, match="unknown inputs"):
        OccupancyFlowMetrics(available=("lidar",))
    with pytest.raises(ConfigError, match="unknown metrics"):
        OccupancyFlowMetrics(metrics=["nope"])


def test_a_shared_truth_scores_several_predictions_as_their_own_inputs_do() -> None:
    """The table's rows share one checked FlowTruth per batch: each row's sums equal those of
    the same row fed its own tensors (the first steps of a longer truth included)."""
    from ogm_lightning.metrics.occupancy_flow import check_truth

    preds, target, pred_flow, true_flow, observed, origin = scene(60)
    others = [(preds.flip(-1), pred_flow * 0.5), (preds.roll(1, -2), torch.zeros_like(pred_flow))]
    truth = check_truth("test", 4, target, observed=observed, true_flow=true_flow, origin=origin)
    for p, f in [(preds, pred_flow), *others]:
        for steps in (4, 3):
            shared, own = (
                OccupancyFlowMetrics(horizons=(steps,)),
                OccupancyFlowMetrics(horizons=(steps,)),
            )
            shared.update(p, truth, pred_flow=f)
            own.update(
                p, target, origin=origin, pred_flow=f, true_flow=true_flow, observed=observed
            )
            for state in own._defaults:
                torch.testing.assert_close(
                    getattr(shared, state), getattr(own, state), rtol=1e-12, atol=0
                )
    with pytest.raises(ShapeError, match="given beside a FlowTruth"):
        OccupancyFlowMetrics(horizons=(4,)).update(
            preds, truth, pred_flow=pred_flow, observed=observed
        )
    with pytest.raises(ShapeError, match="holds 4 steps"):
        OccupancyFlowMetrics(horizons=(5,)).update(preds, truth, pred_flow=pred_flow)
    bare = check_truth("test", 4, target, needs=(), grounded=False)
    with pytest.raises(ShapeError, match="observed mask"):
        OccupancyFlowMetrics(horizons=(4,), available=("observed",)).update(preds, bare)


# ----------------------------------------------------------------------------- registry
def test_the_registry_table_and_the_untouched_study_tables() -> None:
    assert metric_names("occupancy_flow") == FLOW_TABLE
    assert metric_names("study") == ("mse", "is", "is_public", "ap", "accuracy")
    assert {m: METRICS[m].needs for m in FLOW_TABLE if METRICS[m].needs} == {
        "occupancy_auc_observed": ("observed",),
        "occupancy_auc_occluded": ("observed",),
        "pooled_soft_iou_observed": ("observed",),
        "pooled_soft_iou_occluded": ("observed",),
        "flow_epe": ("pred_flow", "true_flow"),
        "flow_grounded_auc": ("pred_flow",),
        "flow_grounded_soft_iou": ("pred_flow",),
    }
    assert [METRICS[m].higher_is_better for m in FLOW_TABLE].count(False) == 1  # the EPE
    assert METRICS["flow_epe"].label == "EPE (cells) ↓"
    # every metric (the default of `test` / `score`) builds the same grid collection as before
    every = build_metric_collection(["occupancy"], horizons=(2,), metrics=metric_names(None))
    grid = (*metric_names("study"), *metric_names("extra"))
    assert every.metric_names == grid
    with pytest.raises(ConfigError, match="none of the metrics"):
        build_metric_collection(["occupancy"], horizons=(2,), metrics=list(FLOW_TABLE))


def test_registering_checks_the_kernel_and_the_needs() -> None:
    from dataclasses import replace

    auc = METRICS["occupancy_auc"]
    with pytest.raises(ConfigError, match="needs a step_kernel"):
        register_metric(replace(auc, name="auc2", step_kernel=None))
    with pytest.raises(ConfigError, match="needs a kernel"):
        register_metric(replace(auc, name="auc3", table="extra"))
    with pytest.raises(ConfigError, match="unknown"):
        register_metric(replace(auc, name="auc4", needs=("lidar",)))
    assert not {"auc2", "auc3", "auc4"} & set(METRICS)


def test_the_result_renders_as_a_table() -> None:
    from ogm_lightning.report import MetricTable

    preds, target, pred_flow, true_flow, observed, origin = scene(50)
    coll = OccupancyFlowMetrics(horizons=(4,), available=("pred_flow",))
    coll.update(preds, target, origin=origin, pred_flow=pred_flow)
    table = MetricTable.from_results({"model": coll.compute()})
    assert table.metrics == (
        "occupancy_auc",
        "pooled_soft_iou",
        "flow_grounded_auc",
        "flow_grounded_soft_iou",
    )
    assert "Flow-grounded AUC ↑" in table.header()


# ----------------------------------------------------------------------------- AUC vs AP
def auc_vs_ap_cases() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Scores and labels where the two summaries of the PR curve part ways (docs/metrics.md)."""
    rng = np.random.default_rng(0)
    n = 4000
    cases = {}
    y = rng.random(n) < 0.3
    cases["separable, continuous scores"] = (np.where(y, 0.6, 0.2) + 0.2 * rng.random(n), y)
    cases["overlapping, continuous scores"] = (np.clip(0.3 * y + 0.7 * rng.random(n), 0, 1), y)
    y = rng.random(n) < 0.03
    cases["rare positives (3 %)"] = (np.clip(0.25 * y + 0.75 * rng.random(n), 0, 1), y)
    y = rng.random(n) < 0.3
    cases["three score levels"] = (
        np.where(y, rng.choice([0.5, 1.0], n), rng.choice([0.0, 0.5], n)),
        y,
    )
    cases["scores within one bucket"] = (0.5 + 0.004 * (0.5 * y + 0.5 * rng.random(n)), y)
    return cases


def test_interpolated_auc_against_stepwise_ap() -> None:
    """The brute-force AP is scikit-learn's average_precision_score (sklearn is not installed):
    with continuous scores spread over many buckets the two agree to a few 10^-3; tied score
    levels lift the interpolated area, scores crowded into one bucket sink it to the prevalence
    (the figures of docs/metrics.md)."""
    diffs = {}
    for label, (s, y) in auc_vs_ap_cases().items():
        ours = float(
            MF.occupancy_auc(
                torch.tensor(s)[None, None, None], torch.tensor(y)[None, None, None].float()
            )
        )
        assert ours == pytest.approx(brute_pr_auc(s, y), abs=1e-9)
        diffs[label] = ours - brute_stepwise_ap(s, y)
    assert abs(diffs["separable, continuous scores"]) < 1e-3
    assert abs(diffs["overlapping, continuous scores"]) < 2e-3
    assert abs(diffs["rare positives (3 %)"]) < 5e-3
    assert diffs["three score levels"] > 0.05  # linear P between tied levels lifts the area
    assert diffs["scores within one bucket"] < -0.5  # 100 thresholds cannot rank them
