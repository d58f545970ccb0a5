"""The predictions format (writer, reader, validator) and the Lightning PredictionWriter callback."""

from __future__ import annotations

import functools
import json
import tracemalloc

import lightning as L
import numpy as np
import pytest
import torch
from helpers import run_command

from ogm_lightning.callbacks.prediction_writer import PredictionWriter
from ogm_lightning.channels import STORAGE_SCALE
from ogm_lightning.data import OGMDataModule
from ogm_lightning.data.predictions import (
    FRAMES_MAX_ERROR,
    PREDS_MAX_ERROR,
    PredictionsWriter,
    decode,
    encode,
    load_predictions,
    manifest_kind,
    validate_predictions,
)
from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.task import OGMTask

GRID = (8, 8)


def _writer(out, n=10, horizon=3, context=2, channels=("occupancy",), ctx=("occupancy",)):
    return PredictionsWriter(
        out,
        num_sequences=n,
        channels=list(channels),
        context=context,
        horizon=horizon,
        grid_shape=GRID,
        context_channels=list(ctx) if ctx is not None else None,
        source={"root": "/data/x", "split": "test"},
    )


def _batch(idx, horizon=3, context=2, c=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    b = len(idx)
    return {
        "preds": torch.rand(b, horizon, c, *GRID, generator=g),
        "target": torch.randint(0, STORAGE_SCALE + 1, (b, horizon, c, *GRID), generator=g)
        / STORAGE_SCALE,
        "context": torch.randint(0, STORAGE_SCALE + 1, (b, context, 1, *GRID), generator=g)
        / STORAGE_SCALE,
    }


def _fill(tmp_path, n=10, **kw):
    w = _writer(tmp_path / "predictions", n=n, **kw)
    w.create()
    batches = {}
    for start in range(0, n, 4):
        idx = list(range(start, min(n, start + 4)))
        batches[start] = (idx, _batch(idx, seed=start))
        b = batches[start][1]
        w.write(idx, preds=b["preds"], target=b["target"], context=b["context"])
    w.finalize()
    return tmp_path / "predictions", batches


# --------------------------------------------------------------------------- format
def test_round_trip_precision_and_manifest(tmp_path):
    out, batches = _fill(tmp_path)
    raw = json.loads((out / "manifest.json").read_text())
    assert raw["kind"] == "predictions" and raw["complete"] is True
    assert raw["num_sequences"] == 10 and raw["context"] == 2 and raw["horizon"] == 3
    assert raw["arrays"]["preds"]["dtype"] == "float16"
    assert raw["arrays"]["target"] == {
        "file": "target.npy",
        "dtype": "uint8",
        "scale": float(STORAGE_SCALE),
        "shape": [10, 3, 1, 8, 8],
    }
    assert raw["source"] == {"root": "/data/x", "split": "test"}
    assert manifest_kind(out) == "predictions"
    p = load_predictions(out)
    assert isinstance(p.preds, np.memmap) and p.preds.dtype == np.float16
    for idx, b in batches.values():
        for j, i in enumerate(idx):
            seq = p.sequence(i)
            err = np.abs(seq["preds"] - b["preds"][j].numpy()).max()
            assert err <= PREDS_MAX_ERROR
            # frames on the 1/254 grid of the data sets come back exactly
            np.testing.assert_array_equal(seq["target"], b["target"][j].numpy().astype(np.float32))
            np.testing.assert_allclose(seq["context"], b["context"][j].numpy(), atol=1e-7)
    validate_predictions(out)
    assert not (tmp_path / ".predictions.partial").exists()


def test_precision_bounds_hold_over_the_whole_range():
    x = np.linspace(0, 1, 200001, dtype=np.float64)
    assert np.abs(decode("preds", encode("preds", x)) - x).max() <= PREDS_MAX_ERROR
    assert np.abs(decode("target", encode("target", x)) - x).max() <= FRAMES_MAX_ERROR + 1e-7
    # the smallest probabilities are kept (uint8 / 254 would round them to 0)
    assert decode("preds", encode("preds", np.array([1e-4])))[0] == pytest.approx(1e-4, rel=1e-3)


def test_duplicates_written_once_and_missing_rows_refused(tmp_path):
    w = _writer(tmp_path / "p", n=5)
    w.create()
    b = _batch([0, 1, 2])
    assert w.write([0, 1, 2], preds=b["preds"], target=b["target"], context=b["context"]) == 3
    # DistributedSampler padding: index 0 again, with a different value that must not win
    b2 = _batch([3, 0, 0], seed=7)
    assert w.write([3, 0, 0], preds=b2["preds"], target=b2["target"], context=b2["context"]) == 1
    with pytest.raises(DataError, match=r"1 of 5 sequences were never written \(indices \[4\]"):
        w.finalize()
    assert not (tmp_path / "p").exists()


def test_ranks_share_the_arrays_and_the_merge_is_exact(tmp_path):
    """Two writers as two DDP ranks: rank 0 creates, rank 1 opens, padding repeats index 0."""
    n = 5
    r0, r1 = _writer(tmp_path / "p", n=n), _writer(tmp_path / "p", n=n)
    r0.create()
    r1.open()
    # DistributedSampler(shuffle=False, 2 ranks, 5 items): rank 0 [0, 2, 4], rank 1 [1, 3, 0]
    full = _batch(list(range(n)), seed=1)
    for w, idx in ((r0, [0, 2, 4]), (r1, [1, 3, 0])):
        w.write(idx, **{k: v[idx] for k, v in full.items()})
    r1.save_written(1)
    r0.save_written(0)
    r0.finalize()
    p = load_predictions(tmp_path / "p")
    np.testing.assert_allclose(
        p.preds.astype(np.float32), full["preds"].numpy(), atol=PREDS_MAX_ERROR
    )
    assert not list((tmp_path / "p").glob("written.rank*"))


def test_writer_rejects_bad_batches(tmp_path):
    w = _writer(tmp_path / "p", n=4)
    w.create()
    b = _batch([0, 1])
    with pytest.raises(
        DataError, match=r"batch 'preds' has shape \(2, 3, 1, 8, 8\), expected \(3,"
    ):
        w.write([0, 1, 2], preds=b["preds"], target=b["target"], context=b["context"])
    with pytest.raises(DataError, match=r"indices \[9\] outside \[0, 4\)"):
        w.write([0, 9], preds=b["preds"], target=b["target"], context=b["context"])
    with pytest.raises(DataError, match="has no 'context'"):
        w.write([0, 1], preds=b["preds"], target=b["target"])


def test_no_context_variant(tmp_path):
    out, _ = _fill(tmp_path, ctx=None)
    p = load_predictions(out)
    assert p.context is None and "context" not in p.sequence(0)
    assert json.loads((out / "manifest.json").read_text())["context_channels"] is None


def test_an_interrupted_run_leaves_the_old_result(tmp_path):
    out, _ = _fill(tmp_path)
    before = (out / "preds.npy").read_bytes()
    w = _writer(out, n=10)
    w.create()
    b = _batch([0])
    w.write([0], preds=b["preds"] * 0, target=b["target"], context=b["context"])
    # killed here: no finalize; the complete result is untouched and still valid
    assert (out / "preds.npy").read_bytes() == before
    validate_predictions(out)
    # the next run removes the stale partial directory
    w2 = _writer(out, n=10)
    w2.create()
    assert not (w2.tmp_dir / "written.rank0.npy").exists()


# --------------------------------------------------------------------------- validation
def _edit_manifest(out, **changes):
    raw = json.loads((out / "manifest.json").read_text())
    for key, value in changes.items():
        target = raw
        *path, last = key.split("__")
        for k in path:
            target = target[k]
        target[last] = value
    (out / "manifest.json").write_text(json.dumps(raw))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"kind": "dataset"}, "field 'kind' is 'dataset'; expected 'predictions'"),
        ({"complete": False}, "field 'complete' is false"),
        ({"format_version": 9}, "format_version 9 is not supported"),
        ({"num_sequences": "ten"}, "field 'num_sequences' should be int"),
        ({"channels": ["occupancy", "cars"]}, r"unknown channel names \['cars'\]"),
        ({"grid_shape": [8]}, "field 'grid_shape' should be"),
        (
            {"arrays__preds__dtype": "uint8"},
            r"arrays.preds: dtype 'uint8'; expected one of \['float16', 'float32'\]",
        ),
        ({"arrays__target__scale": 255}, "arrays.target: scale 255.0; expected 254.0"),
        ({"arrays__preds__shape": [9, 3, 1, 8, 8]}, r"arrays.preds: shape \[9, 3, 1, 8, 8\]"),
        ({"arrays__preds__file": "../x.npy"}, "must be a plain file name"),
        ({"horizon": 4}, "arrays.preds: shape"),
    ],
)
def test_validate_names_the_field(tmp_path, changes, message):
    out, _ = _fill(tmp_path)
    _edit_manifest(out, **changes)
    with pytest.raises(DataError, match=message) as err:
        validate_predictions(out)
    assert "manifest.json" in str(err.value)


