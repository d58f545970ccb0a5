"""The project's benchmarks, one entry point: ``python benchmarks/run.py [--quick]``.

Prints one table per section and writes everything, with machine info, to JSON (``--out``,
default ``benchmarks/results.json``). Timings depend on the machine and its load, so every
comparison is a ratio of functions timed side by side in one run: interleaved, several repeats,
medians. The sections (``--only`` picks some) and what each times: docs/benchmarks.md.

``--quick`` (about a minute on an idle 2-core CPU) shrinks batches, repeats and the slow cases.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _sources import bench_sources  # noqa: E402
from backbones import bench_backbones  # noqa: E402
from plain_predrnnpp import PlainPredRNNpp  # noqa: E402

from ogm_lightning.losses import build_loss  # noqa: E402
from ogm_lightning.models import PredRNNpp, ScheduledSampling  # noqa: E402

SECTIONS = ("model", "losses", "rollout", "metrics", "data", "scaling", "sources", "backbones")
GRID = 128


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median seconds of each function, timed in turn (one warm-up call each)."""
    for f in fns.values():
        f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def matmul_peak(n: int = 1024, repeats: int = 5) -> float:
    """float32 GEMM FLOP/s, the reference for the model's FLOP/s."""
    a, b = torch.rand(n, n), torch.rand(n, n)
    t = interleaved({"mm": lambda: a @ b}, repeats)["mm"]
    return 2 * n**3 / t


def step_flops(num_hidden: list[int], k: int, p: int, batch: int, frames: int, grid: int) -> float:
    """FLOPs of one training step: 3x the forward convolutions (forward + two backward GEMMs)."""
    hw = (grid // p) ** 2
    fwd = 0.0
    for i, w in enumerate(num_hidden):
        x_in = p * p if i == 0 else num_hidden[i - 1]
        m_in = num_hidden[-1] if i == 0 else num_hidden[i - 1]
        fwd += k * k * (x_in * 7 * w + w * 4 * w + w * 3 * w + m_in * 3 * w + w * 4 * w + w * w)
        fwd += 2 * w * w  # 1x1 conv_cell
    if len(num_hidden) > 1:
        fwd += 2 * k * k * num_hidden[0] * 2 * num_hidden[0]
    fwd += num_hidden[-1] * p * p  # head
    return 3 * 2 * fwd * hw * batch * (frames - 1)


def make_step(
    model: torch.nn.Module, batch: int, frames: int, grid: int, loss: Callable | None = None
) -> Callable[[], None]:
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.rand(batch, frames, 1, grid, grid)
    plain = isinstance(model, PlainPredRNNpp)
    sampling = ScheduledSampling()
    loss = loss or (lambda p, t: (p - t).abs().mean())

    def step() -> None:
        if plain:
            pred = model(x, 5, 0.5)
        else:
            mask = sampling.mask(batch, frames, 5, step=500)
            pred = model(x, 5, sampling_mask=mask)
        value = loss(pred.clamp(0, 1), x[:, 1:])
        opt.zero_grad(set_to_none=True)
        value.backward()
        opt.step()

    return step


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def machine() -> dict[str, object]:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "load_avg": os.getloadavg(),
    }


def table(title: str, rows: list[dict[str, object]]) -> None:
    print(f"\n## {title}")
    if not rows:
        return
    cols = list(rows[0])
    fmt = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in cols]
    print(" | ".join(c.ljust(w) for c, w in zip(cols, fmt)))
    print("-|-".join("-" * w for w in fmt))
    for r in rows:
        print(" | ".join(_fmt(r.get(c)).ljust(w) for c, w in zip(cols, fmt)))


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return "" if v is None else str(v)


