"""Stacked ConvLSTM (Shi et al., 2015) on patches, as the benchmark library OpenSTL stacks it."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from ogm_lightning.models.cells import ConvLSTMCell
from ogm_lightning.models.factory import register_model
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode
from ogm_lightning.models.rollout import RecurrentRollout, check_filter_and_patch, check_widths

State = tuple[list[Tensor], list[Tensor]]


@register_model("convlstm")
class ConvLSTM(RecurrentRollout):
    """Layer ``k`` is a :class:`ConvLSTMCell` of width ``num_hidden[k]`` reading the hidden state
    of the layer below (the folded frame for the bottom one); the heads read the top hidden state.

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
        super().__init__(in_channels, out_channels, patch_size, heads, feedback)
        self.num_hidden = num_hidden
        widths_in = [in_channels * patch_size**2, *num_hidden[:-1]]
        self.cells = nn.ModuleList(
            ConvLSTMCell(c_in, w, filter_size, layer_norm) for c_in, w in zip(widths_in, num_hidden)
        )
        self.init_heads(num_hidden[-1], output=output)

    def initial_state(self, batch: int, h: int, w: int, like: Tensor) -> State:
        zeros = [like.new_zeros(batch, n, h, w) for n in self.num_hidden]
        return list(zeros), list(zeros)

    def step(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        h, c = state
        below = x
        for k, cell in enumerate(self.cells):
            h[k], c[k] = cell(below, h[k], c[k])
            below = h[k]
        return below, (h, c)
