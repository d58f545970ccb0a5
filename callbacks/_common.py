"""Plumbing shared by the visual callbacks: where files go, how media reach the loggers, which
sequences are drawn, and the no-grad rollouts of the model on them.

Media go to ``<run_dir>/media/<kind>/…`` and tables to ``<run_dir>/tables/…``, where ``run_dir``
is the task's ``run_dir`` (set by the CLI) or else ``trainer.default_root_dir``. Every file is
written whatever the logger; a logger that can take media also gets them: W&B through
``WandbLogger.log_image`` / ``log_video`` / ``log_table`` (``wandb.Image``, ``wandb.Video``,
``wandb.Table``), TensorBoard through ``experiment.add_image`` / ``add_text``. CSV loggers and
``logger=False`` get nothing and never fail.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.loggers import WandbLogger
from lightning.pytorch.utilities import rank_zero_warn
from torch import Tensor

from ogm_lightning import viz
from ogm_lightning.channels import DEFAULT_EGO_FOOTPRINT_M, SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError
from ogm_lightning.training.loggers import tensorboard_experiment

EGO_MODES = ("auto", True, False)


# --------------------------------------------------------------------------- where files go
def run_dir(trainer: L.Trainer, pl_module: L.LightningModule) -> Path:
    """The task's ``run_dir`` when the CLI set one, else ``trainer.default_root_dir``.

    (``trainer.log_dir`` is a collective call, so it is not used from rank-zero-only code.)
    """
    rd = getattr(pl_module, "run_dir", None)
    return Path(rd) if rd else Path(trainer.default_root_dir)


def media_path(trainer: L.Trainer, pl_module: L.LightningModule, kind: str, name: str) -> Path:
    """``<run_dir>/media/<kind>/<name>`` (parents created)."""
    p = run_dir(trainer, pl_module) / "media" / kind / name
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def table_path(trainer: L.Trainer, pl_module: L.LightningModule, name: str) -> Path:
    """``<run_dir>/tables/<name>`` (parents created)."""
    p = run_dir(trainer, pl_module) / "tables" / name
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


# --------------------------------------------------------------------------- loggers
def log_images(
    trainer: L.Trainer,
    key: str,
    images: Sequence[np.ndarray],
    *,
    captions: Sequence[str] | None = None,
) -> None:
    """Send RGB images ``(H, W, 3)`` uint8 to every logger that takes media."""
    step = trainer.global_step
    for lg in trainer.loggers:
        if isinstance(lg, WandbLogger):
            kwargs = {"caption": list(captions)} if captions is not None else {}
            lg.log_image(key=key, images=list(images), step=step, **kwargs)
            continue
        exp = tensorboard_experiment(lg)
        if exp is not None:
            for i, img in enumerate(images):
                tag = key if len(images) == 1 else f"{key}/{i}"
                exp.add_image(tag, img, global_step=step, dataformats="HWC")


def log_gif(trainer: L.Trainer, key: str, path: Path, *, caption: str | None = None) -> None:
    """Send a GIF file as ``wandb.Video`` to W&B loggers (others keep the file only)."""
    for lg in trainer.loggers:
        if isinstance(lg, WandbLogger):
            kwargs = {"caption": [caption]} if caption is not None else {}
            lg.log_video(key=key, videos=[str(path)], step=trainer.global_step, **kwargs)


# --------------------------------------------------------------------------- data and model
def datamodule_of(trainer: L.Trainer, where: str) -> Any:
    """The trainer's data module; it must serve ``dataset(split, frames)`` and a ``manifest``."""
    dm = getattr(trainer, "datamodule", None)
    if dm is None or not hasattr(dm, "dataset") or getattr(dm, "manifest", None) is None:
        raise ConfigError(
            f"{where} draws sequences from the data set, so it needs an OGMDataModule "
            f"(trainer.datamodule with .dataset(split, frames) and .manifest); got {type(dm).__name__}"
        )
    return dm


def split_frames(dm: Any, split: str) -> int:
    """Frames per sequence for ``split``: :meth:`OGMDataModule.split_frames` (one definition)."""
    return int(dm.split_frames(split))


def check_split(dm: Any, split: str, num_sequences: int | None, frames: int, where: str) -> int:
    """Validate a split request against the manifest; returns the split's number of sequences."""
    splits = dm.manifest.splits
    if split not in splits:
        raise ConfigError(
            f"{where}: split {split!r} is not in the data set {dm.manifest.root} (splits: {', '.join(splits)})"
        )
    info = splits[split]
    if num_sequences is not None and num_sequences < 1:
        raise ConfigError(f"{where}: num_sequences must be >= 1, got {num_sequences}")
    if num_sequences is not None and num_sequences > info.num_sequences:
        raise ConfigError(
            f"{where}: num_sequences={num_sequences} but split {split!r} of {dm.manifest.root} has only "
            f"{info.num_sequences} sequences; ask for at most {info.num_sequences}"
        )
    if info.sequence_length < frames:
        raise ConfigError(
            f"{where}: split {split!r} holds {info.sequence_length}-frame sequences but {frames} frames "
            f"are needed (context {dm.context} + the predicted future); pick a longer split"
        )
    return int(info.num_sequences)


def pick_sequences(available: int, num: int, seed: int) -> list[int]:
    """``num`` distinct sequence indices out of ``available``, fixed by ``seed`` (sorted), so every
    epoch and every configuration trained on the same data set draws the same sequences."""
    rng = np.random.default_rng(seed)
    return sorted(int(i) for i in rng.choice(available, size=num, replace=False))


