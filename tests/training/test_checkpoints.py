"""check_checkpoint: every way a --ckpt_path can be wrong gives one ConfigError naming the path."""

from __future__ import annotations

import os
from pathlib import Path

import lightning as L
import pytest
import torch
from helpers import TINY_MODEL, run_cli

from ogm_lightning.errors import ConfigError
from ogm_lightning.training.checkpoints import (
    check_checkpoint,
    check_ckpt_path,
    is_special_ckpt_path,
)
from ogm_lightning.training.task import OGMTask


@pytest.fixture(scope="module")
def cli_ckpt(tiny_dataset, tmp_path_factory) -> Path:
    """A checkpoint written by the real CLI (one training step)."""
    tmp = tmp_path_factory.mktemp("ckpt")
    run_cli(
        "fit",
        f"--data.root={tiny_dataset}",
        *TINY_MODEL,
        "--trainer.max_epochs=1",
        "--trainer.limit_train_batches=1",
        "--trainer.limit_val_batches=1",
        "--trainer.logger=false",
        f"--run_dir={tmp / 'run'}",
        cwd=tmp,
    )
    return tmp / "run" / "checkpoints" / "last.ckpt"


def test_a_cli_checkpoint_passes_with_a_weights_only_load(cli_ckpt):
    info = check_checkpoint(cli_ckpt)
    assert info["path"] == str(cli_ckpt) and info["global_step"] == 1
    assert info["hyper_parameters"]["backbone"]["init_args"]["num_hidden"] == [4]
    assert info["num_tensors"] == len(OGMTask(**_plain(info["hyper_parameters"])).state_dict())
    # the same file through the --ckpt_path helper; Lightning's own names are left to Lightning
    assert check_ckpt_path(str(cli_ckpt))["global_step"] == 1
    for name in ("last", "best", "hpc", "registry", "registry:my-model:v2", None):
        assert check_ckpt_path(name) is None
    assert is_special_ckpt_path("last") and not is_special_ckpt_path("last.ckpt")


def _plain(hparams):
    return {k: v for k, v in hparams.items() if not k.startswith("_")}


def _fails(path, *fragments):
    with pytest.raises(ConfigError) as err:
        check_checkpoint(path)
    msg = str(err.value)
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, msg
    assert "Traceback" not in msg
    return msg


def test_missing_file_and_directory(tmp_path):
    _fails(tmp_path / "nope" / "x.ckpt", "does not exist", "expected a .ckpt file")
    _fails(tmp_path, "is a directory", "expected a checkpoint file")


def test_random_bytes_text_and_empty(tmp_path):
    rnd = tmp_path / "random.ckpt"
    rnd.write_bytes(os.urandom(4096))
    _fails(rnd, "not a checkpoint", "expected a Lightning checkpoint")
    txt = tmp_path / "notes.ckpt"
    txt.write_text("epoch=3 val_loss=0.1\n")
    _fails(txt, "not a checkpoint", "expected a Lightning checkpoint")
    empty = tmp_path / "empty.ckpt"
    empty.write_bytes(b"")
    _fails(empty, "expected a Lightning checkpoint")


@pytest.mark.parametrize("keep", [0.5, 0.98])
def test_truncated(cli_ckpt, tmp_path, keep):
    data = cli_ckpt.read_bytes()
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(data[: int(len(data) * keep)])
    _fails(cut, "truncated or corrupt", "expected a Lightning checkpoint")


def test_bare_state_dict_and_other_objects(tmp_path):
    sd = tmp_path / "weights.pt"
    torch.save(torch.nn.Linear(2, 2).state_dict(), sd)
    _fails(sd, "missing ['state_dict', 'hyper_parameters']", "bare state_dict")
    lst = tmp_path / "list.pt"
    torch.save([torch.zeros(2)], lst)
    _fails(lst, "holds a list, not a Lightning checkpoint")


class _Other(L.LightningModule):
    def __init__(self, width: int = 3):
        super().__init__()
        self.save_hyperparameters()
        self.layer = torch.nn.Linear(width, 1)


def test_checkpoint_of_another_model(tmp_path, cli_ckpt):
    other = tmp_path / "other.ckpt"
    torch.save(
        {"state_dict": _Other().state_dict(), "hyper_parameters": {"width": 3}, "epoch": 0}, other
    )
    _fails(other, "hyper_parameters do not fit OGMTask", "expected a checkpoint of OGMTask")
    # OGMTask's hyper-parameters but another network's tensors
    ckpt = torch.load(cli_ckpt, map_location="cpu", weights_only=True)
    ckpt["state_dict"] = _Other().state_dict()
    mixed = tmp_path / "mixed.ckpt"
    torch.save(ckpt, mixed)
    _fails(mixed, "state_dict lacks", "unexpected ones")
    # right keys, wrong shapes: a checkpoint of another width than its hyper-parameters say
    ckpt = torch.load(cli_ckpt, map_location="cpu", weights_only=True)
    ckpt["hyper_parameters"]["backbone"]["init_args"]["num_hidden"] = [8]
    wide = tmp_path / "wide.ckpt"
    torch.save(ckpt, wide)
    _fails(wide, "has shape", "needs")
    # and a checkpoint that is fine for its own class
    mine = tmp_path / "mine.ckpt"
    torch.save({"state_dict": _Other().state_dict(), "hyper_parameters": {"width": 3}}, mine)
    assert check_checkpoint(mine, model_class=_Other)["num_tensors"] == 2


class Payload:
    """A pickled object that would run code on a full unpickle."""

    def __reduce__(self):
        return (os.system, ("echo pwned > pwned.txt",))


def test_pickled_objects_are_refused_not_executed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"x": Payload()}}, evil)
    msg = _fails(evil, "weights-only load refuses", "if you trust its origin")
    assert "system" in msg  # the refused global is named
    assert not (tmp_path / "pwned.txt").exists()
