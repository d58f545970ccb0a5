"""Test evaluation of :class:`~ogm_lightning.training.task.OGMTask`: the :class:`TestEvaluator`
owns the short/long split × model/Persistence metric collections, and the helpers say where
object recall's ground-truth classes come from in a test batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor, nn

from ogm_lightning.errors import DataError
from ogm_lightning.metrics import MSE, build_metric_collection
from ogm_lightning.metrics.objects import DYNAMIC_CLASSES, OCCUPIED_CLASS

__all__ = [
    "StepMSE",
    "TestEvaluator",
    "eval_semantics",
    "merged",
    "prediction_batch",
    "semantic_source",
    "task_collection",
    "task_semantics",
]


def semantic_source(
    target_channels: Sequence[str], eval_channels: Sequence[str]
) -> tuple[tuple[str, ...], list[tuple[str, int]]]:
    """Where object recall's ground-truth classes come from in a test batch.

    Returns ``(classes, places)``: the dynamic classes found among the heads' channels
    ``target_channels`` (``("target", index)``) or the data module's evaluation-only channels
    ``eval_channels`` (``("eval", index)``), in canonical order; ``(("occupied",), [])`` when
    none is there (objects are then the occupied components of the occupancy target).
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


def eval_semantics(
    places: Sequence[tuple[str, int]], target: Tensor, extra: Tensor | None
) -> Tensor | None:
    """``(B, T, K, H, W)`` ground truth of the ``places`` of :func:`semantic_source`, from the
    target ``(B, T, C_target, H, W)`` and the evaluation-only channels ``extra`` (or ``None``);
    ``None`` when ``places`` is empty."""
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


def merged(short: nn.Module | None, long: nn.Module | None) -> dict[str, Any]:
    """One collection result from the short-split and long-split collections (either may be
    ``None``): the union of their horizons, the per-step curves of the long one."""
    out: dict[str, Any] = {}
    for part in (short, long):
        if part is not None:
            for key, value in part.compute().items():
                if isinstance(value, dict):
                    out.setdefault(key, {}).update(value)
                else:
                    out[key] = value
    return out


def task_semantics(task: Any) -> tuple[tuple[str, ...], list[tuple[str, int]]]:
    """:func:`semantic_source` of a task: its heads' channels and its data module's
    evaluation-only channels."""
    eval_names = list(getattr(task.datamodule, "eval_channels_in_use", []) or [])
    return semantic_source(task.target_channels, eval_names)


def task_ego_mask(task: Any) -> Tensor | None:
    """``(H, W)`` cells of the ego footprint from the task's data set manifest (``None`` without
    a data module or an ego vehicle): object recall and precision leave its component out."""
    manifest = getattr(task.datamodule, "manifest", None)
    return None if manifest is None else manifest.ego_mask()


def task_collection(
    task: Any,
    metrics: Sequence[str] | None = None,
    *,
    horizons: Sequence[int] | None = None,
    **kwargs: Any,
) -> nn.Module:
    """The test metrics of a task (``model.metrics`` unless ``metrics``, ``model.test_horizons``
    unless ``horizons``) for its heads' channels, object recall reading the classes of
    :func:`task_semantics`; on the task's device. ``kwargs`` go to
    :func:`~ogm_lightning.metrics.build_metric_collection`."""
    return build_metric_collection(
        task.target_channels,
        horizons=horizons or task.test_horizons,
        metrics=metrics or task.metrics,
        ap_thresholds=task.ap_thresholds,
        kernel_options={"object_classes": task_semantics(task)[0], "ego_mask": task_ego_mask(task)},
        **kwargs,
    ).to(task.device)


MakeCollection = Callable[[list[int], bool], nn.Module]
"""``(horizons, per_step) -> metric collection`` on the task's device."""


