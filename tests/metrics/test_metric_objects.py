"""Object recall / precision: hand-built cases, a brute-force flood-fill reference, DDP."""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
from ddp_harness import on_two_ranks

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics.blur import BlurShare, CertainEntropy
from ogm_lightning.metrics.calibration import CalibrationError
from ogm_lightning.metrics.functional_objects import (
    component_table,
    label_components,
    object_precision_counts,
    object_recall_counts,
)
from ogm_lightning.metrics.object_precision import ObjectPrecision, ObjectPrecisionStats
from ogm_lightning.metrics.objects import (
    ObjectRecall,
    ObjectRecallStats,
    size_bucket_labels,
)
from ogm_lightning.metrics.soft_iou import SoftIoU

OCC = ("occupied",)


def square_grid(
    h: int = 16, w: int = 16, top: int = 5, left: int = 5, side: int = 3
) -> torch.Tensor:
    g = torch.zeros(h, w)
    g[top : top + side, left : left + side] = 1.0
    return g


def test_square_predicted_in_place_is_kept() -> None:
    gt = square_grid()[None, None]  # (1, 1, H, W)
    rec, prec = ObjectRecall(OCC), ObjectPrecision()
    rec.update(gt.clone(), gt)
    prec.update(gt.clone(), gt)
    r, p = rec.compute(), prec.compute()
    assert r["value"] == 1 and r["objects"] == 1 and r["kept"] == 1 and r["n"] == 1
    assert p["value"] == 1 and p["hallucinations"] == 0


def test_half_everywhere_loses_the_object() -> None:
    gt = square_grid()[None, None]
    rec = ObjectRecall(OCC)
    rec.update(torch.full_like(gt, 0.5), gt)
    r = rec.compute()
    assert r["value"] == 0 and r["objects"] == 1
    prec = ObjectPrecision()
    prec.update(torch.full_like(gt, 0.5), gt)
    # No predicted object at all: precision undefined, never 0 / 0.
    assert math.isnan(prec.compute()["value"]) and prec.compute()["n"] == 0


@pytest.mark.parametrize("tolerance", [0, 1, 2])
def test_shift_beyond_tolerance_is_lost_and_one_hallucination(tolerance: int) -> None:
    gt = square_grid(left=3)[None, None]  # columns 3..5
    # far: nearest cells tolerance + 1 apart (Chebyshev); near: exactly tolerance apart.
    far = square_grid(left=6 + tolerance)[None, None]
    near = square_grid(left=5 + tolerance)[None, None]
    for pred, kept in ((far, 0.0), (near, None)):
        rec, prec = ObjectRecall(OCC, tolerance=tolerance), ObjectPrecision(tolerance=tolerance)
        rec.update(pred, gt)
        prec.update(pred, gt)
        r, p = rec.compute(), prec.compute()
        if kept == 0.0:
            assert r["value"] == 0
            assert p["value"] == 0 and p["hallucinations"] == 1 and p["objects"] == 1
        else:
            # Touching within tolerance: one column of the object is covered -> lost at
            # min_fraction 0.5 (1/3 of it), but the prediction is no hallucination.
            assert p["value"] == 1 and p["hallucinations"] == 0
            assert r["value"] == 0


def test_shift_within_tolerance_is_kept() -> None:
    gt = square_grid()[None, None]
    pred = gt.roll(1, dims=-1)
    rec = ObjectRecall(OCC, tolerance=1)
    rec.update(pred, gt)
    assert rec.compute()["value"] == 1
    rec0 = ObjectRecall(OCC, tolerance=0)
    rec0.update(pred, gt)
    assert rec0.compute()["value"] == 1  # 2 of 3 columns still overlap: 6/9 >= 0.5
    rec0 = ObjectRecall(OCC, tolerance=0, min_fraction=0.7)
    rec0.update(pred, gt)
    assert rec0.compute()["value"] == 0


@pytest.mark.parametrize("backend", ["scipy", "kornia"])
def test_diagonal_touch_is_one_component(backend: str) -> None:
    m = torch.zeros(1, 6, 6, dtype=torch.bool)
    m[0, 1, 1] = m[0, 2, 2] = m[0, 3, 3] = True  # a diagonal chain
    m[0, 0, 5] = True  # a separate cell
    labels, n = label_components(m, backend)
    assert n == 2 and sorted(labels.unique().tolist()) == [0, 1, 2]
    size, _, grid = component_table(labels, n)
    assert sorted(size.tolist()) == [1, 3] and grid.tolist() == [0, 0]
    # Components never run across grids of the stack.
    two = torch.zeros(2, 4, 4, dtype=torch.bool)
    two[:, 1:3, 1:3] = True
    size, _, grid = component_table(*label_components(two, backend))
    assert size.tolist() == [4, 4] and sorted(grid.tolist()) == [0, 1]


