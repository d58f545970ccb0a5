"""OGMTask: the LightningModule that rolls out a predictor, trains its heads and evaluates it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from ogm_lightning.channels import OCCUPANCY, channel_indices
from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.heads import (
    HeadConfig,
    as_dataclass,
    check_heads,
    default_heads,
    head_channels,
    head_slices,
)
from ogm_lightning.losses import BCELoss, HeadBalance, head_balance
from ogm_lightning.metrics import MSE, build_metric_collection
from ogm_lightning.models import BackboneConfig, ScheduledSampling, build_network

LOSS_FRAMES = ("all", "future")

__all__ = ["LOSS_FRAMES", "BackboneConfig", "OGMTask", "build_network"]


class OGMTask(L.LightningModule):
    """Train and evaluate an OGM predictor.

    Batches are ``(input, target)`` from :class:`~ogm_lightning.data.OGMDataModule`:
    ``input (B, T, C_in, H, W)``, ``target (B, T, C_target, H, W)``, float in [0, 1], where the
    target channels are the heads' channels in order. The model predicts frames ``1 … T − 1``.

    Args:
        backbone: the predictor (see :class:`BackboneConfig`).
        heads: output heads with their channels, activations and losses.
        input_channels: channels the model reads (linked from the data module).
        context: observed frames (linked from the data module).
        horizon: future frames predicted during training/validation (linked).
        loss_frames: ``all`` scores every output frame 1 … T − 1 as the study does; ``future``
            scores only the predicted future.
        sampling: scheduled-sampling schedule for training.
        lr: Adam learning rate. lr_decay: exponential decay factor per epoch (0.977 in the study).
        weight_decay: Adam weight decay.
        test_horizons: horizons the test table averages over (the study: 5 and 15).
        test_baseline: also evaluate the Persistence baseline on the test batches and put it in the
            table next to the model.
        ap_thresholds: bins of the Average Precision metric (``None``: exact).
        clamp_predictions: clamp the predictions to [0, 1] before the test metrics score them
            (default). ``False`` scores the raw head outputs, as the study's Sinkhorn and BCE rows
            must have (their MSE is far above 1): MSE is then unbounded, IS and Accuracy are
            unchanged (they threshold the values), and AP bins values below 0 under every
            threshold and values above 1 over every threshold.
    """

    def __init__(
        self,
        backbone: BackboneConfig | None = None,
        heads: list[HeadConfig] | None = None,
        input_channels: list[str] | None = None,
        context: int = 5,
        horizon: int = 5,
        loss_frames: str = "all",
        sampling: ScheduledSampling | None = None,
        lr: float = 1e-3,
        lr_decay: float = 0.977,
        weight_decay: float = 0.0,
        test_horizons: list[int] | None = None,
        test_baseline: bool = True,
        ap_thresholds: int | None = 100,
        clamp_predictions: bool = True,
    ) -> None:
        super().__init__()
        # Checkpoints written by the CLI hold these as plain mappings: accept both forms.
        self.backbone_cfg = as_dataclass(BackboneConfig, backbone) or BackboneConfig()
        self.head_cfgs = (
            [as_dataclass(HeadConfig, h) for h in heads] if heads is not None else default_heads()
        )
        check_heads(self.head_cfgs)
        self.input_channels = list(input_channels or ["occupancy"])
        channel_indices(self.input_channels)
        if loss_frames not in LOSS_FRAMES:
            raise ConfigError(
                f"model.loss_frames must be one of {LOSS_FRAMES}, got {loss_frames!r}"
            )
        if context < 1 or horizon < 1:
            raise ConfigError("model.context and model.horizon must be >= 1")
        if lr <= 0 or not 0 < lr_decay <= 1:
            raise ConfigError("model.lr must be > 0 and model.lr_decay in (0, 1]")
        self.context, self.horizon, self.loss_frames = context, horizon, loss_frames
        self.sampling = as_dataclass(ScheduledSampling, sampling) or ScheduledSampling()
        self.lr, self.lr_decay, self.weight_decay = lr, lr_decay, weight_decay
        self.test_horizons = sorted(test_horizons or [5, 15])
        self.test_baseline = test_baseline
        self.ap_thresholds = ap_thresholds
        self.clamp_predictions = bool(clamp_predictions)
        self.target_channels = head_channels(self.head_cfgs)
        self.save_hyperparameters()

        self.net = build_network(
            self.backbone_cfg,
            self.input_channels,
            self.target_channels,
            [h.spec() for h in self.head_cfgs],
        )
        self.losses = nn.ModuleList(
            h.build_loss(f"model.heads[{i}] ({h.name})") for i, h in enumerate(self.head_cfgs)
        )
        self.head_slices = head_slices(self.head_cfgs)
        # Filled from the data set's class counts in setup() when class balance is asked for.
        self._balance: list[HeadBalance | None] = [None] * len(self.head_cfgs)
        self.val_mse = nn.ModuleList(MSE() for _ in range(horizon))
        self.test_metrics: nn.Module | None = None
        self.baseline_metrics: nn.Module | None = None
        # with data.short_test_split: the horizons scored on the short split
        self.short_test_metrics: nn.Module | None = None
        self.short_baseline_metrics: nn.Module | None = None
        self._two_test_loaders = False
        self.run_dir: Path | None = None
        # After ``test``: {run name: collection result} and the table built from it.
        self.test_results: dict[str, Any] = {}
        self.test_report: Any = None

    # ------------------------------------------------------------------ setup
    @property
    def observes_targets(self) -> bool:
        return bool(getattr(self.net, "observes_targets", False))

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        manifest = getattr(dm, "manifest", None)
        if dm is not None:
            if list(getattr(dm, "target_channels", self.target_channels)) != self.target_channels:
                raise ConfigError(
                    f"data.target_channels {dm.target_channels} differ from the heads' channels "
                    f"{self.target_channels}; leave data.target_channels unset (the CLI links it)"
                )
        if manifest is not None:
            # e.g. an SSIM window larger than the grid: fail before the first training step
            for loss_fn in self.losses:
                loss_fn.check_grid(*manifest.grid_shape)
        if any(h.class_balance is not None for h in self.head_cfgs):
            if manifest is None:
                raise ConfigError(
                    "class_balance needs the data set's class counts (use OGMDataModule)"
                )
            self._setup_balance(manifest)

    def _setup_balance(self, manifest: Any) -> None:
        """Class-balance weights of every balanced head from the train split's class counts."""
        counts = (manifest.class_counts or {}).get("train")
        for i, h in enumerate(self.head_cfgs):
            if h.class_balance is not None:
                where = f"{manifest.path}: model.heads[{i}] ({h.name}): class_balance"
                self._balance[i] = head_balance(h.channels, counts, h.class_balance, where=where)

    # ------------------------------------------------------------------ rollout and loss
    def forward(
        self, inputs: Tensor, *, targets: Tensor | None = None, sampling_mask: Tensor | None = None
    ):
        """Roll out: ``inputs (B, T, C_in, H, W)`` → ``(preds, logits)`` each ``(B, T − 1, C_target, H, W)``.

        Persistence reads ``targets`` (the observed frames of the predicted channels) instead.
        """
        if self.observes_targets:
            if targets is None:
                raise ConfigError("the persistence baseline needs the target frames")
            return self.net(targets, self.context, return_logits=True)
        return self.net(inputs, self.context, sampling_mask=sampling_mask, return_logits=True)

    def compute_loss(
        self, preds: Tensor, logits: Tensor, target: Tensor
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Weighted sum of the heads' losses on the scored frames; returns ``(total, per-head)``."""
        first = 0 if self.loss_frames == "all" else self.context - 1
        total = preds.new_zeros(())
        parts: dict[str, Tensor] = {}
        for i, (h, sl, loss_fn) in enumerate(zip(self.head_cfgs, self.head_slices, self.losses)):
            p, z, t = preds[:, first:, sl], logits[:, first:, sl], target[:, first:, sl]
            balance = self._balance[i]
            w = balance.weight(t) if balance is not None else None
            # BCE under a sigmoid head reads the logits (HeadConfig.build_loss)
            on_logits = isinstance(loss_fn, BCELoss) and loss_fn.logits
            value = loss_fn(z if on_logits else p, t, weight=w)
            parts[h.name] = value
            total = total + h.weight * value
        return total, parts

    def _log_loss(
        self, stage: str, loss: Tensor, parts: dict[str, Tensor], bs: int, **kw: Any
    ) -> None:
        """``{stage}/loss`` and, with several heads, ``{stage}/loss_{head}``."""
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=bs, **kw)
        for name, v in parts.items() if len(parts) > 1 else ():
            self.log(f"{stage}/loss_{name}", v, batch_size=bs, **kw)

    def training_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> Tensor:
        inputs, target = batch
        b, t = inputs.shape[:2]
        mask = None
        if not self.observes_targets:
            mask = self.sampling.mask(b, t, self.context, self.global_step, device=inputs.device)
        preds, logits = self(inputs, targets=target, sampling_mask=mask)
        loss, parts = self.compute_loss(preds, logits, target[:, 1:])
        self._log_loss("train", loss, parts, b)
        self.log("train/teacher_prob", self.sampling.future_prob(self.global_step), batch_size=b)
        if self._trainer is not None and self.trainer.optimizers:
            self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], batch_size=b)
        return loss

    def validation_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> None:
        inputs, target = batch
        preds, logits = self(inputs, targets=target)
        loss, parts = self.compute_loss(preds, logits, target[:, 1:])
        self._log_loss("val", loss, parts, inputs.shape[0], sync_dist=True)
        k = self.target_channels.index(OCCUPANCY) if OCCUPANCY in self.target_channels else 0
        fut_p = preds[:, self.context - 1 :, k].clamp(0, 1)
        fut_t = target[:, self.context :, k]
        for step, metric in enumerate(self.val_mse[: fut_p.shape[1]]):
            metric.update(fut_p[:, step], fut_t[:, step])

    def on_validation_epoch_end(self) -> None:
        # Pooled MSE per future step (one value per step, exact under DDP), then their mean.
        values = []
        for step, metric in enumerate(self.val_mse):
            if metric.update_called:
                v = metric.compute()["value"].float()
                self.log(f"val/mse_t{step + 1}", v)
                values.append(v)
            metric.reset()
        if values:
            self.log("val/mse", torch.stack(values).mean(), prog_bar=True)

    # ------------------------------------------------------------------ test: the study's table
    def on_test_start(self) -> None:
        def collection(horizons: list[int], per_step: bool = True) -> nn.Module:
            return build_metric_collection(
                self.target_channels,
                horizons=horizons,
                per_step=per_step,
                ap_thresholds=self.ap_thresholds,
                # unclamped predictions may leave [0, 1] on purpose (model.clamp_predictions)
                validate_args=self.clamp_predictions,
            ).to(self.device)

        # data.short_test_split: horizons <= data.horizon on the short split (loader 0), the
        # longer ones on the long split (loader 1), as the study tests T = 5 and T = 15
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        short_h: list[int] = []
        if dm is not None and getattr(dm, "short_test_split", None) is not None:
            short_h = [h for h in self.test_horizons if h <= dm.horizon]
        long_h = [h for h in self.test_horizons if h not in short_h]
        baseline = self.test_baseline and not self.observes_targets
        self.short_test_metrics = collection(short_h, per_step=False) if short_h else None
        self.short_baseline_metrics = (
            collection(short_h, per_step=False) if short_h and baseline else None
        )
        self.test_metrics = collection(long_h) if long_h else None
        self.baseline_metrics = collection(long_h) if long_h and baseline else None
        self._two_test_loaders = (
            dm is not None and getattr(dm, "short_test_split", None) is not None
        )

    def test_step(
        self, batch: tuple[Tensor, Tensor], batch_idx: int, dataloader_idx: int = 0
    ) -> None:
        inputs, target = batch
        short = self._two_test_loaders and dataloader_idx == 0
        metrics = self.short_test_metrics if short else self.test_metrics
        baseline = self.short_baseline_metrics if short else self.baseline_metrics
        if metrics is None:
            return
        future = target.shape[1] - self.context
        if future < metrics.frames_needed:
            raise DataError(
                f"test sequences give {future} future frames but model.test_horizons asks for "
                f"{metrics.frames_needed}; set data.test_horizon >= {metrics.frames_needed}"
            )
        preds, _ = self(inputs, targets=target)
        fut_t = target[:, self.context :]
        fut_p = preds[:, self.context - 1 :]
        metrics.update(fut_p.clamp(0, 1) if self.clamp_predictions else fut_p, fut_t)
        if baseline is not None:
            last = target[:, self.context - 1 : self.context].expand_as(fut_t)
            baseline.update(last, fut_t)

    def on_test_epoch_end(self) -> None:
        from ogm_lightning.report import MetricTable

        name = "persistence" if self.observes_targets else self.backbone_cfg.name
        rows = {name: _merged(self.short_test_metrics, self.test_metrics)}
        if self.baseline_metrics is not None or self.short_baseline_metrics is not None:
            rows["persistence"] = _merged(self.short_baseline_metrics, self.baseline_metrics)
        table = MetricTable.from_results(rows)
        self.test_results = rows
        self.test_report = table
        headline = table.headline()
        for key, value in headline.items():
            self.log(f"test/{key}", value, sync_dist=False)

    # ------------------------------------------------------------------ predict
    def predict_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> dict[str, Tensor]:
        inputs, target = batch
        preds, _ = self(inputs, targets=target)
        return {
            "preds": preds[:, self.context - 1 :].clamp(0, 1),
            "target": target[:, self.context :],
        }

    # ------------------------------------------------------------------ optimiser
    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        if not params:
            return None
        opt = torch.optim.Adam(params, lr=self.lr, weight_decay=self.weight_decay)
        if math.isclose(self.lr_decay, 1.0):
            return opt
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=self.lr_decay)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}


def _merged(short: nn.Module | None, long: nn.Module | None) -> dict[str, Any]:
    """One collection result from the short-split and long-split collections (either may be
    ``None``): the union of their horizons, the per-step curves of the long one."""
    out: dict[str, Any] = {"horizons": {}, "steps": {}}
    for part in (short, long):
        if part is not None:
            res = part.compute()
            out["horizons"].update(res["horizons"])
            out["steps"].update(res["steps"])
    return out
