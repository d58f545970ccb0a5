"""Non-finite guard of the training step: stop with one message, or skip and count.

An injected NaN (in-process, exact step) and a real divergence (``--model.lr 1e30`` without
gradient clipping, through the CLI: stopped by the non-finite or the divergence guard, whichever
the CPU's arithmetic reaches first).
"""

from __future__ import annotations

import functools
from pathlib import Path

import lightning as L
import pytest
import torch
from helpers import TINY_MODEL, run_cli
from lightning.pytorch.callbacks import ModelCheckpoint

from ogm_lightning.data import OGMDataModule
from ogm_lightning.errors import ConfigError
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.nonfinite import NonFiniteLossError
from ogm_lightning.training.task import OGMTask

NAN_STEP = 1


@pytest.fixture(scope="module")
def small_arrays(random_arrays_dataset) -> Path:
    """A 32x32 data set from random arrays (train 6, val 4, test/test_long 5 sequences)."""
    return random_arrays_dataset(train=6, val=4, test=5)


class _NaNAtStep(OGMTask):
    """Predicts NaN in one cell at training step :data:`NAN_STEP` (teacher-forced forward)."""

    def forward(self, inputs, *, sampling_mask=None, poses=None):
        preds, logits = super().forward(inputs, sampling_mask=sampling_mask, poses=poses)
        if self.training and self.global_step == NAN_STEP:
            preds, logits = preds.clone(), logits.clone()
            preds[0, 3, 0, 4, 4] = float("nan")
            logits[0, 3, 0, 4, 4] = float("nan")
        return preds, logits


def _fit(tmp_path: Path, root: Path, **task_kw):
    task = _NaNAtStep(
        backbone=functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=8),
        **task_kw,
    )
    dm = OGMDataModule(root=str(root), context=5, horizon=5, batch_size=2)
    ckpt = ModelCheckpoint(
        dirpath=tmp_path / "ckpt", save_top_k=0, save_last=True, every_n_train_steps=1
    )
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_epochs=1, logger=False, enable_progress_bar=False,
        enable_model_summary=False, callbacks=[ckpt], limit_val_batches=0,
        default_root_dir=tmp_path,
    )  # fmt: skip
    return task, dm, trainer


def test_nan_stops_with_one_message_and_keeps_the_last_good_checkpoint(tmp_path, small_arrays):
    task, dm, trainer = _fit(tmp_path, small_arrays)
    with pytest.raises(NonFiniteLossError) as info:
        trainer.fit(task, datamodule=dm)
    msg = str(info.value)
    assert f"training step {NAN_STEP} (epoch 0, batch {NAN_STEP})" in msg, msg
    assert "head 'occupancy' (loss term l1)" in msg and "1 non-finite predictions" in msg, msg
    # last.ckpt is the checkpoint after the last finite step; nothing was saved after the bad one
    # built in Python with dataclass configs, so not weights-only loadable (see checkpoints.py)
    ckpt = torch.load(tmp_path / "ckpt" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == NAN_STEP
    assert all(torch.isfinite(v).all() for v in ckpt["state_dict"].values())
    # and the model still holds those weights: the bad step made no optimiser step
    for k, v in task.state_dict().items():
        torch.testing.assert_close(v, ckpt["state_dict"][k], rtol=0, atol=0)


def test_nan_skip_mode_skips_counts_and_logs(tmp_path, small_arrays):
    task, dm, trainer = _fit(tmp_path, small_arrays, on_nonfinite="skip")
    snapshots: dict[int, dict[str, torch.Tensor]] = {}

    class Snap(L.Callback):
        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            snapshots[batch_idx] = {k: v.clone() for k, v in pl_module.state_dict().items()}

    trainer.callbacks.append(Snap())
    with pytest.warns(UserWarning, match=f"skipped training step {NAN_STEP}"):
        trainer.fit(task, datamodule=dm)
    assert task.guard.skipped == 1
    assert float(trainer.callback_metrics["train/nonfinite_skipped"]) == 1.0
    # the skipped batch left every parameter as it was; the next batch trained again
    before, after = snapshots[NAN_STEP - 1], snapshots[NAN_STEP]
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert any(not torch.equal(after[k], snapshots[NAN_STEP + 1][k]) for k in after)


def test_on_nonfinite_must_be_stop_or_skip():
    with pytest.raises(ConfigError, match="model.on_nonfinite must be one of"):
        OGMTask(backbone=PredRNNpp, on_nonfinite="ignore")


def test_huge_lr_through_the_cli_stops_with_one_message(tmp_path, small_arrays):
    rd = tmp_path / "run"
    p = run_cli(
        "fit", f"--data.root={small_arrays}", *TINY_MODEL, "--trainer.logger=false",
        "--trainer.callbacks=[]", "--trainer.max_epochs=3", "--model.lr=1e30",
        "--trainer.gradient_clip_val=null", "--trainer.limit_val_batches=0",
        "--last_checkpoint.every_n_train_steps=1", f"--run_dir={rd}", cwd=tmp_path, check=False,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr[-3000:]
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    errors = [line for line in p.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, p.stderr[-3000:]
    msg = errors[0]
    # Where the weights overflow (e.g. Intel) the non-finite guard names the head; where every
    # value saturates at a finite number (e.g. AMD EPYC) the divergence guard names the outputs.
    if "non-finite value at training step" in msg:
        assert "head 'occupancy'" in msg and "loss term l1" in msg, msg
    else:
        assert "training diverged at training step" in msg and "raw outputs" in msg, msg
    assert "batch" in msg, msg
    step = int(msg.split("training step ")[1].split()[0])
    ckpt = torch.load(rd / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == step  # saved after the last sane step, not after the bad one
    assert all(torch.isfinite(v).all() for v in ckpt["state_dict"].values())
