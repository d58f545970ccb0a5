"""Collect the ablation runner's outputs of a CPU study into ``docs/results/<study>/`` and print
the study's tables from them, with the thesis's values beside the rows that reproduce them.

    python docs/results/scripts/study_tables.py collect runs/ablation/cpu-toy-loss-study
    python docs/results/scripts/study_tables.py tables docs/results/cpu-toy-loss-study

``collect`` copies, per finished run (``ABLATE_DONE``):
- ``provenance.json`` (commit, exact commands) and ``config.yaml`` (the resolved config), the
  repository root's absolute path stripped from both, so that their paths are relative to the
  repository root, and an ``out`` directory outside the repository written as ``--out_as``;
- ``tables/{metrics,metrics_extra,curves}.csv`` and, where the run's ``test`` wrote them,
  ``tables/metrics_paired.csv`` (the paired per-sequence comparison against each baseline) and
  ``tables/metrics_occupancy_flow.csv``;
- the last validation prediction grid (``grid.png``; the semantic maps ``semantic.png`` where the
  run has one) and the test horizon curves (``horizon_curves.png``);

plus the runner's ``comparison*.{md,csv}``. Checkpoints and predictions stay in the ``out``
directory.

``tables`` reads only the collected files, so every number in ``docs/results/cpu_studies.md`` is
reproducible from what is committed:
- the study's four metrics with IS in the study's convention and the public code's beside it,
  with a row for each baseline (Persistence; the ego-motion baseline where the runs' tests have
  it);
- skill against each baseline (1 − model / baseline, sign-adjusted: > 0 beats the baseline);
- object recall, precision, blur and soft-IoU, and object recall per class: each test step's
  pooled recall (kept / objects over all sequences) averaged over steps 1–5 and 1–15 of
  ``test_long``, for the model and for each baseline;
- for the runs with a ``metrics_paired.csv``, the paired per-sequence differences against each
  baseline (positive = the model better; :func:`baseline_table.paired_cell`).

Every ``±`` is the std over the test sequences of the one training seed. A run tested before the
ego-motion baseline existed has no ``ego_motion`` row, and its skill row against Persistence is
labelled ``skill``; the tables read it as ``skill/persistence``.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
from pathlib import Path

# the sibling scripts (this directory is on sys.path when a script here runs)
from baseline_table import paired_cell, paired_rows
from class_recall import class_recall as pooled_class_recall

# thesis Table 4.1 (toy world) and Table 4.3 (Waymo, L1 and L1 Semantic rows): (mean, std) of
# MSE (x 10^-2), IS, AP, Accuracy, per horizon
STUDY: dict[str, dict[tuple[int, str], tuple[tuple[float, float], ...]]] = {
    "toy": {
        (5, "l1"): ((0.51, 0.53), (11.367, 16.104), (0.991, 0.005), (0.990, 0.012)),
        (5, "ssim"): ((1.07, 0.90), (1.443, 0.392), (0.989, 0.014), (0.975, 0.018)),
        (5, "sinkhorn"): ((7.16, 2.52), (3.266, 1.674), (0.834, 0.057), (0.959, 0.014)),
        (5, "sinkhorn_l1"): ((1.16, 0.46), (2.807, 1.422), (0.970, 0.009), (0.978, 0.012)),
        (15, "l1"): ((0.35, 0.40), (31.021, 50.514), (0.988, 0.005), (0.995, 0.009)),
        (15, "ssim"): ((2.12, 1.47), (2.150, 0.972), (0.931, 0.096), (0.963, 0.019)),
        (15, "sinkhorn"): ((29.51, 33.10), (5.132, 2.434), (0.796, 0.097), (0.956, 0.014)),
        (15, "sinkhorn_l1"): ((4.77, 8.28), (4.136, 3.137), (0.863, 0.180), (0.915, 0.147)),
    },
    "semantic": {
        (5, "occupancy"): ((1.64, 1.07), (1.029, 0.764), (0.948, 0.050), (0.924, 0.040)),
        (5, "semantic7"): ((1.99, 1.16), (1.312, 0.936), (0.945, 0.052), (0.906, 0.043)),
        (15, "occupancy"): ((3.38, 2.44), (2.630, 2.282), (0.903, 0.098), (0.862, 0.088)),
        (15, "semantic7"): ((3.90, 2.59), (2.988, 2.461), (0.904, 0.099), (0.852, 0.080)),
    },
}
# thesis Table C.1 (Waymo validation, L1 multi-task): AP per semantic class, (mean, std)
STUDY_CLASS_AP: dict[int, dict[str, tuple[float, float]]] = {
    5: {
        "free": (0.944, 0.057),
        "vehicle": (0.676, 0.245),
        "pedestrian": (0.006, 0.009),
        "cyclist": (0.014, 0.035),
        "static": (0.618, 0.158),
        "unknown": (0.934, 0.061),
    },
    15: {
        "free": (0.895, 0.093),
        "vehicle": (0.667, 0.210),
        "pedestrian": (0.005, 0.008),
        "cyclist": (0.013, 0.030),
        "static": (0.454, 0.220),
        "unknown": (0.880, 0.097),
    },
}
# the repository root (this file is docs/results/scripts/study_tables.py)
ROOT = Path(__file__).resolve().parents[3]
CLASSES = ("vehicle", "pedestrian", "cyclist")
SEMANTIC = ("free", "vehicle", "pedestrian", "cyclist", "static", "unknown")
# the baseline rows of a test table, in the order of the tables, and their labels
BASELINES = ("persistence", "ego_motion")
LABELS = {"persistence": "Persistence", "ego_motion": "ego-motion baseline"}
# the paired table's columns: (column prefix in metrics_paired.csv, label, scale)
PAIRED = (
    ("mse", "MSE ×10⁻²", 100.0),
    ("is", "IS", 1.0),
    ("ap", "AP", 1.0),
    ("accuracy", "Accuracy", 1.0),
    ("object_recall", "object recall %", 100.0),
    ("object_precision", "object precision %", 100.0),
    ("soft_iou", "soft-IoU %", 100.0),
)


def collect(src: Path, dest: Path, out_as: str | None = None) -> None:
    """Copy the committed subset of ``src`` (a runner's ``out``) into ``dest``; ``out_as``, when
    given, replaces ``src``'s absolute path in the provenance (an ``out`` outside the
    repository)."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.glob("comparison*")):
        shutil.copy(f, dest / f.name)
    for rd in sorted(p for p in src.iterdir() if (p / "ABLATE_DONE").is_file()):
        out = dest / rd.name
        out.mkdir(exist_ok=True)
        # the runner records absolute paths (ablation file, interpreter, configs, run_dir): make
        # them relative to the repository root, so that the commands paste on another checkout
        for name in ("provenance.json", "config.yaml"):
            text = (rd / name).read_text()
            if out_as is not None:
                text = text.replace(str(src.resolve()), out_as)
            (out / name).write_text(text.replace(f"{ROOT}/", ""))
        for name in ("metrics.csv", "metrics_extra.csv", "curves.csv"):
            shutil.copy(rd / "tables" / name, out / name)
        for name in ("metrics_paired.csv", "metrics_occupancy_flow.csv"):
            if (rd / "tables" / name).is_file():
                shutil.copy(rd / "tables" / name, out / name)
        media = rd / "media"
        for kind, name in (("prediction_grid", "grid.png"), ("semantic_maps", "semantic.png")):
            grids = sorted((media / kind).glob("val_epoch*.png"))
            if grids:
                shutil.copy(grids[-1], out / name)
        curves = media / "horizon_curves" / "test.png"
        if curves.is_file():
            shutil.copy(curves, out / "horizon_curves.png")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _f(x: str | float) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _ms(row: dict[str, str], key: str, scale: float = 1.0, digits: int = 3) -> str:
    m, s = _f(row[f"{key}_mean"]), _f(row[f"{key}_std"])
    if math.isnan(m):
        return "–"
    return f"{scale * m:.{digits}f} ± {scale * s:.{digits}f}"


