"""Why does the default fit predict the ego footprint at ~0.65? Small, one-factor-at-a-time runs.

Each variant trains the default model (configs/default.yaml: PredRNN++ [16, 16], filter 3,
patch 4, L1, identity head, Adam 1e-3) with a plain loop that reproduces ``OGMTask.training_step``
(same loss frames, scheduled-sampling mask, total-norm gradient clipping) and reports, on a fixed
val batch rolled out closed loop (context 5, horizon 5):

* ``ego``: mean prediction over the ego footprint (cells at 1.0 in every target frame of the
  batch), future frames only;
* ``occ%``: share of future cells predicted >= 2/3 (the occupied category) vs the ground truth;
* ``mse``: future-frame MSE of the clamped prediction, and the same for Persistence;
* ``clip%``: share of steps whose total gradient norm exceeded the clip value (and the median norm).

Usage (CPU, a few minutes per variant on a busy 2-core machine)::

    OMP_NUM_THREADS=1 python docs/results/scripts/diagnose_first_model.py --steps 300 \
        --variants base overfit noclip sigmoid future teacher lr3e-3
    python docs/results/scripts/diagnose_first_model.py --ckpt runs/ablation/default-search/*/checkpoints/last.ckpt

``overfit`` trains on a single batch (the classic capacity check); the others on the train split.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, field, replace

import torch

from ogm_lightning.data import SyntheticConfig
from ogm_lightning.data.datamodule import OGMDataModule
from ogm_lightning.models import ScheduledSampling
from ogm_lightning.training.task import OGMTask

OCCUPIED = 2 / 3


@dataclass
class Variant:
    """One training setting (the default, with one factor changed)."""

    overfit: bool = False
    clip: float | None = 1.0
    activation: str = "identity"
    loss: str = "l1"
    loss_frames: str = "all"
    sampling: ScheduledSampling = field(
        default_factory=lambda: ScheduledSampling("linear", 1.0, 0.0, 400)
    )
    lr: float = 1e-3
    num_hidden: tuple[int, ...] = (16, 16)
    patch_size: int = 4


VARIANTS: dict[str, Variant] = {
    "base": Variant(),
    "overfit": Variant(overfit=True),
    "overfit_lr1e-2": Variant(overfit=True, lr=1e-2),
    "noclip": Variant(clip=None),
    "sigmoid": Variant(activation="sigmoid"),
    "future": Variant(loss_frames="future"),
    "teacher": Variant(sampling=ScheduledSampling("teacher")),
    "closed": Variant(sampling=ScheduledSampling("none")),
    "lr3e-3": Variant(lr=3e-3),
    "lr1e-2": Variant(lr=1e-2),
    "patch2": Variant(patch_size=2),
    "wide32": Variant(num_hidden=(32, 32)),
    "mse": Variant(loss="mse"),
}


def build(v: Variant) -> OGMTask:
    heads = [
        {"name": "occupancy", "channels": ["occupancy"], "activation": v.activation, "loss": v.loss}
    ]
    backbone = {
        "name": "predrnnpp",
        "num_hidden": list(v.num_hidden),
        "filter_size": 3,
        "patch_size": v.patch_size,
    }
    return OGMTask(
        backbone=backbone, heads=heads, loss_frames=v.loss_frames, sampling=v.sampling, lr=v.lr
    )


@torch.no_grad()
def evaluate(task: OGMTask, batch: tuple[torch.Tensor, torch.Tensor]) -> dict[str, float]:
    """Closed-loop rollout of one batch ``(B, 10, 1, H, W)``; statistics of the future frames."""
    task.eval()
    inputs, target = batch[0], batch[1]
    preds, _ = task(inputs, targets=target)
    c = task.context
    fut_p, fut_t = preds[:, c - 1 :, 0], target[:, c:, 0]
    ego = (target[:, :, 0] == 1.0).all(dim=1).all(dim=0)  # (H, W): occupied everywhere, always
    last = target[:, c - 1 : c, 0].expand_as(fut_t)
    task.train()
    per_frame = preds[:, :, 0][..., ego].mean(dim=(0, 2))  # (T - 1,): frames 1 … T − 1
    return {
        "ego": fut_p[..., ego].mean().item(),
        "ego_frames": " ".join(f"{x:.2f}" for x in per_frame.tolist()),
        "ego_cells": int(ego.sum()),
        "raw_min": fut_p.min().item(),
        "raw_max": fut_p.max().item(),
        "occ_pred": (fut_p >= OCCUPIED).float().mean().item() * 100,
        "occ_gt": (fut_t >= OCCUPIED).float().mean().item() * 100,
        "mse": (fut_p.clamp(0, 1) - fut_t).pow(2).mean().item(),
        "mse_pers": (last - fut_t).pow(2).mean().item(),
    }


def train(v: Variant, steps: int, dm: OGMDataModule, val_batch, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    task = build(v)
    opt = torch.optim.Adam(task.parameters(), lr=v.lr)
    loader = dm.train_dataloader()
    fixed = next(iter(loader))
    norms, clipped, step, t0 = [], 0, 0, time.perf_counter()
    while step < steps:
        for batch in [fixed] * len(loader) if v.overfit else loader:
            if step >= steps:
                break
            inputs, target = batch[0], batch[1]
            b, t = inputs.shape[:2]
            mask = task.sampling.mask(b, t, task.context, step)
            preds, logits = task(inputs, targets=target, sampling_mask=mask)
            loss, _ = task.compute_loss(preds, logits, target[:, 1:])
            opt.zero_grad()
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(
                task.parameters(), v.clip if v.clip is not None else float("inf")
            )
            norms.append(norm.item())
            clipped += int(v.clip is not None and norm.item() > v.clip)
            opt.step()
            step += 1
    out = evaluate(task, fixed if v.overfit else val_batch)
    out.update(
        steps=steps,
        secs=time.perf_counter() - t0,
        clip_pct=100 * clipped / steps,
        norm_median=statistics.median(norms),
        last_loss=loss.item(),
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--variants", nargs="+", default=["base", "overfit"], choices=list(VARIANTS))
    ap.add_argument("--decay-steps", type=int, default=None, help="scale the linear schedule")
    ap.add_argument(
        "--ckpt",
        nargs="+",
        default=[],
        help="instead of training, evaluate these checkpoints (e.g. the search's last.ckpt files)",
    )
    args = ap.parse_args()
    dm = OGMDataModule(synthetic=SyntheticConfig(world="evidential"), validate="header")
    dm.prepare_data()
    dm.setup("fit")
    val_batch = next(iter(dm.val_dataloader()))
    print(
        "variant | steps | secs | ego | occ% pred/gt | raw min..max | mse (pers) | clip% | "
        "median |g| | last loss | ego per frame"
    )
    for path in args.ckpt:
        task = OGMTask.load_from_checkpoint(path, map_location="cpu")
        r = evaluate(task, val_batch)
        print(
            f"{path} | ego {r['ego']:.3f} ({r['ego_cells']} cells) | occ% "
            f"{r['occ_pred']:.2f}/{r['occ_gt']:.2f} | {r['raw_min']:.2f}..{r['raw_max']:.2f} | "
            f"mse {r['mse']:.4f} ({r['mse_pers']:.4f}) | ego per frame: {r['ego_frames']}",
            flush=True,
        )
    for name in [] if args.ckpt else args.variants:
        v = VARIANTS[name]
        if args.decay_steps is not None and v.sampling.mode == "linear":
            v = replace(v, sampling=replace(v.sampling, decay_steps=args.decay_steps))
        r = train(v, args.steps, dm, val_batch)
        print(
            f"{name} | {r['steps']} | {r['secs']:.0f} | {r['ego']:.3f} ({r['ego_cells']} cells) | "
            f"{r['occ_pred']:.2f}/{r['occ_gt']:.2f} | {r['raw_min']:.2f}..{r['raw_max']:.2f} | "
            f"{r['mse']:.4f} ({r['mse_pers']:.4f}) | {r['clip_pct']:.0f} | "
            f"{r['norm_median']:.3f} | {r['last_loss']:.4f} | ego per frame 1..T-1: {r['ego_frames']}",
            flush=True,
        )


if __name__ == "__main__":
    main()
