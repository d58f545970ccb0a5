"""Every head config, loss config and study experiment config trains through the real CLI.

These run the CLI in-process (``ogm_lightning.__main__.main``), which is the same code path as
``python -m ogm_lightning`` without paying the interpreter start-up for every config.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import TINY_MODEL

from ogm_lightning.__main__ import main

REPO = Path(__file__).resolve().parent.parent
TINY = [
    *TINY_MODEL,
    "--trainer.logger=false",
    "--trainer.fast_dev_run=true",
]


def _fit(*args: str, tmp_path: Path) -> None:
    assert main(["fit", *args, *TINY, f"--run_dir={tmp_path / 'run'}"]) == 0


@pytest.mark.parametrize(
    "head_file", sorted((REPO / "configs" / "heads").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_head_config_trains(
    head_file: Path, tiny_evidential: Path, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.chdir(REPO)
    _fit(f"--config={head_file}", f"--data.root={tiny_evidential}", tmp_path=tmp_path)


@pytest.mark.parametrize(
    "loss_file", sorted((REPO / "configs" / "loss").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_loss_config_trains(
    loss_file: Path, tiny_dataset: Path, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.chdir(REPO)
    act = "sigmoid" if loss_file.stem == "bce" else "identity"
    heads = f"[{{name: occupancy, channels: [occupancy], activation: {act}, loss: {loss_file}}}]"
    _fit(f"--model.heads={heads}", f"--data.root={tiny_dataset}", tmp_path=tmp_path)


EXPERIMENTS = sorted((REPO / "configs" / "experiment").glob("*/*.yaml"))


@pytest.mark.parametrize("exp", EXPERIMENTS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_experiment_config_parses_and_trains(
    exp: Path, tiny_evidential: Path, tmp_path: Path, monkeypatch
) -> None:
    """study_gpu.yaml + one experiment file, shrunk to tiny settings by the later flags."""
    monkeypatch.chdir(REPO)
    _fit(
        f"--config={REPO / 'configs' / 'experiment' / 'study_gpu.yaml'}",
        f"--config={exp}",
        f"--data.root={tiny_evidential}",
        "--data.num_workers=0",
        tmp_path=tmp_path,
    )
