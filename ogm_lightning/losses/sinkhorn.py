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

**Coordinates.** ``coordinates="unit"`` (default) places the cells in the unit square as above.
``coordinates="cells"`` places them at cell indices, row ``i`` at ``y = i + 0.5`` (square grids
only, ``H == W == N``): ``blur`` is then in cells, and every distance is ``N`` times larger. Scaling
the positions by ``N`` scales the cost, the temperature schedule and every ``OT_eps`` by ``N**2``,
so ``cells`` with blur ``b`` is computed exactly as ``N**2 * unit(blur = b / N)`` (the solver is
not changed).

``coordinates="unit"`` is the default; configs/experiment/loss_study/sinkhorn_l1_cells.yaml
offers the cell reading with ``l1_weight`` 100. docs/study_configs.md gives the measured balance of the two terms
of ``sinkhorn_l1`` under each reading, and which one the study's numbers support.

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
is an exact, shifted GEMM against ``exp(-C / eps)`` (float64 on GPUs, so TF32 never applies);
below that the kernel is cut into tiles around whose centres an exponential tilt makes each tile
an exact float64 GEMM again (4 x 4 tiles at blur 0.01 on 128 cells: 8 instead of 128
exponentials per cell), and only at tiny blurs (<~0.001) a chunked dense log-sum-exp is left.
Runs on CPU and CUDA.

Files: this module (measures, options, the losses), :mod:`.sinkhorn_solver` (the grid solver),
:mod:`.sinkhorn_geomloss` (the geomloss backend).
"""

from __future__ import annotations

import torch

from ogm_lightning.errors import ConfigError, ShapeError

from ._base import GridLoss
from ._validation import (
    check_reduction,
    checked_shape,
    choice_option,
    frame_weight,
    real_option,
    reduce_cells,
    reduce_frames,
)
from .sinkhorn_geomloss import GEOMLOSS_MAX_CELLS, sinkhorn_divergence_geomloss
from .sinkhorn_solver import (
    MAX_BLUR,
    sinkhorn_divergence_grid,
)

__all__ = [
    "BACKENDS",
    "COORDINATES",
    "EMPTY_MASS",
    "EMPTY_MODES",
    "SinkhornL1Loss",
    "SinkhornLoss",
    "grid_to_measure",
    "sinkhorn_l1_loss",
    "sinkhorn_loss",
]

EMPTY_MASS = 1e-6
"""Frames whose total mass is at most this are *empty* (see the ``empty`` option)."""

EMPTY_MODES: tuple[str, ...] = ("uniform", "zero")
BACKENDS: tuple[str, ...] = ("grid", "geomloss")
COORDINATES: tuple[str, ...] = ("unit", "cells")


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
    # the upper bound (MAX_BLUR, in unit-square units) is checked once the coordinates are known
    blur = real_option(blur, "blur", loss, low=0.0, low_open=True)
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
    coordinates: str = "unit",
) -> torch.Tensor:
    B, T, C, H, W = pred.shape
    factor = 1.0
    if coordinates == "cells":
        if H != W:
            raise ShapeError(
                f"loss 'sinkhorn': coordinates='cells' needs square grids (H == W), got {H}x{W}; "
                "use coordinates='unit'"
            )
        # positions x N: cost, temperatures and OT values x N^2 (see the module docstring)
        blur, factor = blur / W, float(W * W)
    if blur > MAX_BLUR:
        unit = "" if coordinates == "unit" else f" ({blur * W:g} cells on a {W}-cell grid)"
        raise ConfigError(
            f"loss 'sinkhorn': blur must be <= {MAX_BLUR:g} (MAX_BLUR, unit-square units), got "
            f"{blur:g}{unit}: beyond it the kernel is flat over the grid and carries no shape"
        )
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
    if factor != 1.0:
        s = s * factor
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
    coordinates: str = "unit",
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
        coordinates: ``"unit"`` (cells in the unit square, ``blur * W`` cells) or ``"cells"``
            (cell-index positions, ``blur`` in cells, square grids only; values ``N**2`` times
            the unit reading at blur ``blur / N``).
    """
    shape = checked_shape(pred, target, "sinkhorn")
    blur, scaling, backend, empty = _check_sinkhorn_options(
        blur, scaling, backend, empty, "sinkhorn"
    )
    coordinates = choice_option(coordinates, "coordinates", "sinkhorn", COORDINATES)
    check_reduction(reduction, "sinkhorn")
    w = frame_weight(weight, shape, "sinkhorn")
    s = _per_frame_sinkhorn(
        pred, target, blur, scaling, backend, empty, chunk_elements, coordinates
    )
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
    coordinates: str = "unit",
) -> torch.Tensor:
    """Sinkhorn + ``l1_weight`` * L1, per frame (the study's composite; its blur was 1).

    The Sinkhorn term sees only normalised shapes; the L1 term restores the scale of the values.
    Options as :func:`sinkhorn_loss` (``coordinates`` included); ``l1_weight >= 0`` (1 by default). ``weight`` is per
    channel / frame and multiplies both terms. Returns a scalar (``"mean"``) or ``(B, T, C)``.
    """
    shape = checked_shape(pred, target, "sinkhorn_l1")
    blur, scaling, backend, empty = _check_sinkhorn_options(
        blur, scaling, backend, empty, "sinkhorn_l1"
    )
    l1_weight = real_option(l1_weight, "l1_weight", "sinkhorn_l1", low=0.0)
    coordinates = choice_option(coordinates, "coordinates", "sinkhorn_l1", COORDINATES)
    check_reduction(reduction, "sinkhorn_l1")
    w = frame_weight(weight, shape, "sinkhorn_l1")
    s = _per_frame_sinkhorn(
        pred, target, blur, scaling, backend, empty, chunk_elements, coordinates
    )
    l1 = reduce_cells((pred - target).abs(), None, "none")
    return reduce_frames(s + l1_weight * l1.to(s.dtype), w, reduction)


class SinkhornLoss(GridLoss):
    """Module form of :func:`sinkhorn_loss` (options ``blur``, ``scaling``, ``backend``, ``empty``,
    ``coordinates``)."""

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
        coordinates: str = "unit",
    ) -> None:
        super().__init__()
        self.blur, self.scaling, self.backend, self.empty = _check_sinkhorn_options(
            blur, scaling, backend, empty, self.name
        )
        self.reduction = check_reduction(reduction, self.name)
        self.coordinates = choice_option(coordinates, "coordinates", self.name, COORDINATES)

    def check_grid(self, height: int, width: int) -> None:
        if self.coordinates == "cells" and height != width:
            raise ConfigError(
                f"loss {self.name!r}: coordinates='cells' needs a square grid, the grid is "
                f"{height}x{width}; use coordinates='unit'"
            )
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
            "coordinates": self.coordinates,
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
            coordinates=self.coordinates,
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
        coordinates: str = "unit",
    ) -> None:
        super().__init__(
            blur=blur,
            scaling=scaling,
            backend=backend,
            empty=empty,
            reduction=reduction,
            coordinates=coordinates,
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
            coordinates=self.coordinates,
        )
