"""HorizonCurves: every metric against the prediction step, per channel, as a plot and a table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback

from ogm_lightning import viz
from ogm_lightning.callbacks import _common as common
from ogm_lightning.channels import CHANNELS
from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics import METRICS, build_metric_collection, metric_names
from ogm_lightning.metrics.registry import check_metric_names
from ogm_lightning.report import CURVES_COLUMNS, curves_csv
from ogm_lightning.training.loggers import log_table

COLUMNS = list(CURVES_COLUMNS)
"""CSV / table columns, as :func:`ogm_lightning.report.curves_csv` writes them: ``run`` the model
(or ``persistence``), ``mean``/``std`` over sequences, ``value`` pooled over all grids."""


def curve_rows(results: dict[str, Any]) -> list[list[Any]]:
    """``{model name: OGMMetricCollection.compute()}`` → rows of :data:`COLUMNS`, one per step."""
    rows: list[list[Any]] = []
    for name, res in results.items():
        for (ch, m), s in res.get("steps", {}).items():
            stats = {
                k: np.asarray(viz.as_numpy(s[k]), dtype=np.float64).reshape(-1)
                for k in ("mean", "std", "value", "n")
            }
            for t in range(stats["mean"].size):
                rows.append(
                    [
                        name,
                        ch,
                        m,
                        t + 1,
                        *(float(stats[k][t]) for k in ("mean", "std", "value")),
                        int(stats["n"][t]),
                    ]
                )
    return rows


def curve_plot(results: dict[str, Any], *, title: str | None = None) -> np.ndarray:
    """One row of panels per channel, one column per metric, one line per model (the
    persistence baseline dashed) → RGB ``(H, W, 3)`` uint8. The registry's ``"extra"`` metrics
    (object recall, blur, calibration, ...) form a second figure below the study's metrics."""
    curves: dict[bool, dict[str, dict[str, dict[str, Any]]]] = {}
    metrics_seen: list[str] = []
    for name, res in results.items():
        for (ch, m), s in res.get("steps", {}).items():
            extra = m in METRICS and METRICS[m].table == "extra"
            curves.setdefault(extra, {}).setdefault(ch, {}).setdefault(m, {})[name] = s["mean"]
            if m not in metrics_seen:
                metrics_seen.append(m)
    order = [m for m in METRICS if m in metrics_seen] + [
        m for m in metrics_seen if m not in METRICS
    ]
    shown = {m: METRICS[m].long_name or m if m in METRICS else m for m in order}
    ylabels = {shown[m]: METRICS[m].axis_label if m in METRICS else m for m in order}
    styles = {"persistence": {"linestyle": "--", "color": "0.45"}}
    images = []
    for extra in sorted(curves):
        rows = {
            ch: {shown[m]: panels[m] for m in order if m in panels}
            for ch, panels in sorted(
                curves[extra].items(),
                key=lambda kv: CHANNELS.index(kv[0]) if kv[0] in CHANNELS else 99,
            )
        }
        head = title if not images else None
        images.append(viz.horizon_curve_plot(rows, styles=styles, ylabels=ylabels, title=head))
    return viz.stack_images(images, sep=8)


