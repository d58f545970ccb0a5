"""Time one PredRNN++ training step (forward + backward + Adam) at the default and study configs.

Prints seconds per step, sequences per second and, on CUDA, peak memory. Figures depend on the
machine and its load: compare ratios measured in one run.

    python benchmarks/bench_model.py [--device cpu|cuda] [--repeats 3] [--configs default study]
"""

from __future__ import annotations

import argparse
import time

import torch

from ogm_lightning.models import PredRNNpp, ScheduledSampling

CONFIGS = {
    # configs/default.yaml
    "default": {"num_hidden": [16, 16], "filter_size": 3, "patch_size": 4, "batch": 8},
    # configs/experiment/study_gpu.yaml
    "study": {"num_hidden": [64, 64, 64, 64], "filter_size": 5, "patch_size": 4, "batch": 16},
}


def step_time(
    cfg: dict, device: torch.device, repeats: int, frames: int = 10, context: int = 5
) -> tuple[float, float]:
    model = PredRNNpp(1, 1, cfg["num_hidden"], cfg["filter_size"], cfg["patch_size"]).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.rand(cfg["batch"], frames, 1, 128, 128, device=device)
    sampling = ScheduledSampling()
    times = []
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    for i in range(repeats + 1):  # the first step warms up kernels and allocators
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        mask = sampling.mask(x.shape[0], frames, context, step=i, device=device)
        pred = model(x, context, sampling_mask=mask)
        loss = (pred - x[:, 1:]).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        if i:
            times.append(time.perf_counter() - t0)
    peak = (
        torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else float("nan")
    )
    return min(times), peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    args = ap.parse_args()
    device = torch.device(args.device)
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    for name in args.configs:
        cfg = CONFIGS[name]
        t, peak = step_time(cfg, device, args.repeats)
        params = sum(
            p.numel()
            for p in PredRNNpp(
                1, 1, cfg["num_hidden"], cfg["filter_size"], cfg["patch_size"]
            ).parameters()
        )
        print(
            f"{name:8s} hidden={cfg['num_hidden']} k={cfg['filter_size']} p={cfg['patch_size']} "
            f"batch={cfg['batch']}×10 frames: {t:.3f} s/step, {cfg['batch'] / t:.1f} seq/s, "
            f"{params / 1e6:.2f} M params, peak {peak:.0f} MiB"
        )


if __name__ == "__main__":
    main()
