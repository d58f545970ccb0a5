"""The ``backbones`` section of ``benchmarks/run.py``: every registered backbone at its CPU preset
and at its paper-size preset (``configs/backbone/<name>[_cpu].yaml``).

Each (backbone, size) runs in its own process (``python benchmarks/backbones.py NAME SIZE ...``),
so its peak RSS is its own. Per sequence of 128×128 occupancy frames it reports:

* ``params``;
* ``GMAC/seq``: analytic multiply-accumulates of one 5 → 5 training forward (10 frames), counted
  from the shapes of every convolution, linear layer and attention product (elementwise gate
  maths not counted);
* ``train seq/s``: forward, backward and Adam on 5 → 5 with a scheduled-sampling mask;
* ``infer seq/s``: the 5 → 15 closed-loop rollout under ``inference_mode``;
* ``peak RSS MiB`` of the process;
* ``% matmul peak``: the training step's ``3 × 2 × MACs`` per second against the float32 GEMM
  rate timed in the parent run.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

GRID = 128


def _preset(name: str, size: str):
    """The backbone factory of ``configs/backbone/<name>[_cpu].yaml`` (its class_path form)."""
    import yaml

    from ogm_lightning.models.factory import factory_from_config

    stem = name if size == "paper" else f"{name}_cpu"
    cfg = yaml.safe_load((REPO / "configs" / "backbone" / f"{stem}.yaml").read_text())
    return factory_from_config(cfg["model"]["backbone"], where=f"configs/backbone/{stem}.yaml")


def count_macs(model, frames, context: int) -> int:
    """Multiply-accumulates of one forward: hooks on Conv2d / Linear, and the attention's
    ``scaled_dot_product_attention`` calls (``L_q · L_k · (d_qk + d_v)`` per batch entry)."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    total = 0

    def conv_hook(m, inp, out):
        nonlocal total
        k = m.kernel_size[0] * m.kernel_size[1]
        total += out.numel() * (m.in_channels // m.groups) * k

    def linear_hook(m, inp, out):
        nonlocal total
        total += out.numel() * m.in_features

    handles = []
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            handles.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            handles.append(m.register_forward_hook(linear_hook))
    sdpa = F.scaled_dot_product_attention

    def counted(q, k, v, *a, **kw):
        nonlocal total
        batch = q.numel() // (q.shape[-2] * q.shape[-1])
        total += batch * q.shape[-2] * k.shape[-2] * (q.shape[-1] + v.shape[-1])
        return sdpa(q, k, v, *a, **kw)

    # the fused PredRNN++ cells call the convolutions functionally: count their plain step,
    # which runs the same convolutions through the modules
    fused = [m for m in model.modules() if getattr(m, "fused", False) is True]
    for m in fused:
        m.fused = False
    F.scaled_dot_product_attention = counted
    try:
        with torch.no_grad():
            model(frames, context)
    finally:
        F.scaled_dot_product_attention = sdpa
        for h in handles:
            h.remove()
        for m in fused:
            m.fused = True
    return total


def run_one(name: str, size: str, batch: int, repeats: int) -> dict:
    import torch

    from ogm_lightning.models import HeadSpec, ScheduledSampling, build_network

    torch.manual_seed(0)
    model = build_network(_preset(name, size), ["occupancy"], ["occupancy"], [HeadSpec(1)], context=5)
    params = sum(p.numel() for p in model.parameters())
    macs = count_macs(model.eval(), torch.rand(1, 10, 1, GRID, GRID), 5)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.rand(batch, 10, 1, GRID, GRID)
    long = torch.rand(batch, 20, 1, GRID, GRID)
    sampling = ScheduledSampling()

    def train() -> None:
        mask = sampling.mask(batch, 10, 5, step=100)
        pred = model(x, 5, sampling_mask=mask)
        loss = (pred - x[:, 1:]).abs().mean()
        loss = loss + sum(model.auxiliary_losses(pred, x[:, 1:]).values())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def infer() -> None:
        model.eval()
        with torch.inference_mode():
            model(long, 5)
        model.train()

    times: dict[str, list[float]] = {"train": [], "infer": []}
    train(), infer()  # warm-up
    for _ in range(repeats):
        for key, fn in (("train", train), ("infer", infer)):
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
    t_train = statistics.median(times["train"])
    t_infer = statistics.median(times["infer"])
    return {
        "params": params,
        "gmac_seq": macs / 1e9,
        "train_seq_s": batch / t_train,
        "infer_seq_s": batch / t_infer,
        "train_flops_s": 6 * macs * batch / t_train,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "batch": batch,
    }


def analytic(name: str, size: str) -> dict:
    """Parameters and MACs per sequence without running anything: the model and a 10-frame
    sequence on the ``meta`` device (shapes only)."""
    import torch

    from ogm_lightning.models import HeadSpec, build_network

    with torch.device("meta"):
        model = build_network(_preset(name, size), ["occupancy"], ["occupancy"], [HeadSpec(1)])
        macs = count_macs(model.eval(), torch.empty(1, 10, 1, GRID, GRID), 5)
    return {"params": sum(p.numel() for p in model.parameters()), "gmac_seq": macs / 1e9}


def bench_backbones(
    q: bool, peak: float, names: list[str], sizes: list[str], time_paper: bool = False
) -> list[dict]:
    """One subprocess per (backbone, size), with this process's torch thread count; rows for
    ``run.py``'s table. Paper sizes are timed only with ``time_paper`` (minutes per step on a
    CPU); otherwise their rows hold the analytic columns."""
    import torch

    threads = torch.get_num_threads()
    rows = []
    for size in sizes:
        for name in names:
            if size == "paper" and not time_paper:
                r = analytic(name, size)
                rows.append(
                    {
                        "backbone": name,
                        "size": size,
                        "params M": r["params"] / 1e6,
                        "GMAC/seq": r["gmac_seq"],
                        "note": "not timed (--time-paper)",
                    }
                )
                continue
            batch = 1 if size == "paper" or q else 4
            repeats = 1 if q or size == "paper" else 3
            cmd = [sys.executable, __file__, name, size, str(batch), str(repeats), str(threads)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                rows.append({"backbone": name, "size": size, "error": proc.stderr[-200:]})
                continue
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append(
                {
                    "backbone": name,
                    "size": size,
                    "batch": r["batch"],
                    "params M": r["params"] / 1e6,
                    "GMAC/seq": r["gmac_seq"],
                    "train seq/s": r["train_seq_s"],
                    "5->15 seq/s": r["infer_seq_s"],
                    "peak RSS MiB": r["peak_rss_mib"],
                    "% matmul peak": 100 * r["train_flops_s"] / peak,
                }
            )
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("name")
    ap.add_argument("size", choices=("cpu", "paper"))
    ap.add_argument("batch", type=int)
    ap.add_argument("repeats", type=int)
    ap.add_argument("threads", type=int)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    print(json.dumps(run_one(a.name, a.size, a.batch, a.repeats)))
