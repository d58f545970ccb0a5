"""OGMTask: the LightningModule that rolls out a predictor, trains its heads and evaluates it.

Its hooks delegate: argument checks to :class:`~ogm_lightning.training.options.TaskOptions`, the
head configuration to :mod:`~ogm_lightning.training.head_config`, NaN/inf handling to
:class:`~ogm_lightning.training.nonfinite.NonFiniteGuard`, test and validation metrics to the
evaluation core (:mod:`ogm_lightning.evaluation`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from ogm_lightning.channels import OCCUPANCY, channel_indices
from ogm_lightning.errors import ConfigError
from ogm_lightning.evaluation import (
    DEFAULT_AP_THRESHOLDS,
    BaselineSkill,
    EvalSpec,
    LossMean,
    StepMSE,
    TestEvaluator,
    baseline_names,
    future_frames,
    per_step_flow,
    prediction_batch,
)
from ogm_lightning.losses import HeadBalance
from ogm_lightning.losses.weighting import change_weights, persistence_frames
from ogm_lightning.models import ScheduledSampling, build_network
from ogm_lightning.models.factory import (
    BackboneFactory,
    factory_config,
    factory_from_config,
    model_name,
)
from ogm_lightning.training import rng_state
from ogm_lightning.training.divergence import DivergenceGuard
from ogm_lightning.training.flow_supervision import check_flow_supervision, flow_epe_loss
from ogm_lightning.training.head_config import Heads
from ogm_lightning.training.loggers import log_table
from ogm_lightning.training.nonfinite import NonFiniteGuard
from ogm_lightning.training.options import TaskOptions, TestOptions, as_dataclass

__all__ = ["OGMTask"]


class OGMTask(L.LightningModule):
    """Train and evaluate an OGM predictor.

    Batches are ``(input (B, T, C_in, H, W), target (B, T, C_target, H, W))`` in [0, 1], the
    target channels being the heads' channels in order; test batches may add ``eval
    (B, T, K, H, W)``, the data module's evaluation-only channels (``data.eval_channels``),
    which only the test metrics read. The model predicts frames ``1 … T − 1``.

    Args:
        backbone: the predictor, a :class:`~ogm_lightning.models.BackboneFactory`: a
            :class:`~ogm_lightning.models.Rollout` subclass or a ``functools.partial`` of one (in
            a config ``{class_path: SimVP, init_args: {hid_s: 16}}``; a registered short name
            such as ``"simvp"`` and that mapping also work from Python). The task calls it with
            the keywords it owns: channels, heads, feedback, output mode and context
            (docs/backbones.md).
        heads: output heads with their channels, activations and losses, a
            :class:`~ogm_lightning.training.head_config.Heads` or anything it takes (a preset
            name such as ``separate``, ``{preset: occupancy, loss: l2}``, a list of heads;
            ``None``: one occupancy head with L1); a config prints the resolved list.
        input_channels: channels the model reads (linked from the data module).
        context: observed frames (linked). horizon: future frames in training (linked).
        loss_frames: ``all`` scores every output frame 1 … T − 1 as the study does; ``future``
            only the predicted future.
        sampling: scheduled-sampling schedule for training.
        lr: Adam learning rate. lr_decay: exponential decay per epoch (the study: 0.977).
        weight_decay: Adam weight decay.
        test_horizons: horizons the test table averages over (the study: 5 and 15).
        test_baseline: also score the registered baselines (Persistence: the last observed
            frame; :mod:`ogm_lightning.evaluation.baselines`) next to the model.
        ap_thresholds: bins of the Average Precision metric (``None``: exact).
        metrics: registered metric names the test computes (``None``: all): the study's table
            and a second one of extra diagnostics (docs/metrics.md).
        on_nonfinite: a NaN/inf prediction, loss or gradient in training: ``stop`` raises
            before the optimiser step, ``skip`` drops the batch (docs/reliability.md).
        clamp_predictions: clamp predictions to [0, 1] before the test metrics; ``False``
            scores raw outputs, as the study's Sinkhorn and BCE rows must have been.
        output: output mode of the heads: ``direct`` (the study's), ``residual`` (a correction of
            the fed frame, Persistence at initialisation) or ``warp`` (the fed frame moved by a
            predicted flow, plus the correction); see ``docs/output_modes.md``.
        output_bound: how an identity head's residual is bounded
            (:data:`~ogm_lightning.models.output_modes.RESIDUAL_BOUNDS`).
        output_resample: how the warp resamples the last observed frame, once per horizon:
            ``bilinear``, ``nearest`` or ``splat`` (docs/output_modes.md).
        future_poses: the warp moves by the batch's future ego poses (a planner's intent)
            instead of the motion extrapolated from the context poses. Off by default; a run
            that sets it sees the future and must be labelled so in every table.
        object_flow: the warp learns a per-cell object flow on top of the ego motion (default);
            ``False`` moves the last observed frame by the ego motion alone and learns only the
            bounded correction (docs/output_modes.md).
        flow_loss: weight of the mean end-point error of the warp's per-step flow against the
            batch's true flow on the target's occupied cells
            (:func:`~ogm_lightning.training.flow_supervision.flow_epe_loss`), added to the
            heads' losses; ``None`` (off). Needs a warp with an object flow, closed-loop training
            and a data set with flow (``data.synthetic.flow: true``).
        divergence_factor: stop training when the loss stays above this multiple of its
            starting level (``None``: off); docs/reliability.md.
        output_band: stop training when a raw head output leaves ``[−band, band]``.
    """

    def __init__(
        self,
        backbone: BackboneFactory,
        heads: Heads | None = None,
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
        ap_thresholds: int | None = DEFAULT_AP_THRESHOLDS,
        metrics: list[str] | None = None,
        on_nonfinite: str = "stop",
        clamp_predictions: bool = True,
        output: str = "direct",
        output_bound: str = "gated",
        output_resample: str = "bilinear",
        future_poses: bool = False,
        object_flow: bool = True,
        flow_loss: float | None = None,
        divergence_factor: float | None = 20.0,
        output_band: float | None = 1e4,
    ) -> None:
        super().__init__()
        self.opts = TaskOptions(
            context=context,
            horizon=horizon,
            loss_frames=loss_frames,
            lr=lr,
            lr_decay=lr_decay,
            weight_decay=weight_decay,
            test=TestOptions(
                horizons=test_horizons,
                baseline=test_baseline,
                ap_thresholds=ap_thresholds,
                metrics=metrics,
                clamp_predictions=clamp_predictions,
            ),
        )
        factory = factory_from_config(backbone)
        self.heads = Heads(heads)
        self.input_channels = list(input_channels or ["occupancy"])
        channel_indices(self.input_channels)
        self.sampling = as_dataclass(ScheduledSampling, sampling) or ScheduledSampling()
        self.flow_loss = check_flow_supervision(flow_loss, output, object_flow, self.sampling)
        self._ego_mask: Tensor | None = None  # the data set's ego footprint, from setup()
        self.target_channels = self.heads.channels
        self.save_hyperparameters()
        # the resolved list as plain mappings: a checkpoint rebuilds the same heads without the
        # preset files
        self.hparams["heads"] = self.heads.to_config()
        if not isinstance(self.hparams.get("backbone"), dict):
            # a class or partial from Python: saved as {class_path, init_args}, the form the CLI
            # saves and load_from_checkpoint rebuilds from (None: a callable of another kind,
            # kept as it is)
            self.hparams["backbone"] = factory_config(factory) or self.hparams["backbone"]

        self.net = build_network(
            factory,
            self.input_channels,
            self.target_channels,
            self.heads.specs(),
            context=context,
            output=output,
            output_bound=output_bound,
            output_resample=output_resample,
            future_poses=future_poses,
            object_flow=object_flow,
        )
        self.output, self.output_bound = output, output_bound
        self.future_poses = future_poses
        #: the model's row name in the test tables (its registry key or class name)
        self.model_name = model_name(self.net)
        self.losses = nn.ModuleList(self.heads.build_losses())
        self.head_slices = self.heads.slices
        names = self.heads.names
        self.guard = NonFiniteGuard(on_nonfinite, names, self.head_slices, list(self.losses))
        self.on_nonfinite = on_nonfinite
        self.divergence = DivergenceGuard(divergence_factor, output_band)
        # Filled from the data set's class counts in setup() when class balance is asked for.
        self._balance: list[HeadBalance | None] = [None] * len(self.heads)
        self.val_loss = LossMean(names)
        self.val_mse = StepMSE(horizon)
        # val/skill_<metric>: the model against the strongest baseline on the same batches
        baselines = self.evaluation_baselines()
        self.val_skill = BaselineSkill(baselines, ap_thresholds) if baselines else None
        self.evaluator: TestEvaluator | None = None
        self.run_dir: Path | None = None
        # After ``test``: {run name: collection result} and the table built from it.
        self.test_results: dict[str, Any] = {}
        self.test_report: Any = None
        # ... and the occupancy-flow table's (``None`` when nothing was scored).
        self.test_flow_results: dict[str, Any] = {}
        self.test_flow_report: Any = None
        # ... and the paired table of the model against each baseline (``None`` without one).
        self.test_paired_results: dict[str, Any] = {}
        self.test_paired_report: Any = None

    # ------------------------------------------------------------------ options
    # The checked options of :attr:`opts`, read by the hooks, the evaluation and the callbacks.
    @property
    def context(self) -> int:
        return self.opts.context

    @property
    def horizon(self) -> int:
        return self.opts.horizon

    @property
    def loss_frames(self) -> str:
        return self.opts.loss_frames

    @property
    def lr(self) -> float:
        return self.opts.lr

    @property
    def lr_decay(self) -> float:
        return self.opts.lr_decay

    @property
    def weight_decay(self) -> float:
        return self.opts.weight_decay

    @property
    def test_horizons(self) -> list[int]:
        return list(self.opts.test.horizons or [])

    @property
    def test_baseline(self) -> bool:
        return self.opts.test.baseline

    @property
    def ap_thresholds(self) -> int | None:
        return self.opts.test.ap_thresholds

    @property
    def metrics(self) -> list[str]:
        return list(self.opts.test.metrics or [])

    @property
    def clamp_predictions(self) -> bool:
        return self.opts.test.clamp_predictions

    # ------------------------------------------------------------------ setup
    @property
    def datamodule(self) -> Any:
        return getattr(self.trainer, "datamodule", None) if self._trainer is not None else None

    def setup(self, stage: str) -> None:
        dm = self.datamodule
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
            mode = getattr(getattr(self.net, "heads", None), "mode", None)
            if mode is not None:  # the warp turns poses (metres) into cells at the data's scale
                mode.cell_size = float(manifest.cell_size)
            self._ego_mask = manifest.ego_mask()
        self._balance = self.heads.balances(manifest)

    # ------------------------------------------------------------------ rollout and loss
    def forward(
        self, inputs: Tensor, *, sampling_mask: Tensor | None = None, poses: Tensor | None = None
    ):
        """Roll out: ``inputs (B, T, C_in, H, W)`` → ``(preds, logits)`` each ``(B, T − 1, C_target, H, W)``.

        ``sampling_mask``: scheduled sampling's ``(T − 2, B)`` choice of ground truth over
        prediction after the context (training only). ``poses``: the batch's ego poses
        ``(B, T, 3)`` (x, y, yaw), or ``None``; the warp reads the context poses only unless
        ``future_poses`` is set."""
        return self.net(
            inputs, self.context, sampling_mask=sampling_mask, return_logits=True, poses=poses
        )

    def compute_loss(
        self, preds: Tensor, logits: Tensor, target: Tensor, reference: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Weighted sum of the heads' losses on the scored frames; returns ``(total, per-head)``.

        ``reference``: Persistence's frames ``(B, T − 1, C_target, H, W)``, read by the heads
        with ``change_weight``."""
        first = 0 if self.loss_frames == "all" else self.context - 1
        total = preds.new_zeros(())
        parts: dict[str, Tensor] = {}
        for i, (h, sl, loss_fn) in enumerate(zip(self.heads, self.head_slices, self.losses)):
            p = (logits if loss_fn.takes_logits else preds)[:, first:, sl]
            t = target[:, first:, sl]
            balance = self._balance[i]
            w = balance.weight(t) if balance is not None else None
            if h.change_weight is not None and reference is not None:
                cw = change_weights(t, reference[:, first:, sl], h.change_weight)
                w = cw if w is None else cw * w
            value = loss_fn(p, t, weight=w)
            parts[h.name] = value
            total = total + h.weight * value
        return total, parts

    def _flow_epe(self, batch: Any, target: Tensor) -> Tensor:
        """The flow supervision term of ``model.flow_loss`` (unweighted) for the last forward."""
        k = self.target_channels.index(OCCUPANCY)
        return flow_epe_loss(
            self.net.warp_flow, getattr(batch, "flow", None), target[:, :, k], self.context,
            self._ego_mask,
        )  # fmt: skip

    def _log_loss(
        self, stage: str, loss: Tensor, parts: dict[str, Tensor], bs: int, **kw: Any
    ) -> None:
        """``{stage}/loss`` and, with several heads, ``{stage}/loss_{head}``."""
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=bs, **kw)
        for name, v in parts.items() if len(parts) > 1 else ():
            self.log(f"{stage}/loss_{name}", v, batch_size=bs, **kw)

    def training_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> Tensor | None:
        inputs, target = batch[0], batch[1]
        b, t = inputs.shape[:2]
        mask = self.sampling.mask(b, t, self.context, self.global_step, device=inputs.device)
        preds, logits = self(inputs, sampling_mask=mask, poses=_poses(batch))
        problem = self.guard.outputs(preds, logits)
        ref = persistence_frames(target, self.context)
        loss, parts = (
            (None, {}) if problem else self.compute_loss(preds, logits, target[:, 1:], ref)
        )
        # the backbone's own terms (PredRNN-V2's decoupling, TAU's divergence), already weighted
        aux = getattr(self.net, "auxiliary_losses", lambda *_: {})(preds, target[:, 1:])
        if self.flow_loss is not None and loss is not None:
            aux = {**aux, "flow_epe": self.flow_loss * self._flow_epe(batch, target)}
        if loss is not None:
            loss = loss + sum(aux.values(), loss.new_zeros(()))
        problem = problem or self.guard.loss(loss, parts)
        if self.guard.trips(problem, self._where(batch_idx), self._trainer):
            self.log("train/nonfinite_skipped", float(self.guard.skipped))
            return None  # skip mode: Lightning runs no backward / optimiser step for None
        self.divergence.stop_if_diverged(
            float(loss.detach()), logits, self._where(batch_idx), self._trainer
        )
        self._log_loss("train", loss, parts, b)
        for name, value in aux.items():
            self.log(f"train/aux_{name}", value.detach(), batch_size=b)
        self.log("train/teacher_prob", self.sampling.future_prob(self.global_step), batch_size=b)
        if self._trainer is not None and self.trainer.optimizers:
            self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], batch_size=b)
        if self.guard.mode == "skip":
            self.log("train/nonfinite_skipped", float(self.guard.skipped), batch_size=b)
        return loss

    def on_fit_start(self) -> None:
        self.divergence.reset()

    def _where(self, batch_idx: int) -> tuple[int, int, int]:
        epoch = self.current_epoch if self._trainer is not None else 0
        return self.global_step, epoch, batch_idx

    def on_before_optimizer_step(self, optimizer: Any) -> None:
        problem = self.guard.gradients(self.parameters())
        where = self._where(int(self.trainer.fit_loop.epoch_loop.batch_idx))
        if self.guard.trips(problem, where, self._trainer):
            self.log("train/nonfinite_skipped", float(self.guard.skipped))
            for p in self.parameters():
                p.grad = None  # skip mode: Adam leaves parameters without a gradient unchanged

    def validation_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> None:
        inputs, target = batch[0], batch[1]
        preds, logits = self(inputs, poses=_poses(batch))
        self.guard.validation(preds, logits, self.global_step, batch_idx)
        ref = persistence_frames(target, self.context)
        loss, parts = self.compute_loss(preds, logits, target[:, 1:], ref)
        if self.flow_loss is not None:
            epe = self._flow_epe(batch, target)
            loss = loss + self.flow_loss * epe
            self.log("val/flow_epe", epe, batch_size=inputs.shape[0])
        self.val_loss.update(loss, parts, inputs.shape[0])
        k = self.target_channels.index(OCCUPANCY) if OCCUPANCY in self.target_channels else 0
        fut_p, fut_t = future_frames(preds[:, :, k], target[:, :, k], self.context)
        fut_p = fut_p.clamp(0, 1)
        self.val_mse.update(fut_p, fut_t)
        if self.val_skill is not None:
            self.val_skill.update(fut_p, target[:, : self.context, k], fut_t, poses=_poses(batch))

    def on_validation_epoch_end(self) -> None:
        for key, value in self.val_loss.compute_and_reset().items():
            self.log(key, value, prog_bar=key == "val/loss")
        for key, value in self.val_mse.compute_and_reset().items():
            self.log(key, value, prog_bar=key == "val/mse")
        if self.val_skill is not None and self.val_skill.updated:
            for key, v in self.val_skill.compute().items():
                self.log(f"val/{key}", v.float(), prog_bar=key == "skill_mse")
            self.val_skill.reset()

    # ------------------------------------------------------------------ test: the two tables
    def evaluation_baselines(self) -> list[str]:
        """The registered baselines scored beside the model (Persistence and the ego-motion
        baseline, which reads the batches' ego poses when they have them and estimates the
        motion from the context grids otherwise); those that cannot run without poses are left
        out."""
        return list(baseline_names(poses=False))

    def eval_spec(self) -> EvalSpec:
        """What the test scores (:class:`~ogm_lightning.evaluation.EvalSpec`): the heads'
        channels, ``model.metrics``, ``model.test_horizons``, ``model.ap_thresholds``, the data
        module's evaluation-only channels and its data set's ego footprint."""
        dm = self.datamodule
        manifest = getattr(dm, "manifest", None)
        return EvalSpec(
            self.target_channels,
            metrics=self.metrics,
            horizons=self.test_horizons,
            ap_thresholds=self.ap_thresholds,
            eval_channels=list(getattr(dm, "eval_channels_in_use", []) or []),
            ego_mask=None if manifest is None else manifest.ego_mask(),
            baseline_options={} if manifest is None else {"cell_size": float(manifest.cell_size)},
        )

    def on_test_start(self) -> None:
        dm = self.datamodule
        two = dm is not None and getattr(dm, "short_test_split", None) is not None
        self.evaluator = TestEvaluator(
            self.eval_spec(),
            context=self.context,
            short_horizon=dm.horizon if two else None,
            baselines=self.evaluation_baselines() if self.test_baseline else [],
            clamp=self.clamp_predictions,
            device=self.device,
            flow_table=True,
        )

    def test_step(self, batch: tuple[Tensor, ...], batch_idx: int, dataloader_idx: int = 0) -> None:
        assert self.evaluator is not None
        preds, _ = self(batch[0], poses=_poses(batch))
        self.evaluator.update(
            preds,
            batch[1],
            batch[2] if len(batch) > 2 else None,
            dataloader_idx,
            poses=_poses(batch),
            warp_flow=getattr(self.net, "warp_flow", None),
            flow=getattr(batch, "flow", None),
            observed=getattr(batch, "observed", None),
        )

    def on_test_epoch_end(self) -> None:
        assert self.evaluator is not None
        self.test_results, self.test_report, headline = self.evaluator.report(self.model_name)
        self.test_flow_results, self.test_flow_report = self.evaluator.flow_report(self.model_name)
        self.test_paired_results, self.test_paired_report = self.evaluator.paired_report()
        if self.test_flow_report is not None:
            headline.update(
                {f"occupancy_flow/{k}": v for k, v in self.test_flow_report.headline().items()}
            )
        for key, value in headline.items():
            self.log(f"test/{key}", value, sync_dist=False)
        if self._trainer is not None:
            for key, part in (
                ("test/table", self.test_report),
                ("test/table_extra", self.test_report.extra),
                ("test/table_occupancy_flow", self.test_flow_report),
                ("test/table_paired", self.test_paired_report),
            ):
                if part is not None:
                    log_table(self.trainer, key, part.columns(), part.rows())

    # ------------------------------------------------------------------ predict
    def predict_step(self, batch: tuple[Tensor, Tensor], batch_idx: int) -> dict[str, Tensor]:
        """One batch for the prediction writer (:func:`~ogm_lightning.evaluation.prediction_batch`)."""
        inputs, target = batch[0], batch[1]
        preds, _ = self(inputs, poses=_poses(batch))
        indices = None
        if self._trainer is not None:
            indices = getattr(self.trainer.predict_loop, "current_batch_indices", None)
        out = prediction_batch(inputs, target, preds, self.context, indices)
        tau, horizon = self.context, out["preds"].shape[1]
        warp_flow = getattr(self.net, "warp_flow", None)
        if warp_flow is not None:
            out["flow"] = per_step_flow(warp_flow[:, tau - 1 :])
        poses, flow, observed = (getattr(batch, k, None) for k in ("poses", "flow", "observed"))
        if poses is not None:
            out["poses"] = poses[:, : tau + horizon]
        if flow is not None:
            out["true_flow"] = flow[:, tau : tau + horizon]
        if observed is not None:
            out["observed"] = observed[:, tau : tau + horizon]
        return out

    # ------------------------------------------------------------------ resume: random state
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Store the global random states in the checkpoint (:func:`.rng_state.capture`)."""
        checkpoint["ogm_rng"] = rng_state.capture()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Restore what :meth:`on_save_checkpoint` stored (nothing in a plain Lightning one)."""
        state = checkpoint.get("ogm_rng")
        if state:
            rng_state.restore(state)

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


def _poses(batch: Any) -> Tensor | None:
    """The ego poses ``(B, T, 3)`` of a batch (the data module's ``SequenceBatch.poses``), or
    ``None`` for a batch without them (a plain tuple, or a data set without poses)."""
    return getattr(batch, "poses", None)
