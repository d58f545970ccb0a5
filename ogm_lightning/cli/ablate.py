"""The ablation runner: ``python -m ogm_lightning ablate configs/ablation/NAME.yaml [--print_only true]``.

An ablation file lists runs, or a grid of them, over the same CLI the user runs by hand::

    out: runs/ablation/my-study        # default: runs/ablation/<file stem>
    baseline: l1                       # row the per-cent changes refer to (default: first run)
    configs: [configs/experiment/x.yaml]   # --config files of every run, in this order
    args: {trainer.max_epochs: 2}      # --key=value of every run (fit and test)
    fit_args: {}                       # fit only        (a list of "--key=value" strings works too)
    test_args: {}                      # test only
    runs:                              # a list of runs ...
      - name: l1
        configs: [configs/heads/occupancy.yaml]
        args: {model.heads: [{name: occupancy, channels: [occupancy], loss: l1}]}
    grid:                              # ... and/or the product of axes; names "<a>-<b>-..."
      loss:                            # an axis: value label -> its configs / args
        l1: {args: {model.heads: {preset: occupancy, loss: l1}}}
        ssim: {configs: [configs/loss/ssim.yaml]}

Each run ``NAME`` lives in ``<out>/NAME``; it is

1. ``python -m ogm_lightning fit --config ... --key=value ... --run_dir <out>/NAME``, with
   ``--ckpt_path <out>/NAME/checkpoints/last.ckpt`` added when that checkpoint exists and the
   fit has not finished (an interrupted run resumes), then the marker ``.ablate-fit-done``;
2. ``python -m ogm_lightning test ... --run_dir <out>/NAME --ckpt_path
   <out>/NAME/checkpoints/last.ckpt`` (tables in ``<out>/NAME/tables``);
3. ``python -m ogm_lightning predict ...`` on the same checkpoint, writing
   ``<out>/NAME/predictions`` (``predictions: float16`` by default, ``float32`` for an exact
   re-score, ``none`` to skip): a later metric change is one ``python -m ogm_lightning score
   <out>/NAME/predictions`` per run, no retraining;
4. ``<out>/NAME/provenance.json``: the code's commit (and whether the checkout had uncommitted
   changes), the exact fit / test / predict commands, and ``<out>/NAME/config.yaml``, the
   resolved config (``fit ... --print_config``); then the marker ``ABLATE_DONE``: a run with it is
   skipped next time.

Runs go one after another; a failing command stops the runner (its stderr is the command's).
Finally :func:`ogm_lightning.report.join_reports` joins the runs' tables (mean ± std over test
sequences, % change against ``baseline``) into ``<out>/comparison.{csv,md}`` and prints it --
the same table as ``python -m ogm_lightning report <out>/A <out>/B ... --names A B ...
--baseline NAME``.

``--print_only true`` prints one line per unfinished run, ``fit ... && test ... && touch <marker>``
(shell-quoted), for a cluster (e.g. line ``$SLURM_ARRAY_TASK_ID`` of the file in an array job);
``--only '[NAME, ...]'`` runs a subset.
"""

from __future__ import annotations

import json
import shlex
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ogm_lightning.cli.ablation_file import (
    DONE_MARKER,
    FIT_MARKER,
    Ablation,
    AblationError,
    AblationRun,
    load_ablation,
)

__all__ = ["ablate", "code_version", "print_commands", "run_ablation", "write_provenance"]

PROVENANCE = "provenance.json"
RESOLVED_CONFIG = "config.yaml"


def code_version() -> dict[str, Any]:
    """The commit of the checkout this package runs from and whether it has uncommitted changes
    (``{"commit": None}`` outside a git checkout)."""
    root = Path(__file__).resolve().parents[2]

    def git(*a: str) -> str | None:
        try:
            p = subprocess.run(
                ["git", "-C", str(root), *a], capture_output=True, text=True, check=False
            )
        except OSError:
            return None
        return p.stdout.strip() if p.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "uncommitted_changes": bool(status)}


def write_provenance(
    ablation: Ablation, run: AblationRun, commands: Mapping[str, list[str] | None]
) -> Path:
    """``<run_dir>/provenance.json`` (commit, commands) and ``<run_dir>/config.yaml`` (the
    resolved config); returns the JSON's path."""
    rd = ablation.run_dir(run)
    cmd = ablation.config_command(run)
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise AblationError(
            f"ablation run {run.name!r}: {shlex.join(cmd)} exited with status {p.returncode}: "
            f"{p.stderr[-2000:]}"
        )
    (rd / RESOLVED_CONFIG).write_text(p.stdout)
    record = {
        **code_version(),
        "ablation_file": str(ablation.path.resolve()),
        "run": run.name,
        "commands": {k: shlex.join(v) for k, v in commands.items() if v is not None},
        "resolved_config": RESOLVED_CONFIG,
        "predictions": None if ablation.predictions == "none" else "predictions",
    }
    path = rd / PROVENANCE
    path.write_text(json.dumps(record, indent=2) + "\n")
    return path


