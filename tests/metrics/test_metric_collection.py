"""The channel x horizon x step collection: keys, shapes, agreement with the single metrics."""

from __future__ import annotations

import pytest
import torch
from helpers import assert_float_close, float_tolerance

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics import (
    MSE,
    PUBLIC_CODE_THRESHOLDS,
    Accuracy,
    AveragePrecision,
    ImageSimilarity,
    build_metric_collection,
)
from ogm_lightning.report import flatten_result

CHANNELS = ["occupancy", "vehicle", "unknown"]
STUDY = ("mse", "is", "is_public", "ap", "accuracy")


def make_data(b: int = 3, t: int = 6, c: int = 3, h: int = 12, w: int = 10, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    target = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (b, t, c, h, w), generator=g)]
    target[:, :, 1:] = (target[:, :, 1:] == 1).float()  # semantic channels are binary
    preds = (0.5 * target + 0.5 * torch.rand(b, t, c, h, w, generator=g)).clamp(0, 1)
    return preds, target


def single_metric(name: str, channel: str):
    if name == "mse":
        return MSE()
    if name == "accuracy":
        return Accuracy()
    if name == "is":
        return ImageSimilarity()
    if name == "is_public":
        return ImageSimilarity(
            PUBLIC_CODE_THRESHOLDS, empty_target="penalty", empty_source="penalty"
        )
    return AveragePrecision(200, positive_threshold=2 / 3 if channel == "occupancy" else 0.5)


def test_keys_and_shapes() -> None:
    coll = build_metric_collection(CHANNELS, horizons=(2, 4))
    preds, target = make_data()
    coll.update(preds, target)
    out = coll.compute()
    assert set(out["horizons"]) == {
        (h, ch, m) for h in (2, 4) for ch in CHANNELS for m in STUDY
    }
    assert set(out["steps"]) == {
        (ch, m) for ch in CHANNELS for m in STUDY
    }
    for stats in out["horizons"].values():
        assert set(stats) == {"mean", "std", "value", "n"}
        assert all(v.shape == () for v in stats.values())
    for stats in out["steps"].values():
        assert all(v.shape == (4,) for v in stats.values())
    flat = flatten_result(out, prefix="test/", steps=True)
    assert "test/T4/occupancy/is" in flat and "test/T4/occupancy/is_std" in flat
    assert "test/step1/vehicle/ap" in flat and "test/step4/unknown/mse" in flat
    assert all(v.ndim == 0 for v in flat.values())


def test_matches_single_metrics() -> None:
    preds, target = make_data(b=4, t=5, seed=1)
    coll = build_metric_collection(CHANNELS, horizons=(1, 3))
    coll.update(preds[:2], target[:2])
    coll.update(preds[2:], target[2:])
    out = coll.compute()
    for ci, ch in enumerate(CHANNELS):
        for m in STUDY:
            for h in (1, 3):
                ref = single_metric(m, ch)
                ref.update(preds[:, :h, ci], target[:, :h, ci])
                want, got = ref.compute(), out["horizons"][(h, ch, m)]
                for key in ("mean", "std", "value", "n"):
                    torch.testing.assert_close(got[key], want[key], rtol=1e-9, atol=1e-12)
            for t in range(3):
                ref = single_metric(m, ch)
                ref.update(preds[:, t, ci], target[:, t, ci])
                want = ref.compute()
                torch.testing.assert_close(out["steps"][(ch, m)]["mean"][t], want["mean"])
                torch.testing.assert_close(out["steps"][(ch, m)]["value"][t], want["value"])


def test_last_sequence_values_are_the_latest_batch_per_sequence() -> None:
    preds, target = make_data(b=5, t=4, seed=2)
    coll = build_metric_collection(CHANNELS, horizons=(1, 3))
    coll.update(preds[:2], target[:2])
    coll.update(preds[2:], target[2:])
    got = coll.last_sequence_values
    assert list(got) == coll.horizon_keys and set(got) == set(coll.compute()["horizons"])
    p, y = preds[2:], target[2:]
    for ci, ch in enumerate(CHANNELS):
        for h in (1, 3):
            # MSE of each sequence of the latest batch, directly
            want = ((p[:, :h, ci].double() - y[:, :h, ci].double()) ** 2).mean(dim=(1, 2, 3))
            torch.testing.assert_close(got[(h, ch, "mse")].double(), want)
            for m in STUDY:
                ref = single_metric(m, ch)
                ref.update(p[:, :h, ci], y[:, :h, ci])
                assert ref.last_sequence_values is not None and got[(h, ch, m)].shape == (3,)
                torch.testing.assert_close(
                    got[(h, ch, m)].double(), ref.last_sequence_values.double(), equal_nan=True
                )


