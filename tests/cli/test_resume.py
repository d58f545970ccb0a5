"""Resume after SIGKILL: the same weights and test metrics as a run that was never interrupted.

What Lightning 2.6 restores from a checkpoint: weights, optimiser and scheduler states, the loop
counters (epoch, global step, batch progress) and callback states; not the random state (the
task stores and restores it: :meth:`OGMTask.on_save_checkpoint`), and, mid-epoch, not the
position in the train loader unless the loader is stateful (``state_dict``/``load_state_dict``;
otherwise Lightning warns and draws a fresh shuffle for the rest of the epoch). The data module's
train loader is a plain shuffled ``DataLoader``, so this test resumes from the **epoch-end**
``last.ckpt`` (the default checkpoint) of a run killed in the middle of a later epoch; with that,
CPU training is deterministic and the resumed run matches **bitwise**.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
from helpers import TINY_MODEL, cli_command, cli_env, run_cli

pytestmark = pytest.mark.slow

EPOCHS = 3


@pytest.fixture(scope="module")
def data(random_arrays_dataset) -> Path:
    return random_arrays_dataset(train=40, val=4, test=5)


def _fit_args(data: Path, run_dir: Path) -> list[str]:
    # scheduled sampling draws random masks every step: the random state matters
    return ["fit", f"--data.root={data}", *TINY_MODEL, "--trainer.logger=false",
            "--trainer.callbacks=[]", f"--trainer.max_epochs={EPOCHS}",
            "--model.sampling.decay_steps=40", "--trainer.deterministic=true",
            f"--run_dir={run_dir}"]  # fmt: skip


def _test_metrics(data: Path, ckpt: Path, out: Path, cwd: Path) -> str:
    run_cli("test", f"--data.root={data}", *TINY_MODEL, "--trainer.logger=false",
            "--trainer.callbacks=[]", f"--ckpt_path={ckpt}", f"--run_dir={out}", cwd=cwd)  # fmt: skip
    return (out / "tables" / "metrics.csv").read_text()


def test_sigkill_then_resume_from_last_matches_an_uninterrupted_run(data, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    run_cli(*_fit_args(data, full), cwd=tmp_path, timeout=400)

    # the same command, killed as soon as the first epoch-end checkpoint exists (mid-epoch 1)
    proc = subprocess.Popen(cli_command(*_fit_args(data, cut)), cwd=tmp_path, env=cli_env(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    last = cut / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 300
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    killed = torch.load(last, map_location="cpu", weights_only=True)["global_step"]

    run_cli(*_fit_args(data, cut), "--ckpt_path", "last", cwd=tmp_path, timeout=400)
    a = torch.load(full / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    b = torch.load(last, map_location="cpu", weights_only=True)
    assert 0 < killed < a["global_step"], "killed too late: the run had finished"
    assert a["global_step"] == b["global_step"] == EPOCHS * 20 and a["epoch"] == b["epoch"]
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k  # bitwise
    assert torch.equal(a["ogm_rng"]["torch"], b["ogm_rng"]["torch"])
    assert _test_metrics(data, full / "checkpoints" / "last.ckpt", tmp_path / "tf", tmp_path) == (
        _test_metrics(data, last, tmp_path / "tc", tmp_path)
    )
