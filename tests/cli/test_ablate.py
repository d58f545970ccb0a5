"""The ablation runner: parsing (list, grid, errors), --print, and on two tiny runs the real CLI:
an interrupted run resumes from last.ckpt, finished runs are skipped, the table is joined."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml
from helpers import REPO, TINY_MODEL, printed_config, run_cli, run_command, study_rows

from ogm_lightning.cli.ablation_file import DONE_MARKER, FIT_MARKER, AblationError, load_ablation


def _write(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_list_and_grid_runs(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "abl.yaml",
        {
            "out": str(tmp_path / "out"),
            "baseline": "l1-small",
            "configs": ["configs/heads/occupancy.yaml"],
            "args": {"trainer.max_epochs": 2, "trainer.logger": False},
            "fit_args": ["--trainer.limit_train_batches=3"],
            "runs": [{"name": "single", "args": {"model.heads": [{"name": "o", "loss": "l1"}]}}],
            "grid": {
                "loss": {"l1": {"configs": ["configs/heads/separate.yaml"]}, "ssim": {}},
                "lr": {"small": {"args": {"model.lr": 1e-4}}, "big": {"args": {"model.lr": 0.01}}},
            },
        },
    )
    abl = load_ablation(f)
    assert [r.name for r in abl.runs] == ["single", "l1-small", "l1-big", "ssim-small", "ssim-big"]
    assert abl.baseline == "l1-small" and abl.out == tmp_path / "out"
    single = abl.runs[0]
    assert single.args == [
        "--trainer.max_epochs=2",
        "--trainer.logger=false",
        '--model.heads=[{"name": "o", "loss": "l1"}]',
    ]
    fit = abl.fit_command(abl.runs[1])
    assert fit[1:4] == ["-m", "ogm_lightning", "fit"]
    configs = [fit[i + 1] for i, a in enumerate(fit) if a == "--config"]
    assert [Path(c).name for c in configs] == ["occupancy.yaml", "separate.yaml"]
    assert "--model.lr=0.0001" in fit and "--trainer.limit_train_batches=3" in fit
    assert fit[-1] == f"--run_dir={tmp_path / 'out' / 'l1-small'}"
    test = abl.test_command(abl.runs[1])
    assert "--trainer.limit_train_batches=3" not in test
    assert test[-1] == f"--ckpt_path={tmp_path / 'out' / 'l1-small' / 'checkpoints' / 'last.ckpt'}"


def test_only_unknown_run(tmp_path: Path) -> None:
    from ogm_lightning.cli.ablate import print_commands

    abl = load_ablation(_write(tmp_path / "a.yaml", {"runs": [{"name": "a"}, {"name": "b"}]}))
    assert len(print_commands(abl, only=["b"])) == 1
    with pytest.raises(AblationError, match="unknown runs \\['c'\\]"):
        print_commands(abl, only=["c"])


@pytest.mark.parametrize(
    "doc, match",
    [
        ({"runs": [{"name": "a"}], "oops": 1}, "unknown keys \\['oops'\\]"),
        ({"runs": [{"name": "a", "configs": ["configs/nope.yaml"]}]}, "runs\\[0\\].configs\\[0\\]"),
        ({"runs": [{"name": "a"}, {"name": "a"}]}, "repeated: \\['a'\\]"),
        ({"runs": [{"name": "a"}], "baseline": "b"}, "baseline 'b' is not a run"),
        ({"runs": [{"name": "a/b"}]}, "run name 'a/b'"),
        ({"runs": [{"name": "a", "args": ["trainer.max_epochs=1"]}]}, "runs\\[0\\].args\\[0\\]"),
        ({}, "no runs"),
    ],
)
def test_bad_files(tmp_path: Path, doc: dict, match: str) -> None:
    with pytest.raises(AblationError, match=match):
        load_ablation(_write(tmp_path / "bad.yaml", doc))


def test_two_tiny_runs_resume_skip_and_table(tiny_dataset: Path, tmp_path: Path) -> None:
    import torch

    out = tmp_path / "out"
    f = _write(
        tmp_path / "tiny.yaml",
        {
            "out": str(out),
            "baseline": "l1",
            "args": [
                f"--data.root={tiny_dataset}",
                *TINY_MODEL,
                "--trainer.max_epochs=2",
                "--trainer.logger=false",
                "--trainer.callbacks=[]",
            ],
            "runs": [
                {"name": "l1"},
                {
                    "name": "l2",
                    "args": {
                        "model.heads": [
                            {"name": "occupancy", "channels": ["occupancy"], "loss": "l2"}
                        ]
                    },
                },
            ],
        },
    )
    # --print_only: one line per run, fit && test && marker
    lines = (
        run_cli("ablate", str(f), "--print_only", "true", cwd=tmp_path, timeout=600)
        .stdout.strip()
        .splitlines()
    )
    assert len(lines) == 2 and all(" fit " in ln and " test " in ln for ln in lines)
    assert f"--run_dir={out / 'l2'}" in lines[1] and DONE_MARKER in lines[1]
    only = (
        run_cli(
            "ablate", str(f), "--print_only", "true", "--only", "[l2]", cwd=tmp_path, timeout=600
        )
        .stdout.strip()
        .splitlines()
    )
    assert only == lines[1:]

    # interrupt "l2" after one of its two epochs: a fit of one epoch leaves last.ckpt only
    abl = load_ablation(f)
    l2 = abl.runs[1]
    run_command([*abl.fit_command(l2), "--trainer.max_epochs=1"], cwd=tmp_path, timeout=600)
    last = out / "l2" / "checkpoints" / "last.ckpt"
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 3
    assert abl.status(l2) == "interrupted"
    resumed = run_cli(
        "ablate", str(f), "--print_only", "true", cwd=tmp_path, timeout=600
    ).stdout.splitlines()[1]
    assert f"--ckpt_path={last}" in resumed.split(" && ")[0]

    p = run_cli("ablate", str(f), cwd=tmp_path, timeout=600)
    assert "[l2] resuming from last.ckpt" in p.stdout and "[l1] fit" in p.stdout
    # the resumed run went on to epoch 2 (6 steps), not from scratch (which would also give 6
    # steps but without the resume line above) -- and a fresh fit of l1 also has 6 steps
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 6
    for name in ("l1", "l2"):
        assert (out / name / DONE_MARKER).is_file() and (out / name / FIT_MARKER).is_file()
        assert (out / name / "tables" / "metrics.csv").is_file()
        # every run keeps its predictions and records how it was made
        assert (out / name / "predictions" / "manifest.json").is_file()
        record = json.loads((out / name / "provenance.json").read_text())
        assert set(record["commands"]) == {"fit", "test", "predict"}
        assert f"--run_dir={out / name}" in record["commands"]["test"]
        assert "commit" in record
        config = yaml.safe_load((out / name / record["resolved_config"]).read_text())
        assert config["data"]["root"] == str(tiny_dataset) and "model" in config
    # the resumed fit is recorded as it ran
    assert (
        f"--ckpt_path={last}"
        in json.loads((out / "l2" / "provenance.json").read_text())["commands"]["fit"]
    )
    assert "baseline" in p.stdout and "%" in p.stdout and "T = 15" in p.stdout
    assert f"--ckpt_path={last}" in p.stdout  # the resumed fit's command line
    with (out / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    runs = {r["run"] for r in rows}
    assert {"l1", "l2"} <= runs
    for r in rows:
        if r["run"] == "l1":
            assert r["mse_change_pct"] == ""
        if r["run"] == "l2":
            assert r["mse_change_pct"] != ""
            base = next(
                b
                for b in rows
                if b["run"] == "l1" and (b["horizon"], b["channel"]) == (r["horizon"], r["channel"])
            )
            want = (
                100
                * (float(r["mse_mean"]) - float(base["mse_mean"]))
                / abs(float(base["mse_mean"]))
            )
            assert float(r["mse_change_pct"]) == pytest.approx(want, rel=1e-6)

    # everything finished: a rerun skips both runs (no fit, no test) and prints the table again
    again = run_cli("ablate", str(f), cwd=tmp_path, timeout=600)
    assert again.stdout.count("skipped") == 2
    commands = [ln for ln in again.stdout.splitlines() if ln.startswith("+ ")]
    assert len(commands) == 1 and " report " in commands[0], commands
    assert "baseline" in again.stdout
    assert (
        run_cli("ablate", str(f), "--print_only", "true", cwd=tmp_path, timeout=600).stdout.strip()
        == ""
    )


SHIPPED = {
    "cpu-toy-loss-study": ["l1", "ssim", "sinkhorn", "sinkhorn_l1"],
    "cpu-semantic-study": ["occupancy", "semantic7", "separate", "separate_balanced"],
}
"""The study's rows of each shipped CPU study; the file adds ``warp_<row>`` runs."""
WARP_ROWS = {
    "cpu-toy-loss-study": ["l1", "ssim", "sinkhorn_l1"],
    "cpu-semantic-study": ["occupancy", "semantic7", "separate", "separate_balanced"],
}


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_ablations_load(name: str) -> None:
    abl = load_ablation(REPO / "configs" / "ablation" / f"{name}.yaml")
    names = SHIPPED[name] + [f"warp_{n}" for n in WARP_ROWS[name]]
    assert [r.name for r in abl.runs] == names and abl.baseline == abl.runs[0].name
    assert abl.out == Path("runs") / "ablation" / name


