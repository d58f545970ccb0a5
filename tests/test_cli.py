"""The real CLI in subprocesses on tiny settings: prepare, fit, test, predict, data, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY_MODEL

REPO = Path(__file__).resolve().parent.parent

TINY = TINY_MODEL


def run(
    *args: str, cwd: Path, check: bool = True, timeout: int = 300
) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "WANDB_MODE": "disabled",
        "PYTHONWARNINGS": "ignore",
        "OGM_LIGHTNING_CACHE": str(cwd / "cache"),
    }
    proc = subprocess.run(
        [sys.executable, "-m", "ogm_lightning", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"exit {proc.returncode}\nSTDOUT:\n{proc.stdout[-4000:]}\nSTDERR:\n{proc.stderr[-4000:]}"
        )
    return proc


def test_prepare_and_data_commands(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    p = run(
        "prepare",
        "synthetic",
        "--out",
        str(out),
        "--num-sequences",
        "5",
        "--seed",
        "2",
        "--workers",
        "0",
        cwd=tmp_path,
    )
    assert "wrote" in p.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 2 and manifest["generator"]["num_recordings"] == 5
    assert "OK" in run("data", "check", str(out), cwd=tmp_path).stdout
    stats = run("data", "stats", str(out), cwd=tmp_path).stdout
    assert "vehicle" in stats and "pedestrian" in stats and "train" in stats
    again = run(
        "prepare", "synthetic", "--out", str(out), "--num-sequences", "5", cwd=tmp_path, check=False
    )
    assert (
        again.returncode == 2
        and "already exists" in again.stderr
        and "Traceback" not in again.stderr
    )


def test_fit_fast_dev_run(tiny_dataset: Path, tmp_path: Path) -> None:
    run(
        "fit",
        f"--data.root={tiny_dataset}",
        *TINY,
        "--trainer.fast_dev_run=true",
        f"--run_dir={tmp_path / 'r'}",
        cwd=tmp_path,
    )


def test_fit_then_test_then_predict(tiny_dataset: Path, tmp_path: Path) -> None:
    rd = tmp_path / "run"
    run(
        "fit",
        f"--data.root={tiny_dataset}",
        *TINY,
        "--trainer.max_epochs=2",
        "--model.lr=1e-12",
        "--trainer.logger=false",
        f"--run_dir={rd}",
        cwd=tmp_path,
    )
    ckpts = sorted(p.name for p in (rd / "checkpoints").iterdir())
    assert "last.ckpt" in ckpts and any(c.startswith("best-") for c in ckpts), ckpts
    # lr ~ 0 keeps val/loss flat, so the best checkpoint stays at epoch 0 while last.ckpt must
    # still follow the final epoch (a monitored checkpoint alone would leave it stale)
    import torch

    best = next((rd / "checkpoints").glob("best-*.ckpt"))
    steps = {
        p.name: torch.load(p, map_location="cpu", weights_only=False)["global_step"]
        for p in (best, rd / "checkpoints" / "last.ckpt")
    }
    assert steps["last.ckpt"] == 6 and steps[best.name] == 3, steps
    # the Python API reloads a CLI checkpoint (hyper-parameters stored as plain mappings)
    from ogm_lightning import OGMTask

    task = OGMTask.load_from_checkpoint(rd / "checkpoints" / "last.ckpt", map_location="cpu")
    assert task.backbone_cfg.num_hidden == [4] and task.head_cfgs[0].channels == ["occupancy"]
    test_dir = tmp_path / "test"
    p = run(
        "test",
        f"--data.root={tiny_dataset}",
        *TINY[3:],
        "--trainer.logger=false",
        f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
        f"--run_dir={test_dir}",
        cwd=tmp_path,
    )
    assert "persistence" in p.stdout and "T = 15" in p.stdout, p.stdout
    assert (test_dir / "tables" / "metrics.csv").is_file()
    assert (test_dir / "tables" / "metrics.md").is_file()
    run(
        "predict",
        f"--data.root={tiny_dataset}",
        *TINY,
        "--trainer.logger=false",
        f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
        f"--run_dir={tmp_path / 'pred'}",
        cwd=tmp_path,
    )


def test_print_config_and_links(tmp_path: Path) -> None:
    p = run(
        "fit",
        "--print_config",
        "--model.heads=[{name: occupancy, channels: [occupancy]}, {name: semantic, channels: [vehicle, pedestrian], activation: softmax}]",
        cwd=tmp_path,
    )
    # data.target_channels is a link target (derived from the heads), so it is not printed
    assert "target_channels:" not in p.stdout
    assert (
        "- vehicle" in p.stdout and "num_hidden" in p.stdout and "activation: softmax" in p.stdout
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--model.backbone.name=bogus"],
            "unknown model 'bogus'; valid names: persistence, predrnnpp",
        ),
        (["--data.root=/does/not/exist"], "does not exist"),
        (["--data.input_channels=[bogus]"], "unknown channel 'bogus'"),
        (["--model.heads=[{name: a, channels: [occupancy], loss: nope}]"], "unknown loss 'nope'"),
        (["--data.context=9", "--data.horizon=5"], "context + horizon needs 14"),
        (
            [
                "--model.heads=[{name: occupancy, channels: [occupancy], loss: {name: ssim, window_size: 255}}]"
            ],
            "window_size 255 is larger than the 128x128 grid",
        ),
        (
            ["--model.heads=[{name: occupancy, channels: [occupancy], weight: -1}]"],
            "weight must be >= 0",
        ),
    ],
)
def test_bad_input_gives_one_clear_message(
    tiny_dataset: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    base = (
        [f"--data.root={tiny_dataset}"]
        if not any(a.startswith("--data.root") for a in args)
        else []
    )
    p = run("fit", *base, *TINY, *args, "--trainer.fast_dev_run=true", cwd=tmp_path, check=False)
    assert p.returncode != 0
    assert message in p.stderr, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
