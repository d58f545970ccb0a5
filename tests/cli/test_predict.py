"""``predict`` through the CLI: predictions streamed into ``<run_dir>/predictions``, any data set.

The slow test measures peak memory of ``test`` and ``predict`` on 100 and on 1000 long
sequences (peak RSS of the CLI process, ``VmHWM``; Linux only).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY_MODEL, run_command

from ogm_lightning.cli import main
from ogm_lightning.data.predictions import PREDS_MAX_ERROR, load_predictions, manifest_kind

ARGS = [*TINY_MODEL, "--trainer.logger=false", "--trainer.callbacks=[]"]


def _prepare(root: Path, n_long: int, size: int, seed: int = 0) -> Path:
    """A user's own data set from random arrays (``prepare arrays``)."""
    rng = np.random.default_rng(seed)

    def seqs(n: int, t: int) -> np.ndarray:
        return ((rng.random((n, t, 1, size, size), dtype=np.float32) > 0.7) * 255).astype(np.uint8)

    np.savez(root / f"a{n_long}.npz", train=seqs(4, 10), val=seqs(2, 10), test=seqs(n_long, 20),
             test_long=seqs(n_long, 20))  # fmt: skip
    out = root / f"ds{n_long}"
    assert main(["prepare", "arrays", str(root / f"a{n_long}.npz"), str(out),
                 "--channels", "[occupancy]", "--scale", "255"]) == 0  # fmt: skip
    return out


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("predict")
    ds = _prepare(root, 7, 32)
    run = root / "run"
    assert main(["fit", f"--data.root={ds}", *ARGS, "--trainer.max_epochs=1",
                 f"--run_dir={run}"]) == 0  # fmt: skip
    return ds, run / "checkpoints" / "last.ckpt"


def test_predict_writes_every_sequence_of_a_user_data_set(fitted, tmp_path, capsys):
    from ogm_lightning import OGMTask
    from ogm_lightning.data import OGMDataModule

    ds, ckpt = fitted
    capsys.readouterr()
    rd = tmp_path / "pred"
    assert main(["predict", f"--data.root={ds}", *ARGS, f"--ckpt_path={ckpt}",
                 f"--run_dir={rd}"]) == 0  # fmt: skip
    out = rd / "predictions"
    assert f"predictions written to {out}" in capsys.readouterr().out
    assert main(["data", "check", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"OK {out}: predictions of 7 sequences"), text
    assert manifest_kind(out) == "predictions"
    p = load_predictions(out)
    m = p.manifest
    assert (m.num_sequences, m.context, m.horizon, m.grid_shape) == (7, 5, 15, (32, 32))
    assert m.source == {"root": str(ds.resolve()), "split": "test_long"}
    # each row: the model's own prediction of that sequence, its context and its ground truth
    task = OGMTask.load_from_checkpoint(ckpt, map_location="cpu").eval()
    dm = OGMDataModule(root=str(ds), context=5, horizon=5, test_horizon=15)
    dm.setup("predict")
    data = dm.dataset("test_long", 20)
    with torch.no_grad():
        for i in range(len(data)):
            x, y = data[i][:2]
            ref = task.predict_step((x[None], y[None]), 0)
            seq = p.sequence(i)
            # storage rounding, plus a few ulps: the reference is recomputed in a batch of one
            err = np.abs(seq["preds"] - ref["preds"][0].numpy()).max()
            assert err <= PREDS_MAX_ERROR + 1e-6
            np.testing.assert_allclose(seq["target"], y[5:].numpy(), atol=1e-6)
            np.testing.assert_allclose(seq["context"], x[:5].numpy(), atol=1e-6)


def _peak_rss_mb(args: list[str], cwd: Path) -> float:
    """Peak RSS (MB) of one CLI run in a fresh process: ``VmHWM`` of ``/proc/self/status``.

    Not ``getrusage(RUSAGE_SELF).ru_maxrss``: Linux carries it over ``fork`` + ``exec``, so a
    child reports at least the test process's own peak.
    """
    code = (
        "import re, sys\n"
        "from ogm_lightning.cli import main\n"
        "rc = main(sys.argv[1:])\n"
        "hwm = re.search(r'VmHWM:\\s+(\\d+) kB', open('/proc/self/status').read()).group(1)\n"
        "print('PEAK_RSS_KB', hwm)\n"
        "sys.exit(rc)\n"
    )
    p = run_command([sys.executable, "-c", code, *args], cwd=cwd, timeout=600)
    kb = next(int(line.split()[1]) for line in p.stdout.splitlines() if "PEAK_RSS_KB" in line)
    return kb / 1024


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_test_and_predict_memory_is_flat_in_the_number_of_sequences(fitted, tmp_path):
    _, ckpt = fitted
    peaks: dict[tuple[str, int], float] = {}
    for n in (100, 1000):
        ds = _prepare(tmp_path, n, 32, seed=n)
        for cmd in ("test", "predict"):
            peaks[cmd, n] = _peak_rss_mb(
                [cmd, f"--data.root={ds}", *ARGS, f"--ckpt_path={ckpt}",
                 f"--run_dir={tmp_path / f'{cmd}{n}'}"], tmp_path,
            )  # fmt: skip
    print({f"{c}@{n}": round(v) for (c, n), v in peaks.items()})
    n_more = 900
    for cmd in ("test", "predict"):
        growth = peaks[cmd, 1000] - peaks[cmd, 100]
        # what the predictions alone would take if kept in memory (float32): 900 x 15 x 32 x 32
        kept = n_more * 15 * 32 * 32 * 4 / 2**20
        # the memory-mapped data set pages (file-backed, reclaimable) are the one allowed growth
        data = n_more * 2 * 20 * 32 * 32 / 2**20  # test + test_long, uint8
        assert growth < data + 0.25 * kept, (cmd, peaks)
        assert peaks[cmd, 1000] < 1.15 * peaks[cmd, 100], (cmd, peaks)


def test_eval_only_model_flags_with_ckpt_path_are_applied(fitted, tmp_path):
    """``--model.test_horizons`` / ``--model.test_baseline`` with ``--ckpt_path`` are applied
    (they do not change the weights); see tests/cli/test_bad_input.py for a flag that is refused."""
    import csv

    ds, ckpt = fitted
    rd = tmp_path / "t"
    assert main(["test", f"--data.root={ds}", *ARGS, f"--ckpt_path={ckpt}",
                 "--model.test_horizons=[5]", "--model.test_baseline=false",
                 f"--run_dir={rd}"]) == 0  # fmt: skip
    with open(rd / "tables" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {(r["run"], r["horizon"]) for r in rows} == {("predrnnpp", "5")}, rows
