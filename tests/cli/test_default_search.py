"""configs/ablation/default-search.yaml (docs/results/default_search.md): its runs, and the settings
they resolve to."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import REPO, printed_config

from ogm_lightning.cli.ablation_file import load_ablation

FILE = REPO / "configs" / "ablation" / "default-search.yaml"
RUNS = ["base", "lr1e-2", "lr3e-3", "lr1e-2_ssim_l1", "lr1e-2_ssim", "lr1e-2_balanced"]


def test_default_search_lists_its_runs() -> None:
    abl = load_ablation(FILE)
    assert [r.name for r in abl.runs] == RUNS
    assert abl.baseline == "base"
    assert abl.out == Path("runs") / "ablation" / "default-search"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "lr", "loss"),
    [("base", 1e-3, "l1"), ("lr1e-2_ssim_l1", 1e-2, None), ("lr1e-2_balanced", 1e-2, "l1")],
)
def test_default_search_runs_resolve(
    name: str, lr: float, loss: str | None, tmp_path: Path
) -> None:
    """128 steps with the schedule scaled to 90 steps; the run's own lr and loss on top."""
    abl = load_ablation(FILE, out=tmp_path)
    run = next(r for r in abl.runs if r.name == name)
    cfg = printed_config(abl.fit_command(run)[3:])
    assert cfg["trainer"]["max_epochs"] == 8 and cfg["trainer"]["limit_train_batches"] == 16
    assert cfg["model"]["sampling"]["decay_steps"] == 90
    assert cfg["model"]["lr"] == lr
    head = cfg["model"]["heads"][0]
    if loss is not None:
        assert head["loss"] == loss or head["loss"].get("name") == loss
    else:
        assert set(head["loss"]) == {"ssim", "l1"}
    if name == "lr1e-2_balanced":
        assert head["class_balance"] == 0.9999999
