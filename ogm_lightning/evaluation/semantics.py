"""Where object recall's ground-truth classes come from: the heads' own channels or the data
set's evaluation-only ones (:func:`semantic_source`), and their frames (:func:`semantic_truth`)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from ogm_lightning.channels import DYNAMIC_CLASSES
from ogm_lightning.errors import DataError
from ogm_lightning.metrics.objects import OCCUPIED_CLASS

__all__ = ["Places", "semantic_source", "semantic_truth"]

Places = list[tuple[str, int]]
"""``[("target", i) | ("eval", i)]``: channel ``i`` of the target or of the evaluation-only
channels, one per class."""


def semantic_source(
    target_channels: Sequence[str], eval_channels: Sequence[str]
) -> tuple[tuple[str, ...], Places]:
    """Where object recall's ground-truth classes come from.

    Returns ``(classes, places)``: the dynamic classes found among the predicted channels
    ``target_channels`` (``("target", index)``) or the evaluation-only channels ``eval_channels``
    (``("eval", index)``; the data module's, or the source data set's for ``score``), in
    canonical order; ``(("occupied",), [])`` when none is there (objects are then the occupied
    components of the occupancy target).
    """
    targets, evals = list(target_channels), list(eval_channels)
    classes, places = [], []
    for c in DYNAMIC_CLASSES:
        if c in targets:
            classes.append(c)
            places.append(("target", targets.index(c)))
        elif c in evals:
            classes.append(c)
            places.append(("eval", evals.index(c)))
    if not classes:
        return (OCCUPIED_CLASS,), []
    return tuple(classes), places


def semantic_truth(places: Places, target: Tensor, extra: Tensor | None) -> Tensor | None:
    """``(B, T, K, H, W)`` ground truth of the ``places`` of :func:`semantic_source`, from the
    target ``(B, T, C_target, H, W)`` and the evaluation-only channels ``extra (B, T, C_eval, H,
    W)`` (or ``None``) of the same frames; ``None`` when ``places`` is empty.

    Raises:
        DataError: a place in the evaluation-only channels but ``extra`` is ``None``.
    """
    if not places:
        return None
    parts = []
    for where, i in places:
        src = target if where == "target" else extra
        if src is None:
            raise DataError(
                "test batches carry no evaluation-only channels, but object recall needs "
                f"them ({where} channel {i}); use OGMDataModule's test loader"
            )
        parts.append(src[:, :, i])
    return torch.stack(parts, dim=2)