class HorizonCurves(Callback):
    """Per-step curves of every test metric for every predicted channel: MSE, IS, AP and
    Accuracy, and for occupancy the extra diagnostics (object recall / precision, blur,
    entropy, soft-IoU, ECE) in a row of their own.

    * at the end of ``test``: the task's test metrics (the same numbers as the test table, over
      the whole test split), with the persistence baseline when the task evaluated it;
    * at the end of ``fit`` (``at_fit_end``): a quick evaluation of the final weights on
      ``max_sequences`` seeded sequences of ``split`` (``test_long``: 15 steps), so a plain
      ``fit`` already shows how the error grows with the horizon (``max_sequences`` caps the
      cost; a smaller split is used whole).

    Writes ``<run_dir>/media/horizon_curves/<fit_end|test>.png`` and
    ``<run_dir>/tables/horizon_curves_<fit_end|test>.csv`` (:data:`COLUMNS`), and logs the plot
    (``<stage>/horizon_curves``) and the table (``<stage>/horizon_curves_table``).

    Args:
        at_fit_end: evaluate and plot when ``fit`` ends.
        at_test_end: plot the test metrics when ``test`` ends.
        split: split of the fit-end evaluation (default: the data module's ``test_split``).
        max_sequences: at most this many sequences for the fit-end evaluation, drawn with
            ``seed`` (``None``: the whole split).
        seed: seed of their choice.
        metrics: registered metric names for the fit-end evaluation (default: the task's
            ``model.metrics``, all registered metrics unless set; object recall reads the
            semantic ground truth of the data module's evaluation-only channels, as in ``test``).
        baseline: add the persistence baseline (last observed frame) to the fit-end evaluation.
        batch_size: sequences per forward pass (default: the data module's batch size).
    """

    kind = "horizon_curves"

    def __init__(
        self,
        at_fit_end: bool = True,
        at_test_end: bool = True,
        split: str | None = None,
        max_sequences: int | None = 32,
        seed: int = 0,
        metrics: list[str] | None = None,
        baseline: bool = True,
        batch_size: int | None = None,
    ) -> None:
        if max_sequences is not None and max_sequences < 1:
            raise ConfigError(
                f"HorizonCurves: max_sequences must be >= 1 or null, got {max_sequences}"
            )
        check_metric_names(metrics or [], "HorizonCurves")
        self.at_fit_end, self.at_test_end = at_fit_end, at_test_end
        self.split, self.max_sequences, self.seed = split, max_sequences, seed
        self.metrics = list(metrics) if metrics else None
        self.baseline, self.batch_size = baseline, batch_size
        self.indices: list[int] = []
        self.last_paths: dict[str, Path] = {}
        self._dm: Any = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if not list(getattr(pl_module, "target_channels", [])):
            raise ConfigError("HorizonCurves: the task has no target_channels (use OGMTask)")
        if stage != "fit" or not self.at_fit_end:
            return
        dm = common.datamodule_of(trainer, "HorizonCurves")
        self._split = self.split or str(getattr(dm, "test_split", "test_long"))
        self._frames = int(dm.context) + int(dm.test_horizon)
        available = common.check_split(dm, self._split, None, self._frames, "HorizonCurves")
        n = available if self.max_sequences is None else min(self.max_sequences, available)
        self.indices = common.pick_sequences(available, n, self.seed)
        self._dm = dm

    # ------------------------------------------------------------------ fit end: own evaluation
    def evaluate(self, trainer: L.Trainer, pl_module: L.LightningModule) -> dict[str, Any]:
        """Per-step metrics of the model (and persistence) on the chosen sequences."""
        dm = self._dm
        future = int(dm.test_horizon)
        ctx = int(dm.context)
        chans = list(pl_module.target_channels)
        ap_bins = getattr(pl_module, "ap_thresholds", None) or 100

        task_make = getattr(pl_module, "make_metric_collection", None)

        def make() -> Any:
            if task_make is not None:  # the task's metrics and object classes
                return task_make(metrics=self.metrics, horizons=[future], sync_on_compute=False)
            return build_metric_collection(
                chans,
                horizons=[future],
                metrics=self.metrics or list(metric_names("study")),
                ap_thresholds=ap_bins,
                kernel_options={"object_classes": ("occupied",)},  # no task to ask for classes
                sync_on_compute=False,
            ).to(pl_module.device)

        model, base = make(), (make() if self.baseline else None)
        ds = dm.dataset(self._split, self._frames)
        bs = self.batch_size or int(getattr(dm, "batch_size", 8))
        needs_sem = bool(getattr(model, "needs_semantics", False))
        ds_eval = dm.dataset(self._split, self._frames, with_eval=True) if needs_sem else None
        chunks = [self.indices[i : i + max(1, bs)] for i in range(0, len(self.indices), max(1, bs))]
        for chunk, (_x, y, p) in zip(chunks, common.rollouts(trainer, pl_module, ds, self.indices, bs)):
            fut_t = y[:, ctx:].float()
            sem = None
            if ds_eval is not None:
                items = [ds_eval[i] for i in chunk]
                extra = (
                    torch.stack([it[2] for it in items]).to(y.device) if len(items[0]) > 2 else None
                )
                full = pl_module.eval_semantics(y, extra)
                sem = None if full is None else full[:, ctx:]
            model.update(p[:, ctx - 1 :], fut_t, sem)
            if base is not None:
                base.update(y[:, ctx - 1 : ctx].float().expand_as(fut_t), fut_t, sem)
        out = {_model_name(pl_module): model.compute()}
        if base is not None:
            out["persistence"] = base.compute()
        return out

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.at_fit_end and trainer.is_global_zero and self.indices:
            results = self.evaluate(trainer, pl_module)
            note = f"{self._split}, {len(self.indices)} sequences, final weights"
            self.publish(trainer, pl_module, results, stage="fit_end", note=note)

    # ------------------------------------------------------------------ test end: the task's metrics
    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.at_test_end:
            return
        # the task's computed results (``test_results``), else compute its metrics, on every rank:
        # compute() is a collective unless the task's epoch end cached it
        results = dict(getattr(pl_module, "test_results", None) or {})
        metrics = getattr(pl_module, "test_metrics", None)
        if not results and metrics is not None:
            results = {_model_name(pl_module): metrics.compute()}
            base = getattr(pl_module, "baseline_metrics", None)
            if base is not None:
                results["persistence"] = base.compute()
        if not results:
            common.warn_once(self, "HorizonCurves: the task kept no test results; no curves at test end")
            return
        if not trainer.is_global_zero:
            return
        if not any(r.get("steps") for r in results.values()):
            common.warn_once(
                self, "HorizonCurves: the test metrics hold no per-step curves (per_step=False)"
            )
            return
        split = getattr(getattr(trainer, "datamodule", None), "test_split", "test")
        self.publish(trainer, pl_module, results, stage="test", note=f"{split}, all sequences")

    def publish(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        results: dict[str, Any],
        *,
        stage: str,
        note: str,
    ) -> dict[str, Path]:
        """Write the plot and the CSV, and log both."""
        rows = curve_rows(results)
        image = curve_plot(results, title=f"metrics per prediction step ({note})")
        png = viz.save_png(common.media_path(trainer, pl_module, self.kind, f"{stage}.png"), image)
        csv = common.table_path(trainer, pl_module, f"horizon_curves_{stage}.csv")
        csv.write_text(curves_csv(results), encoding="utf-8")
        common.log_images(trainer, f"{stage}/horizon_curves", [image], captions=[note])
        log_table(trainer, f"{stage}/horizon_curves_table", COLUMNS, rows)
        self.last_paths = {"plot": png, "table": csv}
        return self.last_paths


def _model_name(pl_module: L.LightningModule) -> str:
    return str(getattr(pl_module, "model_name", None) or "model")