def _run(cmd: list[str], run: AblationRun) -> None:
    print("+ " + shlex.join(cmd), flush=True)
    rc = subprocess.run(cmd, check=False).returncode
    if rc != 0:
        raise AblationError(
            f"ablation run {run.name!r}: command exited with status {rc}: {shlex.join(cmd)}"
        )


def _select(ablation: Ablation, only: Sequence[str] | None) -> list[AblationRun]:
    if not only:
        return list(ablation.runs)
    names = [r.name for r in ablation.runs]
    bad = [n for n in only if n not in names]
    if bad:
        raise AblationError(f"{ablation.path}: --only names unknown runs {bad}; runs: {names}")
    return [r for r in ablation.runs if r.name in only]


def run_ablation(ablation: Ablation, *, only: Sequence[str] | None = None) -> str:
    """Run every unfinished run (or those in ``only``), then return the joined table's text
    (or, while some runs are unfinished, a line naming them)."""
    for run in _select(ablation, only):
        state = ablation.status(run)
        rd = ablation.run_dir(run)
        if state == "done":
            print(f"[{run.name}] finished before ({rd / DONE_MARKER}); skipped", flush=True)
            continue
        if state != "fitted":
            verb = "resuming from last.ckpt" if state == "interrupted" else "fit"
            print(f"[{run.name}] {verb}", flush=True)
            cmd = ablation.fit_command(run)
            _run(cmd, run)
            (rd / FIT_MARKER).write_text(shlex.join(cmd) + "\n")
        # the fit as it ran (the marker holds it, also when an earlier invocation ran it)
        fit = shlex.split((rd / FIT_MARKER).read_text().strip())
        print(f"[{run.name}] test", flush=True)
        cmd = ablation.test_command(run)
        _run(cmd, run)
        predict = ablation.predict_command(run)
        if predict is not None:
            print(f"[{run.name}] predict", flush=True)
            _run(predict, run)
        write_provenance(ablation, run, {"fit": fit, "test": cmd, "predict": predict})
        (rd / DONE_MARKER).write_text(shlex.join(cmd) + "\n")
    pending = [r.name for r in ablation.runs if ablation.status(r) != "done"]
    if pending:
        return f"runs not finished yet, no table: {', '.join(pending)}"
    from ogm_lightning.report import join_reports

    print("+ " + shlex.join(ablation.report_command()), flush=True)
    table = join_reports(
        [ablation.run_dir(r) for r in ablation.runs],
        names=[r.name for r in ablation.runs],
        baseline=ablation.baseline,
        out_dir=ablation.out,
    )
    return str(table)


def print_commands(ablation: Ablation, *, only: Sequence[str] | None = None) -> list[str]:
    """One shell line per unfinished run: ``fit && test && touch marker`` (fit left out once
    fitted)."""
    lines = []
    for run in _select(ablation, only):
        state = ablation.status(run)
        if state == "done":
            continue
        rd = ablation.run_dir(run)
        steps = []
        if state != "fitted":
            steps.append(shlex.join(ablation.fit_command(run)))
        steps.append(shlex.join(ablation.test_command(run)))
        predict = ablation.predict_command(run)
        if predict is not None:
            steps.append(shlex.join(predict))
        steps.append(shlex.join(["touch", str(rd / DONE_MARKER)]))
        lines.append(" && ".join(steps))
    return lines


def ablate(
    path: str | Path,
    *,
    print_only: bool = False,
    only: Sequence[str] | None = None,
    out: str | Path | None = None,
) -> int:
    """Run the runs of an ablation file that are not finished, then print its table.

    Args:
        path: the ablation YAML (``configs/ablation/*.yaml``).
        print_only: only print the commands of the unfinished runs, one shell line each.
        only: run only these runs (by name).
        out: output directory (default: the file's ``out``).

    Returns:
        The exit status, 0.
    """
    ablation = load_ablation(path, out=out)
    if print_only:
        for line in print_commands(ablation, only=only):
            print(line)
        return 0
    print(run_ablation(ablation, only=only))
    return 0
