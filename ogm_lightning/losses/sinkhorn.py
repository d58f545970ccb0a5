r"""Debiased Sinkhorn divergence between grids, with a separable log-domain solver.

Each frame (one channel of one step of one sample, ``(H, W)``) is read as a discrete measure on
the cell centres of the unit square -- row ``i`` at ``y = (i + 0.5) / H``, column ``j`` at
``x = (j + 0.5) / W`` -- with the cell values (clamped to >= 0) divided by the frame's total mass.
Between two such measures :math:`\alpha, \beta` the loss is geomloss' debiased divergence

.. math::
    S_\varepsilon(\alpha, \beta) = \mathrm{OT}_\varepsilon(\alpha, \beta)
        - \tfrac12 \mathrm{OT}_\varepsilon(\alpha, \alpha) - \tfrac12 \mathrm{OT}_\varepsilon(\beta, \beta),
    \qquad C(x, y) = \tfrac12 |x - y|^2 \;(p = 2),\quad \varepsilon = \text{blur}^2,

the convention of ``geomloss.SamplesLoss("sinkhorn", p=2, blur=blur, scaling=scaling,
debias=True)`` on the cell centres, so values are comparable with it.

**What ``blur`` means in cells.** The Gibbs kernel :math:`\exp(-C/\varepsilon) =
\exp(-|x - y|^2 / (2\,\text{blur}^2))` is a Gaussian of standard deviation ``blur`` in unit-square
units, i.e. ``blur * W`` cells along a row (``blur * H`` down a column). On the 128x128 grids the
study's ``blur = 0.01`` is about 1.3 cells (close to exact transport) and ``blur = 1`` is about 128
cells, the whole grid (the divergence then behaves like a smooth kernel distance, mostly sensitive
to the centres of mass).

**Annealing.** As in geomloss: the temperature starts at ``diameter**2`` (the diagonal of the
bounding box of the cell centres, as geomloss estimates it) and is multiplied by ``scaling**2`` at
each step until ``blur**2``; symmetric (averaged) updates of the four dual potentials
(alpha<->beta, alpha<->alpha, beta<->beta); a final, non-averaged update at ``blur**2``; the value
is ``<alpha, f_ba - f_aa> + <beta, g_ab - g_bb>``. ``scaling`` in (0, 1), 0.5 by default
(geomloss' default): larger values run more iterations and converge more tightly.

**Gradients.** The iterations run without autograd; as in geomloss the gradient is the envelope
theorem's: ``dS/dalpha = f_ba - f_aa`` (and likewise for beta), which autograd carries through the
mass normalisation back to the predictions. It is the exact derivative at convergence; like
geomloss, the annealing runs one iteration per temperature, so at small blurs it matches
geomloss' gradient (to rounding) rather than a finite difference of the returned value.

**Empty frames** (total mass <= ``EMPTY_MASS`` = 1e-6, e.g. an all-free semantic channel) cannot be
normalised. Option ``empty``:

- ``"uniform"`` (default): an empty frame is replaced by the uniform distribution over the cells
  (the measure that carries no information); two empty frames give exactly 0, an empty frame
  against a non-empty one gives ``S(uniform, beta)``. The empty frame itself gets zero gradient
  (its normalisation is undefined); the other frame gets the usual gradient.
- ``"zero"``: a frame pair in which either frame is empty contributes exactly 0 with zero
  gradient (the Sinkhorn term is then silent and, in ``sinkhorn_l1``, the L1 term alone pushes the
  prediction towards the empty target). The mean still counts those frames.

Either way the value and the gradients are finite.

**Cost.** On a regular grid the cost is separable, so the soft-min
:math:`-\varepsilon \log \sum_{r,c} \exp(h_{rc} - C((i,j),(r,c))/\varepsilon)` factorises into a
1-D log-sum-exp along each row against a ``(W, W)`` kernel, then one along each column against a
``(H, H)`` kernel: ``O(H W (H + W))`` per frame instead of ``O((H W)^2)``, batched over all frames
at once and computed in chunks so the memory stays ``O(frames * H * W)``. While the temperature is
high enough for the Gibbs kernel to be representable (``max C / eps`` below ~330, i.e. ``eps``
above ~1.5e-3: the early annealing steps, and every step for ``blur`` >~ 0.04), each 1-D soft-min
is an exact, row-shifted GEMM against ``exp(-C / eps)`` (float64 on GPUs, so TF32 never applies);
below that it is a chunked log-sum-exp. Runs on CPU and CUDA.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ogm_lightning.errors import ConfigError, ShapeError

from ._base import GridLoss
from ._validation import (
    check_pair,
    check_reduction,
    choice_option,
    frame_weight,
    real_option,
    reduce_cells,
    reduce_frames,
)

__all__ = [
    "BACKENDS",
    "EMPTY_MASS",
    "EMPTY_MODES",
    "GEOMLOSS_MAX_CELLS",
    "MAX_BLUR",
    "SinkhornL1Loss",
    "SinkhornLoss",
    "epsilon_schedule",
    "grid_diameter",
    "grid_to_measure",
    "sinkhorn_divergence_geomloss",
    "sinkhorn_divergence_grid",
    "sinkhorn_l1_loss",
    "sinkhorn_loss",
]

EMPTY_MASS = 1e-6
"""Frames whose total mass is at most this are *empty* (see the ``empty`` option)."""

EMPTY_MODES: tuple[str, ...] = ("uniform", "zero")
BACKENDS: tuple[str, ...] = ("grid", "geomloss")

MAX_BLUR = 10.0
"""Largest accepted ``blur`` (in unit-square units, i.e. ``10 * W`` cells). Beyond a few grid widths
the Gibbs kernel is flat over the grid, the divergence carries no shape information, and the float32
debiased sum cancels: blur 1e3 gives -3e-4 and blur 1e9 gives 4096 on 16x16 binary grids, outside
``[0, max cost <= 1]``. A larger blur is a :class:`~ogm_lightning.errors.ConfigError`."""

GEOMLOSS_MAX_CELLS = 64 * 64
"""Largest grid the ``geomloss`` backend accepts: it builds dense ``(H W)^2`` cost matrices."""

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


def sinkhorn_divergence_geomloss(
    a: torch.Tensor, b: torch.Tensor, *, blur: float = 0.01, scaling: float = 0.5
) -> torch.Tensor:
    """Same as :func:`sinkhorn_divergence_grid` through ``geomloss.SamplesLoss`` (tensorized).

    Dense ``(H W)^2`` cost matrices per frame: only for small grids (at most
    ``GEOMLOSS_MAX_CELLS`` cells); needs no pykeops.
    """
    try:
        from geomloss import SamplesLoss
    except ImportError as e:  # pragma: no cover - geomloss is a dependency
        raise ConfigError("loss 'sinkhorn': backend='geomloss' needs the geomloss package") from e
    if a.dim() != 3 or a.shape != b.shape:
        raise ShapeError(
            f"sinkhorn_divergence_geomloss: a and b must both be (N, H, W), got {tuple(a.shape)} and {tuple(b.shape)}"
        )
    N, H, W = a.shape
    if H * W > GEOMLOSS_MAX_CELLS:
        raise ShapeError(
            f"loss 'sinkhorn': backend='geomloss' builds dense ({H * W})^2 cost matrices per frame; "
            f"{H}x{W} grids exceed its limit of {GEOMLOSS_MAX_CELLS} cells -- use backend='grid'"
        )
    ys = (torch.arange(H, dtype=a.dtype, device=a.device) + 0.5) / H
    xs = (torch.arange(W, dtype=a.dtype, device=a.device) + 0.5) / W
    pts = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), dim=-1).reshape(1, H * W, 2)
    pts = pts.expand(N, H * W, 2).contiguous()
    loss = SamplesLoss(
        "sinkhorn", p=2, blur=blur, scaling=scaling, debias=True, backend="tensorized"
    )
    # geomloss switches autograd off and back *on* inside its loop, whatever the caller had
    grad_mode = torch.is_grad_enabled()
    try:
        return loss(a.reshape(N, H * W), pts, b.reshape(N, H * W), pts)
    finally:
        torch.set_grad_enabled(grad_mode)


def grid_to_measure(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalise ``(..., H, W)`` grids to unit mass; return ``(measure, empty)``.

    Values are clamped to >= 0 (mass cannot be negative). Frames with total mass <=
    ``EMPTY_MASS`` are flagged in the boolean ``empty`` ``(...)`` and replaced by the uniform
    measure, with zero gradient (their normalisation is undefined).
    """
    x = x.clamp(min=0.0)
    mass = x.sum(dim=(-2, -1), keepdim=True)
    empty = mass <= EMPTY_MASS
    # divide by 1 where empty so the unused branch stays finite (a NaN there would leak into grads)
    safe = torch.where(empty, torch.ones_like(mass), mass)
    uniform = torch.full_like(x, 1.0 / (x.shape[-1] * x.shape[-2]))
    return torch.where(empty, uniform, x / safe), empty[..., 0, 0]


