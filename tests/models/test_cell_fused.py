"""The fused Causal LSTM step (one autograd node, hand-written backward) against the plain cell."""

from __future__ import annotations

import pytest
import torch
from helpers import assert_float_close

from ogm_lightning.models import GHU, CausalLSTMCell
from ogm_lightning.models.cell_fused import CausalLSTMFunction, GHUFunction


def _cell_and_inputs(dtype: torch.dtype, batch: int = 2, mixed: bool = True):
    torch.manual_seed(3)
    cell = CausalLSTMCell(5, 4, 6 if mixed else 4, filter_size=3).to(dtype)
    for p in cell.parameters():  # wider than the default init, so every gate is exercised
        p.data.uniform_(-0.6, 0.6)
    shapes = (5, 4, 4, 6 if mixed else 4)
    inputs = [torch.randn(batch, n, 5, 6, dtype=dtype, requires_grad=True) for n in shapes]
    return cell, inputs


def test_fused_step_passes_gradcheck_in_float64() -> None:
    cell, (x, h, c, m) = _cell_and_inputs(torch.float64, batch=1)
    params = [t.detach().clone().requires_grad_() for t in cell.parameters()]
    # parameter order of the cell's convs: x, h, c, m, c2m, om, cell (weight, bias each)
    assert [n for n, _ in cell.named_parameters()][:2] == ["conv_x.weight", "conv_x.bias"]

    def fn(*args):
        return CausalLSTMFunction.apply(*args, cell.forget_bias)

    assert torch.autograd.gradcheck(fn, (x, h, c, m, *params), eps=1e-6, atol=1e-7)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_step_equals_the_plain_step(dtype: torch.dtype) -> None:
    cell, inputs = _cell_and_inputs(dtype)
    # the same sums in another order: a few ulps per term of the widest convolution (6 channels x
    # 3x3 taps); a parameter's gradient also sums over the batch and the 5x6 grid
    terms = 6 * 3**2
    positions = inputs[0].shape[0] * 5 * 6
    plain = cell.forward_plain(*inputs)
    fused = cell.forward_fused(*inputs)
    weights = [torch.randn_like(t) for t in plain]
    wrt = [*inputs, *cell.parameters()]
    g_plain = torch.autograd.grad(sum((t * w).sum() for t, w in zip(plain, weights)), wrt)
    g_fused = torch.autograd.grad(sum((t * w).sum() for t, w in zip(fused, weights)), wrt)
    for a, b in zip(fused, plain):
        assert_float_close(a, b, terms=terms)
    for a, b in zip(g_fused, g_plain):
        assert_float_close(a, b, terms=terms * positions)


def test_fused_step_with_unused_outputs_and_inputs_without_grad() -> None:
    # only h' reaches the loss, and x, c carry no gradient (a first step from zero states)
    cell, (x, h, c, m) = _cell_and_inputs(torch.float64)
    x, c = x.detach(), c.detach()
    wrt = [h, m, *cell.parameters()]
    g_plain = torch.autograd.grad(cell.forward_plain(x, h, c, m)[0].sum(), wrt)
    g_fused = torch.autograd.grad(cell.forward_fused(x, h, c, m)[0].sum(), wrt)
    for a, b in zip(g_fused, g_plain):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


def test_the_cell_falls_back_to_the_plain_step_where_it_must() -> None:
    cell, inputs = _cell_and_inputs(torch.float32)
    assert cell.fused and cell._can_fuse(inputs[0])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert not cell._can_fuse(inputs[0])
        h, _, _ = cell(*inputs)
    assert h.dtype == torch.bfloat16  # the plain step ran under autocast
    normed = CausalLSTMCell(5, 4, 6, filter_size=3, layer_norm=True)
    assert not normed._can_fuse(inputs[0])
    out = cell(*inputs)
    assert out[0].grad_fn is not None and "CausalLSTMFunction" in type(out[0].grad_fn).__name__


def test_fused_ghu_passes_gradcheck_and_equals_the_plain_update() -> None:
    torch.manual_seed(4)
    ghu = GHU(3, filter_size=3).double()
    for p in ghu.parameters():
        p.data.uniform_(-0.6, 0.6)
    x, z = (torch.randn(2, 3, 5, 6, dtype=torch.float64, requires_grad=True) for _ in range(2))
    params = [t.detach().clone().requires_grad_() for t in ghu.parameters()]
    assert [n for n, _ in ghu.named_parameters()] == [
        "conv_x.weight", "conv_x.bias", "conv_z.weight", "conv_z.bias"
    ]  # fmt: skip
    assert torch.autograd.gradcheck(GHUFunction.apply, (x, z, *params), eps=1e-6, atol=1e-7)
    plain, fused = ghu.forward_plain(x, z), ghu(x, z)
    assert "GHUFunction" in type(fused.grad_fn).__name__
    torch.testing.assert_close(fused, plain, rtol=1e-12, atol=1e-12)
    w = torch.randn_like(plain)
    wrt = [x, z, *ghu.parameters()]
    for a, b in zip(
        torch.autograd.grad((fused * w).sum(), wrt), torch.autograd.grad((plain * w).sum(), wrt)
    ):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
