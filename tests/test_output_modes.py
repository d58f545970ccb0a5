"""Output modes: residual and warp start as Persistence, warp moves frames like grid_sample."""

from __future__ import annotations

import functools

import pytest
import torch
import torch.nn.functional as F

from ogm_lightning.errors import ConfigError
from ogm_lightning.models import HeadSpec, Persistence, PredRNNpp, build_network
from ogm_lightning.models.output_modes import (
    RESIDUAL_BOUNDS,
    bounded_residual,
    occupancy_prior,
    warp_frames,
)

SMALL = functools.partial(PredRNNpp, num_hidden=[8, 8], filter_size=3, patch_size=4)


def _frames(b: int = 2, t: int = 10, size: int = 32, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 3, (b, t, 1, size, size), generator=g).float() / 2


@pytest.mark.parametrize("mode", ["residual", "warp"])
def test_untrained_anchored_model_is_persistence_open_and_closed_loop(mode):
    net = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output=mode)
    frames = _frames()
    ref = Persistence()(frames, 5)
    # closed loop after the context: the model's own predictions are fed back
    assert torch.equal(net(frames, 5), ref)
    # open loop: ground truth fed at every step predicts the previous frame at every step
    mask = torch.ones(2, frames.shape[1] - 2, dtype=torch.bool)
    assert torch.equal(net(frames, 5, sampling_mask=mask), frames[:, :-1])


def test_direct_mode_keeps_the_state_dict_keys_and_adds_no_parameters():
    direct = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)])
    residual = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="residual")
    warp = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="warp")
    assert list(direct.state_dict()) == list(residual.state_dict())
    extra = set(warp.state_dict()) - set(direct.state_dict())
    assert extra == {"heads.heads.1.net.0.weight", "heads.heads.1.net.0.bias"}  # the flow head


def test_integer_translation_is_reproduced_exactly():
    x = torch.rand(2, 3, 24, 20, generator=torch.Generator().manual_seed(1))
    flow = torch.zeros(2, 2, 24, 20)
    flow[:, 0], flow[:, 1] = 3.0, -2.0  # 3 cells towards +x, 2 towards -y
    expected = torch.full_like(x, 0.5)  # cells sampled from outside the grid: unknown
    expected[:, :, :22, 3:] = x[:, :, 2:, :17]
    assert torch.equal(warp_frames(x, flow), expected)


def test_fractional_warp_matches_grid_sample():
    g = torch.Generator().manual_seed(2)
    x = torch.rand(2, 3, 17, 23, generator=g)
    flow = torch.randn(2, 2, 17, 23, generator=g) * 4
    ys, xs = torch.meshgrid(torch.arange(17.0), torch.arange(23.0), indexing="ij")
    grid = torch.stack((2 * (xs - flow[:, 0]) / 22 - 1, 2 * (ys - flow[:, 1]) / 16 - 1), dim=-1)
    ref = F.grid_sample(x - 0.5, grid, mode="bilinear", align_corners=True) + 0.5
    torch.testing.assert_close(warp_frames(x, flow), ref, rtol=0, atol=1e-5)


def test_unknown_stays_unknown_unless_evidence_moves_in():
    x = torch.full((1, 1, 16, 16), 0.5)
    x[..., 4:6, 4:6] = 1.0  # an occupied block in unknown space
    flow = torch.zeros(1, 2, 16, 16)
    flow[:, 0] = 2.0
    out = warp_frames(x, flow)
    assert torch.equal(out[..., 4:6, 6:8], torch.ones(1, 1, 2, 2))  # the block moved in
    rest = torch.ones(16, 16, dtype=torch.bool)
    rest[4:6, 6:8] = False
    assert torch.equal(out[0, 0][rest], torch.full((int(rest.sum()),), 0.5))


