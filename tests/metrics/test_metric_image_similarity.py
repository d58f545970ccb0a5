"""Image Similarity against a brute-force nearest-cell search (numpy)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.ndimage import distance_transform_cdt

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics import (
    DEFAULT_THRESHOLDS,
    PUBLIC_CODE_THRESHOLDS,
    ImageSimilarity,
    image_similarity,
    l1_distance_transform,
)


def categories_np(x: np.ndarray, low: float, high: float) -> np.ndarray:
    return (x >= np.float32(low)).astype(int) + (x >= np.float32(high)).astype(int)


def is_bruteforce(
    pred: np.ndarray,
    target: np.ndarray,
    thresholds: tuple[float, float],
    empty_source: str,
    empty_target: str = "penalty",
) -> float:
    """Eq. 3.13-3.14 by exhaustive search over every pair of cells."""
    h, w = pred.shape
    cp, ct = categories_np(pred, *thresholds), categories_np(target, *thresholds)
    total = 0.0
    for c in range(3):
        if empty_target == "skip" and not (ct == c).any():
            continue  # the study's convention: a category the target lacks is not scored
        for a, b in ((cp, ct), (ct, cp)):
            src, dst = np.argwhere(a == c), np.argwhere(b == c)
            if len(src) == 0:
                total += 0.0 if empty_source == "zero" else h + w
            elif len(dst) == 0:
                total += h + w
            else:
                d = np.abs(src[:, None, :] - dst[None, :, :]).sum(-1).min(axis=1)
                total += d.mean()
    return total


def random_pairs(n: int, h: int, w: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    # Mix continuous values with the evidential levels 0 / 0.5 / 1 and sparse occupied blobs.
    pred = torch.rand(n, h, w, generator=g)
    levels = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (n, h, w), generator=g)]
    target = torch.where(torch.rand(n, h, w, generator=g) < 0.7, levels, pred)
    return pred, target


@pytest.mark.parametrize("thresholds", [DEFAULT_THRESHOLDS, PUBLIC_CODE_THRESHOLDS])
@pytest.mark.parametrize("shape", [(7, 9), (12, 5), (1, 6)])
def test_matches_bruteforce(thresholds, shape) -> None:
    pred, target = random_pairs(6, *shape, seed=hash(shape) % 1000)
    got = image_similarity(pred, target, thresholds=thresholds, empty_target="penalty")
    for i in range(pred.shape[0]):
        ref = is_bruteforce(pred[i].numpy(), target[i].numpy(), thresholds, "zero")
        assert got[i].item() == pytest.approx(ref, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("empty_source", ["zero", "penalty"])
@pytest.mark.parametrize("thresholds", [DEFAULT_THRESHOLDS, PUBLIC_CODE_THRESHOLDS])
def test_absent_categories(empty_source, thresholds) -> None:
    h, w = 8, 10
    g = torch.Generator().manual_seed(3)
    free = torch.zeros(h, w)  # only the free category
    occupied = torch.ones(h, w)  # only the occupied category
    blob = torch.zeros(h, w)
    blob[2:4, 5:8] = 1.0  # free + occupied, no unknown
    noisy = torch.rand(h, w, generator=g)
    cases = [(free, free), (free, occupied), (occupied, blob), (blob, noisy), (noisy, free)]
    pred = torch.stack([a for a, _ in cases])
    target = torch.stack([b for _, b in cases])
    got = image_similarity(
        pred, target, thresholds=thresholds, empty_source=empty_source, empty_target="penalty"
    )
    for i, (a, b) in enumerate(cases):
        ref = is_bruteforce(a.numpy(), b.numpy(), thresholds, empty_source)
        assert got[i].item() == pytest.approx(ref, rel=1e-12)
    # Identical single-category maps: 0 by default, the public code's 2 (H + W) per missing
    # category (two of three) otherwise.
    assert got[0].item() == (0.0 if empty_source == "zero" else 2 * 2 * (h + w))
    # Disjoint categories: each present category scores H + W in the direction where it is missing.
    expected = 2 * (h + w) if empty_source == "zero" else 2 * (h + w) + 2 * (h + w) + 2 * (h + w)
    assert got[1].item() == expected


def _drop_categories(x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """``x`` with the cells of the categories not in ``keep`` ``(N, 3)`` moved to a kept one."""
    cat = (x >= 1 / 3).long() + (x >= 2 / 3).long()
    value = torch.tensor([0.0, 0.5, 1.0])
    out = x.clone()
    for n in range(x.shape[0]):
        kept = keep[n].nonzero().flatten()
        for c in range(3):
            if not keep[n, c]:
                out[n][cat[n] == c] = value[kept[0]]
    return out


@pytest.mark.parametrize("kind", ["binary", "three-valued", "continuous"])
@pytest.mark.parametrize("empty_source", ["zero", "penalty"])
@pytest.mark.parametrize("empty_target", ["skip", "penalty"])
def test_conventions_match_bruteforce_with_missing_categories(
    kind: str, empty_source: str, empty_target: str
) -> None:
    """Random grids where the target (and the prediction) lack each category in turn."""
    g = torch.Generator().manual_seed(11)
    n, h, w = 24, 7, 8
    levels = torch.tensor([0.0, 1.0]) if kind == "binary" else torch.tensor([0.0, 0.5, 1.0])
    if kind == "continuous":
        pred, target = torch.rand(n, h, w, generator=g), torch.rand(n, h, w, generator=g)
    else:
        pick = lambda: levels[torch.randint(0, len(levels), (n, h, w), generator=g)]  # noqa: E731
        pred, target = pick(), pick()
    # Every subset of categories (at least one kept) for the target, a random one for the pred.
    subsets = torch.tensor([[(m >> c) & 1 for c in range(3)] for m in range(1, 8)], dtype=torch.bool)
    target = _drop_categories(target, subsets[torch.arange(n) % 7])
    pred = _drop_categories(pred, subsets[torch.randint(0, 7, (n,), generator=g)])
    got = image_similarity(
        pred, target, thresholds=DEFAULT_THRESHOLDS, empty_source=empty_source,
        empty_target=empty_target,
    )
    for i in range(n):
        ref = is_bruteforce(
            pred[i].numpy(), target[i].numpy(), DEFAULT_THRESHOLDS, empty_source, empty_target
        )
        assert got[i].item() == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_study_convention_on_binary_targets() -> None:
    """The study's convention: a perfect prediction of a binary map scores 0 (the public code
    2 (H + W) per missing category), and a prediction that lacks the occupied category costs
    H + W once."""
    h, w = 8, 10
    target = torch.zeros(h, w)
    target[2:4, 3:6] = 1.0
    assert image_similarity(target, target).item() == 0.0
    public = image_similarity(
        target, target, thresholds=PUBLIC_CODE_THRESHOLDS, empty_source="penalty",
        empty_target="penalty",
    )
    assert public.item() == 2 * (h + w)
    empty = torch.zeros(h, w)
    # free: target -> pred 0, pred -> target: the 6 cells under the block are 1 cell from the
    # target's free space, over the 80 free cells of pred; occupied: pred lacks it -> H + W;
    # unknown: the target lacks it -> skipped.
    free_cost = is_bruteforce(empty.numpy(), target.numpy(), DEFAULT_THRESHOLDS, "zero", "skip")
    assert image_similarity(empty, target).item() == pytest.approx(free_cost)
    assert free_cost == pytest.approx(h + w + 6 / (h * w))
    # One predicted cell in the unknown band costs nothing the study's way.
    noisy = target.clone()
    noisy[6, 8] = 0.5
    assert image_similarity(noisy, target).item() == pytest.approx(
        is_bruteforce(noisy.numpy(), target.numpy(), DEFAULT_THRESHOLDS, "zero", "skip")
    )
    assert image_similarity(noisy, target).item() < 1.0
    assert image_similarity(noisy, target, empty_target="penalty").item() >= h + w


def test_symmetric_and_zero_for_equal_maps() -> None:
    pred, target = random_pairs(4, 9, 9, seed=1)
    kw = {"empty_target": "penalty"}
    torch.testing.assert_close(
        image_similarity(pred, target, **kw), image_similarity(target, pred, **kw)
    )
    assert torch.all(image_similarity(pred, pred) == 0)


@pytest.mark.parametrize("method", ["scan", "doubling"])
def test_distance_transform_matches_scipy(method: str) -> None:
    g = torch.Generator().manual_seed(0)
    mask = torch.rand(10, 13, 17, generator=g) > 0.85
    mask[0] = False
    mask[0, 5, 5] = True  # a single site
    mask[1] = False
    mask[1, -1, :] = True  # one full row
    dist = l1_distance_transform(mask, method=method)
    for i in range(mask.shape[0]):
        ref = distance_transform_cdt(~mask[i].numpy(), metric="taxicab")
        np.testing.assert_array_equal(dist[i].numpy(), ref)
    empty = l1_distance_transform(torch.zeros(1, 4, 6, dtype=torch.bool), method=method)
    assert torch.all(empty > 4 + 6)  # sentinel, never a distance
    with pytest.raises(ConfigError, match="method"):
        l1_distance_transform(mask, method="chamfer")  # type: ignore[arg-type]


def test_chunking_does_not_change_values() -> None:
    pred, target = random_pairs(7, 8, 8, seed=5)
    full = image_similarity(pred, target)
    chunked = image_similarity(pred, target, chunk_size=2)
    assert torch.equal(full, chunked)


def test_leading_dims_and_metric() -> None:
    pred, target = random_pairs(12, 6, 7, seed=2)
    per_grid = image_similarity(pred, target).reshape(3, 4)
    metric = ImageSimilarity(ddof=0)
    metric.update(pred.reshape(3, 4, 6, 7), target.reshape(3, 4, 6, 7))
    out = metric.compute()
    seq = per_grid.mean(dim=1).numpy()
    assert out["value"].item() == pytest.approx(per_grid.mean().item(), rel=1e-12)
    assert out["mean"].item() == pytest.approx(seq.mean(), rel=1e-12)
    assert out["std"].item() == pytest.approx(seq.std(ddof=0), rel=1e-9)
    assert out["n"].item() == 3
    assert ImageSimilarity.higher_is_better is False


def test_bad_options() -> None:
    with pytest.raises(ConfigError, match="thresholds"):
        ImageSimilarity(thresholds=(0.7, 0.3))
    with pytest.raises(ConfigError, match="empty_source"):
        ImageSimilarity(empty_source="nan")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="empty_target"):
        ImageSimilarity(empty_target="zero")  # type: ignore[arg-type]