def test_horizon_longer_than_predictions() -> None:
    coll = build_metric_collection(["occupancy"], horizons=(5, 15))
    preds, target = make_data(t=5, c=1)
    with pytest.raises(ShapeError, match="horizon 15 is longer than the 5 predicted frames"):
        coll.update(preds, target)
    # Longer predictions are fine: frames past the last horizon are not used.
    short = build_metric_collection(["occupancy"], horizons=(2,), per_step=False)
    short.update(preds, target)
    out = short.compute()
    assert out["steps"] == {} and set(out["horizons"]) == {(2, "occupancy", m) for m in STUDY}


def test_bad_input_and_config() -> None:
    coll = build_metric_collection(CHANNELS, horizons=(2,))
    preds, target = make_data()
    with pytest.raises(ShapeError, match="2 channels"):
        coll.update(preds[:, :, :2], target[:, :, :2])
    with pytest.raises(ShapeError, match=r"\(B, T, C, H, W\)"):
        build_metric_collection(["occupancy"], horizons=(2,)).update(
            preds[:, :, 0, None, None], target[:, :, 0, None, None]
        )
    with pytest.raises(ShapeError, match="same shape"):
        coll.update(preds, target[..., :5])
    bad = preds.clone()
    bad[0, 0, 0, 0, 0] = -0.1
    with pytest.raises(ShapeError, match="OGMMetricCollection: 1 of"):
        coll.update(bad, target)
    with pytest.raises(ConfigError, match="unknown channel 'lidar'"):
        build_metric_collection(["lidar"])
    with pytest.raises(ConfigError, match="unknown metric 'ssim'"):
        build_metric_collection(["occupancy"], metrics=["ssim"])
    with pytest.raises(ConfigError, match="horizons"):
        build_metric_collection(["occupancy"], horizons=(0, 5))
    with pytest.raises(ConfigError, match="thresholds"):
        build_metric_collection(["occupancy"], thresholds=(0.9, 0.1))
    with pytest.raises(ConfigError, match="ap_thresholds must be an int >= 2"):
        build_metric_collection(["occupancy"], ap_thresholds=1)


def test_exact_ap_matches_torchmetrics_per_sequence_and_pooled() -> None:
    from torchmetrics.functional.classification import binary_average_precision

    preds, target = make_data(b=4, t=5, seed=3)
    coll = build_metric_collection(CHANNELS, horizons=(1, 3), ap_thresholds=None, metrics=["ap"])
    coll.update(preds[:1], target[:1])
    coll.update(preds[1:], target[1:])
    out = coll.compute()
    for ci, ch in enumerate(CHANNELS):
        pos = 2 / 3 if ch == "occupancy" else 0.5
        for h in (1, 3):
            p, y = preds[:, :h, ci], (target[:, :h, ci] >= pos).long()
            per_seq = torch.stack(
                [binary_average_precision(p[i].reshape(-1), y[i].reshape(-1)) for i in range(4)]
            ).double()
            got = out["horizons"][(h, ch, "ap")]
            # torchmetrics sums the precision-recall curve in float32: a few ulps per scored cell
            cells = p.numel()
            assert_float_close(got["mean"], per_seq.mean(), terms=cells, dtype=torch.float32)
            # the spread's rounding follows the magnitude of the values, not of the spread
            tol = float_tolerance(per_seq, terms=cells, dtype=torch.float32)
            torch.testing.assert_close(got["std"], per_seq.std(), rtol=0, atol=tol)
            pooled = binary_average_precision(p.reshape(-1), y.reshape(-1)).double()
            assert_float_close(got["value"], pooled, terms=cells, dtype=torch.float32)
        step2 = binary_average_precision(
            preds[:, 1, ci].reshape(-1), (target[:, 1, ci] >= pos).long().reshape(-1)
        ).double()
        cells = preds[:, 1, ci].numel()
        got = out["steps"][(ch, "ap")]["value"][1]
        assert_float_close(got, step2, terms=cells, dtype=torch.float32)


def test_metric_subset_and_reset() -> None:
    coll = build_metric_collection(
        ["occupancy"], horizons=(3,), per_step=False, metrics=["mse", "ap"]
    )
    preds, target = make_data(c=1)
    coll.update(preds, target)
    first = coll.compute()
    assert {k[2] for k in first["horizons"]} == {"mse", "ap"}
    coll.reset()
    coll.update(preds, target)
    torch.testing.assert_close(coll.compute(), first)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:
    preds, target = make_data(b=3, t=4, seed=2)
    cpu = build_metric_collection(CHANNELS, horizons=(2, 4))
    gpu = build_metric_collection(CHANNELS, horizons=(2, 4)).to("cuda")
    cpu.update(preds, target)
    gpu.update(preds.cuda(), target.cuda())
    out = gpu.compute()
    assert out["horizons"][(2, "occupancy", "is")]["mean"].device.type == "cuda"
    moved = {
        k: {kk: {s: v.cpu() for s, v in vv.items()} for kk, vv in d.items()} for k, d in out.items()
    }
    torch.testing.assert_close(moved, cpu.compute(), rtol=1e-9, atol=1e-12)
