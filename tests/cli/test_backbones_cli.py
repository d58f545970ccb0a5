"""Every backbone through the real CLI (in-process, ``ogm_lightning.__main__.main``): its presets
resolve, ``fit --config backbone/NAME_tiny`` trains, fit → resume → test → predict works, an
option the class does not take is an error, and a network from a module outside the package
trains by its class_path."""

from __future__ import annotations

import contextlib
import io
import textwrap
from pathlib import Path

import pytest
import torch
import yaml
from helpers import run_cli as run_cli_process

from ogm_lightning.cli import main
from ogm_lightning.cli.lightning_cli import run_cli
from ogm_lightning.models import MODELS, HeadSpec, build_network
from ogm_lightning.models.factory import factory_from_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
LEARNED = sorted(MODELS)
PRESETS = ("", "_cpu", "_tiny")
COMMON = ["--data.batch_size=2", "--trainer.accelerator=cpu", "--trainer.enable_progress_bar=false"]


def _tiny(name: str) -> list[str]:
    return [f"--config=backbone/{name}_tiny", *COMMON, "--trainer.logger=false"]


def _resolved(*configs: str) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        run_cli(["fit", *(f"--config={c}" for c in configs), "--run_dir=r", "--print_config"])
    return yaml.safe_load(buf.getvalue())


@pytest.mark.parametrize("name", LEARNED)
def test_presets_resolve_and_build(name: str) -> None:
    for preset in (f"{name}{s}" for s in PRESETS):
        listed = yaml.safe_load((CONFIGS / "backbone" / f"{preset}.yaml").read_text())["model"]
        got = _resolved(f"backbone/{preset}")["model"]
        assert got["backbone"]["class_path"].rsplit(".", 1)[1] == MODELS[name].__name__
        for key, value in listed["backbone"]["init_args"].items():
            assert got["backbone"]["init_args"][key] == value, (preset, key)
        for key, value in listed.get("sampling", {}).items():
            assert got["sampling"][key] == value, (preset, key)
        if preset.endswith("_tiny"):
            net = build_network(
                factory_from_config(got["backbone"]), ["occupancy"], ["occupancy"], [HeadSpec(1)]
            )
            assert type(net) is MODELS[name]


def test_every_backbone_has_its_three_presets() -> None:
    files = {p.stem for p in (CONFIGS / "backbone").glob("*.yaml")}
    assert files == {f"{n}{s}" for n in LEARNED for s in PRESETS}


def test_an_option_the_class_does_not_take_fails_naming_the_class() -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit):
        run_cli(["fit", "--model.backbone.init_args.hid_s=16", "--run_dir=r", "--print_config"])
    assert "PredRNNpp" in err.getvalue() and "'hid_s' is not accepted" in err.getvalue()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        run_cli(["fit", "--model.backbone=SimVP", "--model.backbone.hid_s=16", "--run_dir=r",
                 "--print_config"])  # fmt: skip
    got = yaml.safe_load(buf.getvalue())["model"]["backbone"]
    assert got["class_path"].endswith("SimVP") and got["init_args"]["hid_s"] == 16


USER_MODULE = """
    import torch
    from torch import nn

    from ogm_lightning.models import RecurrentRollout


    class MyNet(RecurrentRollout):
        def __init__(self, in_channels, out_channels, heads=None, feedback=None, output=None,
                     context=5, width: int = 4, patch_size: int = 8):
            super().__init__(in_channels, out_channels, patch_size, heads, feedback)
            self.width = width
            self.conv = nn.Conv2d(in_channels * patch_size**2 + width, width, 3, padding=1)
            self.init_heads(width, output=output)

        def initial_state(self, batch, h, w, like):
            return like.new_zeros(batch, self.width, h, w)

        def step(self, x, state):
            h = torch.tanh(self.conv(torch.cat([x, state], dim=1)))
            return h, h
"""


def test_a_users_own_network_trains_from_outside_the_package(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    mod = tmp_path / "mine"
    mod.mkdir()
    (mod / "my_module.py").write_text(textwrap.dedent(USER_MODULE))
    rd = tmp_path / "run"
    args = ["fit", f"--data.root={tiny_dataset}", "--model.backbone.class_path=my_module.MyNet",
            "--model.backbone.init_args.width=3", *COMMON, "--trainer.logger=false",
            "--trainer.max_epochs=1", f"--run_dir={rd}"]  # fmt: skip
    run_cli_process(*args, cwd=tmp_path, env={"PYTHONPATH": str(mod)})
    ckpt = torch.load(rd / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["hyper_parameters"]["backbone"]["class_path"] == "my_module.MyNet"
    assert ckpt["hyper_parameters"]["backbone"]["init_args"]["width"] == 3
    assert any(k.startswith("net.conv.") for k in ckpt["state_dict"])


# one recurrent backbone with an auxiliary loss and one chunked in the fast suite, all with -m slow
FAST = ("predrnnv2", "tau")


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=() if n in FAST else (pytest.mark.slow,)) for n in LEARNED]
)
def test_fit_by_backbone_name(name: str, tiny_dataset: Path, tmp_path: Path) -> None:
    args = ["fit", f"--data.root={tiny_dataset}", *_tiny(name), "--trainer.fast_dev_run=true"]
    assert main([*args, f"--run_dir={tmp_path / 'run'}"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", LEARNED)
def test_fit_resume_test_predict(name: str, tiny_dataset: Path, tmp_path: Path) -> None:
    rd = tmp_path / "run"
    base = [f"--data.root={tiny_dataset}", *_tiny(name)]
    assert main(["fit", *base, "--trainer.max_epochs=1", f"--run_dir={rd}"]) == 0
    last = rd / "checkpoints" / "last.ckpt"
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 3
    # resume: the second epoch continues from the checkpoint's step
    assert main(["fit", *base, "--trainer.max_epochs=2", f"--ckpt_path={last}",
                 f"--run_dir={rd}"]) == 0  # fmt: skip
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == 6
    saved = ckpt["hyper_parameters"]["backbone"]["class_path"]
    assert saved.rsplit(".", 1)[1] == MODELS[name].__name__
    test_dir = tmp_path / "test"
    assert main(["test", *base, f"--ckpt_path={last}", f"--run_dir={test_dir}"]) == 0
    table = (test_dir / "tables" / "metrics.md").read_text()
    assert name in table and "persistence" in table
    pred = tmp_path / "pred"
    assert main(["predict", *base, f"--ckpt_path={last}", f"--run_dir={pred}"]) == 0
    assert any(pred.rglob("*.npy")), sorted(p.name for p in pred.rglob("*"))
