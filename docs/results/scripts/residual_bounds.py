"""Which bound of the residual correction learns: a small, fixed-budget probe on the default world.

Each bound of :data:`~ogm_lightning.models.output_modes.RESIDUAL_BOUNDS` trains the same reduced
model (PredRNN++ [8, 8], filter 3, patch 8, ``model.output: residual``, L1 on all frames, Adam,
closed loop after the context, the same seed and batches), then scores the future frames of the
first val batches closed loop against Persistence: skill in MSE and in AP (the occupied class),
and the share of cells whose prediction moved off the anchor by more than 0.05.

Usage (a few minutes on a busy 2-core machine)::

    OMP_NUM_THREADS=1 python docs/results/scripts/residual_bounds.py --steps 60 --lr 0.01
"""

from __future__ import annotations

import argparse
import functools
import time

import torch

from ogm_lightning.data import SyntheticConfig
from ogm_lightning.data.datamodule import OGMDataModule
from ogm_lightning.metrics.grid_metrics import MSE, AveragePrecision
from ogm_lightning.metrics.skill import skill_score
from ogm_lightning.models import PredRNNpp
from ogm_lightning.models.output_modes import RESIDUAL_BOUNDS
from ogm_lightning.training.task import OGMTask


def run(
    bound: str, steps: int, lr: float, train: list, val: list, seed: int = 0
) -> dict[str, float]:
    torch.manual_seed(seed)
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[8, 8], filter_size=3, patch_size=8),
        output="residual",
        output_bound=bound,
        lr=lr,
    )
    opt = torch.optim.Adam(task.parameters(), lr=lr)
    c = task.context
    t0 = time.perf_counter()
    first = last = float("nan")
    for step in range(steps):
        inputs, target = train[step % len(train)][:2]
        mask = torch.zeros(inputs.shape[0], inputs.shape[1] - 2, dtype=torch.bool)
        mask[:, : c - 1] = True  # ground truth inside the context, closed loop after it
        preds, logits = task(inputs, sampling_mask=mask)
        loss, _ = task.compute_loss(preds, logits, target[:, 1:])
        opt.zero_grad()
        loss.backward()
        opt.step()
        last = float(loss.detach())
        first = last if step == 0 else first
    mse, mse_p = MSE(), MSE()
    ap, ap_p = AveragePrecision(100), AveragePrecision(100)
    moved = []
    task.eval()
    with torch.no_grad():
        for inputs, target, *_ in val:
            preds, _ = task(inputs)
            fut_p, fut_t = preds[:, c - 1 :, 0].clamp(0, 1), target[:, c:, 0]
            pers = target[:, c - 1 : c, 0].expand_as(fut_t)
            mse.update(fut_p, fut_t)
            mse_p.update(pers, fut_t)
            ap.update(fut_p, fut_t)
            ap_p.update(pers, fut_t)
            moved.append(((fut_p - pers).abs() > 0.05).float().mean())
    return {
        "first_loss": first,
        "last_loss": last,
        "skill_mse": float(skill_score(mse.compute()["value"], mse_p.compute()["value"], False)),
        "skill_ap": float(skill_score(ap.compute()["value"], ap_p.compute()["value"], True)),
        "moved_pct": 100 * float(torch.stack(moved).mean()),
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--lr", type=float, default=0.01)
    ap.add_argument("--train-batches", type=int, default=8)
    ap.add_argument("--val-batches", type=int, default=2)
    ap.add_argument("--bounds", nargs="+", default=sorted(RESIDUAL_BOUNDS))
    ap.add_argument("--seed", type=int, default=0, help="the model's initialisation seed")
    args = ap.parse_args()
    dm = OGMDataModule(synthetic=SyntheticConfig(), batch_size=8, context=5, horizon=5)
    dm.prepare_data()
    dm.setup("fit")
    torch.manual_seed(0)
    train = [b for _, b in zip(range(args.train_batches), dm.train_dataloader())]
    val = [b for _, b in zip(range(args.val_batches), dm.val_dataloader())]
    print(
        f"{args.steps} steps, lr {args.lr}, seed {args.seed}, {len(train)} train batches cycled, "
        f"{len(val)} val"
    )
    print(
        "| bound | loss step 1 | loss last | val skill MSE | val skill AP | cells moved > 0.05 (%) | s |"
    )
    print("|---|---|---|---|---|---|---|")
    for bound in args.bounds:
        r = run(bound, args.steps, args.lr, train, val, args.seed)
        print(
            f"| {bound} | {r['first_loss']:.4f} | {r['last_loss']:.4f} | {r['skill_mse']:+.3f} | "
            f"{r['skill_ap']:+.3f} | {r['moved_pct']:.1f} | {r['seconds']:.0f} |"
        )


if __name__ == "__main__":
    main()
