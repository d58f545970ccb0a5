"""DDP through the CLI on CPU (2 ranks): fit works, ``test`` equals one process, ``predict``
writes each sequence once. The test split has 5 sequences, which 2 ranks do not divide: a padding
sampler would count one twice (the CLI gives the eval loaders a non-padding one)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_MODEL, run_cli

from ogm_lightning.data.predictions import load_predictions, validate_predictions
from ogm_lightning.report.skill import is_skill_row

pytestmark = pytest.mark.slow

ARGS = [*TINY_MODEL, "--trainer.logger=false", "--trainer.callbacks=[]"]
DDP = ["--trainer.strategy=ddp", "--trainer.devices=2"]
N_TEST = 5


def _table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_ddp_fit_test_predict_through_the_cli(tmp_path: Path, random_arrays_dataset) -> None:
    ds = random_arrays_dataset(train=6, val=3, test=N_TEST)
    data = f"--data.root={ds}"
    run_cli("fit", data, *ARGS, *DDP, "--trainer.max_epochs=1", f"--run_dir={tmp_path / 'fit'}",
            cwd=tmp_path, timeout=500)  # fmt: skip
    ckpt = tmp_path / "fit" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()

    for name, extra in (("one", []), ("ddp", DDP)):
        run_cli("test", data, *ARGS, *extra, f"--ckpt_path={ckpt}", f"--run_dir={tmp_path / name}",
                cwd=tmp_path, timeout=500)  # fmt: skip
    one = _table(tmp_path / "one" / "tables" / "metrics.csv")
    ddp = _table(tmp_path / "ddp" / "tables" / "metrics.csv")
    assert len(one) == len(ddp) > 0 and one[0].keys() == ddp[0].keys()
    counts = [k for k in one[0] if k == "n" or k.endswith("_n") or k.endswith("/n")]
    assert counts, one[0].keys()
    for a, b in zip(one, ddp):
        for k in a:
            if k in counts and not is_skill_row(a["run"]):  # a ratio of two rows
                assert a[k] == b[k] == str(N_TEST), (k, a, b)  # no sample counted twice
            try:
                x, y = float(a[k]), float(b[k])
            except ValueError:
                assert a[k] == b[k], k
                continue
            if math.isnan(x) or math.isnan(y):  # e.g. the skill row has no spread
                assert math.isnan(x) and math.isnan(y), (k, x, y)
                continue
            assert abs(x - y) <= 1e-6 * max(1.0, abs(x)), (k, x, y)

    for name, extra in (("pred_one", []), ("pred_ddp", DDP)):
        run_cli("predict", data, *ARGS, *extra, f"--ckpt_path={ckpt}",
                f"--run_dir={tmp_path / name}", cwd=tmp_path, timeout=500)  # fmt: skip
    p1 = load_predictions(validate_predictions(tmp_path / "pred_one" / "predictions").root)
    p2 = load_predictions(validate_predictions(tmp_path / "pred_ddp" / "predictions").root)
    assert p2.manifest.num_sequences == N_TEST and p2.manifest.extra["world_size"] == 2
    # every row written once, by one of the ranks, in data set order
    np.testing.assert_array_equal(p1.target, p2.target)
    np.testing.assert_array_equal(p1.context, p2.context)
    # the ranks run other batch sizes, so float32 kernels may round differently: at most one
    # float16 step apart in storage
    np.testing.assert_allclose(p1.preds, p2.preds, rtol=0, atol=float(np.finfo(np.float16).eps))