def test_empty_ground_truth_has_no_recall() -> None:
    gt = torch.zeros(3, 2, 8, 8)
    gt[1, 0, 2:4, 2:4] = 1.0  # only sequence 1 holds an object
    pred = gt.clone()
    rec = ObjectRecall(OCC)
    rec.update(pred, gt)
    r = rec.compute()
    assert r["value"] == 1 and r["n"] == 1 and r["mean"] == 1
    assert math.isnan(r["std"])  # one sequence: no sample std
    empty = ObjectRecall(OCC)
    empty.update(torch.rand(2, 8, 8), torch.zeros(2, 8, 8))
    e = empty.compute()
    assert math.isnan(e["value"]) and math.isnan(e["mean"]) and e["n"] == 0 and e["objects"] == 0


def test_semantic_classes_and_size_buckets() -> None:
    h = w = 32
    sem = torch.zeros(1, 1, 3, h, w)  # vehicle, pedestrian, cyclist
    sem[0, 0, 0, 2:8, 2:12] = 1  # vehicle, 60 cells -> bucket 17-64
    sem[0, 0, 1, 20, 20] = 1  # pedestrian, 1 cell -> bucket <=4
    sem[0, 0, 2, 25:28, 2:4] = 1  # cyclist, 6 cells -> bucket 5-16
    occ = sem.amax(dim=2)
    pred = occ.clone()
    pred[0, 0, 19:22, 19:22] = 0.0  # the pedestrian vanishes
    rec = ObjectRecall()
    rec.update(pred, occ, semantics=sem)
    r = rec.compute()
    assert r["objects"] == 3 and r["kept"] == 2
    assert r["by_class"]["vehicle"]["value"] == 1
    assert r["by_class"]["pedestrian"]["value"] == 0
    assert r["by_class"]["cyclist"]["value"] == 1
    assert r["by_size"]["<=4"]["value"] == 0 and r["by_size"]["5-16"]["value"] == 1
    assert r["by_size"]["17-64"]["value"] == 1 and math.isnan(r["by_size"][">64"]["value"])
    assert size_bucket_labels((4, 16, 64)) == ("<=4", "5-16", "17-64", ">64")


def test_errors_name_the_problem() -> None:
    rec = ObjectRecall()
    with pytest.raises(ShapeError, match="semantics"):
        rec.update(torch.zeros(1, 8, 8), torch.zeros(1, 8, 8))
    with pytest.raises(ShapeError, match="semantics"):
        ObjectRecall(OCC).update(
            torch.zeros(1, 8, 8), torch.zeros(1, 8, 8), torch.zeros(1, 1, 8, 8)
        )
    with pytest.raises(ConfigError, match="tolerance"):
        ObjectRecall(OCC, tolerance=-1)
    with pytest.raises(ConfigError, match="min_fraction"):
        ObjectRecall(OCC, min_fraction=0)
    with pytest.raises(ConfigError, match="classes"):
        ObjectRecall(("vehicle", "occupied"))
    with pytest.raises(ConfigError, match="size_edges"):
        ObjectRecall(OCC, size_edges=(4, 4))
    with pytest.raises(ConfigError, match="backend"):
        ObjectPrecision(backend="opencv")  # type: ignore[arg-type]


# ---- brute-force reference ------------------------------------------------------------------


def _flood_components(mask: list[list[bool]]) -> list[list[tuple[int, int]]]:
    h, w = len(mask), len(mask[0])
    seen = [[False] * w for _ in range(h)]
    comps = []
    for y in range(h):
        for x in range(w):
            if mask[y][x] and not seen[y][x]:
                comp, queue = [], deque([(y, x)])
                seen[y][x] = True
                while queue:
                    cy, cx = queue.popleft()
                    comp.append((cy, cx))
                    for dy in (-1, 0, 1):
                        for dx in (-1, 0, 1):
                            ny, nx = cy + dy, cx + dx
                            if 0 <= ny < h and 0 <= nx < w and mask[ny][nx] and not seen[ny][nx]:
                                seen[ny][nx] = True
                                queue.append((ny, nx))
                comps.append(comp)
    return comps


