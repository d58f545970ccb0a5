"""Shared fixtures. W&B must be disabled before anything imports it."""

from __future__ import annotations

import os

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))

# The smallest model the CLI accepts, shared by the CLI tests.
TINY_MODEL = [
    "--model.backbone.num_hidden=[4]",
    "--model.backbone.filter_size=3",
    "--model.backbone.patch_size=8",
    "--data.batch_size=2",
    "--trainer.accelerator=cpu",
    "--trainer.enable_progress_bar=false",
]


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op thread for a module of small-tensor tests (``pytest.mark.usefixtures``).

    A second OpenMP thread gains little on such tensors, and on a shared 2-core machine its
    barriers stall whenever another process holds a core (observed: 10x slower runs).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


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
