r"""The separable log-domain Sinkhorn solver on regular grids (see :mod:`.sinkhorn` for the
divergence, its conventions and the losses built on it).

The soft-min :math:`-\varepsilon \log \sum_{r,c} \exp(h_{rc} - C((i,j),(r,c))/\varepsilon)`
factorises into a 1-D log-sum-exp along each row against a ``(W, W)`` kernel, then one along each
column against a ``(H, H)`` kernel. Two ways to evaluate a 1-D log-sum-exp, picked per call:

- **GEMM** while the Gibbs kernel ``exp(-C / eps)`` is representable (``max C / eps`` below ~330
  in float64, ~29 in float32): a row-shifted product against the kernel, ``O(M L)`` exponentials.
- **Dense** chunked log-sum-exp below that (small blurs), ``O(M L^2)`` exponentials. A banded
  variant (skipping kernel blocks provably below float resolution) was tried and left out: at
  blur 0.01 on 128 cells ``exp(-C/eps)`` stays above float32's ``tiny`` out to ~17 cells, and
  per-block bounds on the potentials (which vary like ``C/eps`` themselves) kept 5-7 of 8 column
  blocks, i.e. no measurable gain.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ogm_lightning.errors import ShapeError

from ._validation import real_option

MAX_BLUR = 10.0
"""Largest accepted ``blur`` (in unit-square units, i.e. ``10 * W`` cells). Beyond a few grid widths
the Gibbs kernel is flat over the grid, the divergence carries no shape information, and the float32
debiased sum cancels: blur 1e3 gives -3e-4 and blur 1e9 gives 4096 on 16x16 binary grids, outside
``[0, max cost <= 1]``. A larger blur is a :class:`~ogm_lightning.errors.ConfigError`."""

__all__ = ["MAX_BLUR", "epsilon_schedule", "grid_diameter", "sinkhorn_divergence_grid"]

# Row chunks of the log-sum-exp: small on CPU so the (rows, L, L) block stays in cache (measured
# ~1.7x faster than 16M-element blocks), large on GPU to keep kernel launches few.
_CHUNK_ELEMENTS_CPU = 2**18
_CHUNK_ELEMENTS_GPU = 2**26


def grid_diameter(height: int, width: int) -> float:
    """Diagonal of the bounding box of the cell centres: geomloss' starting blur for the schedule."""
    return math.hypot((height - 1) / height, (width - 1) / width)


def epsilon_schedule(p: int, diameter: float, blur: float, scaling: float) -> list[float]:
    """Temperatures of the annealing, exactly geomloss' ``epsilon_schedule``.

    ``diameter**p``, then ``exp`` of ``arange(p log diameter, p log blur, p log scaling)``, then
    ``blur**p`` (so the first temperature appears twice, as in geomloss).
    """
    return (
        [diameter**p]
        + [
            float(np.exp(e))
            for e in np.arange(p * np.log(diameter), p * np.log(blur), p * np.log(scaling))
        ]
        + [blur**p]
    )


def _half_sq_dist(n: int, device: torch.device) -> torch.Tensor:
    """``(n, n)`` matrix of ``(t_i - t_j)^2 / 2`` for ``t = (k + 0.5) / n``, in float64."""
    t = (torch.arange(n, dtype=torch.float64, device=device) + 0.5) / n
    return (t[:, None] - t[None, :]).square_() / 2


def _exp_floor(dtype: torch.dtype) -> float:
    # exp of values below this would be subnormal: very slow on x86 CPUs and below float
    # resolution relative to the row maximum (which contributes exp(0) = 1) anyway; the +1
    # margin keeps a rounded exp(floor) itself clear of the subnormal range
    return math.log(torch.finfo(dtype).tiny) + 1.0


