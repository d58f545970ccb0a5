"""Time the object / blur / soft-IoU / calibration metrics against Image Similarity.

On a test batch of 16 sequences x 15 future frames of 128 x 128 (the study's evaluation batch):

1. Connected components of the ground-truth class masks (3 classes) with each kept library:
   scipy ``ndimage.label`` (CPU; a CUDA mask is copied to the host) and kornia's exact
   ``connected_components_union_find`` (on the tensor's device); the partitions are checked to
   agree. (kornia's fixed-budget pooling ``connected_components`` is not exact: it splits
   components longer than its budget, so it is not a candidate.)
2. ``update`` of every new metric (ObjectRecall with semantics, ObjectPrecision, BlurShare,
   CertainEntropy, SoftIoU, CalibrationError), their sum, and ``ImageSimilarity.update`` on the
   same batch; the ratio ``new / IS`` is the budget of issue 12 (at most about 1). Timed twice:
   each metric validating its inputs (standalone use), and with ``validate_args=False`` (the
   per-metric kernels alone, as a collection that checks a batch once would run them).

    python benchmarks/bench_new_metrics.py [--repeats 3] [--threads N] [--device cpu|cuda]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torchmetrics import Metric

from ogm_lightning.metrics import ImageSimilarity
from ogm_lightning.metrics.blur import BlurShare, CertainEntropy
from ogm_lightning.metrics.calibration import CalibrationError
from ogm_lightning.metrics.functional_objects import component_table, label_components
from ogm_lightning.metrics.objects import ObjectPrecision, ObjectRecall
from ogm_lightning.metrics.soft_iou import SoftIoU


def synthetic_batch(
    b: int, t: int, h: int, w: int, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Evidential occupancy with boxes of vehicles (~4x9), pedestrians (~2x2), cyclists (~2x4).

    Returns ``(preds, target, semantics)``: ``(b, t, h, w)``, ``(b, t, h, w)``, ``(b, t, 3, h, w)``;
    the prediction is a blurred, noisy copy of the target (objects partly washed out).
    """
    g = torch.Generator().manual_seed(seed)
    n = b * t
    field = F.avg_pool2d(torch.rand(n, 1, h, w, generator=g), 9, stride=1, padding=4)
    field = (field - field.mean()) / field.std()
    target = torch.full((n, h, w), 0.5)
    target[field[:, 0] < -0.3] = 0.0
    target[field[:, 0] > 1.5] = 1.0  # static occupied blobs
    sem = torch.zeros(n, 3, h, w)
    sizes = ((4, 9, 12), (2, 2, 20), (2, 4, 6))  # (rows, cols, objects per grid) per class
    for c, (dh, dw, count) in enumerate(sizes):
        ys = torch.randint(0, h - dh, (n, count), generator=g)
        xs = torch.randint(0, w - dw, (n, count), generator=g)
        for i in range(n):
            for y, x in zip(ys[i].tolist(), xs[i].tolist()):
                sem[i, c, y : y + dh, x : x + dw] = 1.0
    target = torch.maximum(target, sem.amax(dim=1))
    blurred = F.avg_pool2d(target[:, None], 3, stride=1, padding=1, count_include_pad=False)[:, 0]
    preds = (blurred + 0.1 * torch.randn(blurred.shape, generator=g)).clamp(0, 1)
    return (
        preds.reshape(b, t, h, w),
        target.reshape(b, t, h, w),
        sem.reshape(b, t, 3, h, w),
    )


def _time(fn: Callable[[], object], repeats: int, sync: Callable[[], None]) -> float:
    fn()
    sync()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best


def _partition(labels: torch.Tensor, n: int) -> list[tuple[int, int]]:
    """Backend-independent fingerprint: sorted (grid, size) of every component."""
    size, _, grid = component_table(labels, n)
    return sorted(zip(grid.tolist(), size.tolist()))  # type: ignore[arg-type]


def _time_metrics(
    p: torch.Tensor,
    y: torch.Tensor,
    s: torch.Tensor,
    device: torch.device,
    validate: bool,
    repeats: int,
    sync: Callable[[], None],
) -> dict[str, Metric]:
    """Time ``update`` of every new metric and of ImageSimilarity; print them and the ratio."""
    kw = {"validate_args": validate}
    metrics: dict[str, Metric] = {
        "ObjectRecall (3 classes)": ObjectRecall(**kw),
        "ObjectPrecision": ObjectPrecision(**kw),
        "BlurShare": BlurShare(**kw),
        "CertainEntropy": CertainEntropy(**kw),
        "SoftIoU": SoftIoU(**kw),
        "CalibrationError": CalibrationError(**kw),
    }
    times: dict[str, float] = {}
    for label, metric in metrics.items():
        metric.to(device)
        if isinstance(metric, ObjectRecall):
            times[label] = _time(lambda m=metric: m.update(p, y, semantics=s), repeats, sync)
        else:
            times[label] = _time(lambda m=metric: m.update(p, y), repeats, sync)
    is_metric = ImageSimilarity(**kw).to(device)
    t_is = _time(lambda: is_metric.update(p, y), repeats, sync)
    what = "each metric checks its inputs" if validate else "validate_args=False: kernels only"
    print(f"update time per batch, best of {repeats} ({what}):")
    for label, t in times.items():
        print(f"  {label:28s} {t * 1e3:9.2f} ms")
    total = sum(times.values())
    print(f"  {'all new metrics':28s} {total * 1e3:9.2f} ms")
    print(f"  {'ImageSimilarity':28s} {t_is * 1e3:9.2f} ms")
    print(f"  ratio all new / IS: {total / t_is:.2f}")
    return metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--frames", type=int, default=15)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--device", default=None, help="cpu or cuda (default: both if present)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = (
        [args.device] if args.device else ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    )
    preds, target, sem = synthetic_batch(args.batch, args.frames, args.size, args.size)
    n = args.batch * args.frames
    print(
        f"batch: {args.batch} x {args.frames} grids of {args.size}x{args.size}; torch "
        f"{torch.__version__}, {torch.get_num_threads()} CPU threads"
    )
    for dev in devices:
        device = torch.device(dev)
        sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
        p, y, s = preds.to(device), target.to(device), sem.to(device)
        name = torch.cuda.get_device_name() if device.type == "cuda" else "CPU"
        print(f"\n== {dev} ({name}) ==")

        masks = (s >= 0.5).reshape(n * 3, args.size, args.size)
        ref = _partition(*label_components(masks, "scipy"))
        print(f"connected components of {n * 3} class masks ({len(ref)} components):")
        cc: dict[str, float] = {}
        for backend in ("scipy", "kornia"):
            assert _partition(*label_components(masks, backend)) == ref, backend  # type: ignore[arg-type]
            cc[backend] = _time(
                lambda b=backend, m=masks: label_components(m, b), args.repeats, sync
            )
            print(f"  {backend:28s} {cc[backend] * 1e3:9.2f} ms")
        print(f"  faster exact backend on {dev}: {min(cc, key=cc.__getitem__)}")

        for validate in (True, False):
            metrics = _time_metrics(p, y, s, device, validate, args.repeats, sync)
        r = metrics["ObjectRecall (3 classes)"].compute()
        print(
            f"  (sanity: object recall {float(r['value']):.3f} over {int(r['objects'])} objects, "
            f"by class "
            + ", ".join(f"{c} {float(v['value']):.3f}" for c, v in r["by_class"].items())
            + ")"
        )


if __name__ == "__main__":
    main()
