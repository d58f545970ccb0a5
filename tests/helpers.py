"""What several test modules share: the repository's paths, the tiny model's CLI flags, one
subprocess CLI runner, the in-process ``--print_config`` resolver, the study's expectation table
and the float tolerance of comparisons across kernels.

Test modules, in the subfolders that mirror the package (``tests/models/``, ``tests/cli/``, ...),
import it as ``from helpers import ...``: pyproject.toml's ``pythonpath = ["tests"]`` puts
``tests/`` on ``sys.path``, as for ``ddp_harness``. Fixtures live in ``tests/conftest.py``.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"

#: The smallest model the CLI accepts, on CPU, without a progress bar.
TINY_MODEL = [
    "--model.backbone.num_hidden=[4]",
    "--model.backbone.filter_size=3",
    "--model.backbone.patch_size=8",
    "--data.batch_size=2",
    "--trainer.accelerator=cpu",
    "--trainer.enable_progress_bar=false",
]


# ---------------------------------------------------------------- the CLI in a subprocess
def cli_env(cwd: Path, **extra: str) -> dict[str, str]:
    """The environment of a CLI subprocess: W&B disabled, warnings ignored, one OpenMP thread
    (unless the caller's environment sets another count) and a download cache under ``cwd``."""
    return {
        **os.environ,
        "WANDB_MODE": "disabled",
        "PYTHONWARNINGS": "ignore",
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
        "OGM_LIGHTNING_CACHE": str(Path(cwd) / "cache"),
        **extra,
    }


def cli_command(*args: str) -> list[str]:
    """``python -m ogm_lightning ARGS`` with this interpreter."""
    return [sys.executable, "-m", "ogm_lightning", *args]


def run_command(
    cmd: Sequence[str],
    *,
    cwd: Path,
    check: bool = True,
    timeout: float = 300,
    env: Mapping[str, str | None] | None = None,
) -> subprocess.CompletedProcess:
    """Run ``cmd`` in ``cwd`` with :func:`cli_env` updated by ``env`` (a ``None`` value removes
    the variable), capturing its text output. With ``check``, a non-zero exit fails the test with
    the tails of stdout and stderr."""
    merged = {**cli_env(cwd), **(env or {})}
    proc = subprocess.run(
        list(cmd),
        cwd=cwd,
        env={k: v for k, v in merged.items() if v is not None},
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"{' '.join(cmd)}\nexit {proc.returncode}\n"
            f"STDOUT:\n{proc.stdout[-4000:]}\nSTDERR:\n{proc.stderr[-4000:]}"
        )
    return proc


def run_cli(*args: str, **kwargs: Any) -> subprocess.CompletedProcess:
    """``python -m ogm_lightning ARGS`` through :func:`run_command` (same keyword arguments)."""
    return run_command(cli_command(*args), **kwargs)


# ---------------------------------------------------------------- the CLI in-process
def printed_config(argv: Sequence[str]) -> dict:
    """The mapping that ``python -m ogm_lightning ARGV --print_config`` prints, run in-process
    (the Lightning subcommands' parser, with the shipped defaults and config pre-processing)."""
    from ogm_lightning.cli.lightning_cli import run_cli as lightning_main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        lightning_main([*argv, "--print_config"])
    return yaml.safe_load(buf.getvalue())


def resolved_config(*configs: str) -> dict:
    """``fit --config C1 --config C2 ... --print_config`` as a mapping (run_dir fixed to ``r``)."""
    return printed_config(["fit", *(f"--config={c}" for c in configs), "--run_dir=r"])


# ---------------------------------------------------------------- the study's settings
STUDY_TABLE = Path(__file__).resolve().parent / "study_settings.yaml"


@functools.cache
def study_settings() -> dict[str, Any]:
    """``tests/study_settings.yaml``: the study's preset and every experiment file's expected
    settings (see that file)."""
    return yaml.safe_load(STUDY_TABLE.read_text())


def study_rows() -> dict[str, dict[str, Any]]:
    """Every experiment row, ``"<set>/<name>"`` → its settings, the table's and the set's
    defaults filled in (``name``, ``world``, ``batches``, ``group``, ``suffix``, ``heads``,
    ``loss``, ``clamp``)."""
    table = study_settings()
    rows: dict[str, dict[str, Any]] = {}
    for set_name, spec in table["sets"].items():
        defaults = {**table["defaults"], **{k: v for k, v in spec.items() if k != "rows"}}
        for name, row in spec["rows"].items():
            rows[f"{set_name}/{name}"] = {"name": name, **defaults, **(row or {})}
    return rows


# ---------------------------------------------------------------- float tolerances
def float_tolerance(
    expected: torch.Tensor | np.ndarray,
    *,
    terms: int,
    ulps: float = 4,
    dtype: torch.dtype | None = None,
) -> float:
    """The absolute tolerance of a float result whose every element is a reduction of ``terms``
    products (a sum, a convolution's ``in_channels * k * k``, their chain through a network):
    ``ulps`` units in the last place of the largest magnitude in ``expected``, times ``terms``.
    The unit is that of ``dtype``, the precision the result was computed in (default: the dtype
    of ``expected``).

    Two kernels (or CPUs) that sum in different orders differ by rounding only, which this bounds;
    a difference above it is a different computation.
    """
    x = torch.as_tensor(expected)
    if dtype is None:
        dtype = x.dtype if x.is_floating_point() else torch.float32
    magnitude = float(x.abs().max()) if x.numel() else 0.0
    return ulps * torch.finfo(dtype).eps * terms * max(magnitude, torch.finfo(dtype).tiny)


def assert_float_close(
    actual: Any,
    expected: Any,
    *,
    terms: int,
    ulps: float = 4,
    dtype: torch.dtype | None = None,
) -> None:
    """``actual`` equals ``expected`` up to :func:`float_tolerance` (no relative term)."""
    a, e = torch.as_tensor(actual), torch.as_tensor(expected)
    atol = float_tolerance(e, terms=terms, ulps=ulps, dtype=dtype)
    torch.testing.assert_close(a, e, rtol=0, atol=atol)
