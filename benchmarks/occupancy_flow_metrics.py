"""Update time of the occupancy-flow metrics against the study's metric collection on a test
pass: ``--sequences`` sequences of 15 future 128 x 128 frames in batches of ``--batch``.

Run from the repository root: ``python benchmarks/occupancy_flow_metrics.py`` (``--quick`` for a
smoke run). Prints one row per metric set: seconds of ``update`` over the whole pass (the median
of ``--repeats`` interleaved passes) as process CPU time (robust on a shared machine: time spent
waiting for a core is left out) and as wall time, each with its share of the study collection's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _metrics_extra import synthetic_batch  # noqa: E402

from ogm_lightning.metrics import (  # noqa: E402
    OccupancyFlowMetrics,
    build_metric_collection,
    metric_names,
)
from ogm_lightning.metrics.functional_flow import flow_origins  # noqa: E402
from ogm_lightning.metrics.objects import DYNAMIC_CLASSES  # noqa: E402

GRID, STEPS = 128, 15


def make_batches(sequences: int, batch: int) -> list[dict[str, torch.Tensor]]:
    """Evidential-looking batches with objects, their backward flow and an observed mask."""
    out = []
    for i, start in enumerate(range(0, sequences, batch)):
        b = min(batch, sequences - start)
        preds, target, sem = synthetic_batch(b, STEPS + 1, GRID, GRID, seed=i)
        g = torch.Generator().manual_seed(1000 + i)
        objects = sem.amax(dim=2)  # (b, T + 1, H, W) true object occupancy
        moving = objects[:, 1:, None] > 0
        true_flow = torch.randint(-3, 4, (b, STEPS, 2, 1, 1), generator=g).float() * moving
        pred_flow = true_flow + 0.5 * torch.randn(b, STEPS, 2, GRID, GRID, generator=g)
        out.append(
            {
                "preds": preds[:, 1:, None],
                "target": target[:, 1:, None],
                "semantics": sem[:, 1:],
                "occ": preds[:, 1:],
                "objects": objects[:, 1:],
                "origin": flow_origins(objects[:, 0], objects[:, 1:]),
                "pred_flow": pred_flow,
                "true_flow": true_flow,
                "observed": torch.rand(b, STEPS, GRID, GRID, generator=g) > 0.3,
            }
        )
    return out


def timed_pass(
    make: Callable[[], object], feed: Callable[[object, dict], None], batches
) -> tuple[float, float]:
    """``(CPU seconds, wall seconds)`` of feeding every batch to a fresh metric."""
    metric = make()
    c0, t0 = time.process_time(), time.perf_counter()
    for batch in batches:
        feed(metric, batch)
    return time.process_time() - c0, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=100)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="16 sequences, one pass")
    args = parser.parse_args(argv)
    if args.quick:
        args.sequences, args.repeats = 16, 1
    torch.manual_seed(0)
    batches = make_batches(args.sequences, args.batch)

    def grid(names):
        return lambda: build_metric_collection(
            ["occupancy"],
            horizons=(5, 15),
            metrics=names,
            ap_thresholds=100,
            kernel_options={"object_classes": DYNAMIC_CLASSES},
        )

    def feed_grid(m, b):
        m.update(b["preds"], b["target"], b["semantics"] if m.needs_semantics else None)

    def flow(available):
        return lambda: OccupancyFlowMetrics(horizons=(5, 15), available=available)

    def feed_flow(m, b):
        m.update(
            b["occ"],
            b["objects"],
            origin=b["origin"],
            pred_flow=b["pred_flow"],
            true_flow=b["true_flow"],
            observed=b["observed"],
        )

    sets = {
        "study (mse, is, is_public, ap, accuracy)": (grid(metric_names("study")), feed_grid),
        "study + extra (the test default)": (
            grid([*metric_names("study"), *metric_names("extra")]),
            feed_grid,
        ),
        "occupancy-flow, all 9": (flow(("pred_flow", "true_flow", "observed")), feed_flow),
        "occupancy-flow, mask, no flow (6)": (flow(("observed",)), feed_flow),
        "occupancy-flow, predicted flow only (4)": (flow(("pred_flow",)), feed_flow),
        "occupancy-flow, no flow / mask (2)": (flow(()), feed_flow),
    }
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in sets}
    for _ in range(args.repeats):
        for k, (make, feed) in sets.items():
            times[k].append(timed_pass(make, feed, batches))
    cpu = {k: statistics.median(c for c, _ in v) for k, v in times.items()}
    wall = {k: statistics.median(w for _, w in v) for k, v in times.items()}
    ref = "study (mse, is, is_public, ap, accuracy)"
    print(
        f"{args.sequences} sequences of {STEPS} x {GRID} x {GRID}, batches of {args.batch}, "
        f"median of {args.repeats} passes, torch threads {torch.get_num_threads()}"
    )
    print(f"{'metric set':42s} {'CPU s':>8s} {'/ study':>8s} {'wall s':>8s} {'/ study':>8s}")
    for k in sets:
        print(
            f"{k:42s} {cpu[k]:8.2f} {100 * cpu[k] / cpu[ref]:6.1f} % "
            f"{wall[k]:8.2f} {100 * wall[k] / wall[ref]:6.1f} %"
        )


if __name__ == "__main__":
    main()
