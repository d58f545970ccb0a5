"""SSIM loss, applied per frame and channel, computed with matrix products.

The SSIM map uses a Gaussian window of ``window_size`` taps with sigma 1.5 (kornia's and
torchgeometry's fixed sigma, so windows much wider than ~11 change little), data range
``max_val = 1``, ``C1 = (0.01 max_val)^2``, ``C2 = (0.03 max_val)^2``,
``SSIM = num / (den + 1e-12)``, on each channel of each frame on its own. Two library forms, chosen
by ``padding`` (the loss rule follows it unless ``form`` says otherwise):

- ``padding="zeros"``: torchgeometry's ``losses.SSIM`` (the loss the study trained with; paper
  section on losses, study sections 3.3 and 4.1.3): the window is zero-padded at the border and
  the loss is ``clamp(1 - SSIM, 0, 1) / 2`` (``form="torchgeometry"``), in [0, 0.5]. Where
  ``SSIM < 0`` the clamp holds the loss at 0.5 and **no gradient flows** through that cell.
  (torchgeometry has no ``1e-12`` in the denominator; the difference is below float32 rounding.)
- ``padding="reflect"``: :func:`kornia.metrics.ssim` / ``kornia.losses.ssim_loss``, reflect
  padding (``'same'``) and ``clamp((1 - SSIM) / 2, 0, 1)`` (``form="half"``), in [0, 1], whose
  gradient never vanishes (``SSIM >= -1``).

``form="one_minus"`` gives ``clamp(1 - SSIM, 0, 2)``, twice kornia's form. The tests check both
paddings against a direct ``conv2d`` and kornia, gradients included.

**How it is computed.** The separable Gaussian filter with either padding is a linear map along
each axis, i.e. a banded ``(H, H)`` matrix ``A_H`` (and ``A_W``): for reflect padding the taps
that fall outside are folded back into the band, for zero padding they are dropped;
``filter(X) = A_H X A_W^T``. The five moment maps (``x, y, x^2, y^2, xy``) of all frames are
filtered by two batched GEMMs; the elementwise SSIM tail and its hand-written backward
(``ssim_map`` is a :class:`torch.autograd.Function`) run in few passes, and the backward filters
the five cotangent maps with the transposed band matrices. Inputs in half precision are computed
in float32 with autocast off (moments of half-precision grids lose too many digits).

The map is averaged over the cells of each frame, giving per-frame values ``(B, T, C)``.
"""

from __future__ import annotations

import torch

from ogm_lightning.errors import ConfigError

from ._base import GridLoss
from ._validation import (
    bool_option,
    check_reduction,
    checked_shape,
    choice_option,
    frame_weight,
    real_option,
    reduce_frames,
)

__all__ = [
    "SSIM_FORMS",
    "SSIM_PADDINGS",
    "SSIMLoss",
    "check_window_size",
    "filter_matrix",
    "ssim_loss",
    "ssim_map",
]

SSIM_FORMS: tuple[str, ...] = ("half", "one_minus", "torchgeometry")
"""``half``: kornia's ``clamp((1 - SSIM) / 2, 0, 1)``; ``one_minus``: ``clamp(1 - SSIM, 0, 2)``;
``torchgeometry``: ``clamp(1 - SSIM, 0, 1) / 2`` (zero gradient where SSIM < 0)."""

SSIM_PADDINGS: tuple[str, ...] = ("zeros", "reflect")
"""``zeros``: torchgeometry's (the study's) border; ``reflect``: kornia's."""

_DEFAULT_FORM = {"zeros": "torchgeometry", "reflect": "half"}


SIGMA = 1.5
"""Standard deviation of the Gaussian window in cells (kornia's and torchgeometry's)."""

_EPS = 1e-12  # kornia's eps in the denominator


_MATRICES: dict[tuple[int, int, str, torch.dtype], torch.Tensor] = {}


def _filter_matrix_cached(
    n: int, window_size: int, dtype: torch.dtype, padding: str = "reflect"
) -> torch.Tensor:
    key = (n, window_size, padding, dtype)
    if key not in _MATRICES:
        _MATRICES[key] = _build_filter_matrix(n, window_size, padding).to(dtype)
    return _MATRICES[key]


