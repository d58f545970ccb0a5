"""Object-level metrics: object recall (disappearance) and object precision (hallucination).

Objects are connected components (8-connectivity) of a ground-truth class mask (recall) or of the
predicted occupied category (precision), found per grid by
:func:`~ogm_lightning.metrics.functional_objects.label_components`.

Both metrics follow the conventions of :mod:`ogm_lightning.metrics.grid_metrics`: ``update`` takes
grids ``(..., H, W)`` whose dimension 0 indexes sequences (``(B, T, H, W)``, ``(B, T, C, H, W)``),
states are float64 sums (exact under DDP: they are integer counts), and ``compute`` returns the
pooled value and mean +- std over sequences, ``n`` being the number of sequences that entered the
mean (a sequence without any object has no value and is left out, never scored 0/0).

Their kernels (:class:`ObjectRecallStats`, :class:`ObjectPrecisionStats`) have the
:class:`~ogm_lightning.metrics._stats.StatKernel` interface (``size``, ``grid_stats``,
``reduce``), so the collection can stack them per channel x horizon and per future step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from ogm_lightning.channels import DYNAMIC_CLASSES, OCCUPANCY_THRESHOLDS, OCCUPIED_CLASSES
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics._checks import check_pair, check_thresholds, sequences_and_grids
from ogm_lightning.metrics._stats import StatKernel
from ogm_lightning.metrics.functional_objects import (
    Backend,
    check_backend,
    kept_objects,
    object_recall_counts,
)
from ogm_lightning.metrics.grid_metrics import SequenceStatMetric, finite_moments, mean_std

_F64 = torch.float64

OCCUPIED_CLASS = "occupied"
"""Class name used when a data set has no semantics: objects of the occupied category."""

DEFAULT_SIZE_EDGES: tuple[int, ...] = (4, 16, 64)
"""Object size buckets in cells: ``<= 4``, ``5-16``, ``17-64``, ``> 64``."""

DEFAULT_TOLERANCE = 1
DEFAULT_MIN_FRACTION = 0.5


def size_bucket_labels(edges: Sequence[int]) -> tuple[str, ...]:
    """Labels of the buckets of :data:`DEFAULT_SIZE_EDGES`-style edges: ``("<=4", "5-16", ...)``."""
    labels = [f"<={edges[0]}"]
    labels += [f"{a + 1}-{b}" for a, b in zip(edges[:-1], edges[1:])]
    labels.append(f">{edges[-1]}")
    return tuple(labels)


def _check_tolerance(name: str, tolerance: int) -> int:
    if isinstance(tolerance, bool) or not isinstance(tolerance, int) or tolerance < 0:
        raise ConfigError(f"{name}: tolerance must be an int >= 0 (cells); got {tolerance!r}")
    return tolerance


def _check_edges(name: str, edges: Sequence[int]) -> tuple[int, ...]:
    try:
        out = tuple(int(e) for e in edges)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: size_edges must be ints; got {edges!r}") from None
    if not out or any(e < 1 for e in out) or any(b <= a for a, b in zip(out[:-1], out[1:])):
        raise ConfigError(
            f"{name}: size_edges must be strictly increasing positive ints; got {list(edges)}"
        )
    return out


def check_ego_mask(name: str, ego_mask: Any) -> Tensor | None:
    """Validate an ego footprint mask: ``None`` or an ``(H, W)`` bool tensor."""
    if ego_mask is None:
        return None
    if not isinstance(ego_mask, Tensor) or ego_mask.ndim != 2 or ego_mask.dtype != torch.bool:
        got = tuple(ego_mask.shape) if isinstance(ego_mask, Tensor) else type(ego_mask).__name__
        raise ConfigError(f"{name}: ego_mask must be an (H, W) bool tensor or None; got {got}")
    return ego_mask


def _ego_for(ego_mask: Tensor | None, shape: torch.Size, name: str) -> Tensor | None:
    if ego_mask is not None and tuple(ego_mask.shape) != tuple(shape[-2:]):
        raise ShapeError(
            f"{name}: the ego footprint mask is {tuple(ego_mask.shape)} but the grids are "
            f"{tuple(shape[-2:])}"
        )
    return ego_mask


def _safe_ratio(num: Tensor, den: Tensor) -> Tensor:
    return torch.where(den > 0, num / den.clamp_min(1), torch.full_like(num, float("nan")))


class ObjectRecallStats(StatKernel):
    """Per grid ``[kept, objects]`` for every class x size bucket: ``size = 2 K B``.

    ``grid_stats(preds, target, semantics=None)``: ``preds``/``target`` ``(..., H, W)``
    occupancy; with semantic classes ``semantics`` is ``(..., K, H, W)`` (the K class channels
    of the ground truth, binary, a cell belongs to a class when its value is >= 0.5); with the
    single class ``"occupied"`` the objects are the components of ``target >= high``.
    ``reduce`` gives the overall recall, :meth:`reduce_groups` overall, per class, per bucket.
    """

    name = "object_recall"
    higher_is_better = True

    def __init__(
        self,
        classes: Sequence[str] = DYNAMIC_CLASSES,
        *,
        tolerance: int = DEFAULT_TOLERANCE,
        min_fraction: float = DEFAULT_MIN_FRACTION,
        size_edges: Sequence[int] = DEFAULT_SIZE_EDGES,
        thresholds: tuple[float, float] = OCCUPANCY_THRESHOLDS,
        backend: Backend = "auto",
        ego_mask: Tensor | None = None,
    ) -> None:
        self.classes = tuple(classes)
        self.ego_mask = ego_mask
        self.semantic = self.classes != (OCCUPIED_CLASS,)
        self.tolerance = tolerance
        self.min_fraction = min_fraction
        self.size_edges = tuple(size_edges)
        self.thresholds = thresholds
        self.backend = backend
        self.n_buckets = len(self.size_edges) + 1
        self.size = 2 * len(self.classes) * self.n_buckets
        self.group_labels = (*self.classes, *size_bucket_labels(self.size_edges))

    def _masks(
        self, preds: Tensor, target: Tensor, semantics: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """``(N, K, H, W)`` ground-truth class masks and ``(N, H, W)`` predicted occupied cells."""
        h, w = preds.shape[-2:]
        k = len(self.classes)
        if self.semantic:
            if semantics is None:
                raise ShapeError(
                    f"ObjectRecall: classes {list(self.classes)} need the semantic ground truth "
                    f"(semantics of shape (..., {k}, H, W)); got none. Pass semantics=..., or "
                    f"use classes=('{OCCUPIED_CLASS}',) for a data set without semantics"
                )
            masks = semantics.reshape(-1, k, h, w) >= 0.5
        else:
            masks = target.reshape(-1, 1, h, w) >= self.thresholds[1]
        return masks, preds.reshape(-1, h, w) >= self.thresholds[1]

    def grid_stats(self, preds: Tensor, target: Tensor, semantics: Tensor | None = None) -> Tensor:
        lead = preds.shape[:-2]
        masks, pred_occ = self._masks(preds, target, semantics)
        counts = object_recall_counts(
            masks,
            pred_occ,
            tolerance=self.tolerance,
            min_fraction=self.min_fraction,
            size_edges=self.size_edges,
            backend=self.backend,
            exclude=_ego_for(self.ego_mask, preds.shape, "ObjectRecall"),
        )
        return counts.reshape(*lead, self.size)

    def objects(
        self, preds: Tensor, target: Tensor, semantics: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Every ground-truth object and whether it is kept, for drawing (same rule as the
        recall: :func:`~ogm_lightning.metrics.functional_objects.kept_objects`).

        Args: as :meth:`grid_stats` (``(..., H, W)`` occupancy, ``(..., K, H, W)`` semantics).

        Returns:
            ``(labels, kept)``: ``labels`` ``(..., K, H, W)`` int64 (0 background, ``i`` the
            cells of object ``i``), ``kept`` ``(n + 1,)`` bool with ``kept[i]`` for object ``i``
            (``kept[0]``, the background, is False).
        """
        lead, (h, w) = preds.shape[:-2], preds.shape[-2:]
        masks, pred_occ = self._masks(preds, target, semantics)
        labels, _, kept, _ = kept_objects(
            masks,
            pred_occ,
            tolerance=self.tolerance,
            min_fraction=self.min_fraction,
            backend=self.backend,
        )
        flags = torch.cat((kept.new_zeros(1), kept))
        return labels.reshape(*lead, len(self.classes), h, w), flags

    def _split(self, stats: Tensor) -> Tensor:
        return stats.reshape(*stats.shape[:-1], len(self.classes), self.n_buckets, 2)

    def reduce(self, stats: Tensor) -> Tensor:
        s = self._split(stats)
        return _safe_ratio(s[..., 0].sum(dim=(-1, -2)), s[..., 1].sum(dim=(-1, -2)))

    def reduce_groups(self, stats: Tensor) -> Tensor:
        """``(..., size)`` -> ``(..., 1 + K + B)``: recall overall, per class, per size bucket."""
        s = self._split(stats)
        kept, total = s[..., 0], s[..., 1]
        overall = _safe_ratio(kept.sum(dim=(-1, -2)), total.sum(dim=(-1, -2)))[..., None]
        per_class = _safe_ratio(kept.sum(dim=-1), total.sum(dim=-1))
        per_size = _safe_ratio(kept.sum(dim=-2), total.sum(dim=-2))
        return torch.cat((overall, per_class, per_size), dim=-1)