def test_backbone_study_loads() -> None:
    abl = load_ablation(REPO / "configs" / "ablation" / "cpu-backbone-loss-study.yaml")
    names = [
        f"{b}_{loss}"
        for b in ("predrnnpp", "convlstm", "simvp", "aaconvlstm")
        for loss in ("l1", "ssim")
    ]
    assert [r.name for r in abl.runs] == names and abl.baseline == "predrnnpp_l1"


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_ablations_print_config(name: str, tmp_path: Path) -> None:
    """Every run resolves, in its own directory, to the study row it names (its heads), CPU-sized
    by the ablation's arguments."""
    abl = load_ablation(REPO / "configs" / "ablation" / f"{name}.yaml", out=tmp_path)
    study = "toy_study" if "toy" in name else "head_ablation"
    rows = study_rows()
    for run in abl.runs:
        cfg = printed_config(abl.fit_command(run)[3:])
        assert cfg["run_dir"] == str(tmp_path / run.name)
        warp = run.name.startswith("warp_")
        assert cfg["model"]["output"] == ("warp" if warp else "direct")
        assert cfg["model"]["lr"] == (0.0003 if warp else 0.001)
        # the warp of configs/default.yaml (nearest resampling, closed loop throughout); the
        # direct rows decay teacher forcing from 1 to 0
        assert cfg["model"]["sampling"]["start"] == (0.0 if warp else 1.0)
        assert cfg["model"]["sampling"]["end"] == 0.0
        if warp:
            assert cfg["model"]["output_resample"] == "nearest"
        row = rows[f"{study}/{run.name.removeprefix('warp_')}"]
        assert cfg["data"]["synthetic"]["world"] == row["world"]
        assert [h["loss"] for h in cfg["model"]["heads"]] == [row["loss"]] * len(row["heads"])
        assert cfg["data"]["batch_size"] == 8 and cfg["trainer"]["max_epochs"] == 20
        assert (
            cfg["model"]["sampling"]["decay_steps"] == 240 and cfg["data"]["train_samples"] is None
        )
