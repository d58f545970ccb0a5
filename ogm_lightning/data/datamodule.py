"""LightningDataModule serving :class:`SequenceBatch` OGM sequences from a data set directory."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import lightning as L
import numpy as np
import torch
import torch.distributed as dist
from lightning.pytorch.overrides.distributed import UnrepeatedDistributedSampler
from torch.utils.data import DataLoader, Dataset, DistributedSampler, RandomSampler, default_collate

from ogm_lightning.channels import (
    DYNAMIC_CLASSES,
    SEMANTIC_CLASSES,
    STORAGE_SCALE,
    channel_indices,
)
from ogm_lightning.data.format import Manifest, observed_codes, open_array, open_split
from ogm_lightning.data.generate import SyntheticConfig, generate_dataset
from ogm_lightning.data.geometry import relative_pose
from ogm_lightning.data.validate import validate_dataset
from ogm_lightning.errors import ConfigError, DataError


def default_cache_dir() -> Path:
    """``$OGM_LIGHTNING_CACHE`` or ``~/.cache/ogm_lightning`` (``$XDG_CACHE_HOME`` respected)."""
    env = os.environ.get("OGM_LIGHTNING_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ogm_lightning"


BATCH_ARRAYS: tuple[str, ...] = ("poses", "flow", "observed")
"""The optional fields of a :class:`SequenceBatch` that come from a data set's optional arrays."""

_STORED = {"poses": "poses", "flow": "flow", "observed": "instances"}  # field -> stored array


class SequenceBatch(NamedTuple):
    """One item of :class:`OGMSequenceDataset`, or a batch of them (:func:`collate_sequences`
    adds the leading batch dimension ``B`` to every field). Fields a data set or the options do
    not provide are ``None``.

    Attributes:
        inputs: float32 ``(T, C_in, H, W)`` in [0, 1], the channels fed to the model.
        target: float32 ``(T, C_t, H, W)`` in [0, 1], the channels the heads predict.
        eval: float32 ``(T, K, H, W)``: ground truth for the metrics only (evaluation-only
            channels), never fed to the model or a loss.
        poses: float32 ``(T, 3)``, the pose ``(x, y, yaw)`` (metres, radians in ``[-pi, pi)``) of
            every frame's grid expressed in the frame of the sequence's first frame (so
            ``poses[0] = (0, 0, 0)``), for all ``T`` frames: the future ones too, which a model
            reads only as a labelled option.
        flow: float32 ``(T, 2, H, W)``, the true backward flow ``(flow_x, flow_y)`` in cells,
            ego motion included (:mod:`ogm_lightning.data.format`).
        observed: uint8 ``(T, H, W)``: ``0`` no object, ``1`` a cell of an object seen in the
            last context frame (observed), ``2`` of one not seen there (occluded)
            (:func:`~ogm_lightning.data.format.observed_codes`).
    """

    inputs: torch.Tensor
    target: torch.Tensor
    eval: torch.Tensor | None = None
    poses: torch.Tensor | None = None
    flow: torch.Tensor | None = None
    observed: torch.Tensor | None = None


def collate_sequences(items: Sequence[SequenceBatch]) -> SequenceBatch:
    """Stack items into a :class:`SequenceBatch` with a leading batch dimension; a field that is
    ``None`` in every item stays ``None``.

    Raises:
        DataError: a field is ``None`` in some items and not in others.
    """
    fields = []
    for name, values in zip(SequenceBatch._fields, zip(*items)):
        missing = [v is None for v in values]
        if all(missing):
            fields.append(None)
        elif any(missing):
            raise DataError(f"batch field {name!r} is missing in some items but not in others")
        else:
            fields.append(default_collate(list(values)))
    return SequenceBatch(*fields)