def _check_sinkhorn_options(
    blur: object, scaling: object, backend: object, empty: object, loss: str
) -> tuple[float, float, str, str]:
    blur = real_option(blur, "blur", loss, low=0.0, low_open=True, high=MAX_BLUR)
    scaling = real_option(
        scaling, "scaling", loss, low=0.0, high=1.0, low_open=True, high_open=True
    )
    backend = choice_option(backend, "backend", loss, BACKENDS)
    empty = choice_option(empty, "empty", loss, EMPTY_MODES)
    return blur, scaling, backend, empty


def _per_frame_sinkhorn(
    pred: torch.Tensor,
    target: torch.Tensor,
    blur: float,
    scaling: float,
    backend: str,
    empty: str,
    chunk_elements: int | None,
) -> torch.Tensor:
    B, T, C, H, W = pred.shape
    dtype = torch.promote_types(torch.promote_types(pred.dtype, target.dtype), torch.float32)
    # the log-domain iterations need at least float32 even under mixed precision
    with torch.autocast(device_type=pred.device.type, enabled=False):
        a, a_empty = grid_to_measure(pred.reshape(B * T * C, H, W).to(dtype))
        b, b_empty = grid_to_measure(target.reshape(B * T * C, H, W).to(dtype))
        if backend == "grid":
            s = sinkhorn_divergence_grid(
                a, b, blur=blur, scaling=scaling, chunk_elements=chunk_elements
            )
        else:
            s = sinkhorn_divergence_geomloss(a, b, blur=blur, scaling=scaling)
    silent = (a_empty & b_empty) if empty == "uniform" else (a_empty | b_empty)
    s = torch.where(silent, torch.zeros_like(s), s)
    return s.view(B, T, C)


