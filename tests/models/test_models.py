"""PredRNN++ cells and model: shapes, patches, rollout, scheduled sampling, gradients."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
import torch
from helpers import REPO, assert_float_close, printed_config

from ogm_lightning.channels import persistence_index
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models import (
    GHU,
    CausalLSTMCell,
    HeadSpec,
    PredRNNpp,
    ScheduledSampling,
    fold_patches,
    unfold_patches,
)


def test_causal_lstm_cell_shapes_with_mixed_widths() -> None:
    cell = CausalLSTMCell(in_channels=5, hidden=8, memory_in=12, filter_size=3)
    x = torch.rand(2, 5, 6, 7)
    h, c = torch.rand(2, 8, 6, 7), torch.rand(2, 8, 6, 7)
    m = torch.rand(2, 12, 6, 7)
    h2, c2, m2 = cell(x, h, c, m)
    assert h2.shape == c2.shape == m2.shape == (2, 8, 6, 7)
    assert torch.all(h2.abs() <= 1)  # h' = o ⊙ tanh(·) with o = tanh(·)


def test_causal_lstm_temporal_memory_matches_equations() -> None:
    """c' = f ⊙ c + i ⊙ g recomputed by hand from the cell's own convolutions."""
    torch.manual_seed(1)
    cell = CausalLSTMCell(3, 4, 4, filter_size=3)
    x, h, c, m = (torch.rand(1, n, 5, 5) for n in (3, 4, 4, 4))
    _, c_new, m_new = cell(x, h, c, m)
    ix, gx, fx, ox, ix2, gx2, fx2 = cell.conv_x(x).chunk(7, 1)
    ih, gh, fh, oh = cell.conv_h(h).chunk(4, 1)
    ic, gc, fc = cell.conv_c(c).chunk(3, 1)
    im, fm, mm = cell.conv_m(m).chunk(3, 1)
    i, f, g = (
        torch.sigmoid(ix + ih + ic),
        torch.sigmoid(fx + fh + fc + 1.0),
        torch.tanh(gx + gh + gc),
    )
    expect_c = f * c + i * g
    torch.testing.assert_close(c_new, expect_c)
    ic2, gc2, fc2, _ = cell.conv_c2m(expect_c).chunk(4, 1)
    ii, ff, gg = (
        torch.sigmoid(ic2 + ix2 + im),
        torch.sigmoid(fc2 + fx2 + fm + 1.0),
        torch.tanh(gc2 + gx2),
    )
    torch.testing.assert_close(m_new, ff * torch.tanh(mm) + ii * gg)


def test_ghu_is_convex_mix_of_p_and_z() -> None:
    ghu = GHU(4, filter_size=3)
    x, z = torch.rand(2, 4, 5, 5), torch.rand(2, 4, 5, 5)
    z2 = ghu(x, z)
    p, u = (ghu.conv_x(x) + ghu.conv_z(z)).chunk(2, 1)
    u = torch.sigmoid(u)
    torch.testing.assert_close(z2, u * torch.tanh(p) + (1 - u) * z)


@pytest.mark.parametrize("p", [1, 2, 4])
def test_patch_round_trip(p: int) -> None:
    x = torch.rand(3, 2, 16, 8)
    y = fold_patches(x, p)
    assert y.shape == (3, 2 * p * p, 16 // p, 8 // p)
    torch.testing.assert_close(unfold_patches(y, p), x)


def test_patch_rejects_indivisible_grid() -> None:
    with pytest.raises(ShapeError, match="divisible"):
        fold_patches(torch.rand(1, 1, 10, 10), 4)


@pytest.mark.parametrize("p", [1, 2, 4])
def test_model_shapes_mixed_widths_and_patch_sizes(p: int) -> None:
    model = PredRNNpp(1, 3, [8, 4, 6], filter_size=3, patch_size=p)
    out = model(torch.rand(2, 6, 1, 16, 16), context=3)
    assert out.shape == (2, 5, 3, 16, 16)


@pytest.mark.parametrize("frames", [3, 10, 20])
def test_rollout_any_horizon(frames: int) -> None:
    model = PredRNNpp(1, 1, [4, 4], filter_size=3, patch_size=4)
    assert model(torch.rand(1, frames, 1, 16, 16), context=2).shape[1] == frames - 1


def test_closed_loop_ignores_future_ground_truth() -> None:
    """After the context the model must not peek at the ground truth frames."""
    model = PredRNNpp(1, 1, [4, 4], filter_size=3, patch_size=2).eval()
    x = torch.rand(1, 8, 1, 8, 8)
    y = x.clone()
    y[:, 4:] = torch.rand_like(y[:, 4:])
    with torch.no_grad():
        torch.testing.assert_close(model(x, 4), model(y, 4))
        # ...but a mask that asks for ground truth does read it
        mask = torch.ones(1, 6, dtype=torch.bool)
        assert not torch.allclose(model(x, 4, sampling_mask=mask), model(y, 4, sampling_mask=mask))


def test_sampling_mask_all_true_equals_teacher_forcing_inside_context() -> None:
    model = PredRNNpp(1, 1, [4], filter_size=3, patch_size=2).eval()
    x = torch.rand(2, 6, 1, 8, 8)
    with torch.no_grad():
        # context = T-1: every input is ground truth, with or without a mask
        torch.testing.assert_close(
            model(x, 5), model(x, 5, sampling_mask=torch.ones(2, 4, dtype=torch.bool))
        )


def test_gradient_flows_to_all_layers() -> None:
    model = PredRNNpp(1, 1, [4, 6, 4], filter_size=3, patch_size=2)
    model(torch.rand(2, 6, 1, 8, 8), 3).pow(2).mean().backward()
    for name, param in model.named_parameters():
        assert param.grad is not None, name
        assert param.grad.abs().sum() > 0, name


def test_heads_feedback_and_activations() -> None:
    heads = [HeadSpec(1, "sigmoid"), HeadSpec(3, "softmax", layers=2, hidden=5)]
    model = PredRNNpp(1, 4, [4, 4], filter_size=3, patch_size=2, heads=heads)
    out, logits = model(torch.rand(2, 5, 1, 8, 8), 2, return_logits=True)
    assert out.shape == logits.shape == (2, 4, 4, 8, 8)
    assert torch.all((out[:, :, :1] >= 0) & (out[:, :, :1] <= 1))
    torch.testing.assert_close(out[:, :, 1:].sum(2), torch.ones(2, 4, 8, 8))
    torch.testing.assert_close(out[:, :, :1], torch.sigmoid(logits[:, :, :1]))


def test_bad_model_config_errors() -> None:
    with pytest.raises(ConfigError, match="heads emit"):
        PredRNNpp(1, 2, [4], heads=[HeadSpec(3)])
    with pytest.raises(ConfigError, match="filter_size"):
        PredRNNpp(1, 1, [4], filter_size=4)
    with pytest.raises(ConfigError, match="num_hidden"):
        PredRNNpp(1, 1, [])
    with pytest.raises(ShapeError, match="expects frames"):
        PredRNNpp(1, 1, [4], patch_size=1)(torch.rand(1, 4, 2, 8, 8), 2)


def test_persistence_index_repeats_last_observed_frame() -> None:
    x = torch.rand(2, 7, 3, 4, 4)
    out = x[:, persistence_index(range(1, 7), 3)]
    assert out.shape == (2, 6, 3, 4, 4)
    torch.testing.assert_close(out[:, :2], x[:, :2])  # inside the context: previous frame
    for t in range(2, 6):
        torch.testing.assert_close(out[:, t], x[:, 2])


def test_scheduled_sampling_linear_schedule() -> None:
    s = ScheduledSampling("linear", start=1.0, end=0.0, decay_steps=100)
    assert s.future_prob(0) == 1.0
    assert s.future_prob(50) == pytest.approx(0.5)
    assert s.future_prob(1000) == 0.0
    assert s.context_prob(10) == 1.0
    mask = s.mask(4000, 10, 5, step=50, generator=torch.Generator().manual_seed(0))
    assert mask.shape == (4000, 8)
    assert mask[:, :4].all()  # steps 1..4 lie inside the context
    assert mask[:, 4:].float().mean().item() == pytest.approx(0.5, abs=0.02)


def test_scheduled_sampling_reverse_and_fixed_modes() -> None:
    r = ScheduledSampling("reverse", decay_steps=100, reverse_alpha=10)
    assert r.context_prob(0) == pytest.approx(0.5)
    assert r.context_prob(1000) == pytest.approx(1.0)
    assert r.future_prob(0) == pytest.approx(0.5)
    assert r.future_prob(100) == pytest.approx(0.0)
    mask = r.mask(4000, 10, 5, step=0, generator=torch.Generator().manual_seed(0))
    assert mask[:, :4].float().mean().item() == pytest.approx(0.5, abs=0.03)
    assert ScheduledSampling("teacher").mask(3, 6, 2, 0).all()
    assert not ScheduledSampling("none").mask(3, 6, 2, 0)[:, 1:].any()
    with pytest.raises(ConfigError, match="valid"):
        ScheduledSampling("bogus")


# --- before/after equality with the code at ccfe31b (tests/fixtures/make_predrnnpp_fixture.py) ---

_FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "predrnnpp_ccfe31b.pt"


def _fixture_model(name: str, ref: dict, **extra: object) -> PredRNNpp:
    kwargs = dict(ref["kwargs"])
    if name == "norm_heads":
        kwargs["heads"] = [HeadSpec(1, "sigmoid"), HeadSpec(2, "softmax")]
    model = PredRNNpp(**kwargs, **extra)
    model.load_state_dict(ref["state_dict"])  # old checkpoints load: strict, same key names
    return model.eval()


@pytest.mark.parametrize("name", ["plain", "norm_heads"])
def test_outputs_match_the_previous_implementation(name):
    ref = torch.load(_FIXTURE, weights_only=True)[name]
    model = _fixture_model(name, ref)
    with torch.no_grad():
        pred = model(ref["frames"], 3)
        pred_m, logit_m = model(ref["frames"], 3, sampling_mask=ref["mask"], return_logits=True)
    # float32 on another CPU (or kernel) sums in another order: a few ulps per term of the widest
    # convolution's reduction (hidden channels x filter taps)
    kw = ref["kwargs"]
    terms = max(kw["num_hidden"]) * kw["filter_size"] ** 2
    assert_float_close(pred, ref["pred"], terms=terms)
    assert_float_close(pred_m, ref["pred_masked"], terms=terms)
    assert_float_close(logit_m, ref["logits_masked"], terms=terms)


def test_same_seed_gives_the_previous_weights():
    ref = torch.load(_FIXTURE, weights_only=True)["plain"]
    torch.manual_seed(1)
    model = PredRNNpp(**ref["kwargs"])
    assert list(model.state_dict()) == list(ref["state_dict"])
    # the same random draws; scaling them to the init bounds is one multiply-add per element
    for k, v in model.state_dict().items():
        assert_float_close(v, ref["state_dict"][k], terms=1)


def test_compile_flag_is_checked():
    with pytest.raises(ConfigError, match="compile must be true or false"):
        PredRNNpp(1, 1, [4], 3, 2, compile="yes")  # type: ignore[arg-type]


@pytest.mark.slow
def test_compiled_model_matches_eager_and_keeps_state_dict_keys():
    ref = torch.load(_FIXTURE, weights_only=True)["plain"]
    eager = _fixture_model("plain", ref)
    fused = _fixture_model("plain", ref, compile=True)
    assert list(fused.state_dict()) == list(ref["state_dict"])
    frames = ref["frames"].clone().requires_grad_()
    out_e = eager(frames, 3, sampling_mask=ref["mask"])
    out_f = fused(frames, 3, sampling_mask=ref["mask"])
    kw = ref["kwargs"]
    assert_float_close(out_f, out_e, terms=max(kw["num_hidden"]) * kw["filter_size"] ** 2)
    g_e = torch.autograd.grad(out_e.square().sum(), list(eager.parameters()))
    g_f = torch.autograd.grad(out_f.square().sum(), list(fused.parameters()))
    for a, b in zip(g_f, g_e):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_benchmark_plain_port_computes_the_same_model():
    # the benchmark's reference (benchmarks/plain_predrnnpp.py) must time the same maths
    import sys

    sys.path.insert(0, str(REPO / "benchmarks"))
    from plain_predrnnpp import PlainPredRNNpp

    torch.manual_seed(0)
    ours = PredRNNpp(1, 1, [6, 4], 3, 2)
    plain = PlainPredRNNpp([6, 4], 3, 2)
    # one fused convolution per input stream in both: the same tensors under the same names
    for a, b in zip(plain.cells, ours.cells):
        a.load_state_dict({k: v for k, v in b.state_dict().items() if k in a.state_dict()})
    plain.ghu.load_state_dict({k: v for k, v in ours.ghu.state_dict().items()})
    plain.head.load_state_dict(ours.heads.heads[0].net[0].state_dict())
    frames = torch.rand(2, 6, 1, 8, 8)
    with torch.no_grad():
        # mask_prob 0: ground truth inside the context, predictions after it, as ours by default
        # split convolutions against fused ones: the same sums in another order
        assert_float_close(plain(frames, 3, 0.0), ours(frames, 3), terms=6 * 3**2)


def test_backbone_compile_parses_through_the_cli_and_reaches_the_model():
    from ogm_lightning.models import build_network

    cfg = printed_config(["fit", "--run_dir=r", "--model.backbone.compile", "true"])
    assert cfg["model"]["backbone"]["init_args"]["compile"] is True
    net = build_network(
        functools.partial(PredRNNpp, num_hidden=[4], patch_size=2, compile=True),
        ["occupancy"],
        ["occupancy"],
        [HeadSpec(1)],
    )
    assert net.compiled is True