def test_validate_array_files(tmp_path):
    out, _ = _fill(tmp_path)
    arr = np.load(out / "preds.npy", mmap_mode="r+")
    arr[3, 1, 0, 2, 2] = np.nan
    arr.flush()
    del arr
    validate_predictions(out, deep=False)  # header only: fine
    with pytest.raises(DataError, match=r"preds.npy: sequence 3: 1 predictions .* \(1 NaN\)"):
        validate_predictions(out)
    (out / "context.npy").unlink()
    with pytest.raises(DataError, match=r"context.npy: missing \(listed in .*manifest.json"):
        load_predictions(out)
    np.save(out / "target.npy", np.zeros((10, 3, 1, 8, 8), dtype=np.float32))
    with pytest.raises(DataError, match=r"target.npy: dtype float32, expected uint8"):
        load_predictions(out)
    (out / "preds.npy").write_bytes((out / "preds.npy").read_bytes()[:200])
    with pytest.raises(DataError, match=r"preds.npy: cannot be memory-mapped"):
        validate_predictions(out)


def test_stored_target_above_scale_is_found(tmp_path):
    out, _ = _fill(tmp_path)
    target = np.load(out / "target.npy", mmap_mode="r+")
    target[6, 0, 0, 0, 0] = 255
    target.flush()
    del target
    with pytest.raises(DataError, match=r"target.npy: sequence 6: stored values up to 255"):
        validate_predictions(out)