def sinkhorn_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    blur: float = 0.01,
    scaling: float = 0.5,
    backend: str = "grid",
    empty: str = "uniform",
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
    chunk_elements: int | None = None,
) -> torch.Tensor:
    """Debiased Sinkhorn divergence between each frame of ``pred`` and of ``target``.

    Args:
        pred, target: ``(B, T, C, H, W)``, values in [0, 1] (negative values count as 0); each
            ``(H, W)`` frame is normalised to unit mass (see the module docstring).
        blur: in ``(0, MAX_BLUR]`` (10), ``eps = blur**2``; ``blur * W`` cells. Default 0.01, the study's setting.
        scaling: ε-scaling ratio in (0, 1), default 0.5 as geomloss.
        backend: ``"grid"`` (separable solver, any size, CPU/GPU) or ``"geomloss"``
            (``SamplesLoss`` tensorized, small grids only).
        empty: ``"uniform"`` or ``"zero"``, the convention for frames without mass.
        weight: optional per-channel ``(C,)`` or per-frame weight broadcastable to ``(B, T, C)``
            multiplying the per-frame divergences.
        reduction: ``"mean"`` -- mean over samples, frames and channels (scalar); ``"none"`` --
            ``(B, T, C)``.
        chunk_elements: block size of the grid solver's log-sum-exp (see
            :func:`sinkhorn_divergence_grid`).
    """
    shape = check_pair(pred, target, "sinkhorn")
    blur, scaling, backend, empty = _check_sinkhorn_options(
        blur, scaling, backend, empty, "sinkhorn"
    )
    check_reduction(reduction, "sinkhorn")
    w = frame_weight(weight, shape, "sinkhorn")
    s = _per_frame_sinkhorn(pred, target, blur, scaling, backend, empty, chunk_elements)
    return reduce_frames(s, w, reduction)


