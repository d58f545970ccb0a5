"""Ablation files: their format (see :mod:`ogm_lightning.cli.ablate`), parsed into an
:class:`Ablation` of :class:`AblationRun` s, and the commands each run is made of."""

from __future__ import annotations

import itertools
import json
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ogm_lightning.errors import ConfigError

__all__ = [
    "DONE_MARKER",
    "FIT_MARKER",
    "PREDICTIONS",
    "Ablation",
    "AblationError",
    "AblationRun",
    "load_ablation",
]

DONE_MARKER = "ABLATE_DONE"
"""Written into a run directory after its test finished: the run is skipped next time."""
FIT_MARKER = ".ablate-fit-done"
"""Written after the fit finished: a rerun goes straight to the test."""

_TOP_KEYS = {
    "out",
    "baseline",
    "configs",
    "args",
    "fit_args",
    "test_args",
    "runs",
    "grid",
    "predictions",
}
PREDICTIONS = ("float16", "float32", "none")
"""``predictions:`` of an ablation file: the stored dtype of every run's predictions, or none."""
_RUN_KEYS = {"name", "configs", "args", "fit_args", "test_args"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._=+-]*$")


class AblationError(ConfigError):
    """A malformed ablation file, or a run of it that failed."""


@dataclass
class AblationRun:
    """One run: its name, ``--config`` files and ``--key=value`` arguments."""

    name: str
    configs: list[str] = field(default_factory=list)
    args: list[str] = field(default_factory=list)
    fit_args: list[str] = field(default_factory=list)
    test_args: list[str] = field(default_factory=list)


@dataclass
class Ablation:
    """A parsed ablation file: where the runs go, which is the baseline, the runs in order."""

    path: Path
    out: Path
    runs: list[AblationRun]
    baseline: str
    predictions: str = "float16"

    def run_dir(self, run: AblationRun) -> Path:
        return self.out / run.name

    def fit_command(self, run: AblationRun) -> list[str]:
        """The fit of ``run``, resuming from ``last.ckpt`` when one exists."""
        rd = self.run_dir(run)
        cmd = _cli("fit", run, run.fit_args, rd)
        last = rd / "checkpoints" / "last.ckpt"
        if last.is_file():
            cmd.append(f"--ckpt_path={last}")
        return cmd

    def test_command(self, run: AblationRun) -> list[str]:
        """The test of ``run`` on its ``last.ckpt``."""
        rd = self.run_dir(run)
        return [
            *_cli("test", run, run.test_args, rd),
            f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
        ]

    def predict_command(self, run: AblationRun) -> list[str] | None:
        """The predict of ``run`` on its ``last.ckpt`` into ``<run_dir>/predictions`` (``None``
        with ``predictions: none``)."""
        if self.predictions == "none":
            return None
        rd = self.run_dir(run)
        return [
            *_cli("predict", run, run.test_args, rd),
            f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
            "--trainer.callbacks+=ogm_lightning.callbacks.PredictionWriter",
            f"--trainer.callbacks.preds_dtype={self.predictions}",
        ]

    def config_command(self, run: AblationRun) -> list[str]:
        """``fit ... --print_config``: the resolved config of ``run``."""
        return [*_cli("fit", run, run.fit_args, self.run_dir(run)), "--print_config"]

    def report_command(self) -> list[str]:
        """The equivalent ``report`` command of the final table."""
        return [
            sys.executable,
            "-m",
            "ogm_lightning",
            "report",
            *[str(self.run_dir(r)) for r in self.runs],
            f"--names={json.dumps([r.name for r in self.runs])}",
            f"--baseline={self.baseline}",
            f"--out_dir={self.out}",
        ]

    def status(self, run: AblationRun) -> str:
        """``"done"``, ``"fitted"`` (test pending), ``"interrupted"`` (a last.ckpt) or ``"new"``."""
        rd = self.run_dir(run)
        if (rd / DONE_MARKER).is_file():
            return "done"
        if (rd / FIT_MARKER).is_file():
            return "fitted"
        if (rd / "checkpoints" / "last.ckpt").is_file():
            return "interrupted"
        return "new"


def _cli(sub: str, run: AblationRun, extra: list[str], run_dir: Path) -> list[str]:
    cmd = [sys.executable, "-m", "ogm_lightning", sub]
    for c in run.configs:
        cmd += ["--config", c]
    return [*cmd, *run.args, *extra, f"--run_dir={run_dir}"]


def _value(v: Any) -> str:
    if isinstance(v, str):
        return v
    # YAML/JSON for everything else: jsonargparse parses values as YAML (true, 1e-3, [..], {..})
    return json.dumps(v)


def _args(spec: Any, where: str) -> list[str]:
    """``{key: value}`` or ``["--key=value", ...]`` -> ``["--key=value", ...]``."""
    if spec is None:
        return []
    if isinstance(spec, Mapping):
        out = []
        for k, v in spec.items():
            if not isinstance(k, str) or not k or k.startswith("-"):
                raise AblationError(
                    f"{where}: keys are dotted names like trainer.max_epochs, got {k!r}"
                )
            out.append(f"--{k}={_value(v)}")
        return out
    if isinstance(spec, Sequence) and not isinstance(spec, str):
        out = []
        for i, a in enumerate(spec):
            if not isinstance(a, str) or not a.startswith("--"):
                raise AblationError(f"{where}[{i}]: expected a '--key=value' string, got {a!r}")
            out.append(a)
        return out
    raise AblationError(
        f"{where}: expected a mapping key: value or a list of '--key=value', got {type(spec).__name__}"
    )