def test_missing_dir_and_partial_hint(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_predictions(tmp_path / "nope")
    w = _writer(tmp_path / "predictions", n=3)
    w.create()
    (tmp_path / "predictions").mkdir()
    with pytest.raises(DataError, match=r"unfinished predict run"):
        load_predictions(tmp_path / "predictions")


# --------------------------------------------------------------------------- memory
def _peak_bytes(tmp_path, n_batches, batch=4):
    n = n_batches * batch
    w = _writer(tmp_path / f"mem{n}", n=n, horizon=5, context=5)
    w.create()
    b = _batch(list(range(batch)), horizon=5, context=5)
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    for k in range(n_batches):
        # fresh numpy batches each time, as a data loader hands them over
        batch_np = {key: v.numpy().copy() for key, v in b.items()}
        w.write(range(k * batch, (k + 1) * batch), **batch_np)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    w.finalize()
    return peak


def test_memory_is_flat_in_the_number_of_sequences(tmp_path):
    small, large = _peak_bytes(tmp_path, 20), _peak_bytes(tmp_path, 200)
    one_batch = 3 * 4 * 5 * 1 * 8 * 8 * 4  # bytes of the three float32 arrays of a batch
    # 180 more batches held in memory would add 180 * one_batch bytes; allow a few KiB of slack
    assert large - small < 10 * one_batch, (small, large)


# --------------------------------------------------------------------------- Lightning
class _Indexed(torch.utils.data.Dataset):
    """Wraps an OGMSequenceDataset so that each item also says its index (as part 2 will)."""

    def __init__(self, base):
        self.base = base

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        x, y = self.base[i][:2]
        return x, y, i


class _IndexedTask(OGMTask):
    def predict_step(self, batch, batch_idx):
        inputs, target, index = batch
        out = super().predict_step((inputs, target), batch_idx)
        return {**out, "context": inputs[:, : self.context], "index": index}


def _tiny_task(cls=OGMTask):
    return cls(
        backbone=functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=8),
        context=2,
        horizon=3,
        test_horizons=[3],
    )


def _trainer(tmp_path, writer):
    return L.Trainer(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_progress_bar=False,
        enable_checkpointing=False,
        enable_model_summary=False,
        callbacks=[writer],
        default_root_dir=tmp_path,
    )


@pytest.fixture
def tiny_dm(tiny_dataset):
    return OGMDataModule(root=str(tiny_dataset), context=2, horizon=3, test_horizon=3, batch_size=3)


def test_trainer_predict_writes_every_sequence_once(tmp_path, tiny_dm):
    """Real Trainer.predict on OGMTask.predict_step (preds, target, context, index)."""
    task = _tiny_task()
    writer = PredictionWriter()
    _trainer(tmp_path, writer).predict(task, datamodule=tiny_dm, return_predictions=False)
    out = tmp_path / "predictions"
    assert writer.result_dir == out
    p = load_predictions(validate_predictions(out).root)
    n = len(tiny_dm.dataset("test_long", 5))
    assert p.manifest.num_sequences == n == writer.written_rows
    assert p.context is not None and p.manifest.source["split"] == "test_long"
    assert p.manifest.context == 2 and p.manifest.context_channels == ("occupancy",)
    # every row equals the model's own prediction for that sequence, in data set order
    ds = tiny_dm.dataset("test_long", 5)
    task.eval()
    with torch.no_grad():
        for i in range(n):
            x, y = ds[i][:2]
            ref = task.predict_step((x[None], y[None]), 0)
            seq = p.sequence(i)
            # storage rounding, plus a few ulps: the reference is recomputed in a batch of one
            assert np.abs(seq["preds"] - ref["preds"][0].numpy()).max() <= PREDS_MAX_ERROR + 1e-6
            np.testing.assert_array_equal(seq["target"], ref["target"][0].numpy())
            np.testing.assert_allclose(seq["context"], x[:2].numpy(), atol=1e-6)


