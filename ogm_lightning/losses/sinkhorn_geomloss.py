"""The ``geomloss`` backend of the Sinkhorn losses: ``SamplesLoss`` on the cell centres
(tensorized, dense ``(H W)^2`` costs: small grids only). The reference of the grid solver's tests.
"""

from __future__ import annotations

import torch

from ogm_lightning.errors import ConfigError, ShapeError

__all__ = ["GEOMLOSS_MAX_CELLS", "sinkhorn_divergence_geomloss"]

GEOMLOSS_MAX_CELLS = 64 * 64
"""Largest grid the ``geomloss`` backend accepts: it builds dense ``(H W)^2`` cost matrices."""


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
