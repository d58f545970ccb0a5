"""Kept / lost objects for drawing: the same rule as object recall, and the outlines drawn."""

from __future__ import annotations

import numpy as np
import torch

from ogm_lightning.callbacks.prediction_grid import KEPT_COLOR, LOST_COLOR, outline_objects
from ogm_lightning.metrics import ObjectRecall
from ogm_lightning.metrics.objects import ObjectRecallStats


def _scene():
    """Two frames, 12 x 12: a 3 x 3 vehicle predicted in place, a 2 x 2 pedestrian predicted
    4 cells away in frame 0 (lost) and in place in frame 1 (kept)."""
    sem = torch.zeros(2, 3, 12, 12)
    sem[:, 0, 1:4, 1:4] = 1  # vehicle
    sem[:, 1, 8:10, 8:10] = 1  # pedestrian
    target = sem.amax(dim=1)
    preds = torch.zeros(2, 12, 12)
    preds[:, 1:4, 1:4] = 1.0
    preds[0, 8:10, 2:4] = 0.9  # far from the pedestrian (and next to nothing)
    preds[1, 8:10, 8:10] = 0.9
    return preds, target, sem


def test_objects_follow_the_recall_rule() -> None:
    preds, target, sem = _scene()
    kernel = ObjectRecallStats()
    labels, kept = kernel.objects(preds, target, sem)
    assert labels.shape == (2, 3, 12, 12) and kept.dtype == torch.bool and not kept[0]
    # frame 0: vehicle kept, pedestrian lost; frame 1: both kept
    veh0, ped0 = int(labels[0, 0, 2, 2]), int(labels[0, 1, 8, 8])
    veh1, ped1 = int(labels[1, 0, 2, 2]), int(labels[1, 1, 8, 8])
    assert len({veh0, ped0, veh1, ped1}) == 4 and int(labels.max()) == 4
    assert kept[veh0] and not kept[ped0] and kept[veh1] and kept[ped1]
    # the recall counts the same objects: 3 of 4 kept
    metric = ObjectRecall()
    metric.update(preds[None], target[None], sem[None])
    out = metric.compute()
    assert float(out["kept"]) == kept[1:].sum().item() == 3 and float(out["objects"]) == 4


def test_outlines_are_green_when_kept_and_red_when_lost() -> None:
    preds, target, sem = _scene()
    labels, kept = ObjectRecallStats().objects(preds, target, sem)
    rgb = np.zeros((2, 12, 12, 3), dtype=np.uint8)
    out = outline_objects(rgb, labels.numpy(), kept.numpy())
    assert out is not rgb and not rgb.any()
    # a ring just outside each object; cells under it keep the prediction's colour
    assert tuple(out[0, 0, 2]) == KEPT_COLOR and tuple(out[0, 4, 4]) == KEPT_COLOR
    assert tuple(out[0, 2, 2]) == (0, 0, 0)
    assert tuple(out[0, 7, 8]) == LOST_COLOR and tuple(out[0, 10, 10]) == LOST_COLOR
    assert tuple(out[1, 7, 8]) == KEPT_COLOR
    assert tuple(out[0, 8, 8]) == (0, 0, 0)  # inside the lost pedestrian
    red = (out[0] == LOST_COLOR).all(axis=-1)
    assert red.sum() == 4 * 4 - 2 * 2  # the one-cell ring around the 2 x 2 pedestrian