def _configs(spec: Any, where: str) -> list[str]:
    from ogm_lightning.resources import resolve_config

    if spec is None:
        return []
    items = [spec] if isinstance(spec, str) else spec
    if not isinstance(items, Sequence):
        raise AblationError(f"{where}: expected a list of config files, got {type(spec).__name__}")
    out = []
    for i, c in enumerate(items):
        if not isinstance(c, str):
            raise AblationError(f"{where}[{i}]: expected a config file path, got {c!r}")
        try:
            # absolute: the commands may run from another directory (a cluster job)
            out.append(str(resolve_config(c).resolve()))
        except ConfigError as e:
            raise AblationError(f"{where}[{i}]: {e}") from None
    return out


def _part(spec: Any, where: str, keys: set[str]) -> dict[str, list[str]]:
    if spec is None:
        spec = {}
    if not isinstance(spec, Mapping):
        raise AblationError(f"{where}: expected a mapping, got {type(spec).__name__}")
    bad = sorted(set(spec) - keys)
    if bad:
        raise AblationError(f"{where}: unknown keys {bad}; valid: {', '.join(sorted(keys))}")
    return {
        "configs": _configs(spec.get("configs"), f"{where}.configs"),
        "args": _args(spec.get("args"), f"{where}.args"),
        "fit_args": _args(spec.get("fit_args"), f"{where}.fit_args"),
        "test_args": _args(spec.get("test_args"), f"{where}.test_args"),
    }


def _merge(name: str, parts: list[dict[str, list[str]]]) -> AblationRun:
    run = AblationRun(name)
    for p in parts:
        run.configs += p["configs"]
        run.args += p["args"]
        run.fit_args += p["fit_args"]
        run.test_args += p["test_args"]
    return run


def load_ablation(path: str | Path, *, out: str | Path | None = None) -> Ablation:
    """Parse an ablation file (see the module docstring); errors name the file and the field."""

    path = Path(path)
    if not path.is_file():
        raise AblationError(f"ablation file {str(path)!r} not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise AblationError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(doc, Mapping):
        raise AblationError(f"{path}: expected a mapping at the top level")
    bad = sorted(set(doc) - _TOP_KEYS)
    if bad:
        raise AblationError(f"{path}: unknown keys {bad}; valid: {', '.join(sorted(_TOP_KEYS))}")
    common = _part(
        {k: doc[k] for k in ("configs", "args", "fit_args", "test_args") if k in doc},
        str(path),
        _RUN_KEYS,
    )
    runs: list[AblationRun] = []
    listed = doc.get("runs") or []
    if not isinstance(listed, Sequence) or isinstance(listed, str):
        raise AblationError(f"{path}: runs must be a list")
    for i, spec in enumerate(listed):
        where = f"{path}: runs[{i}]"
        if not isinstance(spec, Mapping) or not isinstance(spec.get("name"), str):
            raise AblationError(f"{where}: each run needs a name")
        runs.append(_merge(spec["name"], [common, _part(spec, where, _RUN_KEYS)]))
    grid = doc.get("grid") or {}
    if not isinstance(grid, Mapping):
        raise AblationError(f"{path}: grid must map axis names to {{label: settings}}")
    axes = []
    for axis, values in grid.items():
        if not isinstance(values, Mapping) or not values:
            raise AblationError(f"{path}: grid.{axis} must map value labels to settings")
        axes.append(
            [
                (str(label), _part(v, f"{path}: grid.{axis}.{label}", _RUN_KEYS - {"name"}))
                for label, v in values.items()
            ]
        )
    if axes:
        for combo in itertools.product(*axes):
            runs.append(
                _merge("-".join(label for label, _ in combo), [common, *(p for _, p in combo)])
            )
    if not runs:
        raise AblationError(f"{path}: no runs (give runs: [...] or grid: {{...}})")
    names = [r.name for r in runs]
    for n in names:
        if not _NAME.match(n):
            raise AblationError(
                f"{path}: run name {n!r} must be letters, digits and . _ = + - (a directory name)"
            )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise AblationError(f"{path}: run names must be distinct; repeated: {dup}")
    baseline = doc.get("baseline", names[0])
    if baseline not in names:
        raise AblationError(f"{path}: baseline {baseline!r} is not a run; runs: {names}")
    out_dir = Path(out or doc.get("out") or Path("runs") / "ablation" / path.stem)
    predictions = str(doc.get("predictions", "float16"))
    if predictions not in PREDICTIONS:
        raise AblationError(
            f"{path}: predictions must be one of {list(PREDICTIONS)}, got {predictions!r}"
        )
    return Ablation(path, out_dir, runs, str(baseline), predictions)