class OGMSequenceDataset(Dataset):
    """Windows of one split, read lazily from the memory-mapped arrays.

    Each item is a :class:`SequenceBatch` of the first ``frames`` frames of the stored sequence:
    ``inputs`` and ``target`` always, ``eval`` with ``eval_idx`` (not empty), and each field of
    ``arrays`` (names of :data:`BATCH_ARRAYS`; ``observed`` is computed from the data set's
    ``instances`` and occupancy relative to frame ``context - 1``).

    The arrays are opened in each process on first access, so DataLoader workers share the page
    cache rather than receiving a pickled copy of the data.

    Raises:
        DataError: an entry of ``arrays`` the data set does not have, or ``observed`` without a
            ``context`` in ``[1, frames]`` or without an occupancy channel.
    """

    def __init__(
        self,
        manifest: Manifest,
        split: str,
        frames: int,
        input_idx: list[int],
        target_idx: list[int],
        eval_idx: list[int] | None = None,
        *,
        arrays: Sequence[str] = (),
        context: int | None = None,
    ):
        self.manifest, self.split, self.frames = manifest, split, frames
        self.input_idx, self.target_idx = input_idx, target_idx
        self.eval_idx = list(eval_idx or [])
        self.arrays = tuple(arrays)
        self.context = context
        for name in self.arrays:
            if name not in BATCH_ARRAYS or _STORED[name] not in manifest.arrays:
                raise DataError(
                    f"{manifest.path}: batch field {name!r} needs the optional array "
                    f"{_STORED.get(name, name)!r}, "
                    f"but the data set has {list(manifest.arrays)} (valid fields: {list(BATCH_ARRAYS)})"
                )
        if "observed" in self.arrays:
            if context is None or not 1 <= context <= frames:
                raise DataError(
                    f"batch field 'observed' needs a context in [1, {frames}], got {context}"
                )
            if "occupancy" not in manifest.channels:
                raise DataError(
                    f"{manifest.path}: batch field 'observed' needs the occupancy channel"
                )
        self._n = manifest.splits[split].num_sequences
        self._arr: np.ndarray | None = None
        self._opt: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return self._n

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_arr"], state["_opt"] = None, {}  # never pickle the memmaps into workers
        return state

    def _optional(self, name: str) -> np.ndarray:
        if name not in self._opt:
            self._opt[name] = open_array(self.manifest, self.split, name)
        return self._opt[name]

    def __getitem__(self, i: int) -> SequenceBatch:
        if self._arr is None:
            self._arr = open_split(self.manifest, self.split)
        stored = np.array(self._arr[i, : self.frames])  # copy: the memmap is read-only
        seq = torch.from_numpy(stored).float().div_(STORAGE_SCALE)
        fields: dict[str, torch.Tensor] = {}
        if self.eval_idx:
            fields["eval"] = seq[:, self.eval_idx].contiguous()
        if "poses" in self.arrays:
            poses = np.array(self._optional("poses")[i, : self.frames])
            fields["poses"] = torch.from_numpy(relative_pose(poses[0], poses).astype(np.float32))
        if "flow" in self.arrays:
            flow = np.array(self._optional("flow")[i, : self.frames])
            fields["flow"] = torch.from_numpy(flow.astype(np.float32))
        if "observed" in self.arrays:
            assert self.context is not None
            instances = np.array(self._optional("instances")[i, : self.frames])
            occ = stored[:, self.manifest.channels.index("occupancy")]
            fields["observed"] = torch.from_numpy(observed_codes(instances, occ, self.context))
        return SequenceBatch(
            seq[:, self.input_idx].contiguous(), seq[:, self.target_idx].contiguous(), **fields
        )


def unpadded_sampler(data: Dataset, split: str) -> DistributedSampler | None:
    """Under DDP (``torch.distributed`` initialised with more than one rank), a sampler that
    gives each rank a disjoint, ordered share of ``data`` and never pads: every sequence is
    evaluated exactly once (ranks may get one sequence more or less), so the metrics' sum states
    reduce to the one-process values. ``None`` in one process.

    Lightning injects its own ``DistributedSampler`` (which pads the split to a multiple of the
    rank count, counting some sequences twice) only into loaders whose sampler is not one
    already, so a loader with this one is left as it is by ``fit``, ``validate``, ``test`` and
    ``predict`` alike.

    Raises:
        DataError: fewer sequences in ``split`` than ranks (a rank without a batch would hang
            the others).
    """
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() <= 1:
        return None
    world, rank = dist.get_world_size(), dist.get_rank()
    if len(data) < world:  # type: ignore[arg-type]
        raise DataError(
            f"split {split!r} holds {len(data)} sequences for {world} ranks; "  # type: ignore[arg-type]
            "every rank needs at least one (use fewer devices or a larger split)"
        )
    return UnrepeatedDistributedSampler(data, num_replicas=world, rank=rank, shuffle=False)


