"""PredRNN++ (Wang et al., ICML 2018): stacked Causal LSTMs with a Gradient Highway Unit."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from ogm_lightning.errors import ConfigError
from ogm_lightning.models.cells import GHU, CausalLSTMCell
from ogm_lightning.models.factory import register_model
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode
from ogm_lightning.models.rollout import RecurrentRollout, check_filter_and_patch, check_widths

State = tuple[list[Tensor], list[Tensor], Tensor, Tensor]


@register_model("predrnnpp")
class PredRNNpp(RecurrentRollout):
    """PredRNN++ sequence predictor, faithful to the authors' reference implementation.

    * Layer ``k`` is a :class:`CausalLSTMCell` of width ``num_hidden[k]``; a :class:`GHU` of width
      ``num_hidden[0]`` sits between layers 1 and 2 (none with a single layer).
    * The spatial memory ``m`` runs up the stack and from the top layer at ``t`` to the bottom layer
      at ``t + 1``; all states start at zero.
    * Frames are folded into ``patch_size × patch_size`` patches (space to depth) before the first
      layer; the heads map the top hidden state back to full-resolution outputs.

    Args:
        in_channels: channels of an input frame (1: occupancy).
        out_channels: channels of an output frame (sum over ``heads`` when they are given).
        num_hidden: width of each layer, e.g. ``[128, 64, 64, 64]``.
        filter_size: odd kernel size of the recurrent convolutions (5 in the study).
        patch_size: side of the square patches frames are folded into.
        layer_norm: normalise the cells' convolutions.
        heads: output heads; default one 1×1 convolution with identity activation (the reference).
        feedback: indices of output channels fed back as the next input once the context is over
            (default: the first ``in_channels`` outputs, i.e. the predicted occupancy).
        output: the output mode (default ``direct``, see
            :mod:`~ogm_lightning.models.output_modes`), built for ``heads``.
        compile: compile each cell (and the GHU) with ``torch.compile`` (``nn.Module.compile``,
            in place, so parameter names and checkpoints are unchanged): the elementwise gate
            math and its backward fuse into a few kernels. The same maths; the first steps pay
            the compilation (tens of seconds on a CPU).
        context: observed frames, a keyword every backbone takes from the task
            (:class:`~ogm_lightning.models.factory.BackboneFactory`); unused, the recurrent rollout
            reads the context per call.
    """

    def __init__(
        self,
        in_channels: int = 1,
        out_channels: int = 1,
        num_hidden: Sequence[int] = (64, 64, 64, 64),
        filter_size: int = 5,
        patch_size: int = 4,
        layer_norm: bool = False,
        heads: Sequence[HeadSpec] | None = None,
        feedback: Sequence[int] | None = None,
        compile: bool = False,
        output: OutputMode | None = None,
        context: int = 5,
    ) -> None:
        num_hidden = check_widths(num_hidden)
        check_filter_and_patch(filter_size, patch_size)
        super().__init__(in_channels, out_channels, patch_size, heads, feedback)
        self.num_hidden = num_hidden
        frame_channels = in_channels * patch_size**2
        cells = []
        for k, width in enumerate(num_hidden):
            x_in = frame_channels if k == 0 else num_hidden[k - 1]
            m_in = num_hidden[-1] if k == 0 else num_hidden[k - 1]
            cells.append(CausalLSTMCell(x_in, width, m_in, filter_size, layer_norm))
        self.cells = nn.ModuleList(cells)
        self.ghu = GHU(num_hidden[0], filter_size, layer_norm) if len(num_hidden) > 1 else None
        self.init_heads(num_hidden[-1], output=output)
        if not isinstance(compile, bool):
            raise ConfigError(f"compile must be true or false, got {compile!r}")
        self.compiled = compile
        if compile:
            for cell in self.cells:
                cell.compile(dynamic=False)
            if self.ghu is not None:
                self.ghu.compile(dynamic=False)

    def initial_state(self, batch: int, h: int, w: int, like: Tensor) -> State:
        """All states start at zero: ``h``, ``c`` per layer, the spatial memory ``m`` (top
        width) and the highway ``z`` (bottom width)."""
        zeros = [like.new_zeros(batch, n, h, w) for n in self.num_hidden]
        m = like.new_zeros(batch, self.num_hidden[-1], h, w)
        z = like.new_zeros(batch, self.num_hidden[0], h, w)
        return list(zeros), list(zeros), m, z

    def step(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        """One time step up the stack; the memory ``m`` zigzags from the top layer at ``t`` to
        the bottom layer at ``t + 1``. Returns the top hidden state and the new state."""
        h, c, m, z = state
        h[0], c[0], m = self.cells[0](x, h[0], c[0], m)
        below = h[0]
        if self.ghu is not None:
            z = self.ghu(h[0], z)
            below = z
        for k in range(1, len(self.cells)):
            h[k], c[k], m = self.cells[k](below, h[k], c[k], m)
            below = h[k]
        return below, (h, c, m, z)
