"""The real CLI in subprocesses on tiny settings: prepare, fit, test, predict, data, errors."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest
from helpers import REPO, TINY_MODEL, run_cli


def test_prepare_and_data_commands(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    p = run_cli(
        "prepare",
        "synthetic",
        str(out),
        "--cfg.num_sequences",
        "5",
        "--cfg.seed",
        "2",
        "--workers",
        "0",
        cwd=tmp_path,
    )
    assert "wrote" in p.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 2 and manifest["generator"]["num_recordings"] == 5
    assert "OK" in run_cli("data", "check", str(out), cwd=tmp_path).stdout
    stats = run_cli("data", "stats", str(out), cwd=tmp_path).stdout
    assert "vehicle" in stats and "pedestrian" in stats and "train" in stats
    again = run_cli(
        "prepare", "synthetic", str(out), "--cfg.num_sequences", "5", cwd=tmp_path, check=False
    )
    assert (
        again.returncode == 2
        and "already exists" in again.stderr
        and "Traceback" not in again.stderr
    )


def test_fit_then_test_then_predict(tiny_dataset: Path, tmp_path: Path) -> None:
    rd = tmp_path / "run"
    run_cli(
        "fit",
        f"--data.root={tiny_dataset}",
        *TINY_MODEL,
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
    assert task.net.num_hidden == [4] and task.heads[0].channels == ["occupancy"]
    test_dir = tmp_path / "test"
    p = run_cli(
        "test",
        f"--data.root={tiny_dataset}",
        *TINY_MODEL[3:],
        "--trainer.logger=false",
        f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
        f"--run_dir={test_dir}",
        cwd=tmp_path,
    )
    assert "persistence" in p.stdout and "T = 15" in p.stdout, p.stdout
    assert (test_dir / "tables" / "metrics.csv").is_file()
    assert (test_dir / "tables" / "metrics.md").is_file()
    run_cli(
        "predict",
        f"--data.root={tiny_dataset}",
        *TINY_MODEL,
        "--trainer.logger=false",
        f"--ckpt_path={rd / 'checkpoints' / 'last.ckpt'}",
        f"--run_dir={tmp_path / 'pred'}",
        cwd=tmp_path,
    )


def test_print_config_and_links(tmp_path: Path) -> None:
    p = run_cli(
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
            ["--model.backbone=bogus"],
            "Expected a dot import path string: bogus",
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
    p = run_cli(
        "fit", *base, *TINY_MODEL, *args, "--trainer.fast_dev_run=true", cwd=tmp_path, check=False
    )
    assert p.returncode != 0
    assert message in p.stderr, p.stderr[-3000:]
    assert "Traceback" not in p.stderr


# --- help, config names, head presets ---------------------------------------------------------------


def test_help_lists_every_subcommand_once(tmp_path: Path) -> None:
    from ogm_lightning.cli import COMMANDS, LIGHTNING_COMMANDS

    text = run_cli("--help", cwd=tmp_path).stdout
    lines = text.splitlines()
    assert lines[0].startswith("usage: python -m ogm_lightning ")
    names = [*LIGHTNING_COMMANDS, *COMMANDS]
    assert {"fit", "validate", "test", "predict", "prepare", "data", "report"} <= set(names)
    for name in names:
        hits = [line for line in lines if line.split()[:1] == [name]]
        assert len(hits) == 1 and len(hits[0].split()) > 1, (name, text)  # one line, with help
    fit = run_cli("fit", "--help", cwd=tmp_path).stdout
    assert fit.startswith("usage: python -m ogm_lightning [options] fit") and "--model.heads" in fit
    assert run_cli(cwd=tmp_path, check=False).returncode == 2  # no subcommand: the overview, exit 2


def test_config_names_resolve_relative_to_the_shipped_configs(tmp_path: Path, monkeypatch) -> None:
    import yaml

    from ogm_lightning.cli.config_files import prepare_args
    from ogm_lightning.errors import ConfigError
    from ogm_lightning.resources import resolve_config, shipped_configs_dir
    from ogm_lightning.training.head_config import HeadConfig, Heads

    monkeypatch.chdir(tmp_path)  # names do not depend on the working directory
    root = shipped_configs_dir()
    assert root == REPO / "configs"  # a source checkout finds its own folder
    # l1.yaml exists in three folders: the name's folder decides
    for name in ("loss/l1", "heads/occupancy", "experiment/toy_study/l1"):
        assert resolve_config(name) == root / f"{name}.yaml"
    assert resolve_config("configs/loss/l1.yaml") == root / "loss" / "l1.yaml"
    with pytest.raises(ConfigError, match="'l1' not found"):
        resolve_config("l1")
    args = prepare_args(["fit", "--config", "experiment/study_gpu", "-c=trainer/csv"])
    assert args == [
        "fit",
        f"--config={root / 'experiment' / 'study_gpu.yaml'}",
        f"-c={root / 'trainer' / 'csv.yaml'}",
    ]
    # only --config values are rewritten; --model.heads reaches jsonargparse as given
    assert prepare_args(["--model.heads", "separate"]) == ["--model.heads", "separate"]
    # head presets: the list of configs/heads/<name>.yaml, read here independently
    separate = yaml.safe_load((root / "heads" / "separate.yaml").read_text())["model"]["heads"]
    assert Heads("separate") == Heads([HeadConfig(**h) for h in separate])
    assert Heads({"preset": "separate"}).to_config() == Heads(separate).to_config()
    ssim = yaml.safe_load((root / "loss" / "ssim.yaml").read_text())
    assert ssim == {"name": "ssim", "window_size": 9, "padding": "zeros", "form": "torchgeometry"}
    got = Heads({"preset": "occupancy", "loss": "loss/ssim", "weight": 2.0})
    assert got.to_config() == [
        {
            **HeadConfig().__dict__,
            "name": "occupancy",
            "channels": ["occupancy"],
            "activation": "identity",
            "loss": ssim,
            "weight": 2.0,
        }
    ]
    with pytest.raises(ConfigError, match="not found"):
        Heads("no_such_preset")
    with pytest.raises(ConfigError, match=r"model.heads\[0\]: unknown head fields \['colour'\]"):
        Heads([{"name": "occupancy", "colour": "red"}])
    with pytest.raises(ConfigError, match="needs a preset key"):
        Heads({"name": "occupancy"})


# --- a newcomer's first run ---------------------------------------------------------------------------


def test_default_fit_prints_no_avoidable_warning(tiny_dataset: Path, tmp_path: Path) -> None:
    """The default config (W&B offline logger, every callback) on a tiny set: no warning of the
    project's own, none from W&B, none of the Lightning warnings a config avoids, and no library
    deprecation (torch's ``LeafSpec`` one, raised inside Lightning) -- no warning line at all."""
    proc = run_cli(
        "fit",
        f"--data.root={tiny_dataset}",
        *TINY_MODEL,
        "--trainer.max_epochs=1",
        "--trainer.log_every_n_steps=1",  # 3 train batches: the tiny set's own setting
        f"--run_dir={tmp_path / 'run'}",
        cwd=tmp_path,
        check=False,
        timeout=600,
        env={
            "WANDB_MODE": "offline",
            "PYTHONWARNINGS": "default::UserWarning",
            "WANDB_SILENT": None,
        },
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert (tmp_path / "run" / "wandb").is_dir()  # W&B did run (offline)
    own = [str(REPO / "ogm_lightning"), str(REPO / "callbacks")]
    bad = [
        line
        for line in out.splitlines()
        if ("wandb: WARNING" in line)
        or (any(line.startswith(p) for p in own) and "Warning" in line)
        or any(s in line for s in ("log_every_n_steps", "does not have many workers"))
        # a warning printed by Python (`file.py:12: Category: text`) or Lightning (`file.py:12: text`)
        or re.match(r"\S+\.py:\d+: ", line)
    ]
    assert not bad, "\n".join(bad)


def test_library_deprecation_warnings_are_hidden_and_the_projects_are_not(monkeypatch) -> None:
    import warnings

    from ogm_lightning.cli import quiet_library_deprecations

    def shown(module: str, category: type[Warning] = FutureWarning) -> bool:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            quiet_library_deprecations()
            warnings.warn_explicit("old", category, "f.py", 1, module=module)
        return bool(seen)

    monkeypatch.setattr(sys, "warnoptions", ["default::UserWarning"])
    assert not shown("lightning.pytorch.utilities._pytree")
    assert not shown("torch.nn", DeprecationWarning)
    assert shown("ogm_lightning.training.task")  # the project's own call: the project must act
    assert shown("my_callbacks")  # a user's module: the user can act
    assert shown("torchvision")  # only whole package names match
    assert shown("lightning.pytorch", UserWarning)  # deprecations only
    monkeypatch.setattr(sys, "warnoptions", ["error::FutureWarning"])  # asked for: not filtered
    assert shown("lightning.pytorch.utilities._pytree")


# --- prepare points | ogm | arrays, report -----------------------------------------------------------


def test_prepare_arrays_through_the_cli(tmp_path: Path) -> None:
    import numpy as np

    from ogm_lightning.channels import STORAGE_SCALE
    from ogm_lightning.data.format import load_manifest, open_split

    rng = np.random.default_rng(0)
    occ = rng.integers(0, 256, (4, 5, 1, 8, 8)).astype(np.uint8)  # (N, T, C, H, W)
    np.savez(tmp_path / "a.npz", train=occ[:3], test=occ[3:])
    out = tmp_path / "ds"
    p = run_cli(
        "prepare", "arrays", str(tmp_path / "a.npz"), str(out), "--channels",
        "[occupancy]", "--scale", "255", "--cell_size", "0.5", cwd=tmp_path,
    )  # fmt: skip
    assert f"wrote {out}" in p.stdout
    m = load_manifest(out)
    assert m.channels == ("occupancy",) and set(m.splits) == {"train", "test"}
    np.testing.assert_array_equal(
        open_split(m, "train"), np.rint(occ[:3] / 255 * STORAGE_SCALE).astype(np.uint8)
    )
    assert m.cell_size == 0.5
    bad = run_cli("prepare", "arrays", str(tmp_path / "a.npz"), str(tmp_path / "x"),
              "--channels", "[bogus]", cwd=tmp_path, check=False)  # fmt: skip
    assert bad.returncode == 2 and "bogus" in bad.stderr and "Traceback" not in bad.stderr


def test_prepare_ogm_through_the_cli(tmp_path: Path) -> None:
    import numpy as np

    from ogm_lightning.channels import STORAGE_SCALE
    from ogm_lightning.data.format import load_manifest, open_split

    rng = np.random.default_rng(1)
    masses = rng.dirichlet(np.ones(3), size=(6, 8, 8))[..., :2]  # (T, H, W, [m_free, m_occ])
    np.savez(tmp_path / "g_train.npz", X=masses, sources=np.array(["r"] * 6))
    out = tmp_path / "ds"
    run_cli(
        "prepare", "ogm", str(tmp_path / "g_train.npz"), str(out), "--layout",
        "free_occ", "--window_lengths.train", "3", cwd=tmp_path,
    )  # fmt: skip
    m = load_manifest(out)
    assert m.grid_shape == (8, 8) and m.splits["train"].num_sequences == 2
    assert m.splits["train"].sequence_length == 3
    # pignistic occupancy of the evidential masses: m_occ + unknown / 2 (layout free_occ: m_occ last)
    m_free, m_occ = masses[..., 0], masses[..., 1]
    want = np.rint((m_occ + 0.5 * (1 - m_occ - m_free)) * STORAGE_SCALE).astype(np.uint8)
    got = open_split(m, "train")[:, :, 0].reshape(6, 8, 8)
    np.testing.assert_array_equal(got, want)


def test_prepare_points_through_the_cli(tmp_path: Path) -> None:
    import numpy as np

    from ogm_lightning.data.format import load_manifest
    from ogm_lightning.data.validate import validate_dataset

    src = tmp_path / "rec"
    src.mkdir()
    angles = np.linspace(-np.pi, np.pi, 90, endpoint=False)
    for r, frames in (("a", 6), ("b", 4), ("c", 4)):
        ring = np.stack([6 * np.cos(angles), 6 * np.sin(angles)], axis=1)  # a wall 6 m around
        points = np.concatenate([ring] * frames)
        index = np.repeat(np.arange(frames), len(ring))
        poses = np.zeros((frames, 3))
        np.savez(src / f"{r}.npz", points=points, frame_index=index, poses=poses)
    out = tmp_path / "ds"
    run_cli(
        "prepare", "points", str(src), str(out), "--fusion.grid_size", "32", "--fusion.max_range",
        "10", "--window_lengths", "{train: 2, val: 2, test: 2, test_long: 4}", "--fractions",
        "{train: 0.34, val: 0.33, test: 0.33}", "--workers", "2",
        cwd=tmp_path,
    )  # fmt: skip
    m = validate_dataset(out)
    assert load_manifest(out).grid_shape == (32, 32) and not m.semantic_available
    lengths = {k: v.sequence_length for k, v in m.splits.items()}
    assert {k: n for k, n in lengths.items() if k != "test_long"} == dict.fromkeys(
        set(lengths) - {"test_long"}, 2
    )
    assert lengths.get("test_long", 4) == 4


def test_report_joins_runs_through_the_cli(tmp_path: Path) -> None:
    import csv

    import torch

    from ogm_lightning.report import MetricTable, write_table

    means = {"l1": 2.630, "ssim": 2.091}  # image similarity at T = 15 (study, Table 4.2)
    for run_name, mean in means.items():
        results = {
            "horizons": {
                (15, "occupancy", "is"): {
                    k: torch.tensor(v, dtype=torch.float64)
                    for k, v in {"mean": mean, "std": 1.0, "value": mean, "n": 10.0}.items()
                }
            },
            "steps": {},
        }
        write_table(MetricTable.from_results(results), tmp_path / run_name / "tables")
    p = run_cli(
        "report", str(tmp_path / "l1"), str(tmp_path / "ssim"), "--baseline", "l1", "--out_dir",
        str(tmp_path / "cmp"), cwd=tmp_path,
    )  # fmt: skip
    change = 100 * (means["ssim"] - means["l1"]) / means["l1"]
    assert f"{change:.1f} %".replace("-", "−") in p.stdout, p.stdout
    rows = list(csv.DictReader((tmp_path / "cmp" / "comparison.csv").open()))
    assert [r["run"] for r in rows] == ["l1", "ssim"]
    assert float(rows[1]["is_change_pct"]) == pytest.approx(change, abs=1e-3)
    missing = run_cli("report", str(tmp_path / "nope"), cwd=tmp_path, check=False)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr


# --- startup: what each command imports ---------------------------------------------------------

_IMPORTS = """
import json, sys
from ogm_lightning.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as e:
    rc = e.code
heavy = ("torch", "lightning", "pytorch_lightning", "torchmetrics", "scipy.signal")
print(json.dumps({"rc": rc, "loaded": [m for m in heavy if m in sys.modules]}), file=sys.stderr)
"""


def _loaded(tmp_path: Path, *argv: str) -> list[str]:
    import subprocess

    p = subprocess.run(
        [sys.executable, "-c", _IMPORTS, *argv], cwd=tmp_path, capture_output=True, text=True
    )
    report = json.loads(p.stderr.strip().splitlines()[-1])
    assert report["rc"] == 0, (argv, p.stderr[-2000:])
    return report["loaded"]


def test_help_and_data_commands_start_without_the_training_stack(tmp_path: Path) -> None:
    """``--help``, ``prepare``, ``data`` and ``render`` import no torch, Lightning, torchmetrics or
    scipy.signal (read from ``sys.modules`` of a fresh interpreter)."""
    import numpy as np

    for argv in (["--help"], ["prepare", "--help"], ["prepare", "points", "--help"],
                 ["prepare", "nuscenes", "--help"], ["data", "--help"]):  # fmt: skip
        assert _loaded(tmp_path, *argv) == [], argv
    np.savez(tmp_path / "a.npz", train=np.zeros((2, 4, 1, 8, 8), np.float32))
    ds = str(tmp_path / "ds")
    commands = (
        ["prepare", "arrays", str(tmp_path / "a.npz"), ds, "--channels", "[occupancy]"],
        ["data", "check", ds],
        ["data", "stats", ds],
        ["render", ds, "--sequences", "[0]"],
    )
    for argv in commands:  # none of them needs torch either
        assert _loaded(tmp_path, *argv) == [], argv


def test_prepare_synthetic_print_config_replays_the_data_set(tmp_path: Path) -> None:
    import numpy as np

    from ogm_lightning.data.format import load_manifest, open_split

    tiny = ["--cfg.num_sequences", "4", "--cfg.train", "2", "--cfg.val", "1", "--cfg.test", "1",
            "--cfg.test_long", "1", "--cfg.grid_size", "32", "--cfg.seed", "7", "--workers", "0",
            "--progress", "false"]  # fmt: skip
    config = run_cli("prepare", "synthetic", "a", *tiny, "--print_config", cwd=tmp_path).stdout
    assert "seed: 7" in config and "out_dir: a" in config
    (tmp_path / "a.yaml").write_text(config)
    run_cli("prepare", "synthetic", "--config", "a.yaml", cwd=tmp_path)
    run_cli("prepare", "synthetic", "--config", "a.yaml", "b", cwd=tmp_path)  # same, elsewhere
    a, b = load_manifest(tmp_path / "a"), load_manifest(tmp_path / "b")
    assert set(a.splits) == set(b.splits) == {"train", "val", "test", "test_long"}
    for split in a.splits:
        np.testing.assert_array_equal(open_split(a, split), open_split(b, split))
    other = run_cli("prepare", "synthetic", "--config", "a.yaml", "c", "--cfg.seed", "8",
                    cwd=tmp_path)  # fmt: skip
    assert "wrote" in other.stdout
    c = load_manifest(tmp_path / "c")
    assert not np.array_equal(open_split(a, "train"), open_split(c, "train"))
