"""``model.flow_loss``: the warp's per-step flow against the data set's true flow."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch
from helpers import TINY_MODEL, run_cli

from ogm_lightning import OGMTask
from ogm_lightning.errors import ConfigError, DataError, ShapeError
from ogm_lightning.models import PredRNNpp
from ogm_lightning.models.sampling import ScheduledSampling
from ogm_lightning.training.flow_supervision import check_flow_supervision, flow_epe_loss

CLOSED = ScheduledSampling(start=0.0, end=0.0)


def _cumulative(v: torch.Tensor, b: int, t: int, context: int, h: int, w: int) -> torch.Tensor:
    """A warp flow ``(B, T − 1, 2, H, W)`` that moves by ``v (2,)`` cells per future step."""
    out = torch.zeros(b, t - 1, 2, h, w)
    for k in range(1, t - context + 1):
        out[:, context - 2 + k] = (k * v).view(1, 2, 1, 1)
    return out


def test_epe_on_occupied_cells_matches_a_brute_force_loop():
    g = torch.Generator().manual_seed(0)
    b, t, context, h, w = 2, 6, 3, 7, 9
    v = torch.tensor([1.5, -0.5])
    true = torch.randn(b, t, 2, h, w, generator=g) * 2
    occ = torch.rand(b, t, h, w, generator=g)
    ego = torch.zeros(h, w, dtype=torch.bool)
    ego[3, 4:6] = True
    occ[:, :, 3, 4:6] = 1.0  # occupied, but the ego's: left out
    got = flow_epe_loss(_cumulative(v, b, t, context, h, w), true, occ, context, ego)
    errors = []
    tn, on = true.numpy(), occ.numpy()
    for i in range(b):
        for f in range(context, t):
            for y in range(h):
                for x in range(w):
                    if on[i, f, y, x] >= 2 / 3 and not ego[y, x]:
                        errors.append(math.hypot(1.5 - tn[i, f, 0, y, x], -0.5 - tn[i, f, 1, y, x]))
    assert len(errors) > 20
    assert float(got) == pytest.approx(float(np.mean(errors)), abs=1e-5)
    # no occupied cell: zero, not NaN
    zero = flow_epe_loss(_cumulative(v, b, t, context, h, w), true, occ * 0, context)
    assert float(zero) == 0.0


def test_the_loss_pulls_the_flow_to_the_truth():
    b, t, context, h, w = 1, 5, 2, 6, 6
    true = torch.zeros(b, t, 2, h, w)
    true[:, :, 0] = 2.0
    occ = torch.ones(b, t, h, w)
    v = torch.zeros(2, requires_grad=True)
    opt = torch.optim.SGD([v], lr=0.02)
    for _ in range(300):
        cum = torch.zeros(b, t - 1, 2, h, w)
        steps = torch.arange(1, t - context + 1, dtype=torch.float32)
        cum = torch.cat(
            [cum[:, : context - 1], (steps.view(1, -1, 1, 1, 1) * v.view(1, 1, 2, 1, 1)).expand(
                b, -1, 2, h, w
            )],
            dim=1,
        )  # fmt: skip
        loss = flow_epe_loss(cum, true, occ, context)
        opt.zero_grad()
        loss.backward()
        opt.step()
    torch.testing.assert_close(v.detach(), torch.tensor([2.0, 0.0]), rtol=0, atol=0.05)


def test_bad_settings_and_batches_are_refused():
    assert check_flow_supervision(None, "direct", True, ScheduledSampling()) is None
    assert check_flow_supervision(0.5, "warp", True, CLOSED) == 0.5
    with pytest.raises(ConfigError, match="> 0"):
        check_flow_supervision(0.0, "warp", True, CLOSED)
    with pytest.raises(ConfigError, match="model.output: warp"):
        check_flow_supervision(1.0, "residual", True, CLOSED)
    with pytest.raises(ConfigError, match="object_flow"):
        check_flow_supervision(1.0, "warp", False, CLOSED)
    with pytest.raises(ConfigError, match="closed-loop"):
        check_flow_supervision(1.0, "warp", True, ScheduledSampling())
    occ = torch.ones(1, 4, 5, 5)
    with pytest.raises(DataError, match="true flow"):
        flow_epe_loss(torch.zeros(1, 3, 2, 5, 5), None, occ, 2)
    with pytest.raises(ShapeError, match="warp_flow"):
        flow_epe_loss(torch.zeros(1, 4, 2, 5, 5), torch.zeros(1, 4, 2, 5, 5), occ, 2)


def test_the_task_trains_its_flow_head_from_the_flow_loss():
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=4),
        output="warp",
        output_resample="nearest",
        sampling=CLOSED,
        flow_loss=1.0,
    )
    g = torch.Generator().manual_seed(1)
    frames = (torch.rand(2, 6, 1, 16, 16, generator=g) > 0.7).float()

    class Batch:
        flow = torch.randn(2, 6, 2, 16, 16, generator=g)

    task(frames, poses=torch.zeros(2, 6, 3))
    epe = task._flow_epe(Batch(), frames)
    epe.backward()
    flow_head, ego_head = task.net.heads.heads[1], task.net.heads.heads[2]
    assert flow_head.net[-1].weight.grad.abs().sum() > 0
    assert ego_head.net[-1].weight.grad is None or not ego_head.net[-1].weight.grad.any()


def _fit_with_flow_loss(tmp_path, flow: bool, *, check: bool = True):
    """A tiny ``fit`` with ``model.flow_loss`` on a toy data set with or without its true flow."""
    return run_cli(
        "fit",
        *TINY_MODEL,
        "--run_dir", str(tmp_path / "run"),
        "--data.synthetic.world=toy",
        "--data.synthetic.train=4",
        "--data.synthetic.val=4",
        "--data.synthetic.test=2",
        "--data.synthetic.test_long=2",
        "--data.synthetic.grid_size=64",
        f"--data.synthetic.flow={str(flow).lower()}",
        "--model.object_flow=true",
        "--model.flow_loss=0.5",
        "--trainer.max_epochs=1",
        "--trainer.logger=false",
        cwd=tmp_path,
        check=check,
    )  # fmt: skip


def test_fit_with_flow_supervision_trains_and_saves_the_option(tmp_path):
    _fit_with_flow_loss(tmp_path, True)
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    assert ckpt["hyper_parameters"]["flow_loss"] == 0.5


def test_fit_with_flow_supervision_without_true_flow_names_the_fix(tmp_path):
    proc = _fit_with_flow_loss(tmp_path, False, check=False)
    assert proc.returncode != 0
    assert "data.synthetic.flow: true" in proc.stderr + proc.stdout