def _build_filter_matrix(n: int, window_size: int, padding: str = "reflect") -> torch.Tensor:
    r = window_size // 2
    x = torch.arange(window_size, dtype=torch.float64) - r
    g = torch.exp(-(x**2) / (2 * SIGMA**2))
    g = g / g.sum()
    rows = torch.arange(n)[:, None].expand(n, window_size)
    src = rows + torch.arange(window_size)[None, :] - r
    taps = g.expand(n, window_size)
    if padding == "zeros":
        # zero padding: taps outside the grid multiply zeros, so they are dropped
        inside = (src >= 0) & (src <= n - 1)
        rows, src, taps = rows[inside], src[inside], taps[inside]
    else:
        # reflect padding without repeating the edge cell: -1 -> 1, n -> n - 2 (needs r < n)
        src = torch.where(src < 0, -src, src)
        src = torch.where(src > n - 1, 2 * (n - 1) - src, src)
    a = torch.zeros(n, n, dtype=torch.float64)
    a.index_put_((rows.reshape(-1), src.reshape(-1)), taps.reshape(-1), accumulate=True)
    return a


def filter_matrix(
    n: int,
    window_size: int,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
    padding: str = "reflect",
) -> torch.Tensor:
    """``(n, n)`` matrix ``A`` of the 1-D Gaussian filter (sigma 1.5).

    ``(A @ v)[i] = sum_k g[k] v[i + k - r]`` with ``r = window_size // 2`` and ``g`` the
    normalised window, the index reflected at the border (``padding="reflect"``) or the term
    dropped (``"zeros"``); requires ``window_size`` odd and ``r < n``.
    """
    padding = choice_option(padding, "padding", "ssim", SSIM_PADDINGS)
    if window_size // 2 >= n:
        raise ConfigError(
            f"loss 'ssim': window_size {window_size} needs a grid side > {window_size // 2}, got {n}"
        )
    return _filter_matrix_cached(n, window_size, dtype, padding).to(device, copy=True)


def _filter(x: torch.Tensor, a_h: torch.Tensor, a_w_t: torch.Tensor) -> torch.Tensor:
    """``A_H X A_W^T`` for every ``(H, W)`` slice of ``x`` ``(..., H, W)``."""
    H, W = x.shape[-2:]
    y = (x.reshape(-1, W) @ a_w_t).view(x.shape)
    return torch.matmul(a_h, y)


