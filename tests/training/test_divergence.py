"""Divergence guard: a loss far above its start, or raw outputs out of band, stops the fit."""

from __future__ import annotations

import functools

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from test_nonfinite import small_arrays  # noqa: F401 (fixture)

from ogm_lightning.data import OGMDataModule
from ogm_lightning.errors import ConfigError
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.divergence import DivergenceError, DivergenceGuard
from ogm_lightning.training.task import OGMTask

BAD_STEP = 2


def test_band_stops_at_once_and_loss_rise_after_patience():
    guard = DivergenceGuard(loss_factor=10, output_band=100, warmup=2, patience=2)
    ok = torch.ones(3)
    assert guard.check(1.0, ok) is None and guard.check(3.0, ok) is None  # level 2
    assert guard.level == 2.0
    assert guard.check(25.0, ok) is None  # one step above 10 x 2: not yet
    assert guard.check(5.0, ok) is None  # back below: the count restarts
    assert guard.check(21.0, ok) is None
    msg = guard.check(30.0, ok)
    assert msg is not None and "above 10 x its starting level 2" in msg and "2 steps" in msg
    assert "outside ±100" in (guard.check(1.0, torch.tensor([0.0, -101.0])) or "")


def test_checks_can_be_turned_off_and_bad_values_are_config_errors():
    guard = DivergenceGuard(loss_factor=None, output_band=None, warmup=1)
    assert guard.check(1.0, torch.zeros(1)) is None
    assert guard.check(1e30, torch.full((1,), 1e30)) is None
    with pytest.raises(ConfigError, match="divergence_factor must be > 1"):
        DivergenceGuard(loss_factor=0.5)
    with pytest.raises(ConfigError, match="output_band must be > 0"):
        DivergenceGuard(output_band=0)


class _HugeAtStep(OGMTask):
    """Finite but huge raw outputs from training step :data:`BAD_STEP` on."""

    def forward(self, inputs, *, sampling_mask=None, poses=None):
        preds, logits = super().forward(inputs, sampling_mask=sampling_mask, poses=poses)
        if self.training and self.global_step >= BAD_STEP:
            preds, logits = preds * 1e20, logits * 1e20
        return preds, logits


def test_finite_divergence_stops_with_one_message_before_the_optimiser_step(
    tmp_path,
    small_arrays,  # noqa: F811
):
    task = _HugeAtStep(
        backbone=functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=8)
    )
    dm = OGMDataModule(root=str(small_arrays), context=5, horizon=5, batch_size=2)
    ckpt = ModelCheckpoint(
        dirpath=tmp_path / "ckpt", save_top_k=0, save_last=True, every_n_train_steps=1
    )
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_epochs=1, logger=False, enable_progress_bar=False,
        enable_model_summary=False, callbacks=[ckpt], limit_val_batches=0,
        default_root_dir=tmp_path,
    )  # fmt: skip
    with pytest.raises(DivergenceError) as info:
        trainer.fit(task, datamodule=dm)
    msg = str(info.value)
    assert f"training diverged at training step {BAD_STEP} (epoch 0, batch {BAD_STEP})" in msg
    assert "raw outputs reached" in msg, msg
    saved = torch.load(tmp_path / "ckpt" / "last.ckpt", map_location="cpu", weights_only=False)
    assert saved["global_step"] == BAD_STEP
    for k, v in task.state_dict().items():
        torch.testing.assert_close(v, saved["state_dict"][k], rtol=0, atol=0)
