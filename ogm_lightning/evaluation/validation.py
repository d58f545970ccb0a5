"""Validation's own metrics: the loss (:class:`LossMean`), the MSE per future step
(:class:`StepMSE`) and the model's skill against the registered baselines
(:class:`BaselineSkill`), pooled over the epoch and exact under DDP (torchmetrics' sum states,
whatever share of the split each rank holds)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn
from torchmetrics import MeanMetric

from ogm_lightning.evaluation.baselines import get_baseline
from ogm_lightning.metrics import MSE
from ogm_lightning.metrics.grid_metrics import AveragePrecision
from ogm_lightning.metrics.objects import OCCUPIED_CLASS, ObjectRecall
from ogm_lightning.metrics.skill import skill_score

__all__ = ["SKILL_METRICS", "BaselineSkill", "LossMean", "StepMSE"]

SKILL_METRICS: dict[str, bool] = {"mse": False, "ap": True, "object_recall": True}
"""The metrics validation scores against the baselines, with their direction (higher is
better)."""


class LossMean(nn.Module):
    """The validation loss and, with several heads, each head's, averaged over the sequences of
    the epoch (each batch weighted by its size).

    Float sums of loss × sequences and of sequences, so the mean is exact under DDP when ranks
    hold different numbers of sequences (Lightning's ``self.log(..., sync_dist=True)`` averages
    the ranks' integer batch counts, which is not).

    Args:
        heads: the heads' names.
    """

    def __init__(self, heads: Sequence[str]) -> None:
        super().__init__()
        self.total = MeanMetric()
        self.parts = nn.ModuleDict({h: MeanMetric() for h in heads} if len(heads) > 1 else {})

    def update(self, loss: Tensor, parts: Mapping[str, Tensor], batch_size: int) -> None:
        """Add one batch: the total ``loss`` and the ``parts`` per head (scalars, means over the
        batch's ``batch_size`` sequences)."""
        self.total.update(loss.detach(), weight=batch_size)
        for name, metric in self.parts.items():
            metric.update(parts[name].detach(), weight=batch_size)

    def compute_and_reset(self) -> dict[str, Tensor]:
        """``{"val/loss": mean}`` and ``"val/loss_<head>"`` per head (with several); empty when
        nothing was added."""
        out = {}
        if self.total.update_called:
            out["val/loss"] = self.total.compute()
            for name, metric in self.parts.items():
                out[f"val/loss_{name}"] = metric.compute()
        self.total.reset()
        for metric in self.parts.values():
            metric.reset()
        return out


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


def _skill_metrics(ap_thresholds: int | None) -> nn.ModuleDict:
    return nn.ModuleDict(
        {
            "mse": MSE(),
            "ap": AveragePrecision(ap_thresholds),
            "object_recall": ObjectRecall(classes=(OCCUPIED_CLASS,)),
        }
    )


class BaselineSkill(nn.Module):
    """Validation MSE, AP and object recall of a model and of each baseline on the same batches,
    and the model's skill (:func:`~ogm_lightning.metrics.skill.skill_score`) against the
    strongest baseline of each metric (the lowest MSE, the highest AP, ...).

    Objects for the recall are the occupied components of the occupancy target (validation
    batches carry no semantics).

    Args:
        baselines: registered baseline names (:mod:`.baselines`), at least one.
        ap_thresholds: AP bins (``None``: exact AP).
        baseline_options: keyword options every baseline receives.
    """

    def __init__(
        self,
        baselines: Sequence[str],
        ap_thresholds: int | None = 100,
        baseline_options: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if not baselines:
            raise ValueError("BaselineSkill needs at least one baseline")
        self.names = [get_baseline(n).name for n in baselines]
        self.options = dict(baseline_options or {})
        self.model = _skill_metrics(ap_thresholds)
        self.baselines = nn.ModuleDict({n: _skill_metrics(ap_thresholds) for n in self.names})

    @torch.no_grad()
    def update(
        self, preds: Tensor, context: Tensor, target: Tensor, *, poses: Tensor | None = None
    ) -> None:
        """Add occupancy grids: the model's future ``preds (B, S, H, W)`` in [0, 1], the observed
        ``context (B, τ, H, W)`` the baselines predict from, the future ``target (B, S, H, W)``
        and the ego ``poses (B, τ + S, 3)`` (or ``None``)."""
        steps = target.shape[1]
        for name in self.names:
            pred = get_baseline(name)(context[:, :, None], steps, poses=poses, **self.options)
            for m in self.baselines[name].values():
                m.update(pred[:, :, 0].clamp(0, 1), target)
        for m in self.model.values():
            m.update(preds, target)

    @property
    def updated(self) -> bool:
        return bool(self.model["mse"].update_called)

    def compute(self) -> dict[str, Tensor]:
        """Pooled values for each of :data:`SKILL_METRICS` ``m``: ``"model_<m>"``,
        ``"<baseline>_<m>"`` per baseline and ``"skill_<m>"`` against the strongest of them."""
        out: dict[str, Tensor] = {}
        for name, higher in SKILL_METRICS.items():
            model = self.model[name].compute()["value"].double()
            values = {b: self.baselines[b][name].compute()["value"].double() for b in self.names}
            finite = [v for v in values.values() if torch.isfinite(v)]
            pick = max if higher else min
            strongest = pick(finite) if finite else next(iter(values.values()))
            out[f"skill_{name}"] = skill_score(model, strongest, higher)
            out[f"model_{name}"] = model
            for b, v in values.items():
                out[f"{b}_{name}"] = v
        return out

    def reset(self) -> None:
        for group in (self.model, *self.baselines.values()):
            for metric in group.values():
                metric.reset()
