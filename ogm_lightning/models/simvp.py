"""SimVP with the gSTA translator (Tan et al., 2022) and TAU (Tan et al., CVPR 2023).

Both map ``K`` frames to the next ``K`` at once: a per-frame convolutional encoder (``n_s`` layers,
every second one strided), a translator over the ``K`` frames' latents stacked along the channels
(``n_t`` blocks, ``K·hid_s → hid_t → … → K·hid_s``), and a decoder mirroring the encoder with a
skip from the encoder's first layer. They differ in the translator's attention: gSTA's large-kernel
gated spatial attention, or TAU's temporal attention (the large-kernel attention times a
squeeze-and-excitation channel weight). TAU also trains with the differential divergence
regulariser. Layer structure and initialisation follow the benchmark library OpenSTL; stochastic
depth and dropout are left out (its Moving MNIST configs set both to 0). The 5 → 15 rollout feeds
predictions back in chunks (:class:`~ogm_lightning.models.rollout.ChunkRollout`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models.factory import register_model
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode
from ogm_lightning.models.patches import fold_patches
from ogm_lightning.models.rollout import ChunkRollout


def _trunc_init(conv: nn.Conv2d) -> nn.Conv2d:
    nn.init.trunc_normal_(conv.weight, std=0.02)
    nn.init.zeros_(conv.bias)
    return conv


def _fan_out_init(module: nn.Module) -> None:
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            fan_out = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
            nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / fan_out))
            if m.bias is not None:
                nn.init.zeros_(m.bias)


class ConvSC(nn.Module):
    """3×3 convolution (stride 2 to downsample, or ×4 channels + pixel shuffle to upsample),
    GroupNorm(2) and SiLU: ``(N, c_in, H, W)`` → ``(N, c_out, H', W')``."""

    def __init__(self, c_in: int, c_out: int, kernel: int, *, down: bool, up: bool) -> None:
        super().__init__()
        stride = 2 if down else 1
        pad = (kernel - stride + 1) // 2
        if up:
            self.conv = nn.Sequential(
                _trunc_init(nn.Conv2d(c_in, 4 * c_out, kernel, padding=pad)), nn.PixelShuffle(2)
            )
        else:
            self.conv = _trunc_init(nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=pad))
        self.norm = nn.GroupNorm(2, c_out)
        self.act = nn.SiLU()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.norm(self.conv(x)))


class LargeKernelAttention(nn.Module):
    """Depth-wise 5×5, depth-wise 7×7 dilated by 3 (a 21×21 receptive field), then a 1×1
    convolution. ``gated``: the 1×1 emits ``2·dim`` channels ``(f, g)`` and the output is
    ``σ(g) ⊙ f`` (gSTA); otherwise it emits ``dim`` channels, scaled by a squeeze-and-excitation
    weight of the input and multiplied by the input (TAU)."""

    def __init__(self, dim: int, kernel_size: int = 21, dilation: int = 3, gated: bool = True):
        super().__init__()
        d_k = 2 * dilation - 1
        dd_k = kernel_size // dilation + ((kernel_size // dilation) % 2 - 1)
        self.conv0 = nn.Conv2d(dim, dim, d_k, padding=(d_k - 1) // 2, groups=dim)
        self.conv_spatial = nn.Conv2d(
            dim, dim, dd_k, padding=dilation * (dd_k - 1) // 2, groups=dim, dilation=dilation
        )
        self.gated = gated
        self.conv1 = nn.Conv2d(dim, 2 * dim if gated else dim, 1)
        if not gated:
            hidden = dim // max(dim // 16, 4)
            self.se = nn.Sequential(
                nn.Linear(dim, hidden, bias=False),
                nn.ReLU(),
                nn.Linear(hidden, dim, bias=False),
                nn.Sigmoid(),
            )

    def forward(self, x: Tensor) -> Tensor:
        attn = self.conv1(self.conv_spatial(self.conv0(x)))
        if self.gated:
            f, g = attn.chunk(2, dim=1)
            return torch.sigmoid(g) * f
        se = self.se(x.mean(dim=(2, 3)))[:, :, None, None]
        return se * attn * x


class AttentionBlock(nn.Module):
    """A translator block: ``x + s1 ⊙ attn(BN(x))``, then ``x + s2 ⊙ mlp(BN(x))``, with
    ``attn = proj_2(LKA(GELU(proj_1(·)))) + ·`` and the convolutional MLP
    ``1×1 → depth-wise 3×3 → GELU → 1×1`` of ``mlp_ratio × dim`` hidden channels; the layer
    scales start at 0.01. ``(N, dim, h, w)`` → same."""

    def __init__(self, dim: int, mlp_ratio: float, gated: bool) -> None:
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.norm1 = nn.BatchNorm2d(dim)
        self.proj_1 = nn.Conv2d(dim, dim, 1)
        self.lka = LargeKernelAttention(dim, gated=gated)
        self.proj_2 = nn.Conv2d(dim, dim, 1)
        self.norm2 = nn.BatchNorm2d(dim)
        self.fc1 = nn.Conv2d(dim, hidden, 1)
        self.dwconv = nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden)
        self.fc2 = nn.Conv2d(hidden, dim, 1)
        self.layer_scale_1 = nn.Parameter(torch.full((dim,), 1e-2))
        self.layer_scale_2 = nn.Parameter(torch.full((dim,), 1e-2))
        _fan_out_init(self)
        if not gated:
            # OpenSTL's TAU block swaps in its attention after the block's initialisation, so
            # the attention layers keep PyTorch's default initialisation
            for m in (self.proj_1, self.proj_2, *self.lka.modules()):
                if isinstance(m, (nn.Conv2d, nn.Linear)):
                    m.reset_parameters()

    def forward(self, x: Tensor) -> Tensor:
        y = self.norm1(x)
        y = self.proj_2(self.lka(F.gelu(self.proj_1(y)))) + y
        x = x + self.layer_scale_1[:, None, None] * y
        y = self.fc2(F.gelu(self.dwconv(self.fc1(self.norm2(x)))))
        return x + self.layer_scale_2[:, None, None] * y


class Translator(nn.Module):
    """``n_t`` :class:`AttentionBlock` s, ``c_in → hid_t → … → hid_t → c_in``, a 1×1
    reduction after the first and the last block change the width."""

    def __init__(self, c_in: int, hid_t: int, n_t: int, mlp_ratio: float, gated: bool) -> None:
        super().__init__()
        widths = [c_in] + [hid_t] * (n_t - 1) + [c_in]
        blocks: list[nn.Module] = []
        for k in range(n_t):
            block: list[nn.Module] = [AttentionBlock(widths[k], mlp_ratio, gated)]
            if widths[k] != widths[k + 1]:
                block.append(nn.Conv2d(widths[k], widths[k + 1], 1))
            blocks.append(nn.Sequential(*block))
        self.blocks = nn.Sequential(*blocks)

    def forward(self, z: Tensor) -> Tensor:
        return self.blocks(z)


@register_model("simvp")
class SimVP(ChunkRollout):
    """SimVP with the gSTA translator: ``K`` frames to the next ``K``.

    Args:
        in_channels, out_channels, heads, feedback: as :class:`~ogm_lightning.models.PredRNNpp`.
        context: ``K``, the frames per chunk (the data's context; the translator's width is
            ``K · hid_s``).
        patch_size: frames are folded into patches before the encoder (1: none, as the paper).
        hid_s: encoder/decoder width. hid_t: translator width.
        n_s: encoder layers (even; half of them halve the grid). n_t: translator blocks (≥ 2).
        mlp_ratio: translator MLP expansion. spatio_kernel: encoder/decoder kernel size.
    """

    gated = True

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        context: int = 5,
        patch_size: int = 1,
        hid_s: int = 64,
        hid_t: int = 512,
        n_s: int = 4,
        n_t: int = 8,
        mlp_ratio: float = 8.0,
        spatio_kernel: int = 3,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        output: OutputMode | None = None,
    ) -> None:
        super().__init__(in_channels, out_channels, patch_size, heads, feedback, context=context)
        if n_s < 2 or n_s % 2:
            raise ConfigError(f"n_s must be an even number >= 2, got {n_s}")
        if n_t < 2:
            raise ConfigError(f"n_t must be >= 2, got {n_t}")
        if min(hid_s, hid_t) < 2 or hid_s % 2 or mlp_ratio <= 0:
            raise ConfigError(
                f"hid_s (even, for GroupNorm(2)) and hid_t must be >= 2 and mlp_ratio > 0, got "
                f"hid_s={hid_s}, hid_t={hid_t}, mlp_ratio={mlp_ratio}"
            )
        if spatio_kernel < 1 or spatio_kernel % 2 == 0:
            raise ConfigError(f"spatio_kernel must be odd and positive, got {spatio_kernel}")
        self.n_s, self.hid_s = n_s, hid_s
        strided = [k % 2 == 1 for k in range(n_s)]  # every second layer halves the grid
        c0 = in_channels * patch_size**2
        self.enc = nn.ModuleList(
            ConvSC(c0 if k == 0 else hid_s, hid_s, spatio_kernel, down=s, up=False)
            for k, s in enumerate(strided)
        )
        self.hid = Translator(context * hid_s, hid_t, n_t, mlp_ratio, self.gated)
        self.dec = nn.ModuleList(
            ConvSC(hid_s, hid_s, spatio_kernel, down=False, up=s) for s in reversed(strided)
        )
        self.init_heads(hid_s, output=output)

    def translate(self, window: Tensor) -> Tensor:
        """``(B, K, C_in, H, W)`` → features ``(B, K, hid_s, H/p, W/p)`` of the next ``K``."""
        b, k = window.shape[:2]
        x = fold_patches(window.flatten(0, 1), self.patch_size)
        scale = 2 ** (self.n_s // 2)
        if x.shape[-2] % scale or x.shape[-1] % scale:
            raise ShapeError(
                f"{type(self).__name__}: the patch grid {tuple(x.shape[-2:])} must be divisible "
                f"by 2**(n_s/2) = {scale}"
            )
        skip = x = self.enc[0](x)
        for layer in self.enc[1:]:
            x = layer(x)
        z = self.hid(x.unflatten(0, (b, k)).flatten(1, 2))
        y = z.unflatten(1, (k, self.hid_s)).flatten(0, 1)
        for layer in self.dec[:-1]:
            y = layer(y)
        y = self.dec[-1](y + skip)
        return y.unflatten(0, (b, k))


@register_model("tau")
class TAU(SimVP):
    """TAU: SimVP with the temporal attention unit, trained with the differential divergence
    regulariser: ``divergence_alpha ×`` the mean over cells of
    ``KL(softmax(Δŷ / τ) ‖ softmax(Δy / τ))`` of consecutive predicted and true future frames'
    differences (softmax over each difference's C·H·W cells, τ = 0.1), returned by
    :meth:`auxiliary_losses` as ``divergence``.

    Args: as :class:`SimVP`, plus ``divergence_alpha`` (0.1 in the paper and OpenSTL).
    """

    gated = False

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        context: int = 5,
        patch_size: int = 1,
        hid_s: int = 64,
        hid_t: int = 512,
        n_s: int = 4,
        n_t: int = 8,
        mlp_ratio: float = 8.0,
        spatio_kernel: int = 3,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        output: OutputMode | None = None,
        divergence_alpha: float = 0.1,
    ) -> None:
        if divergence_alpha < 0:
            raise ConfigError(f"divergence_alpha must be >= 0, got {divergence_alpha}")
        super().__init__(
            in_channels, out_channels, context, patch_size, hid_s, hid_t, n_s, n_t, mlp_ratio,
            spatio_kernel, heads, feedback, output,
        )  # fmt: skip
        self.divergence_alpha = float(divergence_alpha)

    def auxiliary_losses(self, preds: Tensor, target: Tensor) -> dict[str, Tensor]:
        aux = super().auxiliary_losses(preds, target)
        first = self.context - 1  # the predicted future
        if self.divergence_alpha > 0 and preds.shape[1] - first > 2:
            value = differential_divergence(preds[:, first:], target[:, first:])
            aux["divergence"] = self.divergence_alpha * value
        return aux


def differential_divergence(
    preds: Tensor, target: Tensor, tau: float = 0.1, eps: float = 1e-12
) -> Tensor:
    """TAU's regulariser: ``(B, T, C, H, W)`` pairs → the mean of
    ``p · log(p / (q + eps) + eps)`` with ``p, q`` the softmax over ``C·H·W`` of the frame
    differences ``x[:, 1:] − x[:, :-1]`` divided by ``tau`` (0 when ``T ≤ 2``)."""
    b, t = preds.shape[:2]
    if t <= 2:
        return preds.new_zeros(())
    gap_p = (preds[:, 1:] - preds[:, :-1]).reshape(b, t - 1, -1)
    gap_t = (target[:, 1:] - target[:, :-1]).reshape(b, t - 1, -1)
    p = torch.softmax(gap_p / tau, dim=-1)
    q = torch.softmax(gap_t / tau, dim=-1)
    return (p * torch.log(p / (q + eps) + eps)).mean()
