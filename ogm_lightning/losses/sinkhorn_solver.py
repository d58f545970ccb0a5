r"""The separable log-domain Sinkhorn solver on regular grids (see :mod:`.sinkhorn` for the
divergence, its conventions and the losses built on it).

The soft-min :math:`-\varepsilon \log \sum_{r,c} \exp(h_{rc} - C((i,j),(r,c))/\varepsilon)`
factorises into a 1-D log-sum-exp along each row against a ``(W, W)`` kernel, then one along each
column against a ``(H, H)`` kernel (``logsumexp_j(h_j - alpha (i - j)^2)``, see :func:`_lse`). Four
exact ways to evaluate it, picked per call from ``alpha`` alone:

- **GEMM** while the Gibbs kernel ``exp(-C / eps)`` is representable (``max C / eps`` below ~29 in
  float32 on CPU, ~337 in float64): a shifted exp-domain product against the kernel, ``O(M L)``
  exponentials. Columns are summed by a left product, without transposing the frames.
- **Tilted tiles** below that (blur under ~0.04 on 128 cells): the kernel is cut into
  ``tile x tile`` tiles; around the tile centres ``(i - j)^2`` splits into a dense centre row, a
  per-cell constant and a tilt ``exp(2 alpha a b)`` that float64 represents exactly, so each tile
  is again a GEMM and a row costs ``2 L / tile`` exponentials per cell instead of ``L``
  (4 x 4 tiles of 32 cells at the study's blur 0.01 on 128 cells).
- **Dense** chunked log-sum-exp at tiny blurs (below ~0.001 on 128 cells, tiles under 8 cells):
  ``O(M L^2)`` exponentials.

A banded variant (skipping kernel blocks provably below float resolution) was tried and left out:
at blur 0.01 on 128 cells per-block bounds on the potentials (which vary like ``C/eps``
themselves) kept 5-7 of 8 column blocks, i.e. no measurable gain. The tiles skip nothing: they
change only how the same sum is computed.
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


def _exp_floor(dtype: torch.dtype) -> float:
    # exp of values below this would be subnormal: very slow on x86 CPUs and below float
    # resolution relative to the row maximum (which contributes exp(0) = 1) anyway; the +1
    # margin keeps a rounded exp(floor) itself clear of the subnormal range
    return math.log(torch.finfo(dtype).tiny) + 1.0


def _max_kernel_for_matmul(compute: torch.dtype, out: torch.dtype, length: int) -> float:
    """Largest log-range ``kmax`` of a kernel in ``[exp(-kmax), 1]`` for which an exp-domain
    product in ``compute`` is as exact as the log-sum-exp in ``out`` precision.

    With each row's maximum shifted to exp(0) = 1 every row sum is at least ``exp(-kmax)``.
    Exponentials are clamped at ``exp(floor)``, ``floor = log(tiny) + 1 + kmax``, so that no
    product with the kernel (>= ``exp(-kmax)``) is subnormal (slow in a CPU GEMM); the clamp adds
    at most ``length * exp(floor)``, a relative ``length * e * tiny * exp(2 kmax)``. Keeping that
    1000x below the machine epsilon of ``out`` gives the bound: about 29 in float32, 337 in
    float64 (for 128 cells and a float32 output).
    """
    tiny = torch.finfo(compute).tiny
    return math.log(1e-3 * torch.finfo(out).eps / (length * math.e * tiny)) / 2


def _tile_size(alpha: float, length: int, bound: float) -> int:
    """Largest tile side ``B`` whose tilt ``exp(2 alpha a b)`` spans at most ``exp(-bound)..1``.

    With ``|a|, |b| <= (B - 1) / 2`` (offsets from the tile centres) the tilt spans
    ``alpha (B - 1)^2`` in log; ``B`` is then evened out over the tiles.
    """
    b_max = min(length, int(math.sqrt(bound / alpha)) + 1)
    tiles = -(-length // b_max)
    return -(-length // tiles)


def _kernel_exponent(alpha: float, length: int, device: torch.device) -> torch.Tensor:
    """The ``(L, L)`` float64 matrix ``alpha (i - j)^2`` (``C / eps`` in cell offsets)."""
    t = torch.arange(length, dtype=torch.float64, device=device)
    return alpha * (t[:, None] - t[None, :]).square()


def _gibbs(alpha: float, length: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """The symmetric ``(L, L)`` Gibbs kernel ``exp(-alpha (i - j)^2)``, built in float64."""
    return torch.exp(-_kernel_exponent(alpha, length, device)).to(dtype)


def _shift(mx: torch.Tensor) -> torch.Tensor:
    # a row with no mass at all (-inf everywhere) must stay -inf, not become finite: shift it by 0
    return torch.where(torch.isinf(mx), torch.zeros_like(mx), mx)


def _lse_gemm(
    h: torch.Tensor, alpha: float, compute: torch.dtype, out: torch.Tensor, chunk: int
) -> None:
    """The high-temperature case: a shifted exp-domain GEMM against the Gibbs kernel.

    ``h`` is ``(M, L)`` with the sum along each row (``exp(h) @ K``) or ``(N, L, W)`` with the
    sum along dim 1 of each frame (columns: ``K @ exp(h)``, no transpose). The
    shift is the maximum along the summed axis, the exponentials are clamped at ``exp(floor)``
    (see :func:`_max_kernel_for_matmul`) and ``out`` (``h``'s shape and dtype) is filled.
    """
    length = h.shape[1]
    kernel = _gibbs(alpha, length, compute, h.device)
    floor = _exp_floor(compute) + alpha * (length - 1) ** 2
    step = max(1, chunk // (h[0].numel() if h.dim() == 3 else length))
    same = compute == h.dtype
    for s in range(0, h.shape[0], step):
        hc, oc = h[s : s + step], out[s : s + step]
        mx = hc.amax(dim=-1 if h.dim() == 2 else 1, keepdim=True)
        e = (hc.to(compute) - _shift(mx).to(compute)).clamp_(min=floor).exp_()
        if same:
            if h.dim() == 2:
                torch.mm(e, kernel, out=oc)
            else:
                torch.matmul(kernel, e, out=oc)
            oc.log_().add_(mx)
        else:  # log and shift in the compute precision: the sums may be below the output's range
            prod = e @ kernel if h.dim() == 2 else torch.matmul(kernel, e)
            oc.copy_(prod.log_().add_(mx))


# tiles whose log-sum lies more than this below a row's largest add under 4e-18 of it (below
# float64 resolution); clamping there keeps the exponentials clear of the slow subnormal range
_TILE_COMBINE_FLOOR = -40.0


def _logsumexp_tiles(part: torch.Tensor) -> torch.Tensor:
    """``logsumexp`` over dim 2 of ``(I, r, J, a)`` tile partials, without subnormal exps."""
    mx = part.amax(dim=2, keepdim=True)
    total = (part - _shift(mx)).clamp_(min=_TILE_COMBINE_FLOOR).exp_().sum(dim=2)
    return total.log_().add_(mx.squeeze(2))


def _lse_tiles(
    h: torch.Tensor, alpha: float, tile: int, out: torch.Tensor, chunk_elements: int
) -> None:
    """Exact row log-sum-exp through float64 GEMMs on ``tile x tile`` tiles of the kernel.

    Both axes are cut into tiles of ``tile`` cells with centres ``c_I``. For an output cell
    ``i = c_I + a`` and an input cell ``j = c_J + b``,
    ``h_j - alpha (i - j)^2 = g_j + 2 alpha a b + c_{IJa}``, with ``g_j = h_j - alpha (c_I - j)^2``
    (the dense kernel row of the tile centre) and ``c_{IJa} = -alpha a^2 + 2 alpha a (c_J - c_I)``.
    Each tile is then one row-shifted product of ``exp(g)`` against the same ``(tile, tile)``
    tilt ``exp(2 alpha a b)``, whose log-range ``alpha (tile - 1)^2`` :func:`_tile_size` keeps
    inside float64's exact range, and the tiles of a row are combined by a log-sum-exp.
    Exponentials per output cell: ``2 L / tile`` instead of ``L``. ``h`` and ``out``: ``(M, L)``.
    """
    M, L = h.shape
    f64 = torch.float64
    tiles = -(-L // tile)
    padded = tiles * tile
    x = torch.arange(padded, dtype=f64, device=h.device)
    a = torch.arange(tile, dtype=f64, device=h.device) - (tile - 1) / 2
    centres = torch.arange(tiles, dtype=f64, device=h.device) * tile + (tile - 1) / 2
    half_range = alpha * (tile - 1) ** 2 / 2
    centre_rows = alpha * (centres[:, None] - x[None, :]).square()  # (tiles, padded)
    # the tilt scaled into [exp(-2 R), 1]; R is added back in the per-cell constant
    tilt = torch.exp(2 * alpha * a[:, None] * a[None, :] - half_range)  # (tile b, tile a)
    offsets = centres[None, :, None] - centres[:, None, None]  # (I, J, 1): c_J - c_I
    const = (-alpha * a.square() + 2 * alpha * a * offsets + half_range)[:, None]  # (I, 1, J, a)
    floor = _exp_floor(f64) + 2 * half_range
    if padded > L:
        h = torch.nn.functional.pad(h, (0, padded - L), value=-math.inf)
    rows = max(1, chunk_elements // (tiles * padded))
    for s in range(0, M, rows):
        g = h[None, s : s + rows].to(f64) - centre_rows[:, None, :]  # (I, r, padded)
        g = g.view(tiles, -1, tiles, tile)  # (I, r, J, b)
        mx = g.amax(dim=-1, keepdim=True)
        e = g.sub_(_shift(mx)).clamp_(min=floor).exp_()
        part = (e @ tilt).log_().add_(mx).add_(const)  # (I, r, J, a)
        res = _logsumexp_tiles(part)  # (I, r, a)
        out[s : s + rows] = res.permute(1, 0, 2).reshape(-1, padded)[:, :L]


def _lse_dense(h: torch.Tensor, alpha: float, out: torch.Tensor, chunk_elements: int) -> None:
    """Chunked log-sum-exp over whole rows, ``O(M L^2)`` exponentials (the tiny-blur fallback)."""
    M, L = h.shape
    k = _kernel_exponent(alpha, L, h.device).to(h.dtype)
    floor = _exp_floor(h.dtype)
    rows = max(1, chunk_elements // (L * L))
    for s in range(0, M, rows):
        blk = h[s : s + rows, None, :] - k  # (r, L, L)
        mx = blk.amax(dim=-1, keepdim=True)
        blk.sub_(_shift(mx)).clamp_(min=floor).exp_()
        out[s : s + rows] = blk.sum(dim=-1).log_().add_(mx.squeeze(-1))


# below this tile size the float64 tile products cost more than float32 dense rows
_MIN_TILE = 8


def _lse_method(
    alpha: float, length: int, dtype: torch.dtype, device: torch.device
) -> tuple[str, int]:
    """Which 1-D log-sum-exp evaluates ``logsumexp_j(h_j - alpha (i - j)^2)``, and its tile."""
    kmax = alpha * (length - 1) ** 2
    # GPUs often run float32 GEMMs in TF32 (Lightning's "high" precision): use float64 there
    if (
        dtype == torch.float32
        and device.type == "cpu"
        and kmax <= _max_kernel_for_matmul(torch.float32, dtype, length)
    ):
        return "gemm32", length
    bound = _max_kernel_for_matmul(torch.float64, dtype, length)
    if kmax <= bound:
        return "gemm64", length
    tile = _tile_size(alpha, length, bound)
    if tile >= min(_MIN_TILE, length):
        return "tiles", tile
    return "dense", 1


def _lse(h: torch.Tensor, alpha: float, out: torch.Tensor, chunk_elements: int) -> None:
    """``out[..., i, :] = logsumexp_j(h[..., j, :] - alpha (i - j)^2)`` along a grid axis.

    ``h``: ``(M, L)`` (the sum along rows, ``L`` last) or ``(N, L, W)`` (the sum along dim 1,
    the columns of ``N`` frames); ``out`` the same shape and dtype, filled in place. Four exact
    evaluations, picked from ``alpha`` alone (no device synchronisation):

    - ``gemm32`` (CPU float32, ``alpha (L-1)^2`` below ~29) and ``gemm64`` (below ~337): one
      shifted exp-domain GEMM against the Gibbs kernel, in that precision, no transposes;
    - ``tiles``: float64 GEMMs on tiles of the kernel against an exponential tilt
      (:func:`_lse_tiles`), 4 x 4 tiles of 32 cells at the study's blur 0.01 on 128 cells;
    - ``dense``: rows of ``L`` exponentials per output cell, below blur ~0.001 on 128 cells.

    Temporaries hold about ``chunk_elements`` numbers.
    """
    length = h.shape[1]
    method, tile = _lse_method(alpha, length, h.dtype, h.device)
    if method in ("gemm32", "gemm64"):
        compute = torch.float32 if method == "gemm32" else torch.float64
        _lse_gemm(h, alpha, compute, out, chunk_elements)
        return
    if h.dim() == 3:  # columns: through rows of the transposed frames
        n, _, w = h.shape
        rows = torch.empty(n * w, length, dtype=h.dtype, device=h.device)
        _lse(h.transpose(1, 2).reshape(n * w, length), alpha, rows, chunk_elements)
        out.copy_(rows.view(n, w, length).transpose(1, 2))
    elif method == "tiles":
        _lse_tiles(h, alpha, tile, out, chunk_elements)
    else:
        _lse_dense(h, alpha, out, chunk_elements)


def _softmin(
    eps: float, h: torch.Tensor, out: torch.Tensor, work: torch.Tensor, chunk_elements: int
) -> torch.Tensor:
    """Soft-min ``-eps log sum_{r,c} exp(h[n, r, c] - C((i, j), (r, c)) / eps)`` on ``(N, H, W)``.

    ``C = |x - y|^2 / 2`` on the cell centres ``((k + 0.5) / n)``; it splits into a row and a
    column part, so the 2-D sum is a 1-D log-sum-exp along each row (``alpha = 1 / (2 W^2 eps)``
    per squared cell offset) followed by one along each column. ``out`` and ``work`` are
    contiguous ``(N, H, W)`` buffers of ``h``'s dtype; ``out`` is returned.
    """
    N, H, W = h.shape
    _lse(h.reshape(N * H, W), 1.0 / (2 * W * W * eps), work.view(N * H, W), chunk_elements)
    _lse(work, 1.0 / (2 * H * H * eps), out, chunk_elements)
    return out.mul_(-eps)


# which potential each of the four problems [f_ba, g_ab, f_aa, g_bb] soft-mins (see below)
_PARTNER = (1, 0, 2, 3)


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

    with torch.no_grad():
        a_log, b_log = _log_weights(a.detach()), _log_weights(b.detach())
        # the four problems side by side as (4, N, H, W): potentials [f_ba, g_ab, f_aa, g_bb],
        # each the soft-min over the measure logw[i] of its partner potential pot[PARTNER[i]]
        logw = torch.stack((b_log, a_log, a_log, b_log))
        h, new, work = (torch.empty_like(logw) for _ in range(3))

        def softmin(eps: float, x: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
            k = x.shape[0] * N
            return _softmin(
                eps,
                x.view(k, H, W),
                out.view(k, H, W),
                work[: x.shape[0]].view(k, H, W),
                chunk_elements,
            ).view(x.shape)

        def inputs(eps: float) -> torch.Tensor:
            # h[i] = logw[i] + pot[PARTNER[i]] / eps, written in place (no new 4N-frame tensors)
            for i, j in enumerate(_PARTNER):
                torch.add(logw[i], pot[j], alpha=1.0 / eps, out=h[i])
            return h

        # on a single grid C_xy = C_yx = C_xx = C_yy, so geomloss' four initial soft-mins are two
        eps = eps_list[0]
        pot = torch.empty_like(logw)
        torch.stack((a_log, b_log), out=h[:2])
        g_ab, f_ba = softmin(eps, h[:2], new[:2]).unbind(0)
        pot[0], pot[1], pot[2], pot[3] = f_ba, g_ab, g_ab, f_ba
        for eps in eps_list:
            pot.add_(softmin(eps, inputs(eps), new)).mul_(0.5)  # geomloss' symmetric updates
        # geomloss' "last extrapolation": one plain (not averaged) update at the final eps
        pot = softmin(eps, inputs(eps), new)
        f_ba, g_ab, f_aa, g_bb = pot.unbind(0)

    return (a * (f_ba - f_aa)).sum(dim=(1, 2)) + (b * (g_ab - g_bb)).sum(dim=(1, 2))
