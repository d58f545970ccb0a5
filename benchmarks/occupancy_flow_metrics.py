"""Cost of the occupancy-flow metrics against the study's metrics on a test pass.

Run from the repository root: ``python benchmarks/occupancy_flow_metrics.py`` (``--quick`` for a
smoke run). Every figure is the median of ``--repeats`` interleaved passes, as process CPU time
(robust on a shared machine: time spent waiting for a core is left out), and for the metric
sets also as wall time.

1. **Metrics alone:** ``update`` of each metric set over ``--sequences`` sequences of 15 future
   128 x 128 frames in batches of ``--batch``, with its share of the study collection's.
2. **The test pass:** :class:`~ogm_lightning.evaluation.TestEvaluator` with the occupancy-flow
   table on ``--pass-sequences`` sequences of 5 + 15 frames of 128 x 128 in batches of
   ``--pass-batch`` (one occupancy channel, the dynamic classes as evaluation-only channels, an
   ego footprint, moving ego poses, a warp model's flow, a true flow and observed codes), scored
   with the study's metrics and the rows model, Persistence and the ego-motion baseline. Each
   part of the pass is timed where it runs (the study's collections of the three rows; the
   table's ground truth, the warp's per-step flow, each baseline's flow, each row's metrics) and
   given as a share of the study's metrics of the same pass; the table with all three rows and
   with the model's row only are sums of these parts. The study's collections and the table's
   metrics alone, on inputs prepared beforehand, are timed between the passes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _metrics_extra import synthetic_batch  # noqa: E402

from ogm_lightning.evaluation import EvalSpec, TestEvaluator  # noqa: E402
from ogm_lightning.evaluation.baselines import get_baseline  # noqa: E402
from ogm_lightning.evaluation.flow_table import (  # noqa: E402
    BASELINE_FLOWS,
    FlowBatch,
    OccupancyFlowTable,
    per_step_flow,
)
from ogm_lightning.metrics import (  # noqa: E402
    OccupancyFlowMetrics,
    build_metric_collection,
    metric_names,
)
from ogm_lightning.metrics.functional_flow import flow_origins  # noqa: E402
from ogm_lightning.metrics.objects import DYNAMIC_CLASSES  # noqa: E402

GRID, STEPS, CONTEXT = 128, 15, 5
BASELINES = ("persistence", "ego_motion")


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


def make_pass_batches(sequences: int, batch: int) -> list[dict[str, torch.Tensor]]:
    """Test batches as ``test_step`` hands them to the evaluator: the rollout ``preds (B, T - 1,
    1, H, W)``, ``target (B, T, 1, H, W)``, the classes ``extra (B, T, 3, H, W)``, ego ``poses``,
    the warp's accumulated ``warp_flow``, the true ``flow`` and ``observed`` codes."""
    frames = CONTEXT + STEPS
    out = []
    for i, start in enumerate(range(0, sequences, batch)):
        b = min(batch, sequences - start)
        preds, target, sem = synthetic_batch(b, frames, GRID, GRID, seed=i)
        g = torch.Generator().manual_seed(2000 + i)
        velocity = torch.randint(-2, 3, (b, 1, 2, 1, 1), generator=g).float()
        k = torch.arange(1, STEPS + 1, dtype=torch.float32).view(1, STEPS, 1, 1, 1)
        warp = torch.zeros(b, frames - 1, 2, GRID, GRID)
        warp[:, CONTEXT - 1 :] = k * velocity + 0.3 * torch.randn(
            b, STEPS, 2, GRID, GRID, generator=g
        )
        moving = sem.amax(dim=2, keepdim=True) > 0
        flow = moving * torch.randint(-3, 4, (b, frames, 2, 1, 1), generator=g).float()
        t = torch.arange(frames, dtype=torch.float32)
        poses = torch.stack((1.0 * t, 0.2 * t, 0.01 * t), dim=-1).expand(b, -1, -1).contiguous()
        out.append(
            {
                "preds": preds[:, 1:, None],
                "target": target[:, :, None],
                "extra": sem,
                "poses": poses,
                "warp_flow": warp,
                "flow": flow,
                "observed": torch.randint(0, 3, (b, frames, GRID, GRID), generator=g).to(
                    torch.uint8
                ),
            }
        )
    return out


