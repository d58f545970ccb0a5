"""The README's first picture: one test_long sequence of the default data set, its ground truth,
Persistence (the last observed frame), the ego-motion baseline (the last frame moved by the ego's
motion extrapolated from the context poses) and the default model's prediction, 1, 5, 10 and 15
frames ahead.

    python docs/results/scripts/readme_figure.py CKPT DATA_DIR OUT.png [--index I]

``DATA_DIR`` is the data set the checkpoint was trained on (``~/.cache/ogm_lightning/datasets/…``);
its ``test_long.npy`` and ``test_long.poses.npy`` are read directly (uint8 / STORAGE_SCALE).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ogm_lightning.channels import STORAGE_SCALE
from ogm_lightning.data.geometry import relative_pose
from ogm_lightning.evaluation import get_baseline
from ogm_lightning.training.task import OGMTask
from ogm_lightning.viz import ego_box, prediction_grid, save_png


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("ckpt")
    ap.add_argument("data")
    ap.add_argument("out")
    ap.add_argument("--index", type=int, default=0)
    args = ap.parse_args()
    root = Path(args.data)
    manifest = json.loads((root / "manifest.json").read_text())
    seq = np.load(root / "test_long.npy", mmap_mode="r")[args.index]
    frames = torch.from_numpy(np.asarray(seq, dtype=np.float32) / STORAGE_SCALE)[None]
    raw_poses = np.load(root / "test_long.poses.npy", mmap_mode="r")[args.index]
    poses = torch.from_numpy(relative_pose(raw_poses[0], np.asarray(raw_poses)).astype(np.float32))
    poses = poses[None, : frames.shape[1]]
    task = OGMTask.load_from_checkpoint(args.ckpt, map_location="cpu").eval()
    task.net.heads.mode.cell_size = float(manifest["cell_size"])
    ctx = task.context
    occ = frames[:, :, :1]
    with torch.no_grad():
        preds, _ = task(occ, poses=poses)
    future = frames.shape[1] - ctx
    gt = occ[0, ctx:, 0].numpy()
    model = preds[0, ctx - 1 :, 0].clamp(0, 1).numpy()
    persistence = np.repeat(occ[0, ctx - 1 : ctx, 0].numpy(), future, axis=0)
    ego_motion = get_baseline("ego_motion")(
        occ[:, :ctx], future, poses=poses, channels=["occupancy"], cell_size=manifest["cell_size"]
    )[0, :, 0].numpy()
    ego = manifest.get("ego")
    box = None
    if ego:
        box = ego_box(
            tuple(manifest["grid_shape"]),
            length_m=ego["length_m"],
            width_m=ego["width_m"],
            cell_size=manifest["cell_size"],
        )
    rgb = prediction_grid(
        occ[0, :ctx, 0].numpy(),
        gt,
        {"Persistence": persistence, "ego motion": ego_motion, f"default ({task.output})": model},
        steps=[1, 5, 10, 15],
        ego=box,
        scale=1,
    )
    save_png(args.out, rgb)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