class TestEvaluator:
    """The test metrics of one ``test`` run: the model's and, when asked, Persistence's (the last
    observed frame repeated), on one test split or two.

    With ``short_horizon`` set (``data.short_test_split``), horizons up to it are scored on the
    short split (loader 0) and the longer ones on the long split (loader 1), as the study tests
    T = 5 and T = 15; per-step curves come from the long split.

    Args:
        make: builds a collection for ``(horizons, per_step)``.
        horizons: the test horizons (``model.test_horizons``).
        context: observed frames per sequence.
        short_horizon: the short split's horizon, or ``None`` for one test loader.
        baseline: also score Persistence.
        clamp: clamp predictions to [0, 1] before scoring.
        places: :func:`semantic_source`'s places of object recall's ground-truth classes.
    """

    def __init__(
        self,
        make: MakeCollection,
        horizons: Sequence[int],
        *,
        context: int,
        short_horizon: int | None,
        baseline: bool,
        clamp: bool,
        places: Sequence[tuple[str, int]],
    ) -> None:
        short_h = [h for h in horizons if short_horizon is not None and h <= short_horizon]
        long_h = [h for h in horizons if h not in short_h]
        self.two_loaders = short_horizon is not None
        self.context, self.clamp, self.places = context, clamp, list(places)
        self.model = {
            "short": make(short_h, False) if short_h else None,
            "long": make(long_h, True) if long_h else None,
        }
        self.baseline = {
            part: make(h, part == "long") if h and baseline else None
            for part, h in (("short", short_h), ("long", long_h))
        }

    @classmethod
    def for_task(cls, task: Any) -> TestEvaluator:
        """The evaluator of an :class:`~ogm_lightning.training.task.OGMTask` under its trainer."""
        dm = task.datamodule
        two = dm is not None and getattr(dm, "short_test_split", None) is not None
        return cls(
            # unclamped predictions may leave [0, 1] on purpose (model.clamp_predictions)
            lambda h, per_step: task.make_metric_collection(
                horizons=h, per_step=per_step, validate_args=task.clamp_predictions
            ),
            task.test_horizons,
            context=task.context,
            short_horizon=dm.horizon if two else None,
            baseline=task.test_baseline,
            clamp=task.clamp_predictions,
            places=task_semantics(task)[1],
        )

    def update(
        self, preds: Tensor, target: Tensor, extra: Tensor | None, dataloader_idx: int
    ) -> None:
        """Score one batch: ``preds (B, T − 1, C, H, W)`` of the rollout, ``target
        (B, T, C, H, W)``, the evaluation-only channels ``extra`` (or ``None``)."""
        part = "short" if self.two_loaders and dataloader_idx == 0 else "long"
        metrics, baseline = self.model[part], self.baseline[part]
        if metrics is None:
            return
        future = target.shape[1] - self.context
        if future < metrics.frames_needed:
            raise DataError(
                f"test sequences give {future} future frames but model.test_horizons asks for "
                f"{metrics.frames_needed}; set data.test_horizon >= {metrics.frames_needed}"
            )
        fut_t = target[:, self.context :]
        sem = None
        if getattr(metrics, "needs_semantics", False):
            full = eval_semantics(self.places, target, extra)
            sem = None if full is None else full[:, self.context :]
        fut_p = preds[:, self.context - 1 :]
        metrics.update(fut_p.clamp(0, 1) if self.clamp else fut_p, fut_t, sem)
        if baseline is not None:
            last = target[:, self.context - 1 : self.context].expand_as(fut_t)
            baseline.update(last, fut_t, sem)

    def report(self, name: str) -> tuple[dict[str, dict[str, Any]], Any, dict[str, float]]:
        """``(results, table, headline)``: :meth:`results`, the report's tables built from them
        (:func:`ogm_lightning.report.build_tables`) and the scalars to log under ``test/``."""
        from ogm_lightning.report import build_tables, group_headline
        from ogm_lightning.report.skill import add_skill_rows

        rows = self.results(name)
        table = add_skill_rows(build_tables(rows), name, "persistence")
        return rows, table, {**table.headline(), **group_headline(rows)}

    def results(self, name: str) -> dict[str, dict[str, Any]]:
        """``{name: result, "persistence": result}`` (the latter when scored), each the merge of
        the short and long collections (:func:`merged`)."""
        rows = {name: merged(self.model["short"], self.model["long"])}
        if any(b is not None for b in self.baseline.values()):
            rows["persistence"] = merged(self.baseline["short"], self.baseline["long"])
        return rows


class StepMSE(nn.Module):
    """Validation MSE of one channel per future step, pooled over the epoch (exact under DDP).

    Args:
        horizon: future steps scored.
    """

    def __init__(self, horizon: int) -> None:
        super().__init__()
        self.steps = nn.ModuleList(MSE() for _ in range(horizon))

    def update(self, preds: Tensor, target: Tensor) -> None:
        """``preds``, ``target`` ``(B, S, H, W)`` future frames (predictions clamped to [0, 1])."""
        for step, metric in enumerate(self.steps[: preds.shape[1]]):
            metric.update(preds[:, step].clamp(0, 1), target[:, step])

    def compute_and_reset(self) -> dict[str, Tensor]:
        """``{"val/mse_t{s}": value}`` per scored step and their mean ``"val/mse"``."""
        out = {}
        for step, metric in enumerate(self.steps):
            if metric.update_called:
                out[f"val/mse_t{step + 1}"] = metric.compute()["value"].float()
            metric.reset()
        if out:
            out["val/mse"] = torch.stack(list(out.values())).mean()
        return out


def prediction_batch(
    inputs: Tensor, target: Tensor, preds: Tensor, context: int, indices: Sequence[int] | None
) -> dict[str, Tensor]:
    """One batch for the prediction writer: ``preds (B, horizon, C, H, W)`` in [0, 1], the
    ``target`` of those frames, the observed ``context (B, τ, C_in, H, W)`` and, when known,
    ``index (B,)``: the data set indices of the sequences."""
    out = {
        "preds": preds[:, context - 1 :].clamp(0, 1),
        "target": target[:, context:],
        "context": inputs[:, :context],
    }
    if indices is not None and len(indices) == inputs.shape[0]:
        out["index"] = torch.as_tensor(list(indices), dtype=torch.long)
    return out
