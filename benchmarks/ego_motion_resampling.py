"""How to resample the ego-motion baseline: bilinear, nearest or forward splatting.

Generates a small evidential data set (only ``test_long`` counts: 5 observed frames, 15
predicted), applies :func:`~ogm_lightning.models.ego_motion.ego_motion_baseline` with each
resampling mode, with the shift estimated from the context grids (the worlds store no poses yet)
as an integer (where the three modes coincide) or refined to a fraction of a cell, and scores every variant and Persistence with
the project's metrics at T = 5 and 15: occupancy MSE, object recall (vehicles, pedestrians,
cyclists; the ego footprint left out), object precision. Prints one markdown table, mean ± std
over sequences where the metric has one.

    python benchmarks/ego_motion_resampling.py --sequences 200
    python benchmarks/ego_motion_resampling.py --root ~/.cache/ogm_lightning/<key>  # a data set

The data set is written once under ``--cache`` and reused; ``--root`` scores the ``test_long``
split of an existing data set instead.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ogm_lightning.channels import CHANNEL_INDEX, STORAGE_SCALE
from ogm_lightning.data.format import load_manifest, open_split
from ogm_lightning.data.generate import SyntheticConfig, generate_dataset
from ogm_lightning.metrics.functional import mse
from ogm_lightning.metrics.object_precision import ObjectPrecision
from ogm_lightning.metrics.objects import ObjectRecall
from ogm_lightning.models.ego_motion import RESAMPLING_MODES, ego_motion_baseline

CONTEXT, HORIZON, HORIZONS = 5, 15, (5, 15)
CLASSES = ("vehicle", "pedestrian", "cyclist")


def dataset(cache: Path, sequences: int, seed: int) -> Path:
    cfg = SyntheticConfig(
        world="evidential", train=1, val=1, test=1, test_long=sequences, seed=seed
    )
    root = cache / f"evidential-{cfg.cache_key()}"
    if not (root / "manifest.json").exists():
        generate_dataset(cfg, root, workers=1, progress=False)
    return root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sequences", type=int, default=200, help="test_long windows")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/ogm_ego_motion_benchmark"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=20)
    ap.add_argument("--root", type=Path, default=None, help="score this data set's test_long")
    args = ap.parse_args()
    torch.set_num_threads(1)

    t0 = time.time()
    root = args.root or dataset(args.cache, args.sequences, args.seed)
    manifest = load_manifest(root)
    data = open_split(manifest, "test_long")
    ego = manifest.ego_mask()
    print(
        f"data: {len(data)} test_long windows of {data.shape[1]} frames, {time.time() - t0:.0f} s"
    )

    # an integer shift moves every cell by whole cells: the three modes give the same grid
    variants: list[tuple[str, dict]] = [
        ("Persistence", {}),
        ("integer shift (any mode)", {"mode": "nearest", "subcell": False}),
    ]
    for mode in RESAMPLING_MODES:
        variants.append((f"{mode}, sub-cell shift", {"mode": mode, "subcell": True}))

    def metrics() -> dict:
        return {
            h: {
                "recall": ObjectRecall(CLASSES, ego_mask=ego),
                "precision": ObjectPrecision(ego_mask=ego),
                "mse": [],
            }
            for h in HORIZONS
        }

    scores = {name: metrics() for name, _ in variants}
    sem = [CHANNEL_INDEX[c] for c in CLASSES]
    t1 = time.time()
    for start in range(0, len(data), args.batch):
        x = torch.from_numpy(np.array(data[start : start + args.batch])).float() / STORAGE_SCALE
        context, future = x[:, :CONTEXT], x[:, CONTEXT : CONTEXT + HORIZON]
        for name, kw in variants:
            if kw:
                pred = ego_motion_baseline(context, HORIZON, **kw)
            else:
                pred = context[:, -1:].expand_as(future)
            for h in HORIZONS:
                p, t = pred[:, h - 1, 0], future[:, h - 1, 0]
                s = scores[name][h]
                s["recall"].update(
                    p.unsqueeze(1), t.unsqueeze(1), future[:, h - 1, sem].unsqueeze(1)
                )
                s["precision"].update(p.unsqueeze(1), t.unsqueeze(1))
                s["mse"] += [float(mse(p[i], t[i])) for i in range(len(p))]
    print(f"scored {len(variants)} variants in {time.time() - t1:.0f} s\n")

    print("| variant | T | MSE ×10⁻² | object recall % | object precision % |")
    print("|---|---|---|---|---|")
    for name, _ in variants:
        for h in HORIZONS:
            s = scores[name][h]
            m = np.asarray(s["mse"]) * 100
            r, pr = s["recall"].compute(), s["precision"].compute()
            print(
                f"| {name} | {h} | {m.mean():.2f} ± {m.std(ddof=1):.2f} "
                f"| {100 * float(r['value']):.1f} ({100 * float(r['mean']):.1f} ± "
                f"{100 * float(r['std']):.1f}) "
                f"| {100 * float(pr['value']):.1f} ({100 * float(pr['mean']):.1f} ± "
                f"{100 * float(pr['std']):.1f}) |"
            )
    print(
        "\nrecall and precision: pooled over objects (mean ± std over sequences); MSE: mean ± std "
        "over sequences; occupancy channel; the ego footprint left out of the object metrics"
    )


if __name__ == "__main__":
    main()
