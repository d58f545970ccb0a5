"""ReliabilityDiagram: how far the predicted occupancy probabilities can be trusted, as a plot."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import Callback

from ogm_lightning import viz
from ogm_lightning.callbacks import _common as common
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.evaluation import BASELINES

METRIC = "ece"
"""The registry's calibration metric, whose pooled bin data the collection keeps."""


def reliability_plot(
    curves: Mapping[str, Mapping[str, Any]],
    *,
    title: str | None = None,
    dpi: int = 100,
    size: tuple[float, float] = (4.8, 5.4),
) -> np.ndarray:
    """Reliability diagram through matplotlib (Agg canvas, no pyplot state).

    Args:
        curves: ``{run: {"confidence", "frequency", "count", "edges"}}`` as in the collection's
            ``result["reliability"]``: per bin the mean predicted probability, the share of
            occupied ground truth and the number of cells (``(n_bins,)``, NaN for an empty
            bin), and the bin edges ``(n_bins + 1,)``. Optionally ``"ece"`` (a float) for the
            legend.
        title: figure title. dpi, size: resolution and size in inches.

    Top panel: observed frequency against mean confidence per bin, one line per run, with the
    diagonal of a perfectly calibrated predictor; bottom panel: cells per bin (log scale).

    Returns:
        ``(H, W, 3)`` uint8 image of the figure.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not curves:
        raise ShapeError("reliability_plot: no runs")
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": (3, 1)})
    top.plot([0, 1], [0, 1], color="0.6", linestyle=":", label="perfect calibration")
    n = len(curves)
    for i, (run, rel) in enumerate(curves.items()):
        conf = viz.as_numpy(rel["confidence"]).astype(np.float64).reshape(-1)
        freq = viz.as_numpy(rel["frequency"]).astype(np.float64).reshape(-1)
        count = viz.as_numpy(rel["count"]).astype(np.float64).reshape(-1)
        edges = viz.as_numpy(rel["edges"]).astype(np.float64).reshape(-1)
        if not (conf.shape == freq.shape == count.shape and edges.size == conf.size + 1):
            raise ShapeError(
                f"reliability_plot: run {run!r}: confidence {conf.shape}, frequency "
                f"{freq.shape}, count {count.shape} must be (n_bins,) and edges (n_bins + 1,); "
                f"got edges {edges.shape}"
            )
        ok = np.isfinite(conf) & np.isfinite(freq) & (count > 0)
        ece = rel.get("ece")
        label = run if ece is None or not math.isfinite(float(ece)) else f"{run} (ECE {ece:.3f})"
        dashed = run in BASELINES
        colour = "0.45" if dashed else f"C{i % 10}"
        top.plot(
            conf[ok],
            freq[ok],
            marker="o",
            markersize=3,
            linestyle="--" if dashed else "-",
            color=colour,
            label=label,
        )
        width = np.diff(edges) / max(n, 1)
        bottom.bar(
            edges[:-1] + i * width,
            np.where(count > 0, count, np.nan),
            width=width,
            align="edge",
            color=colour,
            alpha=0.8,
        )
    top.set_xlim(0, 1)
    top.set_ylim(0, 1)
    top.set_ylabel("observed occupied share")
    top.grid(True, alpha=0.3)
    top.legend(fontsize="small", loc="upper left", frameon=False)
    bottom.set_yscale("log")
    bottom.set_ylabel("cells")
    bottom.set_xlabel("predicted occupancy probability")
    bottom.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize="medium")
    fig.tight_layout()
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)


class ReliabilityDiagram(Callback):
    """Reliability diagram of the occupancy probability at the end of ``test``.

    Reads the calibration metric's pooled bin data from the task's test results (the same cells
    as the ECE of the extra table: ground truth certain, i.e. free or occupied), one line for
    the model and one per baseline (dashed) when the task evaluated them. Writes
    ``<run_dir>/media/reliability_diagram/test_T<h>.png`` and logs it as
    ``test/reliability_diagram`` to the loggers that take images (W&B, TensorBoard).

    Args:
        horizon: the test horizon whose frames are pooled (default: the longest one).
        channel: the predicted channel (the calibration metric is computed for occupancy).
    """

    kind = "reliability_diagram"

    def __init__(self, horizon: int | None = None, channel: str = "occupancy") -> None:
        if horizon is not None and horizon < 1:
            raise ConfigError(f"ReliabilityDiagram: horizon must be >= 1 or null, got {horizon}")
        self.horizon, self.channel = horizon, channel
        self.last_path: Path | None = None

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        results = dict(getattr(pl_module, "test_results", None) or {})
        keys = {
            k
            for res in results.values()
            for k in res.get("reliability", {})
            if k[1] == self.channel and k[2] == METRIC
        }
        if not keys:
            common.warn_once(
                self,
                f"ReliabilityDiagram: the test results hold no calibration data for channel "
                f"{self.channel!r} (add '{METRIC}' to model.metrics); no diagram",
            )
            return
        horizons = sorted(k[0] for k in keys)
        if self.horizon is not None and self.horizon not in horizons:
            raise ConfigError(
                f"ReliabilityDiagram: horizon {self.horizon} is not a test horizon; "
                f"model.test_horizons gives {horizons}"
            )
        h = self.horizon or horizons[-1]
        curves = {}
        for run, res in results.items():
            rel = res.get("reliability", {}).get((h, self.channel, METRIC))
            if rel is None:
                continue
            stats = res["horizons"].get((h, self.channel, METRIC), {})
            curves[run] = {**rel, "ece": float(stats["value"]) if "value" in stats else None}
        note = f"{self.channel}, T = {h}, cells with certain ground truth"
        image = reliability_plot(curves, title=f"reliability ({note})")
        path = viz.save_png(common.media_path(trainer, pl_module, self.kind, f"test_T{h}.png"), image)
        common.log_images(trainer, f"test/{self.kind}", [image], captions=[note])
        self.last_path = path
