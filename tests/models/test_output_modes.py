"""Output modes: residual and warp start as Persistence, warp moves frames like grid_sample."""

from __future__ import annotations

import functools

import pytest
import torch
import torch.nn.functional as F

from ogm_lightning.channels import persistence_index
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models import HeadSpec, PredRNNpp, SimVP, build_network
from ogm_lightning.models.ego_motion import (
    ego_box,
    ego_motion_baseline,
    extrapolate_poses,
    keep_box,
    sample,
)
from ogm_lightning.models.output_modes import (
    RESIDUAL_BOUNDS,
    OutputMode,
    bounded_residual,
    occupancy_prior,
    warp_frames,
)

SMALL = functools.partial(PredRNNpp, num_hidden=[8, 8], filter_size=3, patch_size=4)
SIMVP = functools.partial(SimVP, patch_size=2, hid_s=8, hid_t=16, n_s=2, n_t=2)


def _persistence(frames: torch.Tensor, context: int) -> torch.Tensor:
    """What Persistence predicts in the rollout layout: frames ``1 … T − 1``, each the previous
    frame inside the context and the last observed one after it."""
    return frames[:, persistence_index(range(1, frames.shape[1]), context)]


def _frames(b: int = 2, t: int = 10, size: int = 32, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 3, (b, t, 1, size, size), generator=g).float() / 2


@pytest.mark.parametrize("mode", ["residual", "warp"])
def test_untrained_chunk_model_predicts_its_window_s_last_frame(mode):
    """SimVP maps K frames to the next K: every frame of a chunk is anchored on the last frame of
    its window (frame 0 for the in-context chunk), so the future is Persistence's."""
    net = build_network(SIMVP, ["occupancy"], ["occupancy"], [HeadSpec(1)], output=mode)
    frames = _frames()
    pred = net(frames, 5)
    assert torch.equal(pred[:, 4:], _persistence(frames, 5)[:, 4:])
    assert torch.equal(pred[:, :4], frames[:, :1].expand(-1, 4, -1, -1, -1))


@pytest.mark.parametrize("mode", ["residual", "warp"])
def test_untrained_anchored_model_is_persistence_open_and_closed_loop(mode):
    net = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output=mode)
    frames = _frames()
    ref = _persistence(frames, 5)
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
    assert extra == {  # the object flow head and the ego increment head
        "heads.heads.1.net.0.weight",
        "heads.heads.1.net.0.bias",
        "heads.heads.2.net.0.weight",
        "heads.heads.2.net.0.bias",
    }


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
    assert F.l1_loss(pred[:, 3], seq[:, 4]).item() < 0.25 * persistence
    # the motion of the last step (ego head and object flow together): interior ≈ (+1, 0) cells
    inner = net.warp_flow[:, 3, :, 3:-3, 3:-3]
    assert abs(float(inner[:, 0].median()) - 1.0) < 0.2
    assert abs(float(inner[:, 1].median())) < 0.2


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
    assert torch.equal(pred[:, :, :1], _persistence(frames, 5))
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


def _warp_net(backbone, resample="bilinear", **kw):
    net = build_network(backbone, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="warp")
    net.heads.mode.resample = resample
    for key, value in kw.items():
        setattr(net.heads.mode, key, value)
    return net


def _driving_poses(b: int, t: int, seed: int = 0) -> torch.Tensor:
    """``(B, T, 3)`` poses at constant speed and yaw rate, random per sequence, plus noise."""
    g = torch.Generator().manual_seed(seed)
    speed = 0.5 + torch.rand(b, 1, generator=g)  # metres per frame
    rate = (torch.rand(b, 1, generator=g) - 0.5) * 0.2  # radians per frame
    yaw = 3.0 + rate * torch.arange(t)  # crosses +pi
    x = torch.cumsum(speed * torch.cos(yaw), dim=1)
    y = torch.cumsum(speed * torch.sin(yaw), dim=1)
    poses = torch.stack([x, y, torch.remainder(yaw + torch.pi, 2 * torch.pi) - torch.pi], dim=-1)
    return poses + 0.01 * torch.randn(b, t, 3, generator=g)


def _with_ego_box(frames: torch.Tensor) -> torch.Tensor:
    frames = frames.clone()
    c = frames.shape[-1] // 2
    frames[..., c - 2 : c + 2, c - 3 : c + 3] = 1.0
    return frames


@pytest.mark.parametrize("resample", ["bilinear", "nearest", "splat"])
@pytest.mark.parametrize("backbone", [SMALL, SIMVP], ids=["recurrent", "chunk"])
def test_untrained_warp_moved_by_poses_is_the_ego_motion_baseline(backbone, resample):
    frames = _with_ego_box(_frames())
    poses = _driving_poses(2, frames.shape[1])
    net = _warp_net(backbone, resample)
    pred = net(frames, 5, poses=poses)
    ref = ego_motion_baseline(frames[:, :5], 5, poses=poses, mode=resample, channels=["occupancy"])
    torch.testing.assert_close(pred[:, 4:], ref, rtol=0, atol=1e-4)
    assert ego_box(frames[:, :5, 0]).any()  # the box is in play
    # future poses differ from the extrapolation only when asked for
    other = poses.clone()
    other[:, 5:, 1] += 1.0
    torch.testing.assert_close(net(frames, 5, poses=other), pred, rtol=0, atol=0)
    net.heads.mode.future_poses = True
    assert (net(frames, 5, poses=other)[:, 4:] - pred[:, 4:]).abs().max() > 0.1


