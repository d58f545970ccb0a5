"""Forward + backward time of every loss, the Sinkhorn's peak memory, and its error vs geomloss.

    python benchmarks/bench_losses.py                      # (16, 9, 1, 128, 128), CPU (+ CUDA if present)
    python benchmarks/bench_losses.py --repeats 3 --threads 1
    python benchmarks/bench_losses.py --shape 4,9,1,64,64 --device cuda

Options of each loss are the study's (configs/loss/*.yaml): ssim window 9, sinkhorn blur 0.01,
sinkhorn_l1 blur 1.

Peak memory of the Sinkhorn:
- CUDA: ``torch.cuda.max_memory_allocated`` during fwd+bwd minus what was allocated before
  (inputs included in "before");
- CPU: the growth of the resident set size over fwd+bwd in a fresh spawned process: RSS is
  sampled every millisecond from ``/proc/self/statm`` by a background thread (torch releases
  the GIL in its kernels) and its peak is reported minus the RSS just before the call; the
  process' lifetime high-water mark (``ru_maxrss``) is printed too. ``tracemalloc`` does not see
  torch's allocations, hence this method; it includes allocator slack, so it is an upper bound.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import threading
import time

import torch

from ogm_lightning.losses import (
    LOSSES,
    build_loss,
    grid_to_measure,
    sinkhorn_divergence_geomloss,
    sinkhorn_divergence_grid,
)

STUDY_OPTIONS = {
    "ssim": {"window_size": 9},
    "sinkhorn": {"blur": 0.01},
    "sinkhorn_l1": {"blur": 1.0},
}
BLURS = (0.01, 0.05, 0.1, 0.5, 1.0)


def make_inputs(shape, device, seed=0):
    """Occupancy-like target (free 0 / unknown 0.5 / occupied 1 blobs) and a soft prediction."""
    g = torch.Generator().manual_seed(seed)
    B, T, C, H, W = shape
    coarse = torch.rand(B * T * C, 1, max(H // 8, 1), max(W // 8, 1), generator=g)
    field = torch.nn.functional.interpolate(coarse, size=(H, W), mode="bilinear").view(shape)
    target = torch.where(field > 0.75, 1.0, torch.where(field > 0.45, 0.5, 0.0))
    pred = (target + 0.2 * torch.randn(shape, generator=g)).clamp(0.01, 0.99)
    return pred.to(device), target.to(device)


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_loss(name, shape, device, repeats, warmup=True):
    loss = build_loss(name, **STUDY_OPTIONS.get(name, {}))
    pred, target = make_inputs(shape, device)
    times = []
    for i in range(repeats + (1 if warmup else 0)):
        p = pred.clone().requires_grad_()
        _sync(device)
        t0 = time.perf_counter()
        v = loss(p, target)
        v.backward()
        _sync(device)
        if i or not warmup:
            times.append(time.perf_counter() - t0)
    return min(times), float(v.detach())


def _rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class RssPeak:
    """Peak resident set size while the block runs, sampled every millisecond."""

    def __enter__(self):
        self.before = self.peak = _rss_bytes()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(0.001):
            self.peak = max(self.peak, _rss_bytes())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_bytes())
        self.growth_mib = (self.peak - self.before) / 2**20


def _cpu_sinkhorn_child(name, shape, threads, queue):
    if threads:
        torch.set_num_threads(threads)
    loss = build_loss(name, **STUDY_OPTIONS[name])
    pred, target = make_inputs(shape, torch.device("cpu"))
    p = pred.clone().requires_grad_()
    with RssPeak() as mem:
        t0 = time.perf_counter()
        v = loss(p, target)
        v.backward()
        dt = time.perf_counter() - t0
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    queue.put((dt, mem.growth_mib, maxrss, float(v.detach())))


def cpu_sinkhorn(name, shape, threads):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_cpu_sinkhorn_child, args=(name, shape, threads, q))
    proc.start()
    out = q.get()
    proc.join()
    return out


def cuda_sinkhorn_memory(name, shape, device):
    loss = build_loss(name, **STUDY_OPTIONS[name])
    pred, target = make_inputs(shape, device)
    p = pred.clone().requires_grad_()
    torch.cuda.synchronize(device)
    torch.cuda.reset_peak_memory_stats(device)
    before = torch.cuda.memory_allocated(device)
    loss(p, target).backward()
    torch.cuda.synchronize(device)
    return (torch.cuda.max_memory_allocated(device) - before) / 2**20


def geomloss_errors(sizes=(8, 12, 16)):
    worst = {}
    for dtype in (torch.float32, torch.float64):
        for n in sizes:
            g = torch.Generator().manual_seed(n)
            x = torch.rand(4, n, n, generator=g, dtype=torch.float64) ** 4
            y = torch.rand(4, n, n, generator=g, dtype=torch.float64) ** 4
            a, _ = grid_to_measure(x.to(dtype))
            b, _ = grid_to_measure(y.to(dtype))
            for blur in BLURS:
                ours = sinkhorn_divergence_grid(a, b, blur=blur)
                ref = sinkhorn_divergence_geomloss(a, b, blur=blur)
                rel = float(((ours - ref).abs() / ref.abs()).max())
                key = str(dtype).replace("torch.", "")
                if rel > worst.get(key, (0.0,))[0]:
                    worst[key] = (rel, n, blur)
    return worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="16,9,1,128,128", help="B,T,C,H,W")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per loss (best is shown)")
    ap.add_argument("--device", choices=["all", "cpu", "cuda"], default="all")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--no-geomloss", action="store_true", help="skip the comparison with geomloss")
    args = ap.parse_args(argv)
    shape = tuple(int(s) for s in args.shape.split(","))
    if args.threads:
        torch.set_num_threads(args.threads)

    devices = []
    if args.device in ("all", "cpu"):
        devices.append(torch.device("cpu"))
    if args.device in ("all", "cuda") and torch.cuda.is_available():
        devices.append(torch.device("cuda"))
    print(f"shape {shape}, torch {torch.__version__}, CPU threads {torch.get_num_threads()}")

    for device in devices:
        label = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
        print(f"\n== {label}: fwd+bwd, best of {args.repeats} ==")
        for name in LOSSES:
            if device.type == "cpu" and name.startswith("sinkhorn"):
                dt, rss, maxrss, v = cpu_sinkhorn(name, shape, torch.get_num_threads())
                print(
                    f"{name:12s} {dt * 1e3:10.1f} ms   value {v:.4g}   "
                    f"peak RSS growth {rss:7.1f} MiB (process high-water mark {maxrss:.0f} MiB)"
                )
                continue
            # a first CPU Sinkhorn run takes long enough that a warm-up would double the wait
            dt, v = time_loss(name, shape, device, args.repeats)
            extra = ""
            if device.type == "cuda" and name.startswith("sinkhorn"):
                extra = f"   peak CUDA memory {cuda_sinkhorn_memory(name, shape, device):8.1f} MiB"
            print(f"{name:12s} {dt * 1e3:10.1f} ms   value {v:.4g}{extra}")

    B, T, C, H, W = shape
    dense = 4 * (H * W) ** 2 * 4 * B * T * C / 2**30
    print(
        f"\n(dense geomloss tensorized would hold 4 cost matrices of ({H * W})^2 floats per frame: {dense:.0f} GiB)"
    )
    if not args.no_geomloss:
        print(
            "\n== grid Sinkhorn vs geomloss SamplesLoss (tensorized), 8/12/16 grids, blur",
            BLURS,
            "==",
        )
        for dtype, (rel, n, blur) in geomloss_errors().items():
            print(f"{dtype}: largest relative error {rel:.2e} (at {n}x{n}, blur {blur})")


if __name__ == "__main__":
    main()
