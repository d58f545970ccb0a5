"""Stacked temporal-attention-augmented ConvLSTM on patches (the field's attention-augmented
ConvLSTM; cells in :mod:`ogm_lightning.models.attention`)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from ogm_lightning.errors import ConfigError
from ogm_lightning.models.attention import TAAConvLSTMCell
from ogm_lightning.models.factory import register_model
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode
from ogm_lightning.models.rollout import RecurrentRollout, check_filter_and_patch, check_widths

History = list[tuple[Tensor, Tensor]]
State = tuple[list[Tensor], list[Tensor], list[History], int]


@register_model("aaconvlstm")
class AAConvLSTM(RecurrentRollout):
    """Layer ``k`` is a :class:`~ogm_lightning.models.attention.TAAConvLSTMCell` of width
    ``num_hidden[k]`` reading the hidden state of the layer below (the folded frame for the
    bottom one) and attending over its own last ``attention_horizon`` hidden states; the heads
    read the top hidden state. The public code places these cells in a PredNet; here they stack
    as the other recurrent backbones do, so that the comparison changes only the cell.

    Args:
        in_channels, out_channels, num_hidden, filter_size, patch_size, heads, feedback, output,
            context: as
            :class:`~ogm_lightning.models.PredRNNpp`.
        attention_horizon: past hidden states attended to (4 in the public configs).
        attention_heads: attention heads (4 in the public configs).
        attention_key, attention_value: key (per head) and value widths as fractions of a
            layer's width (0.25 in the public configs).
        attention_max_distance: largest relative offset with its own position embedding; at or
            above the patch grid's side − 1 the relative logits are exact.
    """

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        num_hidden: Sequence[int] = (64, 64, 64, 64),
        filter_size: int = 5,
        patch_size: int = 4,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        attention_horizon: int = 4,
        attention_heads: int = 4,
        attention_key: float = 0.25,
        attention_value: float = 0.25,
        attention_max_distance: int = 32,
        output: OutputMode | None = None,
        context: int = 5,
    ) -> None:
        num_hidden = check_widths(num_hidden)
        check_filter_and_patch(filter_size, patch_size)
        if min(attention_horizon, attention_heads, attention_max_distance) < 1:
            raise ConfigError(
                "attention_horizon, attention_heads and attention_max_distance must be >= 1, got "
                f"{attention_horizon}, {attention_heads}, {attention_max_distance}"
            )
        if not (0 < attention_key <= 1 and 0 < attention_value <= 1):
            raise ConfigError(
                f"attention_key and attention_value are fractions of the width in (0, 1], got "
                f"{attention_key}, {attention_value}"
            )
        super().__init__(in_channels, out_channels, patch_size, heads, feedback)
        self.num_hidden, self.horizon = num_hidden, attention_horizon
        widths_in = [in_channels * patch_size**2, *num_hidden[:-1]]
        self.cells = nn.ModuleList(
            TAAConvLSTMCell(
                c_in,
                w,
                filter_size,
                attention_horizon,
                attention_heads,
                attention_key,
                attention_value,
                attention_max_distance,
            )  # fmt: skip
            for c_in, w in zip(widths_in, num_hidden)
        )
        self.init_heads(num_hidden[-1], output=output)

    def initial_state(self, batch: int, h: int, w: int, like: Tensor) -> State:
        zeros = [like.new_zeros(batch, n, h, w) for n in self.num_hidden]
        history = [[cell.attention.project(z)] for cell, z in zip(self.cells, zeros)]
        return list(zeros), list(zeros), history, 0

    def step(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        h, c, history, t = state
        below = x
        for k, cell in enumerate(self.cells):
            past = history[k]
            # the last `horizon` states, oldest first, the oldest repeated while fewer exist
            padded = [past[0]] * (self.horizon - len(past)) + past
            h[k], c[k] = cell(below, h[k], c[k], [p[0] for p in padded], [p[1] for p in padded])
            entry = cell.attention.project(h[k])
            # the zero initial state is attended to at the first step only
            history[k] = [entry] if t == 0 else (past + [entry])[-self.horizon :]
            below = h[k]
        return below, (h, c, history, t + 1)