def test_warp_by_a_known_rigid_motion_is_exact_and_reports_its_flow():
    frames = _frames(b=1, t=8)
    poses = torch.zeros(1, 8, 3)
    poses[..., 0] = torch.arange(8.0)  # 1 m = 3 cells ahead per frame
    net = _warp_net(SMALL)
    pred = net(frames, 4, poses=poses)
    last = frames[:, 3]
    for k in range(1, 5):  # frame 3 + k: the world 3k cells closer, unknown where nothing was
        expected = torch.full_like(last, 0.5)
        expected[..., : 32 - 3 * k] = last[..., 3 * k :]
        expected = keep_box(expected, last, ego_box(frames[:, :4, 0]))
        torch.testing.assert_close(pred[:, 2 + k], expected, rtol=0, atol=1e-6)
        flow = net.warp_flow[:, 2 + k]
        torch.testing.assert_close(flow[:, 0], torch.full((1, 32, 32), -3.0 * k))
        torch.testing.assert_close(flow[:, 1], torch.zeros(1, 32, 32))
    assert net.warp_flow.shape == (1, 7, 2, 32, 32)


@pytest.mark.parametrize("backbone", [SMALL, SIMVP], ids=["recurrent", "chunk"])
@pytest.mark.parametrize("with_poses", [False, True])
def test_each_future_frame_is_one_resampling_of_the_last_observed_frame(backbone, with_poses):
    torch.manual_seed(0)
    net = _warp_net(backbone)
    for head in net.heads.heads[1:]:  # object flow and ego increment move; no correction
        torch.nn.init.normal_(head.net[-1].weight, std=0.5)
        torch.nn.init.normal_(head.net[-1].bias, std=0.5)
    frames = _frames()
    poses = _driving_poses(2, frames.shape[1]) if with_poses else None
    with torch.no_grad():
        pred = net(frames, 5, poses=poses)
    flow = net.warp_flow
    last = frames[:, 4]
    pos = torch.stack(torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="xy"))
    box = ego_box(frames[:, :5, 0])
    for t in range(4, 9):
        once = sample(last, pos - flow[:, t], "bilinear", torch.tensor([0.5]))
        torch.testing.assert_close(pred[:, t], keep_box(once, last, box), rtol=0, atol=1e-5)
    assert float(flow[:, 4:].abs().amax()) > 0.5  # it did move


def test_accumulated_flow_composes_without_re_warping():
    """Two steps of half a cell are one shift by a whole cell, exactly; re-warping the first
    prediction would blur it."""
    mode = OutputMode("warp", ["identity"], [["occupancy"]])
    x = torch.rand(1, 1, 8, 12, generator=torch.Generator().manual_seed(3))
    zero = torch.zeros(1, 1, 8, 12)
    raw_flow = torch.zeros(1, 2, 8, 12)
    raw_flow[:, 0] = torch.atanh(torch.tensor(0.5 / mode.max_flow))
    raw = [zero, raw_flow, torch.zeros(1, 3, 8, 12)]
    first, _, state, _ = mode.warp_step(raw, mode.start(x))
    second, _, _, flow = mode.warp_step(raw, state)
    expected = torch.full_like(x, 0.5)
    expected[..., 1:] = x[..., :-1]
    torch.testing.assert_close(second[..., 2:], expected[..., 2:], rtol=0, atol=1e-6)
    torch.testing.assert_close(flow[:, 0, :, 2:], torch.ones(1, 8, 10), rtol=0, atol=1e-6)
    rewarped = mode.warp_step(raw, mode.start(first))[0]
    assert (rewarped[..., 2:] - expected[..., 2:]).abs().max() > 0.05


def test_nearest_warp_passes_gradients_to_the_flow():
    net = _warp_net(SMALL, "nearest")
    frames = _frames()
    pred = net(frames, 5)
    F.l1_loss(pred, torch.roll(frames[:, 1:], 1, dims=-1)).backward()
    assert float(net.heads.heads[1].net[-1].weight.grad.abs().sum()) > 0


def test_poses_of_the_wrong_shape_are_refused():
    net = _warp_net(SMALL)
    with pytest.raises(ShapeError, match="poses must be"):
        net(_frames(), 5, poses=torch.zeros(2, 3, 3))
    net.heads.mode.future_poses = True
    with pytest.raises(ShapeError, match="future_poses"):
        net(_frames(), 5, poses=torch.zeros(2, 6, 3))
    assert extrapolate_poses(torch.zeros(2, 5, 3), 5).shape == (2, 5, 3)


def test_without_object_flow_the_warp_moves_by_the_ego_motion_alone():
    """``object_flow=False``: no flow head; however the remaining heads are set, every future
    frame is the ego-motion baseline moved by the poses, plus only the correction."""
    frames = _with_ego_box(_frames())
    poses = _driving_poses(2, frames.shape[1])
    net = build_network(
        SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="warp", object_flow=False
    )
    with_flow = build_network(SMALL, ["occupancy"], ["occupancy"], [HeadSpec(1)], output="warp")
    assert len(net.heads.heads) == len(with_flow.heads.heads) - 1  # correction + ego head
    torch.manual_seed(0)
    torch.nn.init.normal_(net.heads.heads[1].net[-1].weight, std=0.5)  # the ego head: unused
    with torch.no_grad():
        pred = net(frames, 5, poses=poses)
    ref = ego_motion_baseline(frames[:, :5], 5, poses=poses, mode="bilinear", channels=["occupancy"])
    torch.testing.assert_close(pred[:, 4:], ref, rtol=0, atol=1e-4)
    with torch.no_grad():
        with_flow(frames, 5, poses=poses)  # untrained: the ego motion's displacement
    torch.testing.assert_close(net.warp_flow, with_flow.warp_flow, rtol=0, atol=1e-5)
    torch.nn.init.normal_(net.heads.heads[0].net[-1].weight, std=0.5)  # the correction acts
    with torch.no_grad():
        assert (net(frames, 5, poses=poses)[:, 4:] - ref).abs().max() > 0.05