def _near(mask: list[list[bool]], y: int, x: int, tol: int) -> bool:
    h, w = len(mask), len(mask[0])
    return any(
        mask[yy][xx]
        for yy in range(max(0, y - tol), min(h, y + tol + 1))
        for xx in range(max(0, x - tol), min(w, x + tol + 1))
    )


def _brute_recall(
    gt: torch.Tensor, pred: torch.Tensor, tol: int, frac: float, edges, ego=None
) -> list:
    g, p = gt.tolist(), pred.tolist()
    out = [[0, 0] for _ in range(len(edges) + 1)]
    for comp in _flood_components(g):
        if ego is not None and any(bool(ego[y, x]) for y, x in comp):
            continue
        b = sum(len(comp) > e for e in edges)
        hits = sum(_near(p, y, x, tol) for y, x in comp)
        out[b][1] += 1
        out[b][0] += int(hits >= frac * len(comp))
    return out


def _brute_precision(pred: torch.Tensor, gt: torch.Tensor, tol: int, ego=None) -> list:
    g, p = gt.tolist(), pred.tolist()
    comps = _flood_components(p)
    if ego is not None:
        comps = [c for c in comps if not any(bool(ego[y, x]) for y, x in c)]
    return [sum(any(_near(g, y, x, tol) for y, x in c) for c in comps), len(comps)]


@pytest.mark.parametrize("backend", ["scipy", "kornia"])
@pytest.mark.parametrize("tol,frac", [(0, 0.5), (1, 0.5), (2, 0.25), (1, 1.0)])
def test_counts_match_brute_force(backend: str, tol: int, frac: float) -> None:
    g = torch.Generator().manual_seed(tol * 10 + int(frac * 4))
    n, h, w = 6, 13, 11
    gt = torch.rand(n, h, w, generator=g) < 0.25
    pred = torch.rand(n, h, w, generator=g) < 0.2
    edges = (1, 3, 8)
    counts = object_recall_counts(
        gt[:, None], pred, tolerance=tol, min_fraction=frac, size_edges=edges, backend=backend
    )
    prec = object_precision_counts(pred, gt, tolerance=tol, backend=backend)
    for i in range(n):
        assert counts[i, 0].tolist() == _brute_recall(gt[i], pred[i], tol, frac, edges)
        assert prec[i].tolist() == _brute_precision(pred[i], gt[i], tol)


@pytest.mark.parametrize("backend", ["scipy", "kornia"])
def test_the_ego_component_is_left_out(backend: str) -> None:
    """Recall and precision with an ego footprint: every component with a cell on it is dropped,
    against the brute force; the footprint's own component is the ego vehicle."""
    g = torch.Generator().manual_seed(21)
    n, h, w = 6, 14, 12
    ego = torch.zeros(h, w, dtype=torch.bool)
    ego[6:9, 5:7] = True
    gt = (torch.rand(n, h, w, generator=g) < 0.2) | ego
    pred = (torch.rand(n, h, w, generator=g) < 0.2) | ego
    edges = (1, 3, 8)
    counts = object_recall_counts(
        gt[:, None],
        pred,
        tolerance=1,
        min_fraction=0.5,
        size_edges=edges,
        backend=backend,
        exclude=ego,
    )
    plain = object_recall_counts(
        gt[:, None], pred, tolerance=1, min_fraction=0.5, size_edges=edges, backend=backend
    )
    prec = object_precision_counts(pred, gt, tolerance=1, backend=backend, exclude=ego)
    for i in range(n):
        assert counts[i, 0].tolist() == _brute_recall(gt[i], pred[i], 1, 0.5, edges, ego)
        assert prec[i].tolist() == _brute_precision(pred[i], gt[i], 1, ego)
    # exactly one object (the one holding the ego) less per grid, and it was kept
    torch.testing.assert_close(
        plain[..., 1].sum((1, 2)) - counts[..., 1].sum((1, 2)), torch.ones(n, dtype=torch.float64)
    )
    torch.testing.assert_close(
        plain[..., 0].sum((1, 2)) - counts[..., 0].sum((1, 2)), torch.ones(n, dtype=torch.float64)
    )