def pass_spec() -> EvalSpec:
    """The evaluation of the test pass: the study's metrics of the occupancy channel."""
    ego = torch.zeros(GRID, GRID, dtype=torch.bool)
    ego[GRID // 2 - 4 : GRID // 2 + 4, GRID // 2 - 2 : GRID // 2 + 2] = True
    return EvalSpec(
        ["occupancy"],
        metrics=list(metric_names("study")),
        horizons=(5, 15),
        eval_channels=list(DYNAMIC_CLASSES),
        ego_mask=ego,
        baseline_options={"cell_size": 1 / 3},
    )


def evaluator(spec: EvalSpec, table: bool) -> TestEvaluator:
    return TestEvaluator(spec, context=CONTEXT, baselines=list(BASELINES), flow_table=table)


def feed_pass(ev: TestEvaluator, b: dict[str, torch.Tensor]) -> None:
    ev.update(
        b["preds"],
        b["target"],
        b["extra"],
        poses=b["poses"],
        warp_flow=b["warp_flow"],
        flow=b["flow"],
        observed=b["observed"],
    )


def prepared_rows(spec: EvalSpec, batches: list[dict[str, torch.Tensor]]) -> list[dict]:
    """Per batch, what the evaluator hands the metrics: every row's prediction of the future
    frames (and its object occupancy and backward flow for the table), the table's inputs."""
    ev = evaluator(spec, True)
    out = []
    for b in batches:
        tau, h = CONTEXT, STEPS
        fut_p = b["preds"][:, tau - 1 :].clamp(0, 1)
        fut_t = b["target"][:, tau:]
        context = b["target"][:, :tau]
        options = {"poses": b["poses"], "ego_mask": spec.ego_mask, **spec.baseline_options}
        rows = {"model": (fut_p, -per_step_flow(b["warp_flow"][:, tau - 1 :]))}
        for name in BASELINES:
            pred = get_baseline(name)(context, h, channels=["occupancy"], **options).clamp(0, 1)
            rows[name] = (pred, BASELINE_FLOWS[name](context, h, channels=["occupancy"], **options))
        truth = ev.flow_truth(b["target"][:, tau - 1 :], b["extra"][:, tau - 1 :])
        out.append(
            {
                "target": fut_t,
                "rows": rows,
                "truth": truth,
                "true_flow": b["flow"][:, tau : tau + h],
                "observed": b["observed"][:, tau : tau + h],
            }
        )
    return out


def study_rows(spec: EvalSpec) -> dict[str, object]:
    return {row: spec.collection() for row in ("model", *BASELINES)}


def feed_study_rows(colls: dict[str, object], p: dict) -> None:
    for row, coll in colls.items():
        coll.update(p["rows"][row][0], p["target"], None)  # type: ignore[attr-defined]


def flow_table_rows() -> OccupancyFlowTable:
    return OccupancyFlowTable({"long": [5, 15]}, baselines=list(BASELINES))


def feed_flow_table(table: OccupancyFlowTable, p: dict) -> None:
    truth = p["truth"]
    fb = FlowBatch(  # a fresh batch: its checked ground truth is built in the timed pass
        truth=truth[:, 1:],
        origin=truth[:, 0],
        true_flow=torch.where((truth[:, 1:] > 0).unsqueeze(2), -p["true_flow"], 0.0),
        observed=p["observed"] == 1,
    )
    for row, (pred, flow) in p["rows"].items():
        table.update("__model__" if row == "model" else row, "long", pred[:, :, 0], fb, flow)


class PartTimer:
    """Process CPU seconds spent in wrapped callables, summed per part."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)

    def wrap(self, part: str | Callable[[tuple], str], fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            c0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                key = part(args) if callable(part) else part
                self.cpu[key] += time.process_time() - c0

        return timed


def instrumented_pass(spec: EvalSpec, batches: list[dict[str, torch.Tensor]]) -> dict[str, float]:
    """One test pass with the table, the CPU time of each of its parts: the study's collections
    of every row, and the table's work (the warp's per-step flow, the ground truth, each
    baseline's flow, each row's table metrics; the shared truth checks go to the first row)."""
    from ogm_lightning.evaluation import evaluator as evaluator_module

    ev = evaluator(spec, True)
    timer = PartTimer()
    for parts in (ev.model, *ev.baselines.values()):
        for coll in parts.values():
            if coll is not None:
                coll.update = timer.wrap("study", coll.update)  # type: ignore[method-assign]
    assert ev.flow is not None
    ev.flow.update = timer.wrap(  # type: ignore[method-assign]
        lambda args: f"metrics {'model' if args[0] == '__model__' else args[0]}", ev.flow.update
    )
    ev.flow_truth = timer.wrap("truth", ev.flow_truth)  # type: ignore[method-assign]
    saved_flows = dict(evaluator_module.BASELINE_FLOWS)
    saved_step = evaluator_module.per_step_flow
    saved_batch = evaluator_module.FlowBatch.__dict__["from_sequence"]
    try:
        for name, fn in saved_flows.items():
            evaluator_module.BASELINE_FLOWS[name] = timer.wrap(f"flow {name}", fn)
        evaluator_module.per_step_flow = timer.wrap("flow model", saved_step)
        evaluator_module.FlowBatch.from_sequence = timer.wrap(  # type: ignore[method-assign]
            "truth", evaluator_module.FlowBatch.from_sequence
        )
        c0 = time.process_time()
        for b in batches:
            feed_pass(ev, b)
        timer.cpu["pass"] = time.process_time() - c0
    finally:
        evaluator_module.BASELINE_FLOWS.update(saved_flows)
        evaluator_module.per_step_flow = saved_step
        evaluator_module.FlowBatch.from_sequence = saved_batch
    return dict(timer.cpu)


def test_pass(args: argparse.Namespace) -> None:
    spec = pass_spec()
    batches = make_pass_batches(args.pass_sequences, args.pass_batch)
    prepared = prepared_rows(spec, batches)
    alone = {
        "study metrics, 3 rows": (lambda: study_rows(spec), feed_study_rows),
        "occupancy-flow metrics, 3 rows": (flow_table_rows, feed_flow_table),
    }
    runs: list[dict[str, float]] = []
    for _ in range(args.repeats):
        run = instrumented_pass(spec, batches)
        for k, (make, feed) in alone.items():
            run[k] = timed_pass(make, feed, prepared)[0]
        runs.append(run)
    rows = ("model", *BASELINES)
    for run in runs:
        run["table, model row"] = run["flow model"] + run["truth"] + run["metrics model"]
        run["table, 3 rows"] = run["table, model row"] + sum(
            run[f"flow {r}"] + run[f"metrics {r}"] for r in BASELINES
        )
    # every share is a ratio within one pass, then the median over the passes
    share = {k: statistics.median(100 * r[k] / r["study"] for r in runs) for k in runs[0]}
    cpu = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    print()
    print(
        f"test pass: {args.pass_sequences} sequences of {CONTEXT} + {STEPS} x {GRID} x {GRID}, "
        f"batches of {args.pass_batch}, rows {' / '.join(rows)}, median of {args.repeats} "
        "passes; process CPU time, shares of the study's metrics of the same pass"
    )
    print(f"{'part of the pass with the table':48s} {'CPU s':>8s} {'/ study':>8s}")
    lines = [
        ("study", "the study's metrics, 3 rows"),
        ("pass", "the whole pass (predictions, baselines, both tables)"),
        ("truth", "table: ground truth (object truth, flows, masks)"),
        ("flow model", "table: the warp's per-step flow"),
        *((f"flow {r}", f"table: the {r} baseline's flow") for r in BASELINES),
        *((f"metrics {r}", f"table: metrics of the {r} row") for r in rows),
        ("table, model row", "table with the model row only"),
        ("table, 3 rows", "table with all 3 rows"),
    ]
    for key, label in lines:
        print(f"{label:48s} {cpu[key]:8.2f} {share[key]:6.1f} %")
    print()
    print("inputs prepared beforehand (the metrics alone)")
    ref = "study metrics, 3 rows"
    for k in alone:
        ratio = statistics.median(100 * r[k] / r[ref] for r in runs)
        print(f"{k:48s} {cpu[k]:8.2f} {ratio:6.1f} %")


def metrics_alone(args: argparse.Namespace) -> None:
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
        f"median of {args.repeats} passes"
    )
    print(f"{'metric set':42s} {'CPU s':>8s} {'/ study':>8s} {'wall s':>8s} {'/ study':>8s}")
    for k in sets:
        print(
            f"{k:42s} {cpu[k]:8.2f} {100 * cpu[k] / cpu[ref]:6.1f} % "
            f"{wall[k]:8.2f} {100 * wall[k] / wall[ref]:6.1f} %"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=100)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pass-sequences", type=int, default=32)
    parser.add_argument("--pass-batch", type=int, default=4)
    parser.add_argument("--only", choices=("metrics", "pass"), help="one of the two sections")
    parser.add_argument(
        "--quick", action="store_true", help="16 sequences (8 for the pass), one pass"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.sequences, args.pass_sequences, args.repeats = 16, 8, 1
    print(f"torch threads {torch.get_num_threads()}")
    if args.only != "pass":
        metrics_alone(args)
    if args.only != "metrics":
        test_pass(args)


if __name__ == "__main__":
    main()