def bench_model(q: bool, peak: float, study: bool = True) -> list[dict[str, object]]:
    configs = {
        "default b16": ([16, 16], 3, 16),
        "study b16": ([64, 64, 64, 64], 5, 16),
        "w32 4L b4": ([32] * 4, 5, 4),
        "w8 4L b16": ([8] * 4, 5, 16),
    }
    grid = GRID
    if not study:
        del configs["study b16"]
    if q:  # 1/16 of the cells, a quarter of the batch: ~1/64 of the work
        configs = {
            k: (h, f, max(1, b // 4)) for k, (h, f, b) in configs.items() if "study" not in k
        }
        grid = 32
    rows = []
    for name, (hidden, k, batch) in configs.items():
        torch.manual_seed(0)
        ours = make_step(PredRNNpp(1, 1, hidden, k, 4), batch, 10, grid)
        unfused = PredRNNpp(1, 1, hidden, k, 4)
        for cell in [*unfused.cells, unfused.ghu]:  # the same model, steps left to autograd
            if cell is not None:
                cell.fused = False
        plain = make_step(PlainPredRNNpp(hidden, k, 4), batch, 10, grid)
        steps = {"ours": ours, "unfused": make_step(unfused, batch, 10, grid), "plain": plain}
        t = interleaved(steps, 1 if q else 3)
        flops = step_flops(hidden, k, 4, batch, 10, grid)
        rows.append(
            {
                "config": name + (f" grid {grid}" if q else ""),
                "GFLOP/step": flops / 1e9,
                "ours seq/s": batch / t["ours"],
                "unfused seq/s": batch / t["unfused"],
                "plain seq/s": batch / t["plain"],
                "ours/plain speed": t["plain"] / t["ours"],
                "% matmul peak": 100 * flops / t["ours"] / peak,
                "peak RSS MiB": peak_rss_mib(),
            }
        )
    if not q:  # torch.compile: compiles for tens of seconds first
        hidden, k, batch = configs["w8 4L b16"]
        torch.manual_seed(0)
        eager = make_step(PredRNNpp(1, 1, hidden, k, 4), batch, 10, GRID)
        comp = make_step(PredRNNpp(1, 1, hidden, k, 4, compile=True), batch, 10, GRID)
        t = interleaved({"eager": eager, "compiled": comp}, 3)
        rows.append(
            {
                "config": "w8 4L b16 compile=True",
                "ours seq/s": batch / t["compiled"],
                "ours/plain speed": None,
                "note": f"{t['eager'] / t['compiled']:.2f}x eager",
            }
        )
    return rows


def bench_losses(q: bool) -> list[dict[str, object]]:
    batch, grid = (2, 64) if q else (16, GRID)
    losses = {
        "l1": build_loss("l1"),
        "ssim w9": build_loss("ssim", window_size=9),
        "ssim w9 zeros": build_loss("ssim", window_size=9, padding="zeros"),
        "sinkhorn_l1 blur 1": build_loss("sinkhorn_l1", blur=1.0),
    }
    losses["sinkhorn blur 0.01"] = build_loss("sinkhorn", blur=0.01)
    # thesis Table 4.1's composite (the CPU toy study's row)
    losses["sinkhorn_l1 blur 0.01"] = build_loss("sinkhorn_l1", blur=0.01)
    if not q:
        losses["ssim w9 compile"] = build_loss("ssim", window_size=9, compile=True)
    torch.manual_seed(0)
    model = PredRNNpp(1, 1, [16, 16], 3, 4)
    steps = {k: make_step(model, batch, 10, grid, v) for k, v in losses.items()}
    t = interleaved(steps, 1 if q else 3)
    return [
        {"loss": k, "batch x grid": f"{batch} x {grid}", "step s": v, "ratio to l1": v / t["l1"]}
        for k, v in t.items()
    ]


def bench_rollout(q: bool) -> list[dict[str, object]]:
    torch.manual_seed(0)
    model = PredRNNpp(1, 1, [16, 16], 3, 4).eval()
    rows = []
    for batch in (1, 4) if q else (1, 32):
        x = torch.rand(batch, 20, 1, GRID, GRID)

        def run(x: torch.Tensor = x) -> None:
            with torch.inference_mode():
                model(x, 5)

        t = interleaved({"r": run}, 1 if q else 3)["r"]
        rows.append({"rollout 5->15": f"batch {batch}", "s": t, "seq/s": batch / t})
    return rows


def bench_metrics(q: bool) -> list[dict[str, object]]:
    """Every registered metric's update (the study's four and the extra ones) on a synthetic
    evidential batch with vehicles, pedestrians and cyclists; the extra metrics together against
    Image Similarity; the connected-components backends."""
    from _metrics_extra import connected_components_rows, synthetic_batch

    from ogm_lightning.metrics import build_metric_collection, metric_names
    from ogm_lightning.metrics.objects import DYNAMIC_CLASSES

    b = 2 if q else 16
    preds, target, sem = synthetic_batch(b, 15, GRID, GRID)
    preds, target = preds[:, :, None], target[:, :, None]
    shape = f"({b}, 15, 1, {GRID}, {GRID})"
    rows: list[dict[str, object]] = []
    times: dict[str, float] = {}
    for name in metric_names(None):
        try:
            metric = build_metric_collection(
                ["occupancy"],
                horizons=(15,),
                per_step=False,
                metrics=[name],
                kernel_options={"object_classes": DYNAMIC_CLASSES},
            )
            s = sem if getattr(metric, "needs_semantics", False) else None
            t = interleaved({"u": lambda m=metric, s=s: m.update(preds, target, s)}, 1 if q else 3)
            times[name] = t["u"]
            rows.append({"metric": name, "shape": shape, "update s": t["u"]})
        except Exception as e:  # a metric with other needs is reported, not fatal
            rows.append({"metric": name, "shape": "", "update s": None, "error": repr(e)[:60]})
    extra = [n for n in metric_names("extra") if n in times]
    if extra and "is" in times:
        total = sum(times[n] for n in extra)
        rows.append({"metric": "extra metrics together", "shape": shape, "update s": total})
        rows.append(
            {"metric": "extra together / is", "shape": "ratio", "update s": total / times["is"]}
        )
    masks = (sem >= 0.5).reshape(-1, GRID, GRID)
    rows += connected_components_rows(masks, 1 if q else 3, lambda: None)
    return rows


def bench_data(q: bool, consumption: float) -> list[dict[str, object]]:
    from torch.utils.data import DataLoader

    from ogm_lightning.data.datamodule import OGMSequenceDataset
    from ogm_lightning.data.format import load_manifest
    from ogm_lightning.data.generate import SyntheticConfig, generate_dataset

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        n = 8 if q else 64
        cfg = SyntheticConfig(world="toy", train=n, val=2, test=2, test_long=2, seed=0)
        root = generate_dataset(cfg, Path(tmp) / "d", workers=0, progress=False)
        ds = OGMSequenceDataset(load_manifest(root), "train", 10, [0], [0])
        for workers in (0, 2) if q else (0, 2, 4):
            loader = DataLoader(ds, batch_size=16, num_workers=workers, shuffle=True)
            for _ in loader:  # warm-up: starts the workers, fills the page cache
                pass
            t0 = time.perf_counter()
            count = sum(x.shape[0] for x, *_ in loader)
            rate = count / (time.perf_counter() - t0)
            rows.append(
                {
                    "workers": workers,
                    "samples/s": rate,
                    "model consumes seq/s": consumption,
                    "ratio": rate / consumption,
                }
            )
    return rows


def bench_scaling(q: bool) -> list[dict[str, object]]:
    torch.manual_seed(0)
    model = PredRNNpp(1, 1, [16, 16], 3, 4)
    batch = 1 if q else 4
    cases = {f"grid {g}, T 10": (g, 10) for g in ((32, 64, 128) if q else (64, 128, 256))}
    cases.update({f"grid 128, T {t}": (128, t) for t in ((10, 20) if q else (10, 20, 40))})
    t = interleaved(
        {k: make_step(model, batch, f, g) for k, (g, f) in cases.items()}, 1 if q else 3
    )
    base = t["grid 128, T 10"]
    rows = []
    for k, (g, f) in cases.items():
        linear = (g / 128) ** 2 * (f - 1) / 9  # cost proportional to H W (T - 1)
        rows.append(
            {"case": k, "step s": t[k], "vs 128/T10": t[k] / base, "linear would be": linear}
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, one repeat (~1 min)")
    ap.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results.json"))
    ap.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch intra-op threads (default: torch's); 1 is steadier on a loaded machine",
    )
    ap.add_argument(
        "--skip-study",
        action="store_true",
        help="leave out the study model (width 64, 4 layers, batch 16: minutes per step on a CPU)",
    )
    ap.add_argument("--backbones", nargs="+", default=None, help="backbones section: names")
    ap.add_argument("--sizes", nargs="+", choices=("cpu", "paper"), default=["cpu", "paper"])
    ap.add_argument(
        "--time-paper",
        action="store_true",
        help="backbones section: also time the paper-size presets (minutes per step on a CPU)",
    )
    args = ap.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    q = args.quick
    info = machine()
    print("machine:", json.dumps(info))
    peak = matmul_peak(512 if q else 1024)
    print(f"float32 matmul: {peak / 1e9:.1f} GFLOP/s")
    results: dict[str, object] = {"machine": info, "quick": q, "matmul_flops": peak}
    consumption = None
    for sec in args.only:
        t0 = time.perf_counter()
        if sec == "model":
            rows = bench_model(q, peak, study=not args.skip_study)
            consumption = rows[0]["ours seq/s"]
        elif sec == "losses":
            rows = bench_losses(q)
        elif sec == "rollout":
            rows = bench_rollout(q)
        elif sec == "metrics":
            rows = bench_metrics(q)
        elif sec == "data":
            if consumption is None or q:  # the default model on 128x128 grids
                b = 2 if q else 16
                step = make_step(PredRNNpp(1, 1, [16, 16], 3, 4), b, 10, GRID)
                consumption = b / interleaved({"s": step}, 1)["s"]
            rows = bench_data(q, float(consumption))
        elif sec == "sources":
            rows = bench_sources(q)
        elif sec == "backbones":
            from ogm_lightning.models import MODELS

            names = args.backbones or [n for n in MODELS if n != "persistence"]
            rows = bench_backbones(q, peak, names, args.sizes, args.time_paper)
        else:
            rows = bench_scaling(q)
        table(f"{sec} ({time.perf_counter() - t0:.0f} s)", rows)
        results[sec] = rows
    Path(args.out).write_text(json.dumps(results, indent=1, default=str))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
