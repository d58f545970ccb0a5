"""Gradient norms of the two terms of Sinkhorn + L1 on real batches of the evidential world.

``python docs/results/scripts/sinkhorn_l1_balance.py [--batches 4] [--warmup 0] [--out FILE.json]``

For the default model of ``configs/default.yaml`` (PredRNN++, 2 layers of 16, 3x3 filters, patch
4) and a few training batches of a freshly generated evidential-world data set (128x128 grids, the
study's 10-frame windows, batch 8), this computes, per batch, the values of

- the L1 term (mean absolute error per cell),
- the Sinkhorn term at blur 1 in unit-square coordinates (``coordinates: unit``, the default),
- the Sinkhorn term at blur 1 in cell-index coordinates (``coordinates: cells``),

and the L2 norm of each term's gradient with respect to all model parameters, as the training step
sees them (every output frame 1 ... T-1 scored, closed-loop rollout). ``--warmup N`` first trains
the model N steps with L1 (Adam, lr 1e-3), so the norms can also be read on a model that already
predicts the static scene. Prints a table and writes the numbers to JSON.
"""

from __future__ import annotations

import argparse
import functools
import json
import platform
import statistics
import tempfile
from pathlib import Path

import torch

from ogm_lightning.data import OGMDataModule
from ogm_lightning.data.generate import SyntheticConfig, generate_dataset
from ogm_lightning.losses import build_loss
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.task import OGMTask

TERMS = {
    "l1": {"name": "l1"},
    "sinkhorn_unit_blur1": {"name": "sinkhorn", "blur": 1.0, "coordinates": "unit"},
    "sinkhorn_cells_blur1": {"name": "sinkhorn", "blur": 1.0, "coordinates": "cells"},
}


def grad_norm(loss: torch.Tensor, params: list[torch.nn.Parameter]) -> float:
    """L2 norm of ``d loss / d params`` over all parameters (unused ones count as 0)."""
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    sq = sum(float(g.double().pow(2).sum()) for g in grads if g is not None)
    return sq**0.5


def measure(batches: int, warmup: int, seed: int) -> dict:
    """Per-batch values and gradient norms of every term of :data:`TERMS`."""
    torch.manual_seed(seed)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = SyntheticConfig(
            world="evidential", train=max(8 * (batches + warmup), 16), val=2, test=2, test_long=2
        )
        generate_dataset(cfg, Path(tmp) / "ev", workers=0, progress=False)
        dm = OGMDataModule(root=str(Path(tmp) / "ev"), batch_size=8)
        dm.setup("fit")
        # the default model (configs/backbone/predrnnpp_cpu.yaml) and head of configs/default.yaml
        task = OGMTask(backbone=functools.partial(PredRNNpp, num_hidden=[16, 16], filter_size=3))
        params = [p for p in task.parameters() if p.requires_grad]
        losses = {k: build_loss(v) for k, v in TERMS.items()}
        loader = iter(dm.train_dataloader())
        if warmup:
            opt = torch.optim.Adam(params, lr=1e-3)
            for _ in range(warmup):
                inputs, target = next(loader)
                preds, _ = task(inputs)
                loss = losses["l1"](preds, target[:, 1:])
                opt.zero_grad()
                loss.backward()
                opt.step()
        rows = []
        for _ in range(batches):
            inputs, target = next(loader)
            preds, _ = task(inputs)
            row = {}
            for name, fn in losses.items():
                value = fn(preds, target[:, 1:])
                row[name] = {"value": float(value.detach()), "grad_norm": grad_norm(value, params)}
            rows.append(row)
    return {"rows": rows, "grid": list(preds.shape[-2:]), "batch": int(inputs.shape[0])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=0, help="L1 training steps before measuring")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    res = measure(args.batches, args.warmup, args.seed)
    med = {
        name: {
            k: statistics.median(r[name][k] for r in res["rows"]) for k in ("value", "grad_norm")
        }
        for name in TERMS
    }
    l1 = med["l1"]
    print(f"warmup {args.warmup} L1 steps; {args.batches} batches of {res['batch']}; medians")
    print(f"{'term':24s} {'value':>12s} {'grad norm':>12s} {'value/L1':>10s} {'grad/L1':>10s}")
    for name, m in med.items():
        print(
            f"{name:24s} {m['value']:12.4g} {m['grad_norm']:12.4g} "
            f"{m['value'] / l1['value']:10.3g} {m['grad_norm'] / l1['grad_norm']:10.3g}"
        )
    res.update(
        median=med,
        warmup=args.warmup,
        torch=torch.__version__,
        machine=f"{platform.machine()} {platform.processor()} ({torch.get_num_threads()} threads)",
    )
    if args.out:
        args.out.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
