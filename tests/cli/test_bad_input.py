"""Bad input, end to end: one table of cases over the real CLI (``ogm_lightning.cli.main``).

Each case: a non-zero exit, one message naming the file or option and what was expected, no
traceback, and the good files (data set, checkpoint, run directory, predictions) unchanged.
The commands run in-process (the same ``main`` that ``python -m ogm_lightning`` runs), so an
uncaught exception fails the test with its traceback instead of hiding in a subprocess.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY_MODEL

from ogm_lightning.cli import main

FIT = [*TINY_MODEL, "--trainer.logger=false", "--trainer.callbacks=[]"]


def _seqs(rng: np.random.Generator, n: int, t: int, size: int = 32) -> np.ndarray:
    return (rng.random((n, t, 1, size, size)) > 0.7).astype(np.float32)


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A good data set, a good checkpoint and a good predictions directory."""
    root = tmp_path_factory.mktemp("bad_input")
    rng = np.random.default_rng(0)
    arrays = {"train": _seqs(rng, 4, 10), "val": _seqs(rng, 2, 10), "test": _seqs(rng, 3, 20),
              "test_long": _seqs(rng, 3, 20)}  # fmt: skip
    np.savez(root / "a.npz", **arrays)
    ds = root / "ds"
    assert main(["prepare", "arrays", str(root / "a.npz"), str(ds),
                 "--channels", "[occupancy]"]) == 0  # fmt: skip
    run = root / "run"
    assert main(["fit", f"--data.root={ds}", *FIT, "--trainer.max_epochs=1",
                 f"--run_dir={run}"]) == 0  # fmt: skip
    ckpt = run / "checkpoints" / "last.ckpt"
    assert main(["predict", f"--data.root={ds}", *FIT, f"--ckpt_path={ckpt}",
                 f"--run_dir={root / 'pred'}"]) == 0  # fmt: skip
    return {"root": root, "ds": ds, "ckpt": ckpt, "run": run, "pred": root / "pred" / "predictions"}


def _digest(paths: list[Path]) -> dict[str, str]:
    out = {}
    for top in paths:
        for p in sorted([top] if top.is_file() else top.rglob("*")):
            if p.is_file():
                out[str(p)] = hashlib.sha1(p.read_bytes()).hexdigest()
    return out


# --------------------------------------------------------------------------- broken inputs
def _copy_ds(g, tmp):
    return Path(shutil.copytree(g["ds"], tmp / "ds"))


def _edit(root: Path, **changes) -> Path:
    raw = json.loads((root / "manifest.json").read_text())
    raw.update(changes)
    (root / "manifest.json").write_text(json.dumps(raw))
    return root


def _poke(root: Path, name: str, index: tuple, value) -> Path:
    arr = np.load(root / name, mmap_mode="r+")
    arr[index] = value
    arr.flush()
    return root


def _ds(corrupt):
    """A copy of the good data set, broken by ``corrupt(root)``."""

    def make(g, tmp):
        root = _copy_ds(g, tmp)
        corrupt(root)
        return root

    return make


def _pred(corrupt):
    def make(g, tmp):
        root = Path(shutil.copytree(g["pred"], tmp / "pred"))
        corrupt(root)
        return root

    return make


def _npz(**arrays):
    def make(g, tmp):
        np.savez(tmp / "x.npz", **arrays)
        return tmp / "x.npz"

    return make


def _ckpt(make_file):
    def make(g, tmp):
        path = tmp / "x.ckpt"
        make_file(g, path)
        return path

    return make


def _truncated(g, path):
    path.write_bytes(g["ckpt"].read_bytes()[:20000])


def _state_dict_only(g, path):
    torch.save(torch.load(g["ckpt"], weights_only=True)["state_dict"], path)


def _other_shapes(g, path):
    ck = torch.load(g["ckpt"], weights_only=True)
    k = next(iter(ck["state_dict"]))
    ck["state_dict"][k] = torch.zeros(3, 3)
    torch.save(ck, path)


def _ds_data_check(corrupt, message):
    return (["data", "check", "{x}"], _ds(corrupt), message)


def _pred_check(corrupt, message):
    return (["data", "check", "{x}"], _pred(corrupt), message)


