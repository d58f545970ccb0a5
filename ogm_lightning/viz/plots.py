"""Plots through matplotlib (Agg canvas, no pyplot state): metric curves over the horizon."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ogm_lightning.errors import ShapeError
from ogm_lightning.viz.colours import as_numpy


# --------------------------------------------------------------------------- curves
def horizon_curve_plot(
    curves: Mapping[str, Mapping[str, Mapping[str, Any]]],
    *,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
    ylabels: Mapping[str, str] | None = None,
    title: str | None = None,
    dpi: int = 100,
    panel_size: tuple[float, float] = (3.6, 2.4),
) -> np.ndarray:
    """Metric against prediction step: a grid of panels, rendered with matplotlib (Agg canvas).

    Args:
        curves: ``{row: {metric: {series: values (T,)}}}``: one row of panels per ``row`` (e.g. a
            channel), one column per metric, one line per series (e.g. model and baseline);
            value ``i`` belongs to step ``i + 1``; non-finite values leave gaps. Panels missing
            from a row stay empty. A row named ``""`` gets no row label.
        styles: ``{series: matplotlib line kwargs}`` (``color``, ``linestyle`` …); a series
            keeps one colour in every panel.
        ylabels: ``{metric: column title}`` (default the metric name).
        title: figure title.
        dpi, panel_size: resolution and size (inches) of each panel.

    Panels whose series are all non-finite say ``n/a``.

    Returns:
        ``(H, W, 3)`` uint8 of the figure, about ``panel_size · (n_metrics, n_rows) · dpi``
        pixels plus the legend and title.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not curves or not any(curves.values()):
        raise ShapeError("horizon_curve_plot: no curves")
    styles = styles or {}
    ylabels = ylabels or {}
    metrics = list(dict.fromkeys(m for panels in curves.values() for m in panels))
    series = list(
        dict.fromkeys(s for panels in curves.values() for p in panels.values() for s in p)
    )
    colour = {label: f"C{i % 10}" for i, label in enumerate(series)}
    n_rows, n_cols = len(curves), len(metrics)
    legend_rows = math.ceil(len(series) / 4)
    extra = 0.35 * legend_rows + (0.45 if title else 0.0)
    fig = Figure(figsize=(panel_size[0] * n_cols, panel_size[1] * n_rows + extra), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    handles: dict[str, Any] = {}
    for r, (row, panels) in enumerate(curves.items()):
        for c, metric in enumerate(metrics):
            ax = axes[r, c]
            steps = 1
            drawn = False
            for label, values in panels.get(metric, {}).items():
                v = as_numpy(values).astype(np.float64).reshape(-1)
                steps = max(steps, v.size)
                drawn = drawn or bool(np.isfinite(v).any())
                kw = {
                    "color": colour[label],
                    "marker": "o",
                    "markersize": 3,
                    **styles.get(label, {}),
                }
                (line,) = ax.plot(np.arange(1, v.size + 1), v, label=label, **kw)
                handles.setdefault(label, line)
            if not drawn:  # e.g. AP of a class without positives: say so instead of a blank box
                ax.text(
                    0.5, 0.5, "n/a", ha="center", va="center", transform=ax.transAxes, color="0.5"
                )
            ax.set_xlim(0.5, steps + 0.5)
            if r == 0:
                ax.set_title(ylabels.get(metric, metric), fontsize="medium")
            if r == n_rows - 1:
                ax.set_xlabel("prediction step")
            if c == 0 and row:
                ax.set_ylabel(row)
            ax.grid(True, alpha=0.3)
            ax.xaxis.get_major_locator().set_params(integer=True)
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="lower center",
        ncol=min(max(len(handles), 1), 4),
        fontsize="small",
        frameon=False,
    )
    if title:
        fig.suptitle(title)
    height = fig.get_figheight()
    top = 1 - (0.45 / height if title else 0.0)
    fig.tight_layout(rect=(0, (0.35 * legend_rows + 0.1) / height, 1, top))
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)
