"""Every head config, loss config and study experiment config trains through the real CLI, and the
experiment files state only their difference (what each resolves to: tests/cli/test_study_configs.py).

These run the CLI in-process (``ogm_lightning.cli.main``), which is the same code path as
``python -m ogm_lightning`` without paying the interpreter start-up for every config.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from helpers import CONFIGS, TINY_MODEL, resolved_config

from ogm_lightning.cli import main

TINY = [
    *TINY_MODEL,
    "--trainer.logger=false",
    "--trainer.fast_dev_run=true",
]


def _fit(*args: str, tmp_path: Path) -> None:
    assert main(["fit", *args, *TINY, f"--run_dir={tmp_path / 'run'}"]) == 0


@pytest.mark.parametrize(
    "head_file", sorted((CONFIGS / "heads").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_head_config_trains(head_file: Path, tiny_evidential: Path, tmp_path: Path) -> None:
    _fit(f"--config={head_file}", f"--data.root={tiny_evidential}", tmp_path=tmp_path)


def test_head_preset_by_name_equals_the_head_file(tiny_evidential: Path, tmp_path: Path) -> None:
    by_file = resolved_config("heads/vehicle_pedestrian")["model"]["heads"]
    listed = yaml.safe_load((CONFIGS / "heads" / "vehicle_pedestrian.yaml").read_text())
    assert [h["name"] for h in by_file] == [h["name"] for h in listed["model"]["heads"]]
    _fit("--model.heads=vehicle_pedestrian", f"--data.root={tiny_evidential}", tmp_path=tmp_path)


@pytest.mark.parametrize(
    "loss_file", sorted((CONFIGS / "loss").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_loss_config_trains(loss_file: Path, tiny_dataset: Path, tmp_path: Path) -> None:
    act = "sigmoid" if loss_file.stem == "bce" else "identity"
    heads = f"{{preset: occupancy, activation: {act}, loss: loss/{loss_file.stem}}}"
    _fit(f"--model.heads={heads}", f"--data.root={tiny_dataset}", tmp_path=tmp_path)


EXPERIMENTS = sorted((CONFIGS / "experiment").glob("*/*.yaml"))
# One config per set trains in the fast suite; the full sweep is marked slow. (Each resolves to
# its study setting in tests/cli/test_study_configs.py; the losses and head presets train above.)
FAST = {
    "toy_study/ssim",
    "loss_study/l1",
    "semantic_study/l1",
    "paper_table1/bce",
    "ssim_window/w127",
    "sinkhorn_blur/sinkhorn_l1_blur1",
    "head_ablation/occupancy",
}


def _sweep(exp: Path) -> object:
    key = f"{exp.parent.name}/{exp.stem}"
    marks = () if key in FAST else (pytest.mark.slow,)
    return pytest.param(exp, id=key, marks=marks)


def test_experiment_files_state_only_their_diff() -> None:
    """No experiment file repeats the logger's class, a whole head list or the callbacks."""
    for exp in EXPERIMENTS:
        cfg = yaml.safe_load(exp.read_text())
        assert "class_path" not in cfg["trainer"].get("logger", {}), exp
        assert "callbacks" not in cfg["trainer"], exp
        assert isinstance(cfg["model"]["heads"], dict) and "preset" in cfg["model"]["heads"], exp


@pytest.mark.parametrize("exp", [_sweep(e) for e in EXPERIMENTS])
def test_every_experiment_config_trains(
    exp: Path, tiny_dataset: Path, tiny_evidential: Path, tmp_path: Path
) -> None:
    """study_gpu + one experiment file, shrunk by the later flags; toy-world configs on toy data."""
    root = tiny_dataset if exp.parent.name == "toy_study" else tiny_evidential
    _fit(
        "--config=experiment/study_gpu",
        f"--config=experiment/{exp.parent.name}/{exp.stem}",
        f"--data.root={root}",
        "--data.num_workers=0",
        tmp_path=tmp_path,
    )