def _fit(*args, message, make=None):
    return (["fit", "--data.root={ds}", *FIT, "--trainer.fast_dev_run=true", *args], make, message)


def _test_ckpt(make, message, *extra):
    return (["test", "--data.root={ds}", *FIT, "--ckpt_path={x}", *extra], make, message)


def _prepare(make, message, *extra):
    return (["prepare", "arrays", "{x}", "{tmp}/new", *extra], make, message)


RNG = np.random.default_rng(1)
HEADS_BOGUS_LOSS = "[{name: occupancy, channels: [occupancy], loss: bogus}]"
CASES = {
    # ---- each broken data set the validator knows (data check, and fit on a broken set)
    "ds-no-manifest": _ds_data_check(
        lambda r: (r / "manifest.json").unlink(), "manifest.json: missing"
    ),
    "ds-bad-json": _ds_data_check(
        lambda r: (r / "manifest.json").write_text("{no"), "not valid JSON"
    ),
    "ds-format-version": _ds_data_check(lambda r: _edit(r, format_version=99), "format_version 99"),
    "ds-unknown-channel": _ds_data_check(lambda r: _edit(r, channels=["bogus"]), "unknown names"),
    "ds-missing-split-file": _ds_data_check(lambda r: (r / "val.npy").unlink(), "val.npy: missing"),
    "ds-grid-shape": _ds_data_check(lambda r: _edit(r, grid_shape=[64, 64]), "disagrees"),
    "ds-truncated": _ds_data_check(
        lambda r: (r / "train.npy").write_bytes((r / "train.npy").read_bytes()[:3000]), "truncated"
    ),
    "ds-value-out-of-range": _ds_data_check(
        lambda r: _poke(r, "val.npy", (1, 3, 0, 5, 6), 255),
        "outside [0, 1] at sequence 1, frame 3, channel 'occupancy', cell (5, 6)",
    ),
    "fit-ds-truncated": _fit(
        message="train.npy",
        make=_ds(lambda r: (r / "train.npy").write_bytes((r / "train.npy").read_bytes()[:3000])),
    ),
    "fit-ds-no-manifest": _fit(
        message="manifest.json", make=_ds(lambda r: (r / "manifest.json").unlink())
    ),
    # ---- broken predictions directories
    "pred-incomplete": _pred_check(lambda r: _edit(r, complete=False), "complete"),
    "pred-missing-array": _pred_check(lambda r: (r / "preds.npy").unlink(), "preds.npy"),
    "pred-value-out-of-range": _pred_check(
        lambda r: _poke(r, "preds.npy", (1, 2, 0, 3, 3), 2.0), "preds"
    ),
    # ---- broken configs: unknown names, wrong types, impossible shapes, missing channels
    "cfg-unknown-loss": _fit("--model.heads", HEADS_BOGUS_LOSS, message="unknown loss 'bogus'"),
    "cfg-unknown-channel": _fit(
        "--model.heads", "[{name: x, channels: [bogus], loss: l1}]", message="bogus"
    ),
    "cfg-unknown-backbone": _fit("--model.backbone.class_path=bogus", message="bogus"),
    "cfg-unknown-option": _fit("--model.bogus=1", message="model.bogus"),
    "cfg-missing-config-file": _fit("--config=nope/none.yaml", message="none.yaml"),
    "cfg-wrong-type-lr": _fit("--model.lr=fast", message="model.lr"),
    "cfg-wrong-type-batch": _fit("--data.batch_size=two", message="data.batch_size"),
    "cfg-negative-lr": _fit("--model.lr=-1", message="model.lr must be > 0"),
    "cfg-on-nonfinite": _fit("--model.on_nonfinite=ignore", message="model.on_nonfinite"),
    "cfg-ssim-window-too-large": _fit(
        "--model.heads",
        "[{name: occupancy, channels: [occupancy], loss: {ssim: {window_size: 65}}}]",
        message="window_size 65 is larger than the 32x32 grid",
    ),
    "cfg-patch-does-not-divide": _fit("--model.backbone.patch_size=5", message="patch_size"),
    "cfg-head-channel-not-in-data": _fit(
        "--model.heads",
        "[{name: occupancy, channels: [occupancy]}, {name: vehicle, channels: [vehicle]}]",
        message="vehicle",
    ),
    # ---- checkpoints: missing, corrupt, truncated, empty, a directory, another model
    "ckpt-missing": _test_ckpt(lambda g, tmp: tmp / "none.ckpt", "checkpoint file does not exist"),
    "ckpt-random-bytes": _test_ckpt(
        _ckpt(lambda g, p: p.write_bytes(RNG.bytes(4096))), "is not a checkpoint"
    ),
    "ckpt-text": _test_ckpt(_ckpt(lambda g, p: p.write_text("hello")), "is not a checkpoint"),
    "ckpt-empty": _test_ckpt(_ckpt(lambda g, p: p.write_bytes(b"")), "x.ckpt"),
    "ckpt-truncated": _test_ckpt(_ckpt(_truncated), "truncated or corrupt"),
    "ckpt-directory": _test_ckpt(lambda g, tmp: tmp, "is a directory"),
    "ckpt-bare-state-dict": _test_ckpt(_ckpt(_state_dict_only), "bare state_dict"),
    "ckpt-wrong-shapes": _test_ckpt(_ckpt(_other_shapes), "has shape [3, 3]"),
    "ckpt-model-flag-overridden": _test_ckpt(
        lambda g, tmp: g["ckpt"],
        "the checkpoint's value wins",
        "--model.backbone.num_hidden",
        "[8, 8, 8]",
    ),
    # ---- importer inputs of the wrong shape, dtype or layout
    "import-missing-file": _prepare(
        lambda g, tmp: tmp / "none.npz", "none.npz", "--channels", "[occupancy]"
    ),
    "import-4d": _prepare(
        _npz(train=np.zeros((2, 10, 8, 8), np.float32)),
        "(N, T, C, H, W)",
        "--channels",
        "[occupancy]",
    ),  # fmt: skip
    "import-channels-last": _prepare(
        _npz(train=np.zeros((2, 10, 8, 8, 1), np.float32)), "channels", "--channels", "[occupancy]"
    ),
    "import-complex-dtype": _prepare(
        _npz(train=np.zeros((2, 10, 1, 8, 8), np.complex64)),
        "complex64",
        "--channels",
        "[occupancy]",
    ),
    "import-values-above-one": _prepare(
        _npz(train=np.full((2, 10, 1, 8, 8), 3.0, np.float32)),
        "[0, 1]",
        "--channels",
        "[occupancy]",
    ),
    "import-unknown-channel": _prepare(
        _npz(train=np.zeros((2, 10, 1, 8, 8), np.float32)), "bogus", "--channels", "[bogus]"
    ),
    "import-over-existing": (
        ["prepare", "arrays", "{x}", "{ds}", "--channels", "[occupancy]"],
        _npz(train=np.zeros((2, 10, 1, 8, 8), np.float32)),
        "exists",
    ),
}


def test_there_are_at_least_25_cases():
    assert len(CASES) >= 25


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input(name: str, good, tmp_path: Path, capsys) -> None:
    argv, make, message = CASES[name]
    x = make(good, tmp_path) if make is not None else None
    ds = x if name.startswith("fit-ds") else good["ds"]
    fill = {"x": str(x), "ds": str(ds), "tmp": str(tmp_path)}
    argv = [a.format(**fill) if "{" in a and "[" not in a else a for a in argv]
    if argv[0] in ("fit", "test", "predict"):
        argv.append(f"--run_dir={tmp_path / 'out'}")
    protected = [good["ds"], good["ckpt"], good["run"], good["pred"]]
    before = _digest(protected)
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as e:  # argument errors (jsonargparse / argparse) exit this way
        rc = e.code
    err = capsys.readouterr().err
    assert rc not in (0, None), err[-2000:]
    assert "Traceback" not in err, err[-4000:]
    assert message in err, err[-2000:]
    if argv[0] != "data":
        # one message (argument parsers add their usage line before it)
        assert sum(line.startswith("error:") for line in err.splitlines()) == 1, err[-2000:]
    assert _digest(protected) == before
    assert not (tmp_path / "out" / "checkpoints").exists()
