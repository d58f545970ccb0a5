"""One autograd node per Causal LSTM step, with a hand-written backward.

The plain cell (:meth:`CausalLSTMCell.forward`) leaves autograd to record ~40 nodes per step: every
``chunk`` of a fused gate convolution costs a ``cat`` in the backward (stitching the gate
gradients back together), the ``cat`` before the 1×1 cell convolution costs a copy in both
directions, and each gate's sum, activation and product allocates a tensor. Here the seven
convolutions run inside one :class:`torch.autograd.Function`:

* the forward writes the gate activations in place (no autograd temporaries) and ``c'``, ``m'``
  straight into the two halves of the 1×1 convolution's input;
* the backward writes the gate pre-activation gradients into one buffer per convolution, laid out
  as that convolution's output channels (so no ``cat``), and calls ``convolution_backward``
  directly.

The maths are those of the plain cell, operation for operation (only the order of a few float
additions differs); ``tests/models/test_cell_fused.py`` checks it against the plain cell with
``gradcheck`` in float64 and to float rounding in float32.
"""

from __future__ import annotations

import torch
from torch import Tensor

_conv_bwd = torch.ops.aten.convolution_backward.default


def _conv(x: Tensor, w: Tensor, b: Tensor) -> Tensor:
    return torch.nn.functional.conv2d(x, w, b, padding=w.shape[-1] // 2)


def _conv_grad(
    grad: Tensor, x: Tensor, w: Tensor, need_input: bool
) -> tuple[Tensor | None, Tensor, Tensor]:
    """``(d input, d weight, d bias)`` of ``conv2d(x, w, b, padding=k // 2)`` for ``grad``."""
    pad = w.shape[-1] // 2
    gi, gw, gb = _conv_bwd(
        grad, x, w, [w.shape[0]], [1, 1], [pad, pad], [1, 1], False, [0, 0], 1,
        [need_input, True, True],
    )  # fmt: skip
    return gi, gw, gb


def _sigmoid_grad(g: Tensor, s: Tensor, out: Tensor) -> Tensor:
    # g * s * (1 - s), the same as torch's sigmoid_backward
    return torch.ops.aten.sigmoid_backward.grad_input(g, s, grad_input=out)


def _tanh_grad(g: Tensor, t: Tensor, out: Tensor) -> Tensor:
    return torch.ops.aten.tanh_backward.grad_input(g, t, grad_input=out)


class CausalLSTMFunction(torch.autograd.Function):
    """``(x, h, c, m, 14 conv weights/biases, forget_bias) -> (h', c', m')``.

    Shapes as in :class:`~ogm_lightning.models.cells.CausalLSTMCell` (no layer norm): ``x:
    (B, C_x, H, W)``, ``h, c: (B, N, H, W)``, ``m: (B, C_m, H, W)``; outputs ``(B, N, H, W)``.
    Weights in the order ``x, h, c, m, c2m, om, cell`` of the cell's convolutions.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, x, h, c, m, wx, bx, wh, bh, wc, bc, wm, bm, wc2m, bc2m, wom, bom, wcell, bcell, fb
    ):
        n = wh.shape[1]
        ix, gx, fx, ox, ix2, gx2, fx2 = _conv(x, wx, bx).chunk(7, 1)
        ih, gh, fh, oh = _conv(h, wh, bh).chunk(4, 1)
        ic, gc, fc = _conv(c, wc, bc).chunk(3, 1)
        im, fm, mm = _conv(m, wm, bm).chunk(3, 1)
        i = torch.add(ix, ih).add_(ic).sigmoid_()
        f = torch.add(fx, fh).add_(fc).add_(fb).sigmoid_()
        g = torch.add(gx, gh).add_(gc).tanh_()
        b, _, hh, ww = c.shape
        cm = c.new_empty(b, 2 * n, hh, ww)
        c_new, m_new = cm[:, :n], cm[:, n:]
        torch.mul(f, c, out=c_new).addcmul_(i, g)
        ic2, gc2, fc2, oc = _conv(c_new, wc2m, bc2m).chunk(4, 1)
        ii = torch.add(ic2, ix2).add_(im).sigmoid_()
        ff = torch.add(fc2, fx2).add_(fm).add_(fb).sigmoid_()
        gg = torch.add(gc2, gx2).tanh_()
        tm = torch.tanh(mm)
        torch.mul(ff, tm, out=m_new).addcmul_(ii, gg)
        o = torch.add(ox, oh).add_(oc).add_(_conv(m_new, wom, bom)).tanh_()
        tc = _conv(cm, wcell, bcell).tanh_()
        h_new = o * tc
        ctx.save_for_backward(
            x, h, c, m, wx, wh, wc, wm, wc2m, wom, wcell, i, f, g, cm, ii, ff, gg, tm, o, tc
        )
        c_out, m_out = c_new.contiguous(), m_new.contiguous()
        return h_new, c_out, m_out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dh, dc_out, dm_out):  # type: ignore[override]
        (x, h, c, m, wx, wh, wc, wm, wc2m, wom, wcell, i, f, g, cm, ii, ff, gg, tm, o, tc) = (
            ctx.saved_tensors
        )
        need = ctx.needs_input_grad
        n = h.shape[1]
        c_new, m_new = cm[:, :n], cm[:, n:]
        # h' = o * tanh(cell(cm))
        dpcell = _tanh_grad(dh * o, tc, torch.empty_like(tc))
        dcm, dwcell, dbcell = _conv_grad(dpcell, cm, wcell, True)
        dpx = torch.empty(x.shape[0], 7 * n, *x.shape[2:], dtype=x.dtype, device=x.device)
        dpc2m = torch.empty_like(dpx[:, : 4 * n])
        dpm = torch.empty(m.shape[0], 3 * n, *m.shape[2:], dtype=m.dtype, device=m.device)
        d_o = _tanh_grad(dh * tc, o, dpc2m[:, 3 * n :])  # o's pre-activation
        dm_new = dcm[:, n:].add_(dm_out)
        dm_in_om, dwom, dbom = _conv_grad(d_o, m_new, wom, True)
        dm_new.add_(dm_in_om)
        # m' = ff * tanh(mm) + ii * gg
        d_ii = _sigmoid_grad(dm_new * gg, ii, dpc2m[:, :n])
        _tanh_grad(dm_new * ii, gg, dpc2m[:, n : 2 * n])
        d_ff = _sigmoid_grad(dm_new * tm, ff, dpc2m[:, 2 * n : 3 * n])
        _tanh_grad(dm_new * ff, tm, dpm[:, 2 * n :])
        dpm[:, :n].copy_(d_ii)
        dpm[:, n : 2 * n].copy_(d_ff)
        dc_new_c2m, dwc2m, dbc2m = _conv_grad(dpc2m, c_new, wc2m, True)
        dc_new = dcm[:, :n].add_(dc_out).add_(dc_new_c2m)
        # c' = f * c + i * g
        _sigmoid_grad(dc_new * g, i, dpx[:, :n])
        _tanh_grad(dc_new * i, g, dpx[:, n : 2 * n])
        _sigmoid_grad(dc_new * c, f, dpx[:, 2 * n : 3 * n])
        dpx[:, 3 * n : 4 * n].copy_(d_o)
        dpx[:, 4 * n :].copy_(dpc2m[:, : 3 * n])
        dph = dpx[:, : 4 * n].contiguous()
        dpc = dpx[:, : 3 * n].contiguous()
        dx, dwx, dbx = _conv_grad(dpx, x, wx, need[0])
        dh_in, dwh, dbh = _conv_grad(dph, h, wh, need[1])
        dc_in, dwc, dbc = _conv_grad(dpc, c, wc, need[2])
        dm_in, dwm, dbm = _conv_grad(dpm, m, wm, need[3])
        if need[2]:
            dc_in = dc_in.addcmul_(dc_new, f)
        return (
            dx, dh_in, dc_in, dm_in, dwx, dbx, dwh, dbh, dwc, dbc, dwm, dbm,
            dwc2m, dbc2m, dwom, dbom, dwcell, dbcell, None,
        )  # fmt: skip


class GHUFunction(torch.autograd.Function):
    """``(x, z, wx, bx, wz, bz) -> z'`` of :class:`~ogm_lightning.models.cells.GHU` (no layer
    norm): ``p, u = chunk(conv_x(x) + conv_z(z))``, ``z' = σ(u) tanh(p) + (1 − σ(u)) z``; all
    ``(B, C, H, W)``."""

    @staticmethod
    def forward(ctx, x, z, wx, bx, wz, bz):  # type: ignore[override]
        pre = _conv(x, wx, bx).add_(_conv(z, wz, bz))
        p, u = pre.chunk(2, 1)
        tp = p.tanh_()
        su = u.sigmoid_()
        out = torch.rsub(su, 1).mul_(z).addcmul_(su, tp)
        ctx.save_for_backward(x, z, wx, wz, pre)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dout):  # type: ignore[override]
        x, z, wx, wz, act = ctx.saved_tensors
        need = ctx.needs_input_grad
        n = z.shape[1]
        tp, su = act[:, :n], act[:, n:]
        dpre = torch.empty_like(act)
        _tanh_grad(dout * su, tp, dpre[:, :n])
        _sigmoid_grad(dout * (tp - z), su, dpre[:, n:])
        dx, dwx, dbx = _conv_grad(dpre, x, wx, need[0])
        dz, dwz, dbz = _conv_grad(dpre, z, wz, need[1])
        if need[1]:
            dz = dz.addcmul_(dout, torch.rsub(su, 1))
        return dx, dz, dwx, dbx, dwz, dbz