def sinkhorn_l1_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    blur: float = 1.0,
    scaling: float = 0.5,
    l1_weight: float = 1.0,
    backend: str = "grid",
    empty: str = "uniform",
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
    chunk_elements: int | None = None,
) -> torch.Tensor:
    """Sinkhorn + ``l1_weight`` * L1, per frame (the study's composite; its blur was 1).

    The Sinkhorn term sees only normalised shapes; the L1 term restores the scale of the values.
    Options as :func:`sinkhorn_loss`; ``l1_weight >= 0`` (1 by default). ``weight`` is per
    channel / frame and multiplies both terms. Returns a scalar (``"mean"``) or ``(B, T, C)``.
    """
    shape = check_pair(pred, target, "sinkhorn_l1")
    blur, scaling, backend, empty = _check_sinkhorn_options(
        blur, scaling, backend, empty, "sinkhorn_l1"
    )
    l1_weight = real_option(l1_weight, "l1_weight", "sinkhorn_l1", low=0.0)
    check_reduction(reduction, "sinkhorn_l1")
    w = frame_weight(weight, shape, "sinkhorn_l1")
    s = _per_frame_sinkhorn(pred, target, blur, scaling, backend, empty, chunk_elements)
    l1 = reduce_cells((pred - target).abs(), None, "none")
    return reduce_frames(s + l1_weight * l1.to(s.dtype), w, reduction)


class SinkhornLoss(GridLoss):
    """Module form of :func:`sinkhorn_loss` (options ``blur``, ``scaling``, ``backend``, ``empty``)."""

    name = "sinkhorn"
    frame_level = True

    def __init__(
        self,
        *,
        blur: float = 0.01,
        scaling: float = 0.5,
        backend: str = "grid",
        empty: str = "uniform",
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        self.blur, self.scaling, self.backend, self.empty = _check_sinkhorn_options(
            blur, scaling, backend, empty, self.name
        )
        self.reduction = check_reduction(reduction, self.name)

    def check_grid(self, height: int, width: int) -> None:
        if self.backend == "geomloss" and height * width > GEOMLOSS_MAX_CELLS:
            raise ConfigError(
                f"loss {self.name!r}: backend='geomloss' is limited to {GEOMLOSS_MAX_CELLS} cells, "
                f"the grid is {height}x{width}; use backend='grid'"
            )

    def options(self) -> dict[str, object]:
        return {
            "blur": self.blur,
            "scaling": self.scaling,
            "backend": self.backend,
            "empty": self.empty,
        }

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return sinkhorn_loss(
            pred,
            target,
            blur=self.blur,
            scaling=self.scaling,
            backend=self.backend,
            empty=self.empty,
            weight=weight,
            reduction=self.reduction,
        )


class SinkhornL1Loss(SinkhornLoss):
    """Module form of :func:`sinkhorn_l1_loss` (options of :class:`SinkhornLoss` + ``l1_weight``)."""

    name = "sinkhorn_l1"

    def __init__(
        self,
        *,
        blur: float = 1.0,
        scaling: float = 0.5,
        l1_weight: float = 1.0,
        backend: str = "grid",
        empty: str = "uniform",
        reduction: str = "mean",
    ) -> None:
        super().__init__(
            blur=blur, scaling=scaling, backend=backend, empty=empty, reduction=reduction
        )
        self.l1_weight = real_option(l1_weight, "l1_weight", self.name, low=0.0)

    def options(self) -> dict[str, object]:
        return {**super().options(), "l1_weight": self.l1_weight}

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return sinkhorn_l1_loss(
            pred,
            target,
            blur=self.blur,
            scaling=self.scaling,
            l1_weight=self.l1_weight,
            backend=self.backend,
            empty=self.empty,
            weight=weight,
            reduction=self.reduction,
        )
