"""The extra diagnostics (object recall / precision, blur, entropy, soft-IoU, ECE) in the collection:
the same numbers as their standalone metrics, semantic ground truth, groups, reliability data."""

from __future__ import annotations

import math

import pytest
import torch

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics import build_metric_collection, metric_names
from ogm_lightning.metrics.blur import BlurShare, CertainEntropy
from ogm_lightning.metrics.calibration import CalibrationError
from ogm_lightning.metrics.object_precision import ObjectPrecision
from ogm_lightning.metrics.objects import ObjectRecall
from ogm_lightning.metrics.soft_iou import SoftIoU

EXTRA = metric_names("extra")
CHANNELS = ["occupancy", "vehicle"]


def make_data(b: int = 4, t: int = 4, h: int = 16, w: int = 16, seed: int = 0):
    """Occupancy preds / target ``(B, T, 2, H, W)`` and semantics ``(B, T, 3, H, W)`` with blobs."""
    g = torch.Generator().manual_seed(seed)
    target = torch.full((b, t, 2, h, w), 0.0)
    sem = torch.zeros(b, t, 3, h, w)
    for i in range(b):
        for k in range(3):
            if i == b - 1:
                continue  # the last sequence holds no object at all
            for _ in range(2):
                y, x = (int(v) for v in torch.randint(0, h - 3, (2,), generator=g))
                s = int(torch.randint(1, 4, (1,), generator=g))
                sem[i, :, k, y : y + s, x : x + s] = 1.0
    occupied = sem.amax(dim=2) > 0
    target[:, :, 0] = torch.where(occupied, 1.0, 0.0)
    target[:, :, 0, :2] = 0.5  # an unknown band
    target[:, :, 1] = sem[:, :, 0]
    preds = (0.6 * target + 0.4 * torch.rand(b, t, 2, h, w, generator=g)).clamp(0, 1)
    return preds, target, sem


def test_extra_metrics_match_their_standalone_metrics() -> None:
    preds, target, sem = make_data()
    coll = build_metric_collection(CHANNELS, horizons=(2, 4), metrics=["mse", *EXTRA])
    assert coll.needs_semantics
    coll.update(preds, target, semantics=sem)
    out = coll.compute()
    # the extra metrics are occupancy-only (registry), the study ones run on every channel
    assert (4, "vehicle", "mse") in out["horizons"]
    assert not any((4, "vehicle", m) in out["horizons"] for m in EXTRA)
    p, y = preds[:, :, 0], target[:, :, 0]
    for h in (2, 4):
        singles = {
            "object_recall": ObjectRecall(),
            "object_precision": ObjectPrecision(),
            "blur": BlurShare(),
            "entropy": CertainEntropy(),
            "soft_iou": SoftIoU(),
            "ece": CalibrationError(),
        }
        for m, metric in singles.items():
            if m == "object_recall":
                metric.update(p[:, :h], y[:, :h], sem[:, :h])
            else:
                metric.update(p[:, :h], y[:, :h])
            want = metric.compute()
            got = out["horizons"][(h, "occupancy", m)]
            for key in ("value", "mean", "std", "n"):
                torch.testing.assert_close(got[key], want[key], equal_nan=True, msg=f"{m} {key}")
        # per class / per size bucket, as the standalone recall gives them
        want = singles["object_recall"].compute()
        groups = out["groups"][(h, "occupancy", "object_recall")]
        assert list(groups) == ["vehicle", "pedestrian", "cyclist", "<=4", "5-16", "17-64", ">64"]
        for c in ("vehicle", "pedestrian", "cyclist"):
            torch.testing.assert_close(groups[c]["value"], want["by_class"][c]["value"])
            torch.testing.assert_close(groups[c]["n"], want["by_class"][c]["n"])
        torch.testing.assert_close(groups["<=4"]["mean"], want["by_size"]["<=4"]["mean"])
        rel = out["reliability"][(h, "occupancy", "ece")]
        torch.testing.assert_close(rel["count"], want_rel := singles["ece"].reliability()["count"])
        assert rel["edges"].shape == (16,) and want_rel.shape == (15,)
    # the sequence without objects gives no recall value: n counts the 3 others
    assert int(out["horizons"][(4, "occupancy", "object_recall")]["n"]) == 3
    # per-step values equal a horizon of one step taken at that step
    step = out["steps"][("occupancy", "object_recall")]
    assert step["mean"].shape == (4,)
    one = ObjectRecall()
    one.update(p[:, 2], y[:, 2], sem[:, 2])
    torch.testing.assert_close(step["value"][2], one.compute()["value"])
    assert out["group_steps"][("occupancy", "object_recall")]["vehicle"]["mean"].shape == (4,)


def test_objects_from_the_occupied_category_without_semantics() -> None:
    preds, target, _ = make_data()
    coll = build_metric_collection(
        ["occupancy"],
        horizons=(3,),
        per_step=False,
        metrics=["object_recall"],
        kernel_options={"object_classes": ("occupied",), "object_tolerance": 0},
    )
    assert not coll.needs_semantics
    coll.update(preds[:, :, :1], target[:, :, :1])
    single = ObjectRecall(("occupied",), tolerance=0)
    single.update(preds[:, :3, 0], target[:, :3, 0])
    got = coll.compute()["horizons"][(3, "occupancy", "object_recall")]
    torch.testing.assert_close(got["value"], single.compute()["value"])
    assert math.isfinite(float(got["value"]))


def test_missing_or_wrong_semantics_and_bad_options_are_errors() -> None:
    preds, target, sem = make_data()
    coll = build_metric_collection(CHANNELS, horizons=(2,), metrics=["object_recall"])
    with pytest.raises(ShapeError, match="semantic ground truth"):
        coll.update(preds, target)
    with pytest.raises(ShapeError, match=r"\(B, T, 3, H, W\)"):
        coll.update(preds, target, semantics=sem[:, :, :2])
    with pytest.raises(ConfigError, match="unknown kernel_options"):
        build_metric_collection(CHANNELS, metrics=["blur"], kernel_options={"tolerance": 1})
    with pytest.raises(ConfigError, match="tolerance"):
        build_metric_collection(CHANNELS, kernel_options={"object_tolerance": -1})
    with pytest.raises(ConfigError, match="applies to the channels"):
        build_metric_collection(["vehicle"], metrics=["blur"])
    # the study metrics never ask for semantics
    study = build_metric_collection(CHANNELS, horizons=(2,))
    assert not study.needs_semantics
    study.update(preds, target)
