"""The configs that match the study (tests/study_settings.yaml, docs/study_configs.md), and the
options they rely on: Sinkhorn in cell-index coordinates, unclamped scoring
(``model.clamp_predictions``), epochs drawn with replacement (``data.train_samples``).

The fast_dev_run sweep over every experiment file is in tests/cli/test_experiments.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from helpers import CONFIGS, REPO, resolved_config, study_rows, study_settings
from torch import nn

from ogm_lightning.channels import CHANNELS, SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.losses import build_loss, sinkhorn_l1_loss, sinkhorn_loss
from ogm_lightning.models import ScheduledSampling

ROWS = study_rows()
_CHANNELS = {"all": list(CHANNELS), "semantic": list(SEMANTIC_CLASSES)}


# ---------------------------------------------------------------- the study's rows, one by one
@pytest.mark.parametrize("preset", ["study_gpu", "study_gpu_reference"])
def test_gpu_presets_resolve_to_the_study_settings(preset: str) -> None:
    """Thesis §4.1.4 / §4.2: 4 Causal LSTM layers, 5×5 filters, batch 16, 32 batches per epoch,
    200 epochs, lr 1e-3 decayed ×0.977 per epoch, 5 → 5 frames (15 at test); the reference
    overlay changes the widths and the layer norm only."""
    table = study_settings()
    want = {**table["preset"], **(table["reference_preset"] if preset != "study_gpu" else {})}
    overlay = ["experiment/study_gpu_reference"] if preset != "study_gpu" else []
    cfg = resolved_config("experiment/study_gpu", *overlay)
    backbone = cfg["model"]["backbone"]["init_args"]
    assert backbone["num_hidden"] == want["num_hidden"]
    assert backbone["layer_norm"] is want["layer_norm"]
    assert backbone["filter_size"] == want["filter_size"]
    assert cfg["data"]["batch_size"] == want["batch_size"]
    assert cfg["trainer"]["limit_train_batches"] == want["batches"]
    assert cfg["data"]["train_samples"] == want["batch_size"] * want["batches"]  # with replacement
    assert cfg["trainer"]["max_epochs"] == want["max_epochs"]
    assert cfg["model"]["lr"] == want["lr"] and cfg["model"]["lr_decay"] == want["lr_decay"]
    frames = (cfg["data"]["context"], cfg["data"]["horizon"], cfg["data"]["test_horizon"])
    assert frames == (want["context"], want["horizon"], want["test_horizon"])
    assert cfg["trainer"]["logger"]["init_args"]["group"] == want["group"]
    assert cfg["model"]["output"] == "direct"  # the study's output, whatever default.yaml says


@pytest.mark.parametrize("row", sorted(ROWS))
def test_study_row_resolves_to_the_studys_setting(row: str) -> None:
    """``study_gpu`` + one experiment file: heads, loss, scoring, world, epochs and W&B names as
    tests/study_settings.yaml states them; the preset underneath is untouched."""
    want = ROWS[row]
    cfg = resolved_config("experiment/study_gpu", f"experiment/{row}")
    heads = cfg["model"]["heads"]
    got = [
        (h["channels"], h["activation"], h["layers"], h["loss"], h["class_balance"]) for h in heads
    ]
    channels = [h["channels"] for h in want["heads"]]
    channels = [_CHANNELS[c] if isinstance(c, str) else c for c in channels]
    assert got == [
        (c, h["activation"], h["layers"], want["loss"], h.get("class_balance"))
        for c, h in zip(channels, want["heads"])
    ]
    assert cfg["model"]["clamp_predictions"] is want["clamp"]
    assert cfg["data"]["synthetic"]["world"] == want["world"]
    batches = want["batches"]
    assert cfg["trainer"]["limit_train_batches"] == batches
    assert cfg["data"]["batch_size"] == 16 and cfg["data"]["train_samples"] == 16 * batches
    # training ends closed-loop, as testing is
    total = cfg["trainer"]["max_epochs"] * batches
    sampling = ScheduledSampling(**cfg["model"]["sampling"])
    assert sampling.decay_steps <= 0.8 * total and sampling.future_prob(total - 1) == 0.0
    assert (
        cfg["model"]["backbone"]["init_args"]["num_hidden"]
        == study_settings()["preset"]["num_hidden"]
    )
    logger = cfg["trainer"]["logger"]
    assert logger["class_path"] == "lightning.pytorch.loggers.WandbLogger"
    name = want["name"] + want["suffix"]
    init = logger["init_args"]
    assert (init["group"], init["name"], init["tags"]) == (
        want["group"],
        name,
        [want["group"], name],
    )
    assert init["project"] == "ogm_lightning" and init["offline"]


def test_every_experiment_file_is_in_the_table_and_in_the_docs() -> None:
    """No experiment file goes untested, no row of the table is missing its file, and
    docs/study_configs.md names every experiment file."""
    files = {f"{p.parent.name}/{p.stem}" for p in (CONFIGS / "experiment").glob("*/*.yaml")}
    assert files == set(ROWS)
    doc = (REPO / "docs" / "study_configs.md").read_text()
    missing = sorted(f for f in files if f"experiment/{f}" not in doc)
    assert not missing, missing


# ---------------------------------------------------------------- Sinkhorn coordinates
def _grids(shape: tuple[int, ...], seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(shape, generator=g, dtype=torch.float64) ** 3
    b = torch.rand(shape, generator=g, dtype=torch.float64) ** 3
    return a, b


@pytest.mark.parametrize("blur", [1.0, 2.5])
def test_cells_coordinates_equal_geomloss_on_cell_index_points(blur: float) -> None:
    """Independent reference: geomloss' SamplesLoss on the points (j + 0.5, i + 0.5)."""
    geomloss = pytest.importorskip("geomloss")
    n = 8
    a, b = _grids((1, 2, 1, n, n), 0)
    ours = sinkhorn_loss(a, b, blur=blur, coordinates="cells", reduction="none")
    idx = torch.arange(n, dtype=torch.float64) + 0.5
    pts = torch.stack(torch.meshgrid(idx, idx, indexing="ij"), dim=-1).reshape(1, n * n, 2)
    ref = geomloss.SamplesLoss("sinkhorn", p=2, blur=blur, scaling=0.5, debias=True)
    for t in range(2):
        wa = (a[0, t, 0] / a[0, t, 0].sum()).reshape(1, -1)
        wb = (b[0, t, 0] / b[0, t, 0].sum()).reshape(1, -1)
        expected = float(ref(wa, pts, wb, pts))
        assert float(ours[0, t, 0]) == pytest.approx(expected, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("blur", [0.01, 0.1, 1.0])
def test_cells_with_blur_bn_equal_unit_with_blur_b_times_n_squared(blur: float) -> None:
    n = 16
    a, b = _grids((2, 2, 1, n, n), 1)
    a.requires_grad_(True)
    unit = sinkhorn_loss(a, b, blur=blur, reduction="none")
    cells = sinkhorn_loss(a, b, blur=blur * n, coordinates="cells", reduction="none")
    torch.testing.assert_close(cells, n * n * unit, rtol=1e-9, atol=1e-12)
    (g_unit,) = torch.autograd.grad(unit.sum(), a)
    (g_cells,) = torch.autograd.grad(cells.sum(), a)
    torch.testing.assert_close(g_cells, n * n * g_unit, rtol=1e-9, atol=1e-12)
    # the composite adds the same L1 term in both readings
    l1 = (a - b).abs().mean(dim=(-2, -1))
    composite = sinkhorn_l1_loss(
        a, b, blur=blur * n, coordinates="cells", l1_weight=0.5, reduction="none"
    )
    torch.testing.assert_close(composite, cells + 0.5 * l1, rtol=1e-9, atol=1e-12)


def test_coordinates_option_errors() -> None:
    a, b = _grids((1, 1, 1, 8, 6), 2)
    with pytest.raises(ShapeError, match="square"):
        sinkhorn_loss(a, b, coordinates="cells")
    with pytest.raises(ConfigError, match="coordinates"):
        sinkhorn_loss(a, b, coordinates="pixels")
    loss = build_loss({"name": "sinkhorn_l1", "coordinates": "cells"})
    assert loss.options()["coordinates"] == "cells"
    with pytest.raises(ConfigError, match="square grid"):
        loss.check_grid(8, 6)
    loss.check_grid(8, 8)


# ---------------------------------------------------------------- unclamped scoring
class _Constant(nn.Module):
    """A stand-in network predicting the value 2.0 everywhere (outside [0, 1])."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, inputs, context, sampling_mask=None, return_logits=True, poses=None):
        b, t, _, h, w = inputs.shape
        out = torch.full((b, t - 1, 1, h, w), 2.0) + 0 * self.dummy
        return out, out


@pytest.mark.parametrize("clamp", [True, False])
def test_clamp_predictions_decides_what_the_test_metrics_score(clamp: bool) -> None:
    from ogm_lightning.training.task import OGMTask

    task = OGMTask(
        backbone={"class_path": "predrnnpp", "init_args": {"num_hidden": [4], "patch_size": 8}},
        test_horizons=[5],
        test_baseline=False,
        clamp_predictions=clamp,
    )
    task.net = _Constant()
    g = torch.Generator().manual_seed(3)
    target = (torch.rand(3, 10, 1, 16, 16, generator=g) > 0.6).float()
    task.on_test_start()
    task.test_step((target.clone(), target), 0)
    assert task.evaluator is not None and task.evaluator.model["long"] is not None
    got = task.evaluator.model["long"].compute()["horizons"][(5, "occupancy", "mse")]["mean"]
    value = 2.0 if not clamp else 1.0
    expected = ((value - target[:, 5:]) ** 2).mean(dim=(1, 2, 3, 4)).double().mean()
    assert float(got) == pytest.approx(float(expected), rel=1e-6)
    assert (float(got) > 1.0) is (not clamp)


# ---------------------------------------------------------------- epochs with replacement
def test_train_samples_draws_with_replacement(tiny_dataset: Path) -> None:
    from ogm_lightning.data import OGMDataModule

    dm = OGMDataModule(root=str(tiny_dataset), batch_size=4, train_samples=20)
    dm.setup("fit")
    loader = dm.train_dataloader()
    assert len(loader) == 5  # 20 windows from a split of 6
    assert loader.sampler.replacement and loader.sampler.num_samples == 20
    assert sum(x.shape[0] for x, *_ in loader) == 20
    plain = OGMDataModule(root=str(tiny_dataset), batch_size=4)
    plain.setup("fit")
    assert len(plain.train_dataloader()) == 2
    with pytest.raises(ConfigError, match="train_samples"):
        OGMDataModule(root=str(tiny_dataset), train_samples=0)


# ---------------------------------------------------------------- T = 5 on the 10-frame test split
def _persistence_mse(dm, split: str, frames: int, context: int, h: int) -> float:
    """Mean over sequences of the per-sequence MSE of copying the last context frame."""
    data = dm.dataset(split, frames)
    per_seq = []
    for i in range(len(data)):
        target = data[i].target
        fut = target[context : context + h]
        per_seq.append(float(((target[context - 1] - fut) ** 2).mean()))
    return sum(per_seq) / len(per_seq)


@pytest.mark.parametrize("short", [None, "test"])
def test_short_test_split_scores_t5_on_the_10_frame_split(
    short: str | None, tiny_dataset: Path, tmp_path: Path
) -> None:
    import lightning as L

    from ogm_lightning.data import OGMDataModule
    from ogm_lightning.training.task import OGMTask

    dm = OGMDataModule(root=str(tiny_dataset), batch_size=3, short_test_split=short)
    task = OGMTask(
        backbone={"class_path": "predrnnpp", "init_args": {"num_hidden": [2], "patch_size": 8}}
    )
    trainer = L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    trainer.test(task, datamodule=dm, verbose=False)
    got = task.test_results["persistence"]["horizons"]
    dm.setup("test")
    split5 = short or "test_long"
    frames5 = 10 if short else 20
    mse5 = _persistence_mse(dm, split5, frames5, 5, 5)
    mse15 = _persistence_mse(dm, "test_long", 20, 5, 15)
    assert float(got[(5, "occupancy", "mse")]["mean"]) == pytest.approx(mse5, rel=1e-5)
    assert float(got[(15, "occupancy", "mse")]["mean"]) == pytest.approx(mse15, rel=1e-5)
    model = task.test_results["predrnnpp"]
    assert set(model["horizons"]) == set(got) and model["steps"]  # per-step curves kept
    assert int(got[(5, "occupancy", "mse")]["n"]) == len(dm.dataset(split5, frames5))
