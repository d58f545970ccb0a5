"""Change-focused loss weighting: more weight where the target differs from the last observed frame."""

from __future__ import annotations

import functools

import pytest
import torch

from ogm_lightning.errors import ConfigError
from ogm_lightning.losses.weighting import change_weights, persistence_frames
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.head_config import HeadConfig, Heads
from ogm_lightning.training.task import OGMTask


def test_persistence_frames_and_weights_by_hand():
    frames = torch.arange(6.0).view(1, 6, 1, 1, 1)
    assert persistence_frames(frames, 3).flatten().tolist() == [0, 1, 2, 2, 2]
    t = torch.tensor([0.0, 1.0, 0.5, 1.0])
    r = torch.tensor([0.0, 0.0, 1.0, 1.0])
    assert change_weights(t, r, 4.0).tolist() == [1.0, 5.0, 3.0, 1.0]
    with pytest.raises(ConfigError, match="change_weight must be a number >= 0"):
        change_weights(t, r, -1.0)


def test_task_loss_with_change_weight_is_the_hand_weighted_l1():
    g = torch.Generator().manual_seed(0)
    target = (torch.randint(0, 3, (2, 6, 1, 8, 8), generator=g) / 2).float()
    preds = torch.rand(2, 5, 1, 8, 8, generator=g)
    ref = persistence_frames(target, 3)
    plain = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], patch_size=4), context=3, horizon=3
    )
    weighted = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], patch_size=4), context=3, horizon=3,
        heads=[HeadConfig(change_weight=2.0)],
    )  # fmt: skip
    w = 1 + 2.0 * (target[:, 1:] - ref).abs()
    expect = (w * (preds - target[:, 1:]).abs()).mean()
    got, _ = weighted.compute_loss(preds, preds, target[:, 1:], ref)
    torch.testing.assert_close(got, expect, rtol=1e-6, atol=0)
    base, _ = plain.compute_loss(preds, preds, target[:, 1:], ref)
    torch.testing.assert_close(base, (preds - target[:, 1:]).abs().mean(), rtol=1e-6, atol=0)


def test_change_weight_needs_a_per_pixel_loss_and_a_non_negative_gain():
    with pytest.raises(ConfigError, match="change_weight weights each cell"):
        HeadConfig(change_weight=1.0, loss={"name": "ssim", "window_size": 7}).build_loss()
    with pytest.raises(ConfigError, match="change_weight must be >= 0"):
        Heads([HeadConfig(change_weight=-1.0)])
