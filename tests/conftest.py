"""Shared fixtures (shared constants and functions: ``helpers.py``). W&B must be disabled before
anything imports it."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")

import pytest  # noqa: E402
import torch  # noqa: E402

# One intra-op thread for the whole session, as the CLI subprocesses get (helpers.cli_env). The
# tests' tensors are small: a second OpenMP thread gains little, and on a shared 2-core machine
# its barriers spin whenever another process holds a core (measured on the backbone tests under
# load: 129 s with 2 threads, 18 s with 1).
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory):
    """A small toy-world data set (128×128 grids, the study's size) shared by the data / task / CLI
    tests."""
    from ogm_lightning.data.generate import SyntheticConfig, generate_dataset

    out = tmp_path_factory.mktemp("data") / "tiny"
    cfg = SyntheticConfig(world="toy", train=6, val=4, test=4, test_long=4, grid_size=128, seed=3)
    generate_dataset(cfg, out, workers=0, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_evidential(tmp_path_factory: pytest.TempPathFactory):
    """A small evidential-world data set (all seven channels, semantic classes present)."""
    from ogm_lightning.data.generate import SyntheticConfig, generate_dataset

    out = tmp_path_factory.mktemp("data") / "tiny_evidential"
    cfg = SyntheticConfig(world="evidential", train=8, val=4, test=4, test_long=4, seed=1)
    generate_dataset(cfg, out, workers=0, progress=False)
    return out


@pytest.fixture(scope="session")
def random_arrays_dataset(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """A factory of data sets from random binary 32x32 occupancy arrays, imported by
    ``prepare arrays``: ``make(train=6, val=4, test=5)`` → the data set's root. ``test_long``
    has as many sequences as ``test``; train and val sequences have 10 frames, test ones 20."""
    import numpy as np

    from ogm_lightning.cli import main

    def make(*, train: int, val: int, test: int, seed: int = 0) -> Path:
        root = tmp_path_factory.mktemp("arrays")
        rng = np.random.default_rng(seed)

        def seqs(n: int, t: int) -> np.ndarray:
            return (rng.random((n, t, 1, 32, 32)) > 0.7).astype(np.float32)

        splits = {"train": seqs(train, 10), "val": seqs(val, 10), "test": seqs(test, 20),
                  "test_long": seqs(test, 20)}  # fmt: skip
        np.savez(root / "a.npz", **splits)
        out = root / "ds"
        argv = [
            "prepare",
            "arrays",
            str(root / "a.npz"),
            str(out),
            "--channels",
            "[occupancy]",
        ]
        assert main(argv) == 0
        return out

    return make