def _max_kernel_for_matmul(compute: torch.dtype, out: torch.dtype, length: int) -> float:
    """Largest ``kmax = max C / eps`` for which an exp-domain product in ``compute`` is as exact
    as the log-sum-exp in ``out`` precision.

    With each row's maximum shifted to exp(0) = 1 every row sum is at least ``exp(-kmax)``.
    Exponentials are clamped at ``exp(floor)``, ``floor = log(tiny) + 1 + kmax``, so that no
    product with the kernel (>= ``exp(-kmax)``) is subnormal (slow in a CPU GEMM); the clamp adds
    at most ``length * exp(floor)``, a relative ``length * e * tiny * exp(2 kmax)``. Keeping that
    1000x below the machine epsilon of ``out`` gives the bound: about 29 in float32, 337 in
    float64 (for 128 cells and a float32 output).
    """
    tiny = torch.finfo(compute).tiny
    return math.log(1e-3 * torch.finfo(out).eps / (length * math.e * tiny)) / 2


def _lse_rows(h: torch.Tensor, k: torch.Tensor, kmax: float, chunk_elements: int) -> torch.Tensor:
    """``out[m, i] = logsumexp_j(h[m, j] - k[i, j])`` for ``h`` ``(M, L)``, ``k`` ``(L, L)`` float64.

    ``kmax`` is ``k.max()``, passed in so that no device synchronisation is needed. Rows are
    processed in blocks whose temporaries hold about ``chunk_elements`` numbers.
    """
    M, L = h.shape
    compute = None
    # GPUs often run float32 GEMMs in TF32 (Lightning's "high" precision): use float64 there
    if (
        h.dtype == torch.float32
        and h.device.type == "cpu"
        and kmax <= _max_kernel_for_matmul(torch.float32, h.dtype, L)
    ):
        compute = torch.float32
    elif kmax <= _max_kernel_for_matmul(torch.float64, h.dtype, L):
        compute = torch.float64
    if compute is not None:
        # high temperature: the Gibbs kernel exp(-k) is representable, so the sum is a GEMM on
        # row-shifted exponentials -- O(M L) exps instead of O(M L^2)
        kernel_t = torch.exp(-k).to(compute).T
        floor = math.log(torch.finfo(compute).tiny) + 1.0 + kmax
        out = torch.empty_like(h)
        rows = max(1, chunk_elements // L)
        for s in range(0, M, rows):
            hc = h[s : s + rows].to(compute)
            mx = hc.amax(dim=-1, keepdim=True)
            shift = torch.where(torch.isinf(mx), torch.zeros_like(mx), mx)
            e = (hc - shift).clamp_(min=floor).exp_()
            out[s : s + rows] = (e @ kernel_t).log_().add_(mx)
        return out
    floor = _exp_floor(h.dtype)
    k = k.to(h.dtype)
    out = torch.empty_like(h)
    rows = max(1, chunk_elements // (L * L))
    for s in range(0, M, rows):
        blk = h[s : s + rows, None, :] - k  # (r, L, L)
        mx = blk.amax(dim=-1, keepdim=True)
        # a row with no mass at all (-inf everywhere) must stay -inf, not become log(L * tiny)
        shift = torch.where(torch.isinf(mx), torch.zeros_like(mx), mx)
        blk.sub_(shift).clamp_(min=floor).exp_()
        out[s : s + rows] = blk.sum(dim=-1).log_().add_(mx.squeeze(-1))
    return out


def _softmin(
    eps: float,
    h: torch.Tensor,
    cy: torch.Tensor,
    cx: torch.Tensor,
    chunk_elements: int,
) -> torch.Tensor:
    """Soft-min ``-eps log sum_{r,c} exp(h[n, r, c] - C((i, j), (r, c)) / eps)`` on ``(N, H, W)``.

    The squared distance splits into a row and a column part, so the 2-D sum is a 1-D
    log-sum-exp along each row (``(W, W)`` kernel) followed by one along each column.
    """
    N, H, W = h.shape
    # largest entry of (t_i - t_j)^2 / 2 with t = (k + 0.5) / n, known without reading the device
    kx_max = 0.5 * ((W - 1) / W) ** 2 / eps
    ky_max = 0.5 * ((H - 1) / H) ** 2 / eps
    u = _lse_rows(h.reshape(N * H, W), cx / eps, kx_max, chunk_elements).view(N, H, W)
    v = _lse_rows(u.transpose(1, 2).reshape(N * W, H), cy / eps, ky_max, chunk_elements)
    return v.mul_(-eps).view(N, W, H).transpose(1, 2)


def _log_weights(a: torch.Tensor) -> torch.Tensor:
    return torch.where(a > 0, a.log(), torch.full_like(a, -math.inf))


def sinkhorn_divergence_grid(
    a: torch.Tensor,
    b: torch.Tensor,
    *,
    blur: float = 0.01,
    scaling: float = 0.5,
    chunk_elements: int | None = None,
) -> torch.Tensor:
    """Debiased Sinkhorn divergence between measures on a regular grid (the low-level solver).

    Args:
        a, b: ``(N, H, W)`` non-negative weights, each frame summing to 1 (not normalised here;
            see :func:`grid_to_measure`). Gradients flow to both.
        blur: in ``(0, MAX_BLUR]``; ``eps = blur**2`` (a Gaussian blur of ``blur * W`` cells).
        scaling: in (0, 1), ratio of successive blurs of the annealing.
        chunk_elements: size of the blocks of the log-sum-exp (memory/speed trade-off; by
            default small on CPU, large on GPU).

    Returns:
        ``(N,)`` divergences, as geomloss' ``SamplesLoss("sinkhorn", p=2, debias=True)`` on the
        cell centres would return them.
    """
    if a.dim() != 3 or a.shape != b.shape:
        raise ShapeError(
            f"sinkhorn_divergence_grid: a and b must both be (N, H, W), got {tuple(a.shape)} and {tuple(b.shape)}"
        )
    blur = real_option(blur, "blur", "sinkhorn", low=0.0, low_open=True, high=MAX_BLUR)
    scaling = real_option(
        scaling, "scaling", "sinkhorn", low=0.0, high=1.0, low_open=True, high_open=True
    )
    N, H, W = a.shape
    if chunk_elements is None:
        chunk_elements = _CHUNK_ELEMENTS_CPU if a.device.type == "cpu" else _CHUNK_ELEMENTS_GPU
    # a 1x1 grid has diameter 0; any positive start gives the same (zero) divergence
    diameter = grid_diameter(H, W) or blur
    eps_list = epsilon_schedule(2, diameter, blur, scaling)
    cy = _half_sq_dist(H, a.device)
    cx = _half_sq_dist(W, a.device)

    with torch.no_grad():
        a_log, b_log = _log_weights(a.detach()), _log_weights(b.detach())
        # the four problems side by side as (4, N, H, W): potentials [f_ba, g_ab, f_aa, g_bb],
        # each the soft-min over the measure logw[i] of its partner potential pot[partner[i]]
        logw = torch.stack((b_log, a_log, a_log, b_log))
        partner = torch.tensor([1, 0, 2, 3], device=a.device)

        def softmin(eps: float, h: torch.Tensor) -> torch.Tensor:
            return _softmin(eps, h.reshape(-1, H, W), cy, cx, chunk_elements).view(h.shape)

        # on a single grid C_xy = C_yx = C_xx = C_yy, so geomloss' four initial soft-mins are two
        eps = eps_list[0]
        g_ab, f_ba = softmin(eps, torch.stack((a_log, b_log))).unbind(0)
        pot = torch.stack((f_ba, g_ab, g_ab, f_ba))
        for eps in eps_list:
            new = softmin(eps, torch.add(logw, pot[partner], alpha=1.0 / eps))
            pot.add_(new).mul_(0.5)  # geomloss' symmetric (averaged) updates
        # geomloss' "last extrapolation": one plain (not averaged) update at the final eps
        pot = softmin(eps, torch.add(logw, pot[partner], alpha=1.0 / eps))
        f_ba, g_ab, f_aa, g_bb = pot.unbind(0)

    return (a * (f_ba - f_aa)).sum(dim=(1, 2)) + (b * (g_ab - g_bb)).sum(dim=(1, 2))