def test_trainer_predict_with_index_and_context(tmp_path, tiny_dm):
    task = _tiny_task(_IndexedTask)
    tiny_dm.setup("predict")
    base = tiny_dm.dataset("test_long", 5)
    loader = torch.utils.data.DataLoader(_Indexed(base), batch_size=3, shuffle=True)
    writer = PredictionWriter(tmp_path / "out" / "predictions")
    _trainer(tmp_path, writer).predict(task, dataloaders=loader, return_predictions=False)
    p = load_predictions(tmp_path / "out" / "predictions")
    assert p.manifest.context == 2 and p.manifest.context_channels == ("occupancy",)
    for i in range(len(base)):
        x, y = base[i][:2]
        seq = p.sequence(i)
        np.testing.assert_array_equal(seq["context"], x[:2].numpy())
        np.testing.assert_array_equal(seq["target"], y[2:].numpy())
    # and a user can look at them
    from ogm_lightning.cli.render import render

    files = render(tmp_path / "out" / "predictions", sequences=[0])
    assert [f.name for f in files] == ["seq00000.png", "seq00000.gif"]


def test_trainer_predict_rejects_a_wrong_step_output(tmp_path, tiny_dm):
    class Bad(OGMTask):
        def predict_step(self, batch, batch_idx):
            return super().predict_step(batch, batch_idx)["preds"]

    with pytest.raises(ConfigError, match="must return a mapping with 'preds' and 'target'"):
        _trainer(tmp_path, PredictionWriter()).predict(
            _tiny_task(Bad), datamodule=tiny_dm, return_predictions=False
        )
    assert not (tmp_path / "predictions").exists()
    assert not (tmp_path / ".predictions.partial").exists()


DDP_SCRIPT = """
import sys
import lightning as L
import torch
from torch.utils.data import DataLoader, Subset
from ogm_lightning.callbacks.prediction_writer import PredictionWriter
from ogm_lightning.data import OGMDataModule
from ogm_lightning.data.datamodule import collate_sequences
from test_predictions import _tiny_task

root, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
torch.manual_seed(0)
task = _tiny_task()
dm = OGMDataModule(root=root, context=2, horizon=3, test_horizon=3, batch_size=2)
dm.setup("fit")
loader = DataLoader(
    Subset(dm.dataset("train", 5), range(n)), batch_size=2, collate_fn=collate_sequences
)
trainer = L.Trainer(
    accelerator="cpu", devices=2, strategy="ddp", logger=False, enable_progress_bar=False,
    enable_checkpointing=False, enable_model_summary=False, callbacks=[PredictionWriter(out)],
)
trainer.predict(task, dataloaders=loader, return_predictions=False)
# one file per rank: the ranks' stdout lines interleave
with open(f"wrote.rank{trainer.global_rank}", "w") as f:
    f.write(str(trainer.callbacks[0].written_rows))
"""


@pytest.mark.slow
@pytest.mark.parametrize(("n", "rows"), [(5, {"0": "3", "1": "2"}), (6, {"0": "3", "1": "3"})])
def test_ddp_two_ranks_write_each_sequence_once(tiny_dataset, tmp_path, n, rows):
    """Real DDP (2 CPU processes). Lightning's predict sampler does not pad: 5 sequences split
    3 + 2 (rank 0: 0, 2, 4; rank 1: 1, 3), 6 split 3 + 3."""
    import os
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent  # tests/data: this module; tests/: helpers.py
    tests = os.pathsep.join([str(here), str(here.parent)])
    script = tmp_path / "ddp_predict.py"
    script.write_text(DDP_SCRIPT)
    out = tmp_path / "predictions"
    proc = run_command(
        [sys.executable, str(script), str(tiny_dataset), str(out), str(n)],
        cwd=tmp_path,
        env={"PYTHONPATH": tests},
    )
    wrote = {r: (tmp_path / f"wrote.rank{r}").read_text() for r in ("0", "1")}
    assert wrote == rows, proc.stdout
    p = load_predictions(validate_predictions(out).root)
    assert p.manifest.num_sequences == n and p.manifest.extra["world_size"] == 2
    torch.manual_seed(0)
    task = _tiny_task().eval()
    dm = OGMDataModule(root=str(tiny_dataset), context=2, horizon=3, test_horizon=3)
    dm.setup("fit")
    ds = dm.dataset("train", 5)
    with torch.no_grad():
        for i in range(n):
            x, y = ds[i][:2]
            ref = task.predict_step((x[None], y[None]), 0)
            # storage rounding, plus a few ulps: the reference is recomputed in a batch of one
            err = np.abs(p.sequence(i)["preds"] - ref["preds"][0].numpy()).max()
            assert err <= PREDS_MAX_ERROR + 1e-6
            np.testing.assert_array_equal(p.sequence(i)["target"], ref["target"][0].numpy())