class ObjectRecall(SequenceStatMetric):
    """Share of ground-truth objects the prediction keeps (1 - disappearance); higher is better.

    Objects are the 8-connected components of each class mask in every ground-truth grid. An
    object is *kept* when at least ``min_fraction`` of its cells have a cell predicted occupied
    (``pred >= 2/3``) within ``tolerance`` cells (Chebyshev distance).

    Args:
        classes: the semantic classes whose components are objects, in the order of the class
            axis of ``semantics`` (default the dynamic classes vehicle, pedestrian, cyclist);
            ``("occupied",)`` for a data set without semantics: objects are then the components
            of the occupied category ``target >= 2/3``.
        tolerance: default 1 cell. One cell forgives the sub-cell localisation error that
            rasterisation and a one-step motion offset cause, without letting a prediction next
            to, rather than on, a pedestrian-sized (1-4 cell) object count: at 0 a prediction
            one cell off loses every small object, at 2 a 2 x 2 pedestrian is matched by anything
            in a 6 x 6 window.
        min_fraction: default 0.5: a majority of the object's cells must be covered. A prediction
            that keeps the core of an object (shrunk by blur) still keeps it; one that washes it
            into the unknown band, or keeps only a sliver of a vehicle, loses it. Must lie in
            (0, 1].
        size_edges: bucket upper bounds in cells, default ``(4, 16, 64)``: ``<= 4`` (pedestrians,
            cyclists at 0.5 m cells), ``5-16``, ``17-64`` (cars), ``> 64`` (buses, trucks,
            merged groups).
        thresholds: occupancy categories ``(low, high)``, default
            :data:`ogm_lightning.channels.OCCUPANCY_THRESHOLDS`.
        backend: connected-components backend: ``"auto"`` (scipy on CPU, kornia on CUDA),
            ``"scipy"`` or ``"kornia"``.
        ego_mask: ``(H, W)`` bool cells of the ego footprint (from the manifest's ``ego``:
            :meth:`ogm_lightning.data.format.Manifest.ego_mask`), or ``None``. An object with a
            cell in it (the ego vehicle, always present and trivially kept, and anything merged
            with it) is left out of every count: overall, per class and per size bucket.

    ``update(preds, target, semantics=None)``: ``preds``/``target`` ``(..., H, W)`` occupancy in
    [0, 1], dimension 0 = sequences; ``semantics`` ``(..., K, H, W)`` (same leading shape, the
    K ground-truth class channels) unless ``classes == ("occupied",)``.

    ``compute()`` -> ``{"value", "mean", "std", "n", "objects", "kept", "by_class", "by_size"}``:
    the overall recall pooled over all objects (``value``) and mean +- std over the sequences
    that hold at least one object (``n`` of them); ``objects`` / ``kept`` the object counts;
    ``by_class[c]`` and ``by_size[label]`` the same ``{"value", "mean", "std", "n"}`` dicts for
    one class / one size bucket (labels from :func:`size_bucket_labels`).
    """

    higher_is_better = True
    kernel: ObjectRecallStats

    def __init__(
        self,
        classes: Sequence[str] = DYNAMIC_CLASSES,
        *,
        tolerance: int = DEFAULT_TOLERANCE,
        min_fraction: float = DEFAULT_MIN_FRACTION,
        size_edges: Sequence[int] = DEFAULT_SIZE_EDGES,
        thresholds: Sequence[float] = OCCUPANCY_THRESHOLDS,
        backend: Backend = "auto",
        ego_mask: Tensor | None = None,
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        name = type(self).__name__
        classes = (classes,) if isinstance(classes, str) else tuple(classes)
        valid = (*OCCUPIED_CLASSES, OCCUPIED_CLASS)
        if not classes or len(set(classes)) != len(classes) or any(c not in valid for c in classes):
            raise ConfigError(
                f"{name}: classes must be distinct names from {list(valid)}; got {list(classes)}"
            )
        if OCCUPIED_CLASS in classes and len(classes) > 1:
            raise ConfigError(
                f"{name}: '{OCCUPIED_CLASS}' is the no-semantics mode and cannot be mixed with "
                f"semantic classes; got {list(classes)}"
            )
        mf = float(min_fraction)
        if not (math.isfinite(mf) and 0.0 < mf <= 1.0):
            raise ConfigError(f"{name}: min_fraction must lie in (0, 1]; got {min_fraction!r}")
        low, high = check_thresholds(name, thresholds)
        self.kernel = ObjectRecallStats(
            classes,
            tolerance=_check_tolerance(name, tolerance),
            min_fraction=mf,
            size_edges=_check_edges(name, size_edges),
            thresholds=(low, high),
            backend=check_backend(name, backend),  # type: ignore[arg-type]
            ego_mask=check_ego_mask(name, ego_mask),
        )
        self.classes = self.kernel.classes
        self.size_labels = size_bucket_labels(self.kernel.size_edges)
        g = self.kernel.n_groups
        self.add_state("total", torch.zeros(self.kernel.size, dtype=_F64), dist_reduce_fx="sum")
        for state in ("seq_sum", "seq_sumsq", "seq_count"):
            self.add_state(state, torch.zeros(g, dtype=_F64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor, semantics: Tensor | None = None) -> None:  # type: ignore[override]
        """Add grid pairs ``(..., H, W)`` (+ ``semantics`` ``(..., K, H, W)``); dim 0 = sequences."""
        name = type(self).__name__
        preds, target = check_pair(name, preds, target, validate_values=self.validate_args)
        if self.kernel.semantic:
            want = (*preds.shape[:-2], len(self.classes), *preds.shape[-2:])
            if semantics is None or tuple(semantics.shape) != want:
                got = None if semantics is None else tuple(semantics.shape)
                raise ShapeError(
                    f"{name}: semantics must have shape {want} (preds' leading dims, then the "
                    f"{len(self.classes)} classes {list(self.classes)}, then H, W); got {got}"
                )
        elif semantics is not None:
            raise ShapeError(
                f"{name}: built with classes=('{OCCUPIED_CLASS}',) (objects from the occupancy "
                f"target); semantics must not be given"
            )
        n_seq, per_seq = sequences_and_grids(preds.shape)
        stats = self.kernel.grid_stats(preds, target, semantics)
        stats = stats.reshape(n_seq, per_seq, self.kernel.size)
        self.total += stats.sum(dim=(0, 1))
        self._add_group_values(self.kernel.reduce_groups(stats.sum(dim=1)))

    def _add_group_values(self, values: Tensor) -> None:
        # values (n_seq, groups); NaN = no object of that group
        self.last_sequence_values = values[:, 0]
        total, total_sq, count = finite_moments(values)
        self.seq_sum += total
        self.seq_sumsq += total_sq
        self.seq_count += count

    def compute(self) -> dict[str, Any]:
        """Pooled value, mean / std / n over sequences, overall and by class and size bucket."""
        mean, std = mean_std(self.seq_sum, self.seq_sumsq, self.seq_count, self.ddof)
        value = self.kernel.reduce_groups(self.total)
        s = self.kernel._split(self.total)

        def entry(i: int) -> dict[str, Tensor]:
            return {"value": value[i], "mean": mean[i], "std": std[i], "n": self.seq_count[i]}

        k = len(self.classes)
        out: dict[str, Any] = entry(0)
        out["objects"] = s[..., 1].sum()
        out["kept"] = s[..., 0].sum()
        out["by_class"] = {c: entry(1 + i) for i, c in enumerate(self.classes)}
        out["by_size"] = {lab: entry(1 + k + j) for j, lab in enumerate(self.size_labels)}
        return out


def object_options(o: Any) -> dict[str, Any]:
    """The object metrics' fields of a :class:`~ogm_lightning.metrics.registry.KernelOptions`,
    checked by :class:`ObjectRecall` itself and returned normalised (its registry check)."""
    classes = (o.object_classes,) if isinstance(o.object_classes, str) else o.object_classes
    recall = ObjectRecall(
        tuple(classes),
        tolerance=o.object_tolerance,
        min_fraction=o.object_min_fraction,
        size_edges=o.object_size_edges,
        thresholds=o.thresholds,
        backend=o.object_backend,
        ego_mask=o.ego_mask,
    )
    return {
        "object_classes": recall.classes,
        "object_size_edges": recall.kernel.size_edges,
        "object_min_fraction": recall.kernel.min_fraction,
        "ego_mask": recall.kernel.ego_mask,
    }