class OGMDataModule(L.LightningDataModule):
    """Serves :class:`SequenceBatch` batches: ``inputs`` and ``target`` ``(B, T, C, H, W)`` float
    in [0, 1], and the optional fields.

    ``T = context + horizon`` for train/val (and ``context + test_horizon`` for test/predict). Test
    batches carry ``eval (B, T, K, H, W)`` when evaluation-only channels are in use
    (:attr:`eval_channels_in_use`); every batch carries the fields of :attr:`arrays_in_use`
    (``poses``, ``flow``, ``observed``), the others are ``None``. The input holds every frame (the model sees ground truth for the first ``context`` frames, and
    scheduled sampling may use later ones during training); the target holds the chosen channels of
    every frame, the task decides which of them it scores.

    Args:
        root: data set directory; ``None`` uses ``cache_dir`` and generates ``synthetic`` there on
            first use (with a progress bar), then reuses it.
        context: observed frames (τ).
        horizon: predicted frames during training and validation.
        test_horizon: predicted frames for ``test`` / ``predict`` (the study: 15).
        batch_size: sequences per batch.
        num_workers: DataLoader worker processes.
        input_channels: channels fed to the model (the study: occupancy only).
        target_channels: channels the heads predict, in head order.
        test_split: split used by ``test`` (``test_long`` for 5 → 15, ``test`` for 5 → 5).
        short_test_split: ``None`` (default): every test horizon is scored on ``test_split``.
            A split name (the study: ``test``, its 10-frame windows): ``test`` then serves two
            loaders, this split cut to ``context + horizon`` frames first and ``test_split``
            (``context + test_horizon`` frames) second; the task scores the horizons up to
            ``horizon`` on the first and the longer ones on the second, as the study tests
            T = 5 on its 10-frame test set and T = 15 on the 20-frame one.
        predict_split: split used by ``predict``.
        synthetic: what to generate when ``root`` is ``None``.
        cache_dir: where generated data sets live (default: :func:`default_cache_dir`).
        validate: ``"full"`` scans every value before training; ``"header"`` checks manifest and
            array headers only (for very large, already checked data sets).
        generation_workers: worker processes for generating the synthetic set.
        eval_channels: channels served in **test** batches for the metrics only (not fed to the
            model or the loss), e.g. the semantic ground truth that object recall takes its
            objects from while the heads predict occupancy only. ``None`` (default): the
            dynamic classes vehicle, pedestrian, cyclist when the data set has semantic labels,
            none otherwise (object metrics then use the occupied category); ``[]``: none.
        train_samples: ``None`` (default) shuffles the train split once per epoch (an epoch is
            ``ceil(len(train) / batch_size)`` batches). An int draws that many train windows per
            epoch uniformly *with replacement* (a ``RandomSampler(replacement=True)``), so an
            epoch can be longer than the split: the study's 32 batches of 16 from 300 windows.
        arrays: the optional batch fields to serve, names of :data:`BATCH_ARRAYS` (``poses``,
            ``flow``, ``observed``), each needing the data set's optional array (``observed``:
            its ``instances``). ``None`` (default): every one the data set has; ``[]``: none.
    """

    def __init__(
        self,
        root: str | None = None,
        context: int = 5,
        horizon: int = 5,
        test_horizon: int = 15,
        batch_size: int = 8,
        num_workers: int = 0,
        input_channels: list[str] | None = None,
        target_channels: list[str] | None = None,
        test_split: str = "test_long",
        short_test_split: str | None = None,
        predict_split: str = "test_long",
        synthetic: SyntheticConfig | None = None,
        cache_dir: str | None = None,
        validate: str = "full",
        generation_workers: int | None = None,
        eval_channels: list[str] | None = None,
        train_samples: int | None = None,
        arrays: list[str] | None = None,
    ) -> None:
        super().__init__()
        self.root = root
        self.context, self.horizon, self.test_horizon = context, horizon, test_horizon
        self.batch_size, self.num_workers = batch_size, num_workers
        self.input_channels = list(input_channels or ["occupancy"])
        self.target_channels = list(target_channels or ["occupancy"])
        self.test_split, self.predict_split = test_split, predict_split
        self.short_test_split = short_test_split
        self.synthetic = synthetic or SyntheticConfig()
        self.cache_dir = cache_dir
        self.validate = validate
        self.generation_workers = generation_workers
        self.eval_channels = None if eval_channels is None else list(eval_channels)
        self.train_samples = train_samples
        self.arrays = None if arrays is None else list(arrays)
        self.manifest: Manifest | None = None
        self._check_options()

    def _check_options(self) -> None:
        for name in ("context", "horizon", "test_horizon", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"data.{name} must be >= 1, got {getattr(self, name)}")
        if self.train_samples is not None and self.train_samples < 1:
            raise ConfigError(f"data.train_samples must be >= 1 or null, got {self.train_samples}")
        if self.num_workers < 0:
            raise ConfigError(f"data.num_workers must be >= 0, got {self.num_workers}")
        channel_indices(self.input_channels)
        channel_indices(self.target_channels)
        if self.eval_channels is not None:
            channel_indices(self.eval_channels)
            if len(set(self.eval_channels)) != len(self.eval_channels):
                raise ConfigError(f"data.eval_channels repeat a name: {self.eval_channels}")
        if self.arrays is not None:
            bad = [a for a in self.arrays if a not in BATCH_ARRAYS]
            if bad or len(set(self.arrays)) != len(self.arrays):
                raise ConfigError(
                    f"data.arrays should be distinct names of {list(BATCH_ARRAYS)}, got {self.arrays}"
                )
        if self.validate not in ("full", "header"):
            raise ConfigError(f"data.validate must be 'full' or 'header', got {self.validate!r}")
        if self.root is not None and not Path(self.root).expanduser().exists():
            raise DataError(
                f"data.root {self.root!r} does not exist (expected a data set directory)"
            )

    # ------------------------------------------------------------------ locating the data set
    @property
    def dataset_dir(self) -> Path:
        """The data set directory in use (the cache entry when ``root`` is ``None``)."""
        if self.root is not None:
            return Path(self.root).expanduser()
        base = Path(self.cache_dir).expanduser() if self.cache_dir else default_cache_dir()
        return base / "datasets" / f"{self.synthetic.world}-{self.synthetic.cache_key()}"

    def prepare_data(self) -> None:
        """Generate the default synthetic data set on first use (rank 0 only)."""
        if self.root is None and not (self.dataset_dir / "manifest.json").exists():
            generate_dataset(self.synthetic, self.dataset_dir, workers=self.generation_workers)

    def stage_frames(self, stage: str) -> int:
        """Frames per sequence a stage reads: ``context + horizon`` for ``fit`` / ``validate``,
        ``context + test_horizon`` for ``test`` / ``predict``."""
        return self.context + (self.test_horizon if stage in ("test", "predict") else self.horizon)

    def split_frames(self, split: str) -> int:
        """Frames per sequence drawn from ``split`` outside a stage's own loader (e.g. by a
        callback): the training length for ``train`` / ``val``, the test length for the others."""
        return self.stage_frames("fit" if split in ("train", "val") else "test")

    def setup(self, stage: str | None = None) -> None:
        if self.root is None and not (self.dataset_dir / "manifest.json").exists():
            self.prepare_data()
        needs: dict[str, int] = {}
        if stage in (None, "fit"):
            needs.update(train=self.stage_frames("fit"), val=self.stage_frames("fit"))
        if stage == "validate":
            needs["val"] = self.stage_frames("fit")
        if stage in (None, "test"):
            needs[self.test_split] = self.stage_frames("test")
            if self.short_test_split is not None:
                short = self.stage_frames("fit")
                needs[self.short_test_split] = max(short, needs.get(self.short_test_split, 0))
        if stage in (None, "predict"):
            needs[self.predict_split] = self.stage_frames("predict")
        manifest = validate_dataset(
            self.dataset_dir, splits=list(needs), min_length=needs, deep=self.validate == "full"
        )
        self._check_channels(manifest)
        self.manifest = manifest

    @property
    def eval_channels_in_use(self) -> list[str]:
        """The evaluation-only channels test batches carry (``data.eval_channels`` resolved
        against the data set: the dynamic classes when it has semantics and the option is unset)."""
        if self.eval_channels is not None:
            return list(self.eval_channels)
        m = self.manifest
        if m is None or not m.semantic_available:
            return []
        return [c for c in DYNAMIC_CLASSES if c in m.channels]

    @property
    def arrays_in_use(self) -> list[str]:
        """The optional batch fields every batch carries (``data.arrays`` resolved against the
        data set: every field whose array it has when the option is unset)."""
        if self.arrays is not None:
            return list(self.arrays)
        m = self.manifest
        if m is None:
            return []
        return [a for a in BATCH_ARRAYS if _STORED[a] in m.arrays]

    def _check_channels(self, manifest: Manifest) -> None:
        lacking = [a for a in self.arrays or [] if _STORED[a] not in manifest.arrays]
        if lacking:
            raise DataError(
                f"{manifest.path}: data.arrays {lacking} need the optional arrays "
                f"{[_STORED[a] for a in lacking]}, but the data set has {list(manifest.arrays)} "
                "(generate it with flow, or leave data.arrays unset)"
            )
        for role, names in (
            ("input_channels", self.input_channels),
            ("target_channels", self.target_channels),
            ("eval_channels", self.eval_channels or []),
        ):
            missing = [c for c in names if c not in manifest.channels]
            if missing:
                raise DataError(
                    f"{manifest.path}: data.{role} {missing} are not in the data set {list(manifest.channels)}"
                )
            if not manifest.semantic_available:
                sem = [c for c in names if c in SEMANTIC_CLASSES]
                if sem:
                    raise DataError(
                        f"{manifest.path}: data.{role} asks for semantic channels {sem}, "
                        "but this data set has no semantic labels (semantic_available: false)"
                    )

    # ------------------------------------------------------------------ loaders
    def dataset(self, split: str, frames: int, *, with_eval: bool = False) -> OGMSequenceDataset:
        """The windows of ``split``, each cut to its first ``frames`` frames; ``with_eval`` adds
        the evaluation-only channels (:attr:`eval_channels_in_use`) as the ``eval`` field; every
        item carries the optional fields of :attr:`arrays_in_use`."""
        if self.manifest is None:
            self.setup(None)
        assert self.manifest is not None
        available = self.manifest.channels
        return OGMSequenceDataset(
            self.manifest,
            split,
            frames,
            channel_indices(self.input_channels, available=available),
            channel_indices(self.target_channels, available=available),
            channel_indices(self.eval_channels_in_use, available=available) if with_eval else None,
            arrays=self.arrays_in_use,
            context=self.context,
        )

    def _loader(
        self, split: str, frames: int, shuffle: bool, with_eval: bool = False
    ) -> DataLoader:
        """The loader of ``split``: shuffled (or drawn with replacement, ``train_samples``) for
        training; in order otherwise, split across the ranks without padding under DDP
        (:func:`unpadded_sampler`), which Lightning leaves as it is."""
        data = self.dataset(split, frames, with_eval=with_eval)
        sampler = None
        if shuffle and self.train_samples is not None:
            sampler = RandomSampler(data, replacement=True, num_samples=self.train_samples)
        elif not shuffle:
            sampler = unpadded_sampler(data, split)
        return DataLoader(
            data,
            batch_size=self.batch_size,
            shuffle=shuffle and sampler is None,
            sampler=sampler,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=torch.cuda.is_available(),
            drop_last=False,
            collate_fn=collate_sequences,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.stage_frames("fit"), shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", self.stage_frames("fit"), shuffle=False)

    def test_dataloader(self) -> DataLoader | list[DataLoader]:
        """The ``test_split`` loader; with ``short_test_split`` the list ``[short, long]``. Test
        batches also carry the evaluation-only channels (``eval_channels``)."""
        long = self._loader(self.test_split, self.stage_frames("test"), False, with_eval=True)
        if self.short_test_split is None:
            return long
        short = self._loader(self.short_test_split, self.stage_frames("fit"), False, with_eval=True)
        return [short, long]

    def predict_dataloader(self) -> DataLoader:
        return self._loader(self.predict_split, self.stage_frames("predict"), shuffle=False)
