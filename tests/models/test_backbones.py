"""Every backbone of the registry (``MODELS``, none listed by hand): shapes, causality, closed
loop, gradients, the state-dict round trip and determinism given the seed; parameter counts
against the benchmark library, the shared rollout, auxiliary losses and the attention against a
brute-force reference."""

from __future__ import annotations

import functools

import pytest
import torch

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models import MODELS, AAConvLSTM, HeadSpec, build_network
from ogm_lightning.models.attention import TemporalAttention
from ogm_lightning.models.factory import factory_config, factory_from_config
from ogm_lightning.models.rollout import ChunkRollout, RecurrentRollout, Rollout
from ogm_lightning.models.simvp import differential_divergence

RECURRENT = sorted(n for n, cls in MODELS.items() if issubclass(cls, RecurrentRollout))
CHUNKED = sorted(n for n, cls in MODELS.items() if issubclass(cls, ChunkRollout))
LEARNED = sorted(MODELS)

# Parameters OpenSTL's code uses at its Moving MNIST setting (10 -> 10, 64 x 64, 1 channel,
# patch 4; recurrent: 4 layers of 128, filter 5; SimVP/TAU: hid_S 64, hid_T 512, N_T 8, N_S 4).
OPENSTL_USED_MILLIONS = {
    "convlstm": 11.7,
    "predrnn": 23.8,
    "predrnnpp": 35.3,
    "predrnnv2": 23.9,
    "simvp": 46.8,
    "tau": 44.7,
}


def _count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _small(name: str, **over: object) -> functools.partial:
    """A small factory of backbone ``name`` for 8x8 grids (by its rollout kind)."""
    cls = MODELS[name]
    cfg: dict[str, object] = dict(num_hidden=[8, 8], filter_size=3, patch_size=2)
    if issubclass(cls, ChunkRollout):
        cfg = dict(patch_size=2, hid_s=8, hid_t=16, n_s=2, n_t=2)
    if issubclass(cls, AAConvLSTM):
        cfg.update(attention_horizon=3, attention_heads=2, attention_key=0.5, attention_value=0.5)
    return functools.partial(cls, **{**cfg, **over})


def _tiny(name: str, **over: object) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_network(
        _small(name, **over), ["occupancy"], ["occupancy"], [HeadSpec(1)], context=3
    ).eval()


@pytest.mark.parametrize("name", sorted(OPENSTL_USED_MILLIONS))
def test_parameter_counts_match_the_benchmark_library(name):
    cls = MODELS[name]
    if name in CHUNKED:  # OpenSTL's SimVP has no patches; its translator reads 10 frames
        cfg = functools.partial(cls, patch_size=1, hid_s=64, hid_t=512, n_s=4, n_t=8,
                                mlp_ratio=8.0)  # fmt: skip
    else:
        cfg = functools.partial(cls, num_hidden=[128] * 4, filter_size=5, patch_size=4)
    model = build_network(cfg, ["occupancy"], ["occupancy"], [HeadSpec(1)], context=10)
    assert _count(model) == pytest.approx(OPENSTL_USED_MILLIONS[name] * 1e6, rel=0.01)


def test_registry_holds_rollouts_of_one_kind_each_and_rejects_unknown_names():
    assert {"predrnnpp", "convlstm", "predrnn", "predrnnv2", "aaconvlstm", "simvp", "tau"} <= set(
        MODELS
    )
    assert "persistence" not in MODELS  # a baseline of the evaluation, not a backbone
    for cls in MODELS.values():
        assert issubclass(cls, Rollout) and issubclass(cls, RecurrentRollout) != issubclass(
            cls, ChunkRollout
        )
    with pytest.raises(ConfigError, match="convlstm"):
        factory_from_config("nope")
    with pytest.raises(ConfigError, match="does not import"):
        factory_from_config({"class_path": "no_such_module.Net"})


@pytest.mark.parametrize("name", LEARNED)
def test_the_class_signature_is_the_config(name):
    """Every constructor takes the task's keywords; an option it does not take is an error
    naming the class; the saved form rebuilds the same factory."""
    import inspect

    from ogm_lightning.models.factory import TASK_ARGUMENTS

    params = inspect.signature(MODELS[name].__init__).parameters
    assert set(TASK_ARGUMENTS) <= set(params)
    wrong = "hid_s" if name not in CHUNKED else "num_hidden"
    with pytest.raises(ConfigError, match=rf"{MODELS[name].__name__} does not take \['{wrong}'\]"):
        factory_from_config({"class_path": name, "init_args": {wrong: 4}})
    with pytest.raises(ConfigError, match="set by the task"):
        factory_from_config({"class_path": name, "init_args": {"in_channels": 2}})
    saved = factory_config(_small(name))
    assert saved is not None and saved["class_path"].endswith(MODELS[name].__name__)
    rebuilt = factory_from_config(saved)
    torch.manual_seed(0)
    a = build_network(rebuilt, ["occupancy"], ["occupancy"], [HeadSpec(1)], context=3)
    b = _tiny(name)
    assert [k for k in a.state_dict()] == [k for k in b.state_dict()]
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


