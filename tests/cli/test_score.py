"""``score`` from a predictions directory equals ``test`` on the same sequences (the real CLI)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from helpers import TINY_MODEL, run_cli

from ogm_lightning.errors import DataError


def _rows(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(path, newline="") as f:
        return {(r["horizon"], r["channel"], r["run"]): r for r in csv.DictReader(f)}


@pytest.mark.slow
def test_score_equals_test_on_the_same_sequences(tiny_dataset: Path, tmp_path: Path) -> None:
    rd = tmp_path / "run"
    common = [f"--data.root={tiny_dataset}", *TINY_MODEL, "--trainer.logger=false"]
    run_cli("fit", *common, "--trainer.max_epochs=1", f"--run_dir={rd}", cwd=tmp_path)
    ckpt = rd / "checkpoints" / "last.ckpt"
    run_cli("test", *common, f"--ckpt_path={ckpt}", f"--run_dir={tmp_path / 'test'}", cwd=tmp_path)
    run_cli(
        "predict",
        *common,
        f"--ckpt_path={ckpt}",
        "--trainer.callbacks+=ogm_lightning.callbacks.PredictionWriter",
        "--trainer.callbacks.preds_dtype=float32",
        f"--run_dir={tmp_path / 'pred'}",
        cwd=tmp_path,
    )
    out = tmp_path / "scored"
    p = run_cli("score", str(tmp_path / "pred" / "predictions"), "--out", str(out), cwd=tmp_path)
    assert "persistence" in p.stdout and "ego_motion" in p.stdout
    stems = ("metrics.csv", "metrics_extra.csv", "metrics_occupancy_flow.csv", "metrics_paired.csv")
    for stem in stems:
        tested = _rows(tmp_path / "test" / "tables" / stem)
        scored = _rows(out / stem)
        assert set(tested) == set(scored) and tested
        for key, row in tested.items():
            for col, value in row.items():
                if col in ("run", "horizon", "channel"):
                    continue
                a, b = float(value), float(scored[key][col])
                assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(
                    b, rel=1e-5, abs=1e-9
                ), (stem, key, col, a, b)
    assert (out / "curves.csv").is_file()


def test_score_errors(tmp_path: Path) -> None:
    from ogm_lightning.evaluation import score_predictions

    p = run_cli("score", str(tmp_path / "nope"), cwd=tmp_path, check=False)
    assert p.returncode == 2 and "does not exist" in p.stderr and "Traceback" not in p.stderr
    with pytest.raises(DataError, match="directory does not exist"):
        score_predictions(tmp_path / "nope")