def test_a_short_training_run_learns_a_constant_translation():
    torch.manual_seed(0)
    net = build_network(
        functools.partial(PredRNNpp, num_hidden=[8], filter_size=3, patch_size=2),
        ["occupancy"], ["occupancy"], [HeadSpec(1)], output="warp",
    )  # fmt: skip
    # blobs that move one cell per frame towards +x; frames 0..3 observed, 4 predicted
    g = torch.Generator().manual_seed(0)
    base = (torch.rand(8, 1, 16, 16, generator=g) > 0.8).float()
    base = F.max_pool2d(base, 3, 1, 1)
    seq = torch.stack([torch.roll(base, s, dims=-1) for s in range(5)], dim=1)
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    persistence = F.l1_loss(seq[:, 3], seq[:, 4]).item()
    for _ in range(150):
        pred = net(seq, 4)
        loss = F.l1_loss(pred, seq[:, 1:])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = net(seq, 4)
        flow = net.heads.mode.flow(net.heads.heads[1](net_features(net, seq)))
    assert F.l1_loss(pred[:, 3], seq[:, 4]).item() < 0.25 * persistence
    # interior flow ≈ (+1, 0) cells per frame
    inner = flow[:, :, 3:-3, 3:-3]
    assert abs(float(inner[:, 0].median()) - 1.0) < 0.2
    assert abs(float(inner[:, 1].median())) < 0.2


def net_features(net, seq):
    """Top features of the last context step (a re-run of the rollout up to it)."""
    feats = {}

    def grab(_module, args, _out):
        feats["x"] = args[0]

    handle = net.heads.register_forward_hook(grab)
    try:
        net(seq, 4)
    finally:
        handle.remove()
    return feats["x"]


def test_gated_bound_stays_in_unit_interval_and_moves_certain_cells():
    anchor = torch.tensor([0.0, 0.5, 1.0])
    raw = torch.tensor([1e6, -1e6, -1e6])
    out = bounded_residual(anchor, raw, "gated")
    torch.testing.assert_close(out, torch.tensor([1.0, 0.0, 0.0]))
    z = torch.zeros(3, requires_grad=True)
    bounded_residual(torch.tensor([0.0, 1.0, 0.5]), z, "gated").sum().backward()
    assert z.grad is not None and bool((z.grad > 0).all())  # never starved at 0 or 1
    z = torch.zeros(2, requires_grad=True)
    bounded_residual(torch.tensor([0.0, 1.0]), z, "logit").sum().backward()
    assert z.grad is not None and float(z.grad.max()) < 1e-2  # saturated: the logit bound starves


@pytest.mark.parametrize("bound", sorted(RESIDUAL_BOUNDS))
def test_every_bound_is_the_anchor_at_zero(bound):
    anchor = torch.tensor([0.0, 0.5, 1.0])
    out = bounded_residual(anchor, torch.zeros(3), bound)
    tol = 1e-3 if bound == "logit" else 0.0  # logit: the anchor is floored at 1e-3 / 1 - 1e-3
    torch.testing.assert_close(out, anchor, rtol=0, atol=tol)


def test_semantic_heads_start_from_the_occupancy_prior():
    targets = ["occupancy", "free", "vehicle", "pedestrian", "cyclist", "static", "unknown"]
    heads = [HeadSpec(1), HeadSpec(6, activation="softmax")]
    net = build_network(SMALL, ["occupancy"], targets, heads, output="residual")
    frames = _frames()
    pred = net(frames, 5)
    prior = occupancy_prior(frames[:, 0], targets[1:])
    softmax_prior = (prior + 1e-3) / (prior + 1e-3).sum(dim=1, keepdim=True)
    torch.testing.assert_close(pred[:, 0, 1:], softmax_prior, rtol=1e-6, atol=1e-7)
    assert torch.equal(pred[:, :, :1], Persistence()(frames, 5))
    # an occupied cell: P(occupied) shared by the four occupied classes; a free cell: free
    o = torch.tensor([1.0, 0.0, 0.5]).view(3, 1, 1, 1)
    p = occupancy_prior(o, targets[1:]).flatten(1)
    torch.testing.assert_close(p[0], torch.tensor([0, 0.25, 0.25, 0.25, 0.25, 0]))
    torch.testing.assert_close(p[1], torch.tensor([1.0, 0, 0, 0, 0, 0]))
    torch.testing.assert_close(p[2], torch.tensor([0.0, 0, 0, 0, 0, 1]))


def test_unknown_mode_or_bound_lists_the_valid_names():
    with pytest.raises(ConfigError, match="direct, residual, warp"):
        build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="flow")
    with pytest.raises(ConfigError, match="additive, clamp, gated, logit"):
        build_network(
            SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="residual",
            output_bound="tanh",
        )  # fmt: skip


def test_anchored_mode_needs_an_occupancy_input():
    with pytest.raises(ConfigError, match="anchors on the fed occupancy frame"):
        build_network(SMALL, ["free"], ["free"], [HeadSpec(1)], output="residual")
