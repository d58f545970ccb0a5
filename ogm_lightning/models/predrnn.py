"""PredRNN (Wang et al., NeurIPS 2017) and PredRNN-V2 (Wang et al., TPAMI 2022): stacked ST-LSTMs
with the zigzag spatio-temporal memory; V2 adds the memory-decoupling loss (its reverse scheduled
sampling is :class:`~ogm_lightning.models.ScheduledSampling` mode ``reverse``)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ogm_lightning.errors import ConfigError
from ogm_lightning.models.cells import SpatioTemporalLSTMCell
from ogm_lightning.models.factory import register_model
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode
from ogm_lightning.models.rollout import RecurrentRollout, check_filter_and_patch, check_widths

State = tuple[list[Tensor], list[Tensor], Tensor, list[Tensor]]


@register_model("predrnn")
class PredRNN(RecurrentRollout):
    """Layer ``k`` is a :class:`SpatioTemporalLSTMCell`; the spatio-temporal memory ``m`` runs up
    the stack and from the top layer at ``t`` to the bottom layer at ``t + 1`` (the zigzag). The
    memory is shared by every layer, so all widths must be equal.

    Args: as :class:`~ogm_lightning.models.PredRNNpp` (``in_channels``, ``out_channels``,
    ``num_hidden``, ``filter_size``, ``patch_size``, ``layer_norm``, ``heads``, ``feedback``,
    ``output``, ``context``).
    """

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        num_hidden: Sequence[int] = (128, 128, 128, 128),
        filter_size: int = 5,
        patch_size: int = 4,
        layer_norm: bool = False,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        output: OutputMode | None = None,
        context: int = 5,
    ) -> None:
        num_hidden = check_widths(num_hidden)
        check_filter_and_patch(filter_size, patch_size)
        if len(set(num_hidden)) != 1:
            raise ConfigError(
                f"{type(self).__name__}: the zigzag memory passes through every layer, so "
                f"num_hidden must hold one width, got {num_hidden}"
            )
        super().__init__(in_channels, out_channels, patch_size, heads, feedback)
        self.num_hidden = num_hidden
        widths_in = [in_channels * patch_size**2, *num_hidden[:-1]]
        self.cells = nn.ModuleList(
            SpatioTemporalLSTMCell(c_in, w, filter_size, layer_norm)
            for c_in, w in zip(widths_in, num_hidden)
        )
        self.build_extra()
        self.init_heads(num_hidden[-1], output=output)

    def build_extra(self) -> None:
        """Layers a variant adds between the cells and the heads (none here)."""

    def initial_state(self, batch: int, h: int, w: int, like: Tensor) -> State:
        zeros = [like.new_zeros(batch, n, h, w) for n in self.num_hidden]
        return list(zeros), list(zeros), like.new_zeros(batch, self.num_hidden[0], h, w), []

    def step(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        h, c, m, deltas = state
        below = x
        for k, cell in enumerate(self.cells):
            h[k], c[k], m, delta_c, delta_m = cell(below, h[k], c[k], m)
            self.on_deltas(delta_c, delta_m, deltas)
            below = h[k]
        return below, (h, c, m, deltas)

    def on_deltas(self, delta_c: Tensor, delta_m: Tensor, acc: list[Tensor]) -> None:
        """Receives each layer's memory increments ``(B, C, h, w)`` (unused by PredRNN)."""


@register_model("predrnnv2")
class PredRNNv2(PredRNN):
    """PredRNN with the memory-decoupling loss of PredRNN-V2.

    A 1×1 convolution shared by all layers (``adapter``) maps the increments ``Δc`` and ``Δm`` of
    every layer and step; the loss is the mean over layers, steps, samples and channels of
    ``|cos(adapter(Δc), adapter(Δm))|``, the cosine taken over the spatial positions of each
    channel. In training, each forward stores ``decouple_beta`` × that mean as the auxiliary loss
    ``decouple`` (:meth:`auxiliary_losses`); it pushes the two memories to hold different
    information.

    Args: as :class:`PredRNN`, plus ``decouple_beta`` (0.1 in the paper and the benchmark library).
    """

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        num_hidden: Sequence[int] = (128, 128, 128, 128),
        filter_size: int = 5,
        patch_size: int = 4,
        layer_norm: bool = False,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        output: OutputMode | None = None,
        decouple_beta: float = 0.1,
        context: int = 5,
    ) -> None:
        if decouple_beta < 0:
            raise ConfigError(f"decouple_beta must be >= 0, got {decouple_beta}")
        super().__init__(
            in_channels, out_channels, num_hidden, filter_size, patch_size, layer_norm, heads,
            feedback, output,
        )  # fmt: skip
        self.decouple_beta = float(decouple_beta)

    def build_extra(self) -> None:
        width = self.num_hidden[0]
        self.adapter = nn.Conv2d(width, width, 1, bias=False)

    def on_deltas(self, delta_c: Tensor, delta_m: Tensor, acc: list[Tensor]) -> None:
        if not (self.training and torch.is_grad_enabled()):
            return
        dc = F.normalize(self.adapter(delta_c).flatten(2), dim=2)
        dm = F.normalize(self.adapter(delta_m).flatten(2), dim=2)
        acc.append((dc * dm).sum(dim=2).abs().mean())

    def finish(self, state: State) -> None:
        deltas = state[3]
        if deltas:
            self._set_aux("decouple", self.decouple_beta * torch.stack(deltas).mean())