def _moments(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return torch.stack((x, y, x * x, y * y, x * y))


def _forward_tail(m: torch.Tensor, c1: float, c2: float) -> torch.Tensor:
    """SSIM from the five filtered moments ``m = (mu1, mu2, E[x^2], E[y^2], E[xy])``."""
    # kornia's grouping: each variance is formed on its own (E[x^2] - mu^2 cancels)
    mu1, mu2, e11, e22, e12 = m.unbind(0)
    mu1_sq, mu2_sq, mu12 = mu1 * mu1, mu2 * mu2, mu1 * mu2
    num = (2 * mu12 + c1) * (2 * (e12 - mu12) + c2)
    return num / ((mu1_sq + mu2_sq + c1) * ((e11 - mu1_sq) + (e22 - mu2_sq) + c2) + _EPS)


def _backward_tail(m: torch.Tensor, grad: torch.Tensor, c1: float, c2: float) -> torch.Tensor:
    """Cotangents of the moments given the cotangent ``grad`` of SSIM: ``(4, ...)`` for ``mu1,
    mu2, E[x^2] (= that of E[y^2]), E[xy]`` -- one map fewer to filter back.

    With ``A1 = 2 mu1 mu2 + C1``, ``A2 = 2 s12 + C2``, ``B1 = mu1^2 + mu2^2 + C1``, ``B2 = s11 +
    s22 + C2``, ``D = B1 B2 + eps``, ``S = A1 A2 / D``: ``dS/dmu1 = 2 mu2 (A2 - A1) / D + 2 mu1 S
    (B1 - B2) / D`` (``mu1 <-> mu2`` for ``dS/dmu2``), ``dS/dE[x^2] = dS/dE[y^2] = -S B1 / D``,
    ``dS/dE[xy] = 2 A1 / D``.
    """
    mu1, mu2, e11, e22, e12 = m.unbind(0)
    mu1_sq, mu2_sq, mu12 = mu1 * mu1, mu2 * mu2, mu1 * mu2
    a1 = 2 * mu12 + c1
    a2 = 2 * (e12 - mu12) + c2
    b1 = mu1_sq + mu2_sq + c1
    b2 = (e11 - mu1_sq) + (e22 - mu2_sq) + c2
    inv_d = 1.0 / (b1 * b2 + _EPS)
    g = grad * inv_d
    sg = a1 * a2 * inv_d * g  # S * grad / D
    da = (a2 - a1) * g
    db = (b1 - b2) * sg
    d_sq = -b1 * sg
    return torch.stack((2 * (mu2 * da + mu1 * db), 2 * (mu1 * da + mu2 * db), d_sq, 2 * a1 * g))


def _backward_inputs(
    dm: torch.Tensor, x: torch.Tensor, y: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Chain rule through the moments ``(x, y, x^2, y^2, xy)``."""
    return dm[0] + 2 * x * dm[2] + y * dm[3], dm[1] + 2 * y * dm[2] + x * dm[3]


_ELEMENTWISE = {
    "moments": _moments,
    "forward": _forward_tail,
    "backward": _backward_tail,
    "inputs": _backward_inputs,
}
_COMPILED: dict[str, object] = {}


def _elementwise(name: str, fused: bool):  # noqa: ANN202 - returns one of the functions above
    """The elementwise stage ``name``, eager or fused into one kernel by ``torch.compile``."""
    if not fused:
        return _ELEMENTWISE[name]
    if name not in _COMPILED:
        _COMPILED[name] = torch.compile(_ELEMENTWISE[name], dynamic=False)
    return _COMPILED[name]


class _SSIMMap(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, y, a_h, a_w, c1, c2, fused):  # type: ignore[override]
        m = _filter(_elementwise("moments", fused)(x, y), a_h, a_w.T)
        ctx.save_for_backward(x, y, a_h, a_w, m)
        ctx.options = (c1, c2, fused)
        return _elementwise("forward", fused)(m, c1, c2)

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        x, y, a_h, a_w, m = ctx.saved_tensors
        c1, c2, fused = ctx.options
        d = _elementwise("backward", fused)(m, grad.contiguous(), c1, c2)
        dx, dy = _elementwise("inputs", fused)(_filter(d, a_h.T, a_w), x, y)
        return dx, dy, None, None, None, None, None


def ssim_map(
    img1: torch.Tensor,
    img2: torch.Tensor,
    window_size: int,
    max_val: float = 1.0,
    *,
    padding: str = "reflect",
    compile: bool = False,
) -> torch.Tensor:
    """SSIM map of ``(..., H, W)`` images: :func:`kornia.metrics.ssim` (``'same'``) with
    ``padding="reflect"``, torchgeometry's zero-padded map with ``padding="zeros"``.

    Differentiable in both images; computed in float32 (float64 for float64 inputs) with autocast
    off, returned in that dtype. ``compile=True`` fuses each elementwise stage (moments, SSIM,
    its derivative, chain rule) into one kernel with ``torch.compile`` -- the same arithmetic,
    about 10x less memory traffic, after a one-off compilation of ~30 s per input shape.
    """
    H, W = img1.shape[-2:]
    dtype = torch.promote_types(torch.promote_types(img1.dtype, img2.dtype), torch.float32)
    with torch.autocast(device_type=img1.device.type, enabled=False):
        x, y = img1.to(dtype).contiguous(), img2.to(dtype).contiguous()
        check_window_size(window_size, height=H, width=W)
        # shared, read-only
        a_h = _filter_matrix_cached(H, window_size, dtype, padding).to(x.device)
        a_w = _filter_matrix_cached(W, window_size, dtype, padding).to(x.device)
        c1, c2 = (0.01 * max_val) ** 2, (0.03 * max_val) ** 2
        return _SSIMMap.apply(x, y, a_h, a_w, c1, c2, compile)


def check_window_size(
    window_size: object, *, height: int | None = None, width: int | None = None
) -> int:
    """Validate an SSIM window: a positive odd integer no larger than the grid (when known)."""
    if isinstance(window_size, bool) or not isinstance(window_size, int) or window_size < 1:
        raise ConfigError(
            f"loss 'ssim': window_size must be a positive odd integer, got {window_size!r}"
        )
    if window_size % 2 == 0:
        raise ConfigError(
            f"loss 'ssim': window_size must be odd (the window is centred on a cell), got {window_size}"
        )
    if height is not None and width is not None and window_size > min(height, width):
        raise ConfigError(
            f"loss 'ssim': window_size {window_size} is larger than the {height}x{width} grid; "
            f"use an odd size <= {min(height, width) - (1 - min(height, width) % 2)}"
        )
    return window_size


def ssim_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    window_size: int = 9,
    padding: str = "reflect",
    form: str | None = None,
    max_val: float = 1.0,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
    compile: bool = False,
) -> torch.Tensor:
    """SSIM dissimilarity between ``pred`` and ``target``, per frame and channel.

    Args:
        pred, target: ``(B, T, C, H, W)`` in [0, 1].
        window_size: odd, ``<= min(H, W)``; the study used 7...15 and 127 (9 in its main runs).
        padding: ``"zeros"`` (torchgeometry, the study) or ``"reflect"`` (kornia, default).
        form: ``"torchgeometry"`` = ``clamp(1 - SSIM, 0, 1) / 2`` (no gradient where SSIM < 0),
            ``"half"`` = kornia's ``clamp((1 - SSIM) / 2, 0, 1)`` or ``"one_minus"`` =
            ``clamp(1 - SSIM, 0, 2)``; ``None``: the rule of the padding's library
            (``zeros`` -> ``torchgeometry``, ``reflect`` -> ``half``).
        max_val: data range of the grids (1 for probabilities).
        weight: optional per-channel ``(C,)`` or per-frame weight broadcastable to ``(B, T, C)``
            multiplying the per-frame losses (SSIM compares windows, so there is no per-cell weight).
        reduction: ``"mean"`` -- mean over samples, frames and channels (a scalar); ``"none"`` --
            ``(B, T, C)``.
        compile: fuse the elementwise stages with ``torch.compile`` (see :func:`ssim_map`).

    Returns float32 (float64 for float64 inputs) whatever the autocast state.
    """
    B, T, C, H, W = checked_shape(pred, target, "ssim")
    check_window_size(window_size, height=H, width=W)
    padding = choice_option(padding, "padding", "ssim", SSIM_PADDINGS)
    form = choice_option(_DEFAULT_FORM[padding] if form is None else form, "form", "ssim", SSIM_FORMS)
    max_val = real_option(max_val, "max_val", "ssim", low=0.0, low_open=True)
    check_reduction(reduction, "ssim")
    w = frame_weight(weight, (B, T, C, H, W), "ssim")

    smap = ssim_map(
        pred.reshape(B * T * C, H, W),
        target.reshape(B * T * C, H, W),
        window_size,
        max_val,
        padding=padding,
        compile=bool_option(compile, "compile", "ssim"),
    )
    if form == "torchgeometry":
        # torchgeometry's rule: the clamp at 1 bites wherever SSIM < 0 (gradient 0 there)
        cell = torch.clamp(1.0 - smap, min=0.0, max=1.0) / 2
    elif form == "half":
        # kornia's clamps: they only bite where roundoff leaves [-1, 1]
        cell = torch.clamp((1.0 - smap) / 2, min=0.0, max=1.0)
    else:
        cell = torch.clamp(1.0 - smap, min=0.0, max=2.0)
    per_frame = cell.mean(dim=(-2, -1)).view(B, T, C)
    return reduce_frames(per_frame, w, reduction)


class SSIMLoss(GridLoss):
    """Module form of :func:`ssim_loss` (options ``window_size``, ``padding``, ``form``,
    ``max_val``, ``compile``); ``form=None`` resolves to the padding's library rule."""

    name = "ssim"
    frame_level = True

    def __init__(
        self,
        *,
        window_size: int = 9,
        padding: str = "reflect",
        form: str | None = None,
        max_val: float = 1.0,
        reduction: str = "mean",
        compile: bool = False,
    ) -> None:
        super().__init__()
        self.compile = bool_option(compile, "compile", self.name)
        self.window_size = check_window_size(window_size)
        self.padding = choice_option(padding, "padding", self.name, SSIM_PADDINGS)
        if form is None:
            form = _DEFAULT_FORM[self.padding]
        self.form = choice_option(form, "form", self.name, SSIM_FORMS)
        self.max_val = real_option(max_val, "max_val", self.name, low=0.0, low_open=True)
        self.reduction = check_reduction(reduction, self.name)

    def check_grid(self, height: int, width: int) -> None:
        check_window_size(self.window_size, height=height, width=width)

    def options(self) -> dict[str, object]:
        return {
            "window_size": self.window_size,
            "padding": self.padding,
            "form": self.form,
            "max_val": self.max_val,
            "compile": self.compile,
        }

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return ssim_loss(
            pred,
            target,
            window_size=self.window_size,
            padding=self.padding,
            form=self.form,
            max_val=self.max_val,
            weight=weight,
            reduction=self.reduction,
            compile=self.compile,
        )
