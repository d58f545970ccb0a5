"""MSE and Accuracy against numpy, mean +- std over sequences, batching invariance, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics import (
    MSE,
    PUBLIC_CODE_THRESHOLDS,
    Accuracy,
    AveragePrecision,
    ImageSimilarity,
    mean_std,
)


def make_data(n_seq: int = 6, t: int = 3, h: int = 10, w: int = 12, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    target = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (n_seq, t, h, w), generator=g)]
    preds = (0.6 * target + 0.4 * torch.rand(n_seq, t, h, w, generator=g)).clamp(0, 1)
    return preds, target


def categories_np(x: np.ndarray, low: float, high: float) -> np.ndarray:
    return (x >= np.float32(low)).astype(int) + (x >= np.float32(high)).astype(int)


@pytest.mark.parametrize("ddof", [0, 1])
def test_mse_matches_numpy(ddof: int) -> None:
    preds, target = make_data()
    metric = MSE(ddof=ddof)
    metric.update(preds, target)
    out = metric.compute()
    err = (preds.numpy().astype(np.float64) - target.numpy()) ** 2
    per_seq = err.mean(axis=(1, 2, 3))
    assert out["value"].item() == pytest.approx(err.mean(), rel=1e-12)
    assert out["mean"].item() == pytest.approx(per_seq.mean(), rel=1e-12)
    assert out["std"].item() == pytest.approx(per_seq.std(ddof=ddof), rel=1e-9)
    assert out["n"].item() == preds.shape[0]
    assert MSE.higher_is_better is False and MSE.is_differentiable is False


@pytest.mark.parametrize("thresholds", [(1 / 3, 2 / 3), PUBLIC_CODE_THRESHOLDS])
def test_accuracy_matches_numpy(thresholds) -> None:
    preds, target = make_data(seed=1)
    metric = Accuracy(thresholds)
    metric.update(preds, target)
    out = metric.compute()
    same = categories_np(preds.numpy(), *thresholds) == categories_np(target.numpy(), *thresholds)
    per_seq = same.mean(axis=(1, 2, 3))
    assert out["value"].item() == pytest.approx(same.mean(), rel=1e-12)
    assert out["mean"].item() == pytest.approx(per_seq.mean(), rel=1e-12)
    assert out["std"].item() == pytest.approx(per_seq.std(ddof=1), rel=1e-9)
    assert Accuracy.higher_is_better is True


def test_mean_std_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    values = rng.normal(3.0, 2.0, size=50)
    x = torch.from_numpy(values)
    for ddof in (0, 1):
        mean, std = mean_std(x.sum(), (x * x).sum(), torch.tensor(50.0, dtype=torch.float64), ddof)
        assert mean.item() == pytest.approx(values.mean(), rel=1e-12)
        assert std.item() == pytest.approx(values.std(ddof=ddof), rel=1e-10)
    _, std1 = mean_std(x[:1].sum(), (x[:1] ** 2).sum(), torch.tensor(1.0, dtype=torch.float64), 1)
    assert torch.isnan(std1)  # one sequence has no sample std


METRICS = [
    lambda: MSE(),
    lambda: Accuracy(),
    lambda: ImageSimilarity(),
    lambda: ImageSimilarity(PUBLIC_CODE_THRESHOLDS, empty_source="penalty"),
    lambda: AveragePrecision(thresholds=100),
    lambda: AveragePrecision(thresholds=None),
]


@pytest.mark.parametrize("factory", METRICS)
def test_one_batch_or_many(factory) -> None:
    preds, target = make_data(n_seq=7, seed=2)
    one, many = factory(), factory()
    one.update(preds, target)
    for sl in (slice(0, 1), slice(1, 4), slice(4, 7)):
        many.update(preds[sl], target[sl])
    a, b = one.compute(), many.compute()
    for key in ("value", "mean", "n"):
        assert a[key].item() == pytest.approx(b[key].item(), rel=1e-12, abs=1e-15), key
    # std from sums of squares: cancellation costs ~(mean / std)^2 ulps, still far below print.
    assert a["std"].item() == pytest.approx(b["std"].item(), rel=1e-9)
    many.reset()
    many.update(preds, target)
    assert many.compute()["mean"].item() == pytest.approx(a["mean"].item(), rel=1e-12)


def test_grid_and_sequence_shapes() -> None:
    preds, target = make_data(n_seq=4, t=1, seed=3)
    as_seq, as_grids, single = MSE(), MSE(), MSE()
    as_seq.update(preds, target)  # (4, 1, H, W): 4 sequences of 1 grid
    as_grids.update(preds[:, 0], target[:, 0])  # (4, H, W): 4 sequences of 1 grid
    single.update(preds[0, 0], target[0, 0])  # (H, W): one sequence
    assert as_seq.compute()["std"].item() == pytest.approx(as_grids.compute()["std"].item())
    assert single.compute()["n"].item() == 1


@pytest.mark.parametrize("factory", METRICS)
def test_bad_input(factory) -> None:
    preds, target = make_data(n_seq=2, seed=4)
    name = type(factory()).__name__
    with pytest.raises(ShapeError, match=rf"{name}.*\(2, 3, 10, 12\).*\(2, 3, 10, 11\)"):
        factory().update(preds, target[..., :11])
    bad = preds.clone()
    bad[0, 0, 0, :3] = float("nan")
    with pytest.raises(ShapeError, match=rf"{name}: 3 of .* preds .*NaN"):
        factory().update(bad, target)
    bad = target.clone()
    bad[1, 2, 3, 4] = 1.5
    with pytest.raises(ShapeError, match=rf"{name}: 1 of .* target"):
        factory().update(preds, bad)
    with pytest.raises(ShapeError, match="at least 2 dimensions"):
        factory().update(preds[0, 0, 0], target[0, 0, 0])


@pytest.mark.parametrize(
    "thresholds", [(0.6, 0.4), (0.0, 0.5), (0.5, 1.0), (0.5,), (0.2, float("nan"))]
)
def test_bad_thresholds(thresholds) -> None:
    with pytest.raises(ConfigError, match="thresholds"):
        Accuracy(thresholds)
    with pytest.raises(ConfigError, match="thresholds"):
        ImageSimilarity(thresholds)
    with pytest.raises(ConfigError, match="ddof"):
        MSE(ddof=2)


@pytest.mark.parametrize("cls", [MSE, Accuracy, ImageSimilarity, AveragePrecision])
def test_states_keep_float64_under_module_casts_and_follow_the_device(cls) -> None:
    preds, target = make_data(n_seq=3, seed=5)
    reference = cls()
    reference.update(preds, target)
    # a whole-model cast (half precision) must not round the float64 sums of the states
    cast = cls().half()
    cast.update(preds, target)
    states = list(cast._defaults)
    assert states and all(getattr(cast, s).dtype == torch.float64 for s in states)
    torch.testing.assert_close(cast.compute(), reference.compute(), rtol=0, atol=0)
    # every state is a registered state: moving the module moves all of them
    moved = cls().to("meta")
    assert all(getattr(moved, s).device.type == "meta" for s in states)


def test_collection_states_follow_the_device() -> None:
    from ogm_lightning.metrics import build_metric_collection

    coll = build_metric_collection(["occupancy", "vehicle"], horizons=(2,)).to("meta")
    assert coll._defaults and all(getattr(coll, s).device.type == "meta" for s in coll._defaults)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("cls", [MSE, Accuracy, ImageSimilarity, AveragePrecision])
def test_cuda_states_and_result_match_cpu(cls) -> None:
    preds, target = make_data(n_seq=3, seed=6)
    cpu, gpu = cls(), cls().to("cuda")
    cpu.update(preds, target)
    gpu.update(preds.cuda(), target.cuda())
    out = gpu.compute()
    assert all(v.device.type == "cuda" for v in out.values())
    torch.testing.assert_close({k: v.cpu() for k, v in out.items()}, cpu.compute())