def _skill(row: dict[str, str] | None, key: str) -> str:
    v = _f(row[f"{key}_mean"]) if row else math.nan
    return "–" if math.isnan(v) else f"{v:+.3f}".replace("-", "−")


def _study(value: tuple[float, float] | str | None, digits: int) -> str:
    if value is None or isinstance(value, str):
        return "–"
    return f"{value[0]:.{digits}f} ± {value[1]:.{digits}f}"


def class_recall(curves: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """``{(model|<baseline>, class): (steps 1–5 mean, steps 1–15 mean)}`` of the pooled recall
    (:func:`class_recall.class_recall`), for the classes of :data:`CLASSES`."""
    return {
        (run if run in BASELINES else "model", cls): means
        for (run, cls), means in pooled_class_recall(curves).items()
        if cls in CLASSES
    }


def tables(root: Path, study: str, order: list[str] | None = None) -> str:
    """The markdown tables of the collected study in ``root`` (runs in ``order``, default: the
    study-output rows, then the ``warp_`` rows, each alphabetically); the thesis columns only
    for a ``study`` of :data:`STUDY`."""
    found = {p.name: p for p in root.iterdir() if (p / "metrics.csv").is_file()}
    if order:
        missing = [n for n in order if n not in found]
        if missing:
            raise SystemExit(f"{root}: no collected run {missing}; found {sorted(found)}")
        runs = [found[n] for n in order]
    else:
        runs = sorted(found.values(), key=lambda p: (p.name.startswith("warp_"), p.name))
    if not runs:
        raise SystemExit(f"{root}: no collected runs (run `collect` first)")
    ref_cols = study in STUDY
    metrics = {p.name: _rows(p / "metrics.csv") for p in runs}
    extra = {p.name: _rows(p / "metrics_extra.csv") for p in runs}
    recall = {p.name: class_recall(p / "curves.csv") for p in runs}

    def pick(rows: list[dict[str, str]], who: str, t: int, ch: str = "occupancy"):
        """The row of ``who`` ("model", a baseline or "skill/<baseline>") at ``t``, ``ch``."""
        names = {who, "skill"} if who == "skill/persistence" else {who}
        for r in rows:
            is_model = r["run"] not in BASELINES and not r["run"].startswith("skill")
            if (is_model if who == "model" else r["run"] in names) and int(r["horizon"]) == t:
                if r["channel"] == ch:
                    return r
        return None

    def sources(b: str, t: int) -> list[tuple[str, list[str]]]:
        """``[(label, runs)]``: the runs whose tests have baseline ``b`` at ``t``, grouped by
        equal baseline rows (occupancy MSE, AP and Accuracy to a relative 1e-6); one group is
        labelled by the baseline, several (tests on other code or data) also by their runs."""
        groups: list[tuple[dict[str, str], list[str]]] = []
        for rd in runs:
            r = pick(metrics[rd.name], b, t)
            if r is None:
                continue
            for ref_row, names in groups:
                if all(
                    math.isclose(_f(r[k]), _f(ref_row[k]), rel_tol=1e-6)
                    for k in ("mse_mean", "ap_mean", "accuracy_mean")
                ):
                    names.append(rd.name)
                    break
            else:
                groups.append((r, [rd.name]))
        if len(groups) == 1:
            return [(LABELS[b], groups[0][1])]
        return [(f"{LABELS[b]} (tests of {', '.join(names)})", names) for _, names in groups]

    def row(t: int, name: str, m: dict[str, str] | None, st: tuple | None) -> str:
        st = st or (None, None, None, None)
        cells = [
            (_ms(m, "mse", 100, 2), _study(st[0], 2)),
            (_ms(m, "is"), _study(st[1], 3)),
            (_ms(m, "is_public"), None),
            (_ms(m, "ap"), _study(st[2], 3)),
            (_ms(m, "accuracy"), _study(st[3], 3)),
        ]
        flat = [c for ours, ref in cells for c in ((ours, ref) if ref and ref_cols else (ours,))]
        return f"| {t} | {name} | " + " | ".join(flat) + " |"

    ref = " | study" if ref_cols else ""
    out = [
        f"| T | run | MSE (×10⁻²) ↓{ref} | IS ↓{ref} | IS (public code) ↓ | AP ↑{ref} "
        f"| Accuracy ↑{ref} |",
        "|---|---|" + "---|" * (9 if ref_cols else 5),
    ]
    for t in (5, 15):
        for b in BASELINES:
            for label, names in sources(b, t):
                p = pick(metrics[names[0]], b, t)
                out.append(row(t, label, p, ("–",) * 4 if ref_cols else None))
        for rd in runs:
            m = pick(metrics[rd.name], "model", t)
            out.append(row(t, rd.name, m, STUDY.get(study, {}).get((t, rd.name))))
    for b in BASELINES:
        with_b = [rd for rd in runs if pick(metrics[rd.name], f"skill/{b}", 5)]
        if not with_b:
            continue
        out.append("")
        out.append(
            f"Skill against the {LABELS[b]} (1 − model / baseline, sign-adjusted; > 0 beats it):"
            if b != "persistence"
            else "Skill against Persistence (1 − model / Persistence, sign-adjusted; > 0 beats "
            "copying the last frame):"
        )
        out.append("")
        out.append("| T | run | MSE | IS | AP | Accuracy | object recall | soft-IoU |")
        out.append("|---|---|---|---|---|---|---|---|")
        for t in (5, 15):
            for rd in with_b:
                s = pick(metrics[rd.name], f"skill/{b}", t)
                e = pick(extra[rd.name], f"skill/{b}", t)
                out.append(
                    f"| {t} | {rd.name} | {_skill(s, 'mse')} | {_skill(s, 'is')} "
                    f"| {_skill(s, 'ap')} | {_skill(s, 'accuracy')} "
                    f"| {_skill(e, 'object_recall')} | {_skill(e, 'soft_iou')} |"
                )
    out.append("")
    out.append(
        "Objects (the ego footprint left out) and blur; per-class recall is the pooled recall "
        "of `test_long`, averaged over steps 1–5 (T = 5) and 1–15 (T = 15):"
    )
    out.append("")
    head = " | ".join(f"{c} recall (%) ↑" for c in CLASSES)
    out.append(
        f"| T | run | object recall (%) ↑ | object precision (%) ↑ | blur (%) ↓ "
        f"| soft-IoU (%) ↑ | {head} |"
    )
    out.append("|---|---|---|---|---|---|" + "---|" * len(CLASSES))

    def cls(rc: dict[tuple[str, str], tuple[float, float]], who: str, t: int) -> str:
        vals = []
        for c in CLASSES:
            v = rc.get((who, c), (math.nan, math.nan))[0 if t == 5 else 1]
            vals.append("–" if math.isnan(v) else f"{100 * v:.1f}")
        return " | ".join(vals)

    for t in (5, 15):
        for b in BASELINES:
            for label, names in sources(b, t):
                p = pick(extra[names[0]], b, t)
                out.append(
                    f"| {t} | {label} | {_ms(p, 'object_recall', 100, 1)} "
                    f"| {_ms(p, 'object_precision', 100, 1)} | {_ms(p, 'blur', 100, 1)} "
                    f"| {_ms(p, 'soft_iou', 100, 1)} | {cls(recall[names[0]], b, t)} |"
                )
        for rd in runs:
            e = pick(extra[rd.name], "model", t)
            out.append(
                f"| {t} | {rd.name} | {_ms(e, 'object_recall', 100, 1)} "
                f"| {_ms(e, 'object_precision', 100, 1)} | {_ms(e, 'blur', 100, 1)} "
                f"| {_ms(e, 'soft_iou', 100, 1)} | {cls(recall[rd.name], 'model', t)} |"
            )
    semantic = [rd for rd in runs if pick(metrics[rd.name], "model", 5, "vehicle")]
    if semantic:
        for t in (5, 15):
            out.append("")
            out.append(f"AP of the semantic channels, T = {t}:")
            out.append("")
            names = " | ".join(rd.name for rd in semantic)
            with_classes = {rd.name for rd in semantic}
            bases = [
                (b, label, src)
                for b in BASELINES
                for label, names in sources(b, t)
                if (src := next((n for n in names if n in with_classes), None))
                and pick(metrics[src], b, t, "vehicle")
            ]
            labels = "".join(f" | {label}" for _, label, _ in bases)
            out.append(f"| class | {names}{labels} | study (Table C.1, L1) |")
            out.append("|---|" + "---|" * (len(semantic) + len(bases) + 1))
            for c in SEMANTIC:
                vals = [_ms(pick(metrics[rd.name], "model", t, c), "ap") for rd in semantic]
                vals += [_ms(pick(metrics[src], b, t, c), "ap") for b, _, src in bases]
                ref = _study(STUDY_CLASS_AP[t][c], 3)
                out.append(f"| {c} | " + " | ".join(vals) + f" | {ref} |")
    with_paired = [rd for rd in runs if (rd / "metrics_paired.csv").is_file()]
    if with_paired:
        out.append("")
        out.append(
            "Paired per-sequence differences against each baseline (occupancy; positive = the "
            "model better): mean ± std of the differences (share of sequences the model wins), "
            "`better` / `worse` when |mean| > std, else `tie`:"
        )
        out.append("")
        out.append("| T | run | against | " + " | ".join(label for _, label, _ in PAIRED) + " |")
        out.append("|---|---|---|" + "---|" * len(PAIRED))
        paired = {rd.name: paired_rows(rd) for rd in with_paired}
        for t in (5, 15):
            for rd in with_paired:
                for b in BASELINES:
                    stats = paired[rd.name].get((b, t))
                    if stats is None:
                        continue
                    cells = [paired_cell(stats, key, scale) for key, _, scale in PAIRED]
                    out.append(f"| {t} | {rd.name} | {LABELS[b]} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("src", type=Path)
    c.add_argument("--dest", type=Path, default=None, help="default: docs/results/<src name>")
    c.add_argument(
        "--out_as",
        default=None,
        help="the path the provenance gives for src (default: src's absolute path), e.g. "
        "runs/ablation/<study> for an out directory outside the repository",
    )
    t = sub.add_parser("tables")
    t.add_argument("root", type=Path)
    t.add_argument("--runs", nargs="+", default=None, help="rows, in this order")
    t.add_argument(
        "--study",
        choices=sorted(STUDY),
        default=None,
        help="the thesis table beside the rows (default: from the directory name)",
    )
    args = ap.parse_args()
    if args.cmd == "collect":
        collect(args.src, args.dest or Path("docs/results") / args.src.name, args.out_as)
    else:
        name = args.root.name
        study = args.study or ("toy" if "toy" in name else "semantic" if "semantic" in name else "")
        print(tables(args.root, study, args.runs))


if __name__ == "__main__":
    main()