def test_ego_mask_reaches_the_metrics_and_the_collection() -> None:
    from ogm_lightning.metrics import build_metric_collection

    h = w = 16
    ego = torch.zeros(h, w, dtype=torch.bool)
    ego[7:9, 6:10] = True
    target = torch.zeros(2, 3, 1, h, w)
    target[..., 7:9, 6:10] = 1.0  # the ego
    target[0, :, :, 1:3, 1:3] = 1.0  # one more object in sequence 0, lost by the prediction
    preds = torch.zeros_like(target)
    preds[..., 7:9, 6:10] = 1.0
    coll = build_metric_collection(
        ["occupancy"],
        horizons=(3,),
        per_step=False,
        metrics=["object_recall", "object_precision", "mse"],
        kernel_options={"object_classes": ("occupied",), "ego_mask": ego},
    )
    coll.update(preds, target)
    out = coll.compute()["horizons"]
    recall = out[(3, "occupancy", "object_recall")]
    assert recall["value"].item() == 0.0 and recall["n"].item() == 1  # only sequence 0 has one
    # the prediction's only object is the ego: no predicted object is left to score
    assert out[(3, "occupancy", "object_precision")]["n"].item() == 0
    single = ObjectRecall(OCC, ego_mask=ego)
    single.update(preds[:, :, 0], target[:, :, 0])
    assert single.compute()["value"].item() == 0.0
    with_ego = ObjectRecall(OCC)
    with_ego.update(preds[:, :, 0], target[:, :, 0])
    assert with_ego.compute()["value"].item() == pytest.approx(6 / 9)
    with pytest.raises(ConfigError, match="ego_mask"):
        ObjectRecall(OCC, ego_mask=ego.float())
    with pytest.raises(ShapeError, match="ego footprint"):
        ObjectRecall(OCC, ego_mask=ego[:8]).update(preds[:, :, 0], target[:, :, 0])


def test_kernels_stack_per_step_like_the_collection() -> None:
    """grid_stats of (B, T, H, W) summed over a step equals the metric on that step alone."""
    g = torch.Generator().manual_seed(3)
    gt = (torch.rand(4, 3, 12, 12, generator=g) < 0.3).float()
    pred = (torch.rand(4, 3, 12, 12, generator=g) < 0.3).float()
    for kernel, metric in (
        (ObjectRecallStats(OCC), lambda: ObjectRecall(OCC)),
        (ObjectPrecisionStats(), ObjectPrecision),
    ):
        stats = kernel.grid_stats(pred, gt)
        assert stats.shape == (4, 3, kernel.size) and stats.dtype == torch.float64
        for t in range(3):
            m = metric()
            m.update(pred[:, t], gt[:, t])
            torch.testing.assert_close(kernel.reduce(stats[:, t].sum(0)), m.compute()["value"])


# ---- DDP: two gloo processes equal one ------------------------------------------------------


def make_data(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    b, t, h, w = 5, 3, 12, 10
    sem = (torch.rand(b, t, 3, h, w, generator=g) < 0.08).float()
    occ = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (b, t, h, w), generator=g)]
    occ = torch.maximum(occ, sem.amax(dim=2))
    occ[2] = 0.0  # a sequence without objects: left out of recall on whichever rank holds it
    sem[2] = 0.0
    preds = (0.6 * occ + 0.4 * torch.rand(b, t, h, w, generator=g)).clamp(0, 1)
    return preds, occ, sem


def build_all():
    return {
        "recall_sem": ObjectRecall(),
        "recall_occ": ObjectRecall(OCC),
        "precision": ObjectPrecision(),
        "blur": BlurShare(),
        "entropy": CertainEntropy(),
        "soft_iou": SoftIoU(),
        "ece": CalibrationError(),
    }


def run(metrics, preds, occ, sem):
    for name, metric in metrics.items():
        if name == "recall_sem":
            metric.update(preds, occ, semantics=sem)
        else:
            metric.update(preds, occ)
    return {name: metric.compute() for name, metric in metrics.items()}


def _rank_result(rank: int) -> dict:
    preds, occ, sem = make_data()
    part = slice(0, 3) if rank == 0 else slice(3, None)
    return run(build_all(), preds[part], occ[part], sem[part])


@pytest.mark.skipif(not dist.is_available(), reason="torch.distributed not available")
def test_two_processes_equal_one(tmp_path: Path) -> None:
    ddp = on_two_ranks(_rank_result, tmp_path)
    single = run(build_all(), *make_data())
    torch.testing.assert_close(ddp, single, rtol=1e-9, atol=1e-12, equal_nan=True)
    assert single["recall_sem"]["n"] == 4  # the empty sequence entered neither
