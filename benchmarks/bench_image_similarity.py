"""Time Image Similarity on a test batch (16 sequences x 15 frames of 128 x 128) three ways.

1. ``ogm_lightning.metrics.image_similarity``: exact separable L1 distance transform, vectorised
   over all grids and categories (torch; CPU, and CUDA when available).
2. A plain per-cell Python loop (categorise, two-pass chamfer distance map and sums cell by cell,
   the structure of the public OGM metric code). It takes seconds per grid pair, so it runs on a
   few pairs and the batch time is **extrapolated** linearly (printed as such).
3. For reference, scipy's C distance transform (``distance_transform_cdt``), one grid at a time.

The loop and scipy values are checked against the torch values on the pairs they run.

    python benchmarks/bench_image_similarity.py [--loop-pairs 2] [--repeats 3] [--threads N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F

from ogm_lightning.metrics import DEFAULT_THRESHOLDS, image_similarity


def synthetic_batch(
    b: int, t: int, h: int, w: int, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Evidential-looking grids: smooth free / unknown / occupied regions, blurred predictions."""
    g = torch.Generator().manual_seed(seed)
    field = F.avg_pool2d(torch.rand(b * t, 1, h, w, generator=g), 9, stride=1, padding=4)
    field = (field - field.mean()) / field.std()
    target = torch.full_like(field, 0.5)
    target[field < -0.3] = 0.0
    target[field > 1.2] = 1.0
    blurred = F.avg_pool2d(target, 5, stride=1, padding=2, count_include_pad=False)
    preds = (blurred + 0.1 * torch.randn(blurred.shape, generator=g)).clamp(0, 1)
    return preds.reshape(b, t, h, w), target.reshape(b, t, h, w)


# ---- 2. plain per-cell loop --------------------------------------------------------------


def _loop_categories(m: np.ndarray, low: float, high: float) -> list[list[int]]:
    h, w = m.shape
    out = [[0] * w for _ in range(h)]
    for y in range(h):
        for x in range(w):
            v = m[y, x]
            out[y][x] = 2 if v >= high else (1 if v >= low else 0)
    return out


def _loop_distance_map(cat: list[list[int]], c: int) -> list[list[float]]:
    """Two-pass 4-neighbour chamfer: exact for the Manhattan distance."""
    h, w = len(cat), len(cat[0])
    inf = float("inf")
    d = [[0.0 if cat[y][x] == c else inf for x in range(w)] for y in range(h)]
    for y in range(h):
        for x in range(w):
            if y > 0:
                d[y][x] = min(d[y][x], d[y - 1][x] + 1)
            if x > 0:
                d[y][x] = min(d[y][x], d[y][x - 1] + 1)
    for y in range(h - 1, -1, -1):
        for x in range(w - 1, -1, -1):
            if y < h - 1:
                d[y][x] = min(d[y][x], d[y + 1][x] + 1)
            if x < w - 1:
                d[y][x] = min(d[y][x], d[y][x + 1] + 1)
    return d


def _loop_directed(src: list[list[int]], dist: list[list[float]], c: int, h: int, w: int) -> float:
    total, count = 0.0, 0
    for y in range(h):
        for x in range(w):
            if src[y][x] == c:
                total += dist[y][x]
                count += 1
    if count == 0:
        return 0.0  # category absent from the source map (ogm_lightning's default convention)
    if total == float("inf"):
        return float(h + w)  # absent from the other map
    return total / count


def loop_image_similarity(
    pred: np.ndarray, target: np.ndarray, thresholds=DEFAULT_THRESHOLDS
) -> float:
    h, w = pred.shape
    cp, ct = _loop_categories(pred, *thresholds), _loop_categories(target, *thresholds)
    score = 0.0
    for c in range(3):
        score += _loop_directed(cp, _loop_distance_map(ct, c), c, h, w)
        score += _loop_directed(ct, _loop_distance_map(cp, c), c, h, w)
    return score


