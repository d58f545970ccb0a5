"""rng_state.capture/restore round-trip the global Python, NumPy and torch generators."""

import random

import numpy as np
import torch

from ogm_lightning.training import rng_state


def _draw() -> tuple[float, float, list[float]]:
    return random.random(), float(np.random.rand()), torch.rand(3).tolist()  # noqa: NPY002


def test_restore_replays_the_same_draws():
    random.seed(1)
    np.random.seed(2)  # noqa: NPY002
    torch.manual_seed(3)
    _draw()
    state = rng_state.capture()
    first = _draw()
    _draw()
    rng_state.restore(state)
    assert _draw() == first


def test_a_saved_state_loads_weights_only_and_restores(tmp_path):
    """What a checkpoint stores: saved, loaded with ``weights_only=True`` (no pickled objects),
    then restored, it replays the same draws."""
    random.seed(4)
    np.random.seed(5)  # noqa: NPY002
    torch.manual_seed(6)
    torch.save(rng_state.capture(), tmp_path / "rng.pt")
    first = _draw()
    _draw()
    rng_state.restore(torch.load(tmp_path / "rng.pt", weights_only=True))
    assert _draw() == first
