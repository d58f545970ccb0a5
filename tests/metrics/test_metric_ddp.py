"""Two CPU processes (gloo), each updating half of the data, compute what one process computes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.distributed as dist
from ddp_harness import on_two_ranks

from ogm_lightning.metrics import (
    MSE,
    Accuracy,
    AveragePrecision,
    ImageSimilarity,
    build_metric_collection,
    metric_names,
)

CHANNELS = ["occupancy", "pedestrian"]


def make_data(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    b, t, h, w = 5, 3, 10, 9
    occ = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (b, t, 1, h, w), generator=g)]
    ped = (torch.rand(b, t, 1, h, w, generator=g) < 0.1).float()
    ped[2] = 0.0  # one sequence without pedestrians: AP skips it on whichever rank holds it
    target = torch.cat((occ, ped), dim=2)
    preds = (0.5 * target + 0.5 * torch.rand(b, t, 2, h, w, generator=g)).clamp(0, 1)
    # semantic GT of the object metrics (vehicle, pedestrian, cyclist); no cyclist anywhere
    vehicle = ((occ == 1) & (torch.rand(b, t, 1, h, w, generator=g) < 0.5)).float()
    sem = torch.cat((vehicle, ped, torch.zeros_like(ped)), dim=2)
    return preds, target, sem


def build_all():
    return {
        "mse": MSE(),
        "accuracy": Accuracy(),
        "is": ImageSimilarity(),
        "ap_binned": AveragePrecision(50),
        "ap_exact": AveragePrecision(None),
        "collection": build_metric_collection(CHANNELS, horizons=(1, 3)),
        # every registered metric: object recall with semantics, groups, reliability bins
        "collection_all": build_metric_collection(
            CHANNELS, horizons=(1, 3), metrics=metric_names(None)
        ),
    }


def run(metrics, preds, target, sem):
    for name, metric in metrics.items():
        if name == "collection":
            metric.update(preds, target)
        elif name == "collection_all":
            metric.update(preds, target, sem)
        else:
            metric.update(preds[:, :, 0], target[:, :, 0])
    return {name: metric.compute() for name, metric in metrics.items()}


def _rank_result(rank: int) -> dict:
    preds, target, sem = make_data()
    # Uneven halves (3 + 2 sequences) also exercise the padding of the exact-AP list state.
    part = slice(0, 3) if rank == 0 else slice(3, None)
    return run(build_all(), preds[part], target[part], sem[part])


@pytest.mark.skipif(not dist.is_available(), reason="torch.distributed not available")
def test_two_processes_equal_one(tmp_path: Path) -> None:
    ddp = on_two_ranks(_rank_result, tmp_path)
    single = run(build_all(), *make_data())
    torch.testing.assert_close(ddp, single, rtol=1e-9, atol=1e-12, equal_nan=True)