@pytest.mark.parametrize("name", LEARNED)
def test_shapes_logits_and_any_horizon(name):
    model = _tiny(name)
    for t in (4, 6, 9):
        x = torch.rand(2, t, 1, 8, 8)
        pred, logits = model(x, 3, return_logits=True)
        assert pred.shape == logits.shape == (2, t - 1, 1, 8, 8)
        assert torch.isfinite(pred).all()


@pytest.mark.parametrize("name", LEARNED)
def test_causal_changing_frame_j_changes_no_earlier_output(name):
    model = _tiny(name)
    torch.manual_seed(1)
    x = torch.rand(2, 10, 1, 8, 8)
    teacher = torch.ones(2, 8, dtype=torch.bool)  # every frame read, so every frame matters
    base = model(x, 3, sampling_mask=teacher)
    for j in (1, 2, 4, 6):
        y = x.clone()
        y[:, j] = torch.rand_like(y[:, j])
        out = model(y, 3, sampling_mask=teacher)
        # output t predicts frame t + 1 from frames <= t
        torch.testing.assert_close(out[:, :j], base[:, :j], rtol=0, atol=0)
        if name in RECURRENT:
            assert not torch.allclose(out[:, j], base[:, j])
        else:  # a chunk reads the window before it: the next chunk changes
            nxt = ((j // 3) + 1) * 3 - 1  # first output of the chunk after frame j
            torch.testing.assert_close(out[:, :nxt], base[:, :nxt], rtol=0, atol=0)
            assert not torch.allclose(out[:, nxt], base[:, nxt])


@pytest.mark.parametrize("name", LEARNED)
def test_closed_loop_ignores_future_ground_truth(name):
    model = _tiny(name)
    x = torch.rand(1, 8, 1, 8, 8)
    y = x.clone()
    y[:, 3:] = torch.rand_like(y[:, 3:])
    torch.testing.assert_close(model(x, 3), model(y, 3), rtol=0, atol=0)


@pytest.mark.parametrize("name", LEARNED)
def test_gradients_reach_every_parameter(name):
    model = _tiny(name).train()
    x = torch.rand(2, 7, 1, 8, 8)
    mask = torch.rand(2, 5) < 0.5
    pred = model(x, 3, sampling_mask=mask)
    loss = pred.square().mean() + sum(model.auxiliary_losses(pred, x[:, 1:]).values())
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing


def test_chunk_rollout_feeds_predictions_back_in_chunks():
    # 5 -> 15 with K = 5: the warm-up chunk on frame 0 repeated, then three chunks, each on the
    # previous chunk's predictions
    model = _tiny("simvp", patch_size=1)
    calls: list[torch.Tensor] = []
    translate = model.translate

    def spy(window: torch.Tensor) -> torch.Tensor:
        calls.append(window.clone())
        return translate(window)

    model.translate = spy  # type: ignore[method-assign]
    model.context = 5
    model.hid = type(model.hid)(5 * 8, 16, 2, 4.0, True).eval()
    x = torch.rand(1, 20, 1, 8, 8)
    pred = model(x, 5)
    assert pred.shape == (1, 19, 1, 8, 8) and len(calls) == 4
    torch.testing.assert_close(calls[0], x[:, :1].expand(-1, 5, -1, -1, -1))
    torch.testing.assert_close(calls[1], x[:, :5])
    torch.testing.assert_close(calls[2], pred[:, 4:9])
    torch.testing.assert_close(calls[3], pred[:, 9:14])


def test_chunk_backbones_need_the_context_they_were_built_with():
    with pytest.raises(ShapeError, match="context=3"):
        _tiny("tau")(torch.rand(1, 8, 1, 8, 8), 4)


def test_shared_rollout_base_classes():
    for name in RECURRENT:
        assert isinstance(_tiny(name), RecurrentRollout)
    for name in CHUNKED:
        assert isinstance(_tiny(name), ChunkRollout)


def test_predrnnv2_stores_the_decoupling_loss_in_training_only():
    model = _tiny("predrnnv2").train()
    x = torch.rand(2, 6, 1, 8, 8)
    pred = model(x, 3)
    aux = model.auxiliary_losses(pred, x[:, 1:])
    assert set(aux) == {"decouple"} and 0 <= float(aux["decouple"].detach()) <= 0.1 + 1e-6
    assert model.auxiliary_losses(pred, x[:, 1:]) == {}  # read once
    model.eval()
    model(x, 3)
    assert model.auxiliary_losses(pred, x[:, 1:]) == {}


def test_decoupling_loss_matches_its_definition():
    model = _tiny("predrnnv2", num_hidden=[4]).train()
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    cell = model.cells[0]
    forward = cell.forward

    def spy(*a):  # record every step's increments
        out = forward(*a)
        seen.append((out[3], out[4]))
        return out

    cell.forward = spy  # type: ignore[method-assign]
    x = torch.rand(2, 5, 1, 8, 8)
    model(x, 3)
    got = model.auxiliary_losses(x, x)["decouple"]
    terms = []
    for dc, dm in seen:
        a, b = model.adapter(dc).flatten(2), model.adapter(dm).flatten(2)
        terms.append(torch.nn.functional.cosine_similarity(a, b, dim=2).abs().mean())
    torch.testing.assert_close(got, 0.1 * torch.stack(terms).mean(), rtol=1e-5, atol=1e-7)


def test_tau_divergence_regulariser():
    model = _tiny("tau")
    x = torch.rand(2, 8, 1, 8, 8)
    pred = model(x, 3)
    aux = model.auxiliary_losses(pred, x[:, 1:])
    assert set(aux) == {"divergence"}
    same = differential_divergence(x[:, 2:], x[:, 2:])
    assert float(same) == pytest.approx(0.0, abs=1e-6)
    # brute force: KL of the softmaxed differences per sequence and step, averaged per cell
    p, t = torch.rand(2, 4, 1, 3, 3), torch.rand(2, 4, 1, 3, 3)
    ref = 0.0
    for b in range(2):
        for s in range(3):
            dp = torch.softmax((p[b, s + 1] - p[b, s]).flatten() / 0.1, 0)
            dt = torch.softmax((t[b, s + 1] - t[b, s]).flatten() / 0.1, 0)
            ref += float((dp * torch.log(dp / (dt + 1e-12) + 1e-12)).sum())
    assert float(differential_divergence(p, t)) == pytest.approx(ref / (2 * 3 * 9), rel=1e-5)


def _attention_brute_force(att: TemporalAttention, h, hist):
    """Explicit logits, relative terms and softmax, gate by gate, head by head."""
    b, _, height, width = h.shape
    g_n, n_h, dk, dv = att.gates, att.heads, att.dk, att.dv
    q = att.q(h).reshape(b, g_n, n_h, dk, height * width) * dk**-0.5
    out = torch.zeros(b, g_n, dv, height, width)
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    ys, xs = ys.flatten(), xs.flatten()
    d = att.max_distance
    rw = (xs[None, :] - xs[:, None]).clamp(-d, d) + d  # (L_q, L_k)
    rh = (ys[None, :] - ys[:, None]).clamp(-d, d) + d
    for tau, past in enumerate(hist):
        k = att.k(past).reshape(b, g_n, n_h, dk, -1)
        v = att.v(past).reshape(b, g_n, n_h, dv, -1)
        heads_out = torch.zeros(b, g_n, n_h, dv, height * width)
        for g in range(g_n):
            for n in range(n_h):
                qq = q[:, g, n].transpose(1, 2)  # (B, L, dk)
                logits = qq @ k[:, g, n]  # (B, L, L)
                logits = logits + torch.einsum("bld,lmd->blm", qq, att.rel_w[g][rw])
                logits = logits + torch.einsum("bld,lmd->blm", qq, att.rel_h[g][rh])
                w = torch.softmax(logits, dim=-1)
                heads_out[:, g, n] = (w @ v[:, g, n].transpose(1, 2)).transpose(1, 2)
        mixed = att.out(heads_out.reshape(b, g_n * n_h * dv, height, width))
        out = out + att.temporal[:, tau].view(1, g_n, 1, 1, 1) * mixed.view(
            b, g_n, dv, height, width
        )
    return out.reshape(b, g_n * dv, height, width)


@pytest.mark.parametrize("max_distance", [1, 6])
def test_temporal_attention_matches_brute_force(max_distance):
    torch.manual_seed(0)
    att = TemporalAttention(6, gates=2, heads=2, key_dim=3, value_dim=2, horizon=3,
                            max_distance=max_distance)  # fmt: skip
    h = torch.randn(2, 6, 4, 5)
    hist = [torch.randn(2, 6, 4, 5) for _ in range(3)]
    keys, values = zip(*(att.project(p) for p in hist))
    got = att(h, list(keys), list(values))
    ref = _attention_brute_force(att, h, hist)
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-5)


def test_bad_backbone_options_are_config_errors():
    with pytest.raises(ConfigError, match="one width"):
        _tiny("predrnn", num_hidden=[8, 4])
    with pytest.raises(ConfigError, match="n_s"):
        _tiny("simvp", n_s=3)
    with pytest.raises(ConfigError, match="attention_horizon"):
        _tiny("aaconvlstm", attention_horizon=0)
    with pytest.raises(ConfigError, match="decouple_beta"):
        _tiny("predrnnv2", decouple_beta=-1.0)


@pytest.mark.parametrize("mode", ["residual", "warp"])
@pytest.mark.parametrize("name", LEARNED)
def test_every_backbone_goes_through_the_output_mode(name, mode):
    # the anchored modes start as Persistence: every prediction is the frame fed before it
    model = build_network(
        _small(name), ["occupancy"], ["occupancy"], [HeadSpec(1)], context=3, output=mode
    ).eval()
    x = torch.rand(2, 8, 1, 8, 8)
    with torch.no_grad():
        pred = model(x, 3)
    torch.testing.assert_close(pred[:, 2:], x[:, 2:3].expand(-1, 5, -1, -1, -1))
    if name in RECURRENT:
        torch.testing.assert_close(pred[:, :2], x[:, :2])
    else:  # the in-context chunk reads frame 0 repeated
        torch.testing.assert_close(pred[:, :2], x[:, :1].expand(-1, 2, -1, -1, -1))
    assert model.heads.mode.mode == mode


@pytest.mark.parametrize("name", ["predrnnv2", "tau"])
def test_task_adds_and_logs_the_auxiliary_loss(name, monkeypatch):
    from ogm_lightning.training.task import OGMTask

    cfg: dict[str, object] = dict(num_hidden=[4], patch_size=4)
    if name == "tau":
        cfg = dict(patch_size=4, hid_s=4, hid_t=8, n_s=2, n_t=2)
    task = OGMTask(backbone=functools.partial(MODELS[name], **cfg), context=3, horizon=5)
    logged: dict[str, torch.Tensor] = {}
    monkeypatch.setattr(task, "log", lambda key, value, **_: logged.__setitem__(key, value))
    x = torch.rand(2, 8, 1, 16, 16)
    torch.manual_seed(0)
    loss = task.training_step((x, x), 0)
    key = {"predrnnv2": "train/aux_decouple", "tau": "train/aux_divergence"}[name]
    assert key in logged and float(logged[key]) > 0
    torch.manual_seed(0)
    preds, logits = task(x, sampling_mask=task.sampling.mask(2, 8, 3, 0))
    heads_only, _ = task.compute_loss(preds, logits, x[:, 1:])
    task.net.auxiliary_losses(preds, x[:, 1:])  # clear what this forward stored
    torch.testing.assert_close(loss, heads_only + logged[key], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("name", LEARNED)
def test_state_dict_round_trip_gives_the_same_outputs(name):
    """A network built with another seed, loaded from the state dict, predicts the same."""
    model = _tiny(name)
    torch.manual_seed(7)
    other = build_network(_small(name), ["occupancy"], ["occupancy"], [HeadSpec(1)], context=3)
    other.eval()
    x = torch.rand(2, 7, 1, 8, 8)
    assert not torch.allclose(other(x, 3), model(x, 3))
    other.load_state_dict(model.state_dict())
    torch.testing.assert_close(other(x, 3), model(x, 3), rtol=0, atol=0)


@pytest.mark.parametrize("name", LEARNED)
def test_same_seed_same_weights_and_outputs(name):
    """Deterministic given the seed: two builds under ``manual_seed(0)`` are equal, in weights
    and in outputs, in open and closed loop."""
    a, b = _tiny(name), _tiny(name)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    x = torch.rand(2, 7, 1, 8, 8)
    teacher = torch.ones(2, 5, dtype=torch.bool)
    torch.testing.assert_close(a(x, 3), b(x, 3), rtol=0, atol=0)
    torch.testing.assert_close(
        a(x, 3, sampling_mask=teacher), b(x, 3, sampling_mask=teacher), rtol=0, atol=0
    )