def predicted_index(pl_module: L.LightningModule, channel: str, where: str) -> int:
    """Index of ``channel`` in the heads' output, or a :class:`ConfigError` listing what is predicted."""
    chans = list(getattr(pl_module, "target_channels", []))
    if channel not in chans:
        raise ConfigError(
            f"{where}: channel {channel!r} is not predicted; the heads predict {chans}"
        )
    return chans.index(channel)


def semantic_indices(pl_module: L.LightningModule) -> tuple[list[int], list[str]]:
    """Positions and names of the semantic classes among the heads' channels."""
    chans = list(getattr(pl_module, "target_channels", []))
    pairs = [(i, c) for i, c in enumerate(chans) if c in SEMANTIC_CLASSES]
    return [i for i, _ in pairs], [c for _, c in pairs]


def ego_for(manifest: Any, mode: bool | str) -> tuple[int, int, int, int] | None:
    """The ego box to outline, from the manifest's ``ego`` field only: ``False`` none; ``"auto"``
    the manifest's footprint, none when the data hold no ego vehicle (``ego: null``); ``True``
    always, the default footprint (:data:`~ogm_lightning.channels.DEFAULT_EGO_FOOTPRINT_M`) where
    the manifest states none."""
    if mode not in EGO_MODES:
        raise ConfigError(f"ego must be one of {EGO_MODES}, got {mode!r}")
    if mode is False:
        return None
    ego = manifest.ego
    if ego is None:
        if mode == "auto":
            return None
        ego = DEFAULT_EGO_FOOTPRINT_M
    return viz.ego_box(
        tuple(manifest.grid_shape),
        length_m=float(ego[0]),
        width_m=float(ego[1]),
        cell_size=float(manifest.cell_size),
    )


def auto_scale(grid_shape: Sequence[int], scale: int | None) -> int:
    """Tile enlargement: as given, or enough to draw small grids at about 128 pixels."""
    if scale is not None:
        if scale < 1:
            raise ConfigError(f"scale must be >= 1, got {scale}")
        return int(scale)
    return max(1, 128 // max(1, int(grid_shape[0])))


def rollouts(
    trainer: L.Trainer,
    pl_module: L.LightningModule,
    dataset: Any,
    indices: Sequence[int],
    batch_size: int,
) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
    """Roll the model out on ``dataset[indices]`` without gradients, in eval mode.

    Yields ``(inputs (B, T, C_in, H, W), target (B, T, C_t, H, W), preds (B, T − 1, C_t, H, W))``
    on the module's device, ``preds`` clamped to [0, 1]; the module's train/eval mode is restored.
    """
    was_training = pl_module.training
    pl_module.eval()
    plugin = getattr(trainer, "precision_plugin", None)
    try:
        for start in range(0, len(indices), max(1, batch_size)):
            chunk = indices[start : start + max(1, batch_size)]
            items = [dataset[i] for i in chunk]
            x = torch.stack([it[0] for it in items]).to(pl_module.device)
            y = torch.stack([it[1] for it in items]).to(pl_module.device)
            poses = None
            if getattr(items[0], "poses", None) is not None:
                poses = torch.stack([it.poses for it in items]).to(pl_module.device)
            with torch.no_grad():
                if plugin is not None:
                    with plugin.forward_context():
                        preds, _ = pl_module(x, poses=poses)
                else:
                    preds, _ = pl_module(x, poses=poses)
            yield x, y, preds.float().clamp(0, 1)
    finally:
        pl_module.train(was_training)


# The last rollout per module: PredictionGrid and SemanticMaps (and a RolloutVideo on the same
# split) draw the same seeded sequences at the same moment, so they share one forward pass.
_ROLLOUT_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _weights_fingerprint(pl_module: L.LightningModule) -> float:
    """A cheap checksum of the parameters: a cached rollout is reused only with the same weights
    (``global_step`` alone would not see a checkpoint loaded for ``test``)."""
    with torch.no_grad():
        total = sum(
            (p.detach().double().sum() for p in pl_module.parameters()),
            torch.zeros((), dtype=torch.float64),
        )
    return float(total)


def collect(
    trainer: L.Trainer,
    pl_module: L.LightningModule,
    dataset: Any,
    indices: Sequence[int],
    batch_size: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rollouts` gathered on the CPU as float32 numpy arrays (for a few sequences only).

    The result of the last call per module is reused when the split, frames, sequences and
    weights are the same (treat the arrays as read-only).
    """
    key = (
        getattr(dataset, "split", None),
        getattr(dataset, "frames", None),
        str(getattr(getattr(dataset, "manifest", None), "root", "")),
        tuple(int(i) for i in indices),
        _weights_fingerprint(pl_module),
    )
    hit = _ROLLOUT_CACHE.get(pl_module)
    if hit is not None and hit[0] == key and key[0] is not None:
        return hit[1]
    xs, ys, ps = [], [], []
    for x, y, p in rollouts(trainer, pl_module, dataset, indices, batch_size):
        xs.append(x.float().cpu().numpy())
        ys.append(y.float().cpu().numpy())
        ps.append(p.cpu().numpy())
    out = (np.concatenate(xs), np.concatenate(ys), np.concatenate(ps))
    _ROLLOUT_CACHE[pl_module] = (key, out)
    return out


def warn_once(owner: Any, message: str) -> None:
    """``rank_zero_warn`` a message at most once per callback instance."""
    seen = owner.__dict__.setdefault("_warned", set())
    if message not in seen:
        seen.add(message)
        rank_zero_warn(message)
