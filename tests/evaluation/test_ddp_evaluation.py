"""DDP through the Python API on CPU (2 gloo ranks): ``Trainer(strategy="ddp").test(task, dm)``
and ``.validate`` give the one-process numbers (the test table and the paired table), each
sequence counted once. The splits hold odd
numbers of sequences, which 2 ranks do not divide: Lightning's padding sampler would count one
twice; the DataModule's own loaders split them without padding."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch
from ddp_harness import on_two_launched_ranks

from ogm_lightning import OGMDataModule, OGMTask, PredRNNpp
from ogm_lightning.report.skill import is_skill_row

N_TEST, N_VAL = 5, 3
METRICS = ["mse", "ap", "accuracy", "object_recall"]


def _evaluate(rank: int, root: str, devices: int, workdir: str) -> dict[str, Any]:
    """The test table and the validation scalars of a seeded tiny model on ``devices`` ranks."""
    torch.manual_seed(0)  # the same weights on every rank (test and validate broadcast none)
    task = OGMTask(
        backbone=partial(PredRNNpp, num_hidden=[2], filter_size=3, patch_size=8),
        metrics=METRICS,
    )
    dm = OGMDataModule(root=root, batch_size=2, num_workers=0, short_test_split="test")
    trainer = L.Trainer(
        strategy="ddp" if devices > 1 else "auto", devices=devices, accelerator="cpu",
        logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, default_root_dir=workdir,
    )  # fmt: skip
    trainer.test(task, datamodule=dm, verbose=False)
    table, paired = task.test_report, task.test_paired_report
    trainer.validate(task, datamodule=dm, verbose=False)
    val = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    return {
        "columns": table.columns(),
        "rows": table.rows(),
        "paired_columns": paired.columns(),
        "paired_rows": paired.rows(),
        "val": val,
    }


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return abs(a - b) <= 1e-6 * max(1.0, abs(a))
    return a == b


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_two_ranks_through_the_python_api_equal_one_process(
    random_arrays_dataset: Any, tmp_path: Path
) -> None:
    root = str(random_arrays_dataset(train=2, val=N_VAL, test=N_TEST))
    one = _evaluate(0, root, 1, str(tmp_path / "one"))
    two = on_two_launched_ranks(
        partial(_evaluate, root=root, devices=2, workdir=str(tmp_path)), tmp_path
    )

    assert one["columns"] == two["columns"] and len(one["rows"]) == len(two["rows"]) > 0
    cols = one["columns"]
    runs = {r[0] for r in one["rows"]}
    assert {"predrnnpp", "persistence", "skill/persistence"} <= runs, runs
    for a, b in zip(one["rows"], two["rows"]):
        assert [_close(x, y) for x, y in zip(a, b)] == [True] * len(cols), (a, b)
        if not is_skill_row(a[0]):  # a skill row is a ratio of two rows: no count
            for col, value in zip(cols, b):
                # every sequence once (object recall counts only the sequences with objects)
                if col.endswith("_n") and col != "object_recall_n":
                    assert value == N_TEST, (col, a[:3], value)
    # the paired table: the same differences, every sequence paired once
    assert one["paired_columns"] == two["paired_columns"]
    assert len(one["paired_rows"]) == len(two["paired_rows"]) > 0
    for a, b in zip(one["paired_rows"], two["paired_rows"]):
        assert [_close(x, y) for x, y in zip(a, b)] == [True] * len(a), (a, b)
        assert b[one["paired_columns"].index("mse_n")] == N_TEST, b[:3]
    assert one["val"].keys() == two["val"].keys() and "val/skill_mse" in one["val"]
    for key, value in one["val"].items():
        assert _close(value, two["val"][key]), (key, value, two["val"][key])