# ---- 3. scipy reference --------------------------------------------------------------------


def scipy_image_similarity(
    pred: np.ndarray, target: np.ndarray, thresholds=DEFAULT_THRESHOLDS
) -> float:
    from scipy.ndimage import distance_transform_cdt

    h, w = pred.shape
    low, high = np.float32(thresholds[0]), np.float32(thresholds[1])
    cp = (pred >= low).astype(int) + (pred >= high)
    ct = (target >= low).astype(int) + (target >= high)
    score = 0.0
    for c in range(3):
        for a, b in ((cp, ct), (ct, cp)):
            src, dst = a == c, b == c
            if not src.any():
                continue
            if not dst.any():
                score += h + w
                continue
            score += distance_transform_cdt(~dst, metric="taxicab")[src].mean()
    return score


def _time(fn, repeats: int, sync=lambda: None) -> float:
    fn()
    sync()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--frames", type=int, default=15)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--loop-pairs", type=int, default=2, help="grid pairs the Python loop runs")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    preds, target = synthetic_batch(args.batch, args.frames, args.size, args.size)
    n = args.batch * args.frames
    print(
        f"batch: {args.batch} x {args.frames} grid pairs of {args.size}x{args.size} = {n} pairs; "
        f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads"
    )

    results: dict[str, float] = {}
    ref = image_similarity(preds, target).reshape(-1)
    results["torch cpu"] = _time(lambda: image_similarity(preds, target), args.repeats)
    print(
        f"torch (vectorised, CPU):  {results['torch cpu']:8.3f} s per batch  (best of {args.repeats})"
    )
    if torch.cuda.is_available():
        p, t = preds.cuda(), target.cuda()
        gpu = image_similarity(p, t).reshape(-1).cpu()
        assert torch.allclose(gpu, ref), "CUDA and CPU image similarity differ"
        results["torch cuda"] = _time(
            lambda: image_similarity(p, t), args.repeats, sync=torch.cuda.synchronize
        )
        print(
            f"torch (vectorised, CUDA): {results['torch cuda']:8.4f} s per batch  ({torch.cuda.get_device_name()})"
        )

    flat_p = preds.reshape(n, args.size, args.size).numpy()
    flat_t = target.reshape(n, args.size, args.size).numpy()
    k = max(1, min(args.loop_pairs, n))
    t0 = time.perf_counter()
    loop_vals = [loop_image_similarity(flat_p[i], flat_t[i]) for i in range(k)]
    per_pair = (time.perf_counter() - t0) / k
    np.testing.assert_allclose(loop_vals, ref[:k].numpy(), rtol=1e-12)
    results["loop"] = per_pair * n
    print(
        f"plain per-cell Python loop: {per_pair:6.3f} s per pair, measured on {k} pair(s), "
        f"EXTRAPOLATED to {n} pairs: {results['loop']:8.1f} s per batch"
    )

    t0 = time.perf_counter()
    sp_vals = [scipy_image_similarity(flat_p[i], flat_t[i]) for i in range(n)]
    results["scipy"] = time.perf_counter() - t0
    np.testing.assert_allclose(sp_vals, ref.numpy(), rtol=1e-12)
    print(
        f"scipy distance_transform_cdt, grid by grid: {results['scipy']:8.3f} s per batch (all {n} pairs)"
    )

    print(f"speed-up torch CPU vs per-cell loop: {results['loop'] / results['torch cpu']:8.0f}x")
    print(f"speed-up torch CPU vs scipy:         {results['scipy'] / results['torch cpu']:8.1f}x")
    if "torch cuda" in results:
        print(
            f"speed-up torch CUDA vs per-cell loop: {results['loop'] / results['torch cuda']:8.0f}x"
        )
    print(
        f"values agree (loop on {k} pairs, scipy on all {n}); mean IS of the batch {ref.mean():.3f}"
    )


if __name__ == "__main__":
    main()
