"""Output modes: how a step's head outputs and the frame fed at that step become its prediction.

Every backbone calls one function at one place of its rollout::

    pred, logits = self.heads(features, last=frame_fed_at_this_step)

where ``self.heads`` is an :class:`~ogm_lightning.models.heads.OutputHeads` built with an
:class:`OutputMode` (:func:`build_output_mode`). The mode owns the step from the heads'
pre-activation outputs ``raw`` to the prediction:

``direct``
    ``pred = activation(raw)``: the reference PredRNN++ (the study's models).
``residual``
    the prediction is the *anchor* (the frame fed at this step: the last observed frame inside the
    context, the model's own previous prediction in closed loop) plus a learned correction whose
    last convolution starts at zero, so an untrained model *is* Persistence. The correction is
    bounded by :data:`RESIDUAL_BOUNDS` (``gated`` by default, see ``docs/output_modes.md``).
``warp``
    the last observed frame moved, in one resampling per predicted frame, by the accumulated
    motion: the ego's rigid motion (from the ego poses when the batch has them, else a small
    zero-initialised head predicting an SE(2) increment per step) and a per-cell object flow on
    top (2 channels, zero-initialised, bounded to ``±max_flow`` cells per step). Cells with no
    source are unknown, the ego box stays in place; the moved anchor then gets the residual
    correction, as in ``residual`` (see :meth:`OutputMode.warp_step` and ``docs/output_modes.md``).

Anchors per channel, from what the model has at prediction time (its input is occupancy only):
the occupancy channel's anchor is the fed occupancy frame ``o``; a semantic channel's anchor is
the class prior that ``o`` alone implies: ``free = max(1 − 2o, 0)``,
``unknown = 1 − |2o − 1|``, and each occupied class (vehicle, pedestrian, cyclist, static)
``max(2o − 1, 0) / 4`` (occupied, class not observable). The anchors of a head are bounded per
activation: identity heads by the residual bound, sigmoid heads in logit space, softmax heads in
log-probability space (``log(anchor + 1e-3) + raw``, renormalised by the softmax).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ogm_lightning.channels import OCCUPANCY, OCCUPIED_CLASSES
from ogm_lightning.errors import ConfigError, unknown_name
from ogm_lightning.models.ego_motion import (
    RESAMPLING_MODES,
    CellMap,
    compose_maps,
    free_fill,
    identity_map,
    invert_map,
    keep_box,
    map_points,
    sample,
    splat,
    unknown_fill,
    vacate_box,
)

__all__ = [
    "OUTPUT_MODES",
    "RESIDUAL_BOUNDS",
    "OutputMode",
    "WarpState",
    "bounded_residual",
    "build_output_mode",
    "occupancy_prior",
    "warp_frames",
]

OUTPUT_MODES = ("direct", "residual", "warp")
"""Valid values of ``model.output``."""


_EPS = 1e-3  # floor of an anchor probability before a log (logit / log-probability anchors)


def _bound_gated(anchor: Tensor, raw: Tensor) -> Tensor:
    a = torch.tanh(raw)
    return anchor + a.clamp(min=0) * (1 - anchor) + a.clamp(max=0) * anchor


def _bound_clamp(anchor: Tensor, raw: Tensor) -> Tensor:
    return (anchor + raw).clamp(0, 1)


def _bound_additive(anchor: Tensor, raw: Tensor) -> Tensor:
    return anchor + raw


def _bound_logit(anchor: Tensor, raw: Tensor) -> Tensor:
    a = anchor.clamp(_EPS, 1 - _EPS)
    return torch.sigmoid(torch.log(a) - torch.log1p(-a) + raw)


RESIDUAL_BOUNDS: dict[str, Callable[[Tensor, Tensor], Tensor]] = {
    "gated": _bound_gated,
    "clamp": _bound_clamp,
    "additive": _bound_additive,
    "logit": _bound_logit,
}
"""How a residual correction ``raw`` (zero at init) moves an anchor ``a`` in [0, 1]:

* ``gated``: ``a + max(tanh raw, 0)·(1 − a) + min(tanh raw, 0)·a``: in [0, 1] always, and the
  gradient at ``raw = 0`` is ``1 − a`` upwards and ``a`` downwards, so a certain cell (0 or 1)
  can always be moved towards the other end (the default);
* ``clamp``: ``clamp(a + raw, 0, 1)`` (zero gradient once outside);
* ``additive``: ``a + raw``, unbounded (the test metrics clamp it to [0, 1]);
* ``logit``: ``sigmoid(logit(clamp(a, 1e-3, 1 − 1e-3)) + raw)``: saturated at certain cells.
"""


def bounded_residual(anchor: Tensor, raw: Tensor, bound: str = "gated") -> Tensor:
    """``anchor`` moved by the correction ``raw`` (same shape, any), bounded by ``bound``."""
    if bound not in RESIDUAL_BOUNDS:
        raise unknown_name("residual bound", bound, list(RESIDUAL_BOUNDS))
    return RESIDUAL_BOUNDS[bound](anchor, raw)


def occupancy_prior(occupancy: Tensor, channels: Sequence[str]) -> Tensor:
    """Anchor of each of ``channels`` implied by an occupancy frame alone.

    Args:
        occupancy: ``(B, 1, H, W)`` in [0, 1] (0 free, 0.5 unknown, 1 occupied).
        channels: channel names (see :data:`~ogm_lightning.channels.CHANNELS`).

    Returns:
        ``(B, len(channels), H, W)`` in [0, 1]: ``occupancy`` itself for the occupancy channel,
        else the class prior of the module doc.
    """
    o = occupancy
    parts = []
    for c in channels:
        if c == OCCUPANCY:
            parts.append(o)
        elif c == "free":
            parts.append((1 - 2 * o).clamp(min=0))
        elif c == "unknown":
            parts.append(1 - (2 * o - 1).abs())
        elif c in OCCUPIED_CLASSES:
            parts.append((2 * o - 1).clamp(min=0) / len(OCCUPIED_CLASSES))
        else:
            raise unknown_name("channel", c, [OCCUPANCY, "free", "unknown", *OCCUPIED_CLASSES])
    return torch.cat(parts, dim=1)


def warp_frames(frames: Tensor, flow: Tensor, *, outside: float = 0.5) -> Tensor:
    """Move ``frames`` along ``flow`` by bilinear sampling (differentiable in both).

    ``out[y, x] = frames[y − flow_y[y, x], x − flow_x[y, x]]``, interpolated bilinearly between
    the four surrounding cells: a flow of ``(+1, 0)`` moves the content one cell towards larger
    ``x``. Samples from outside the grid read ``outside``. The same sampling as
    ``F.grid_sample(..., mode="bilinear", align_corners=True)``, computed from the cell indices
    directly so that an integer flow moves every value exactly (weights exactly 1 and 0).

    Args:
        frames: ``(B, C, H, W)``.
        flow: ``(B, 2, H, W)``, ``(flow_x, flow_y)`` in cells.
        outside: value of cells sampled from outside the grid (0.5: unknown).

    Returns:
        ``(B, C, H, W)``.
    """
    b, c, h, w = frames.shape
    ys = torch.arange(h, device=frames.device, dtype=frames.dtype).view(1, h, 1)
    xs = torch.arange(w, device=frames.device, dtype=frames.dtype).view(1, 1, w)
    sx, sy = xs - flow[:, 0], ys - flow[:, 1]
    x0, y0 = sx.floor(), sy.floor()
    fx, fy = sx - x0, sy - y0
    flat = frames.reshape(b, c, h * w)
    out = frames.new_zeros(b, c, h, w)
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            xi, yi = (x0 + dx).long(), (y0 + dy).long()
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            index = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).view(b, 1, h * w)
            value = flat.gather(2, index.expand(b, c, h * w)).view(b, c, h, w)
            value = torch.where(inside.unsqueeze(1), value, value.new_tensor(outside))
            out = out + (wx * wy).unsqueeze(1) * value
    return out


class WarpState(NamedTuple):
    """Where a frame of the ``warp`` rollout comes from: every predicted frame is one resampling of
    its ``anchor`` (the last ground-truth frame fed before it).

    Attributes:
        anchor: ``(N, C, H, W)`` the anchors of the configured heads' channels from the anchor
            frame's occupancy (:func:`occupancy_prior`).
        rigid: cell map ``(lin (N, 2, 2), shift (N, 2))``: the cells of this frame → positions in
            the anchor frame by the ego's motion alone (:mod:`~ogm_lightning.models.ego_motion`).
        objects: ``(N, 2, H, W)`` accumulated object flow ``a`` in cells, in this frame's cells:
            the content at cell ``x`` was at ``x − a(x)`` before the objects moved, i.e. at
            ``rigid(x − a(x))`` in the anchor frame.
    """

    anchor: Tensor
    rigid: CellMap
    objects: Tensor


def _positions(n: int, h: int, w: int, like: Tensor) -> Tensor:
    """``(N, 2, H, W)`` absolute positions ``(col, row)`` of the cells."""
    cols = torch.arange(w, dtype=like.dtype, device=like.device).view(1, w).expand(h, w)
    rows = torch.arange(h, dtype=like.dtype, device=like.device).view(h, 1).expand(h, w)
    return torch.stack([cols, rows]).unsqueeze(0).expand(n, 2, h, w)


def _sample_field(field: Tensor, points: Tensor) -> Tensor:
    """A vector field ``(N, 2, H, W)`` read bilinearly at ``points (N, 2, H, W)``, the border
    repeated outside (an object flow continues past the grid's edge)."""
    h, w = field.shape[-2:]
    clamped = torch.stack([points[:, 0].clamp(0, w - 1), points[:, 1].clamp(0, h - 1)], dim=1)
    return sample(field, clamped, "bilinear", field.new_zeros(2))


class OutputMode(nn.Module):
    """From the heads' pre-activation outputs and the fed frame to one step's prediction.

    Built by :func:`build_output_mode`; :class:`~ogm_lightning.models.heads.OutputHeads` builds
    the convolutions of the configured heads and of :attr:`extra_channels` (the object flow and
    the ego increment of ``warp``), calls :meth:`initialise` on their last convolutions once, and
    :meth:`forward` at every step (the rollouts call :meth:`warp_step` in ``warp``).

    Args:
        mode: one of :data:`OUTPUT_MODES`.
        activations: activation of each configured head (``identity``, ``sigmoid``, ``softmax``).
        head_channels: the channel names of each configured head.
        anchor_index: index of the occupancy channel in the fed frame ``(B, C_in, H, W)``.
        bound: residual bound for identity heads, a key of :data:`RESIDUAL_BOUNDS`.
        max_flow: bound of the object flow and of the learned ego translation in cells per step
            (``warp``): ``max_flow · tanh(raw)``.
        resample: how ``warp`` moves the anchor, a key of
            :data:`~ogm_lightning.models.ego_motion.RESAMPLING_MODES`: ``bilinear`` gathers
            bilinearly, ``nearest`` gathers the nearest cell (its gradient is the bilinear one,
            a straight-through estimate), ``splat`` sends every anchor cell forward and conserves
            occupied mass.
        future_poses: ``warp`` moves by the batch's future ego poses (a planner's intent) instead
            of the context poses extrapolated at constant velocity and yaw rate. Off by default;
            a run using it must say so.
        object_flow: ``warp`` learns a per-cell object flow on top of the ego motion (the
            default); ``False`` moves the anchor by the ego motion alone, and only the bounded
            correction is learned (no flow head).
        cell_size: metres per cell, the unit of the poses to cells.
        max_yaw: bound of the learned ego yaw increment in radians per step.
    """

    def __init__(
        self,
        mode: str,
        activations: Sequence[str],
        head_channels: Sequence[Sequence[str]],
        anchor_index: int = 0,
        bound: str = "gated",
        max_flow: float = 4.0,
        resample: str = "bilinear",
        future_poses: bool = False,
        cell_size: float = 1 / 3,
        max_yaw: float = 0.1,
        object_flow: bool = True,
    ) -> None:
        super().__init__()
        if mode not in OUTPUT_MODES:
            raise unknown_name("model.output", mode, list(OUTPUT_MODES))
        if bound not in RESIDUAL_BOUNDS:
            raise unknown_name("model.output_bound", bound, list(RESIDUAL_BOUNDS))
        if resample not in RESAMPLING_MODES:
            raise unknown_name("model.output_resample", resample, list(RESAMPLING_MODES))
        if len(activations) != len(head_channels):
            raise ConfigError("one activation per head is needed")
        if max_flow <= 0 or max_yaw <= 0 or cell_size <= 0:
            raise ConfigError(
                f"max_flow, max_yaw and cell_size must be > 0, got {max_flow}, {max_yaw}, "
                f"{cell_size}"
            )
        self.mode, self.bound, self.max_flow = mode, bound, float(max_flow)
        self.resample, self.future_poses = resample, bool(future_poses)
        self.cell_size, self.max_yaw = float(cell_size), float(max_yaw)
        self.object_flow = bool(object_flow)
        self.activations = list(activations)
        self.head_channels = [list(c) for c in head_channels]
        self.anchor_index = int(anchor_index)

    @property
    def extra_channels(self) -> list[int]:
        """Channels of the extra heads this mode needs after the configured ones (warp: the object
        flow, 2, unless ``object_flow`` is off, and the ego increment, 3)."""
        if self.mode != "warp":
            return []
        return [2, 3] if self.object_flow else [3]

    @property
    def anchored(self) -> bool:
        return self.mode != "direct"

    def initialise(self, last_convs: Sequence[nn.Conv2d]) -> None:
        """Zero the last convolution of every head (configured heads, then the extra ones) in the
        anchored modes, so that the untrained model predicts its anchor; ``direct``: nothing."""
        if not self.anchored:
            return
        for conv in last_convs:
            nn.init.zeros_(conv.weight)
            if conv.bias is not None:
                nn.init.zeros_(conv.bias)

    def flow(self, raw_flow: Tensor) -> Tensor:
        """Bounded object flow ``(B, 2, H, W)`` in cells from the flow head's raw output."""
        return self.max_flow * torch.tanh(raw_flow)

    def ego_increment(self, raw_ego: Tensor) -> CellMap:
        """The learned ego motion of one step, a cell map ``(N, 2, 2)``, ``(N, 2)`` (cells of the
        predicted frame → positions in the fed frame), from the ego head's raw output
        ``(N, 3, H, W)`` averaged over the grid: translation ``max_flow · tanh`` cells, yaw
        ``max_yaw · tanh`` radians; the identity at zero."""
        z = raw_ego.mean(dim=(2, 3))
        shift = self.max_flow * torch.tanh(z[:, :2])
        yaw = self.max_yaw * torch.tanh(z[:, 2])
        c, s = torch.cos(yaw), torch.sin(yaw)
        lin = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], dim=-2)
        return lin, shift

    def anchors(self, last: Tensor) -> Tensor:
        """``(N, sum C_k, H, W)`` anchors of the configured heads' channels from the fed frame."""
        occ = last[:, self.anchor_index : self.anchor_index + 1]
        return torch.cat([occupancy_prior(occ, ch) for ch in self.head_channels], dim=1)

    def start(self, last: Tensor) -> WarpState:
        """The :class:`WarpState` of a ground-truth frame ``last (N, C_in, H, W)``: its own
        anchor, no motion."""
        n, _, h, w = last.shape
        return WarpState(self.anchors(last), identity_map((n,), last), last.new_zeros(n, 2, h, w))

    def restart(self, state: WarpState, last: Tensor, truth: Tensor) -> WarpState:
        """``state`` where ``truth (N,)`` is False, :meth:`start` of ``last`` where it is True
        (the fed frame was ground truth: the accumulation starts again from it)."""
        fresh = self.start(last)
        t4 = truth.view(-1, 1, 1, 1)
        return WarpState(
            torch.where(t4, fresh.anchor, state.anchor),
            (
                torch.where(truth.view(-1, 1, 1), fresh.rigid[0], state.rigid[0]),
                torch.where(truth.view(-1, 1), fresh.rigid[1], state.rigid[1]),
            ),
            torch.where(t4, fresh.objects, state.objects),
        )

    def warp_step(
        self,
        raw: Sequence[Tensor],
        base: WarpState,
        ego: CellMap | None = None,
        box: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, WarpState, Tensor]:
        """One ``warp`` prediction: the anchor of ``base`` resampled once by the accumulated
        motion, then the bounded correction.

        With ``f`` the step's object flow (cells of the predicted frame) and ``e`` the ego motion
        from the predicted frame to the fed one (``ego``, else the learned
        :meth:`ego_increment`), the accumulated object flow is
        ``a(x) = f(x) + Rᵀ a_fed(e(x − f(x)))`` (``R`` the rotation of ``e``; with no ego motion
        ``a(x) = f(x) + a_fed(x − f(x))``), the rigid map ``rigid_fed ∘ e``, and the prediction
        reads the anchor at ``rigid(x − a(x))``. Cells with no source are unknown; the cells of
        ``box`` keep the anchor's values.

        Args:
            raw: the heads' raw outputs, as :meth:`forward`.
            base: the :class:`WarpState` of the fed frame.
            ego: cell map ``(N, 2, 2)``, ``(N, 2)`` of the ego motion, or ``None`` (learned).
            box: ``(N, H, W)`` bool ego box, or ``None``.

        Returns:
            ``(pred, logits, state, flow)``: the prediction and logits as :meth:`forward`, the
            predicted frame's :class:`WarpState`, and ``flow (N, 2, H, W)``, the displacement
            ``x − source(x)`` in cells from the anchor frame's cell to this frame's (ego motion
            included).
        """
        n = len(self.activations)
        self._check_raw(raw)
        b, _, h, w = base.anchor.shape
        if self.object_flow:
            f = self.flow(raw[n])
        else:
            f = base.anchor.new_zeros(b, 2, h, w)
        e = ego if ego is not None else self.ego_increment(raw[-1])
        pos = _positions(b, h, w, f)
        lin_e = e[0]
        carried = _sample_field(base.objects, map_points(e, pos - f, h, w))
        objects = f + torch.einsum("nji,njhw->nihw", lin_e, carried)
        rigid = compose_maps(base.rigid, e)
        source = map_points(rigid, pos - objects, h, w)
        names = [c for ch in self.head_channels for c in ch]
        fill = unknown_fill(names, f)
        anchor = vacate_box(base.anchor, box, free_fill(names, f))
        if self.resample == "splat":
            back = map_points(invert_map(rigid), pos, h, w)
            moved = splat(anchor, back + _sample_field(objects, back), fill)
        else:
            moved = sample(anchor, source, "bilinear", fill)
            if self.resample == "nearest":
                moved = moved + (sample(anchor, source, "nearest", fill) - moved).detach()
        moved = keep_box(moved, base.anchor, box)
        sizes = [len(ch) for ch in self.head_channels]
        pred, logits = self._corrected(raw[:n], list(moved.split(sizes, dim=1)))
        return pred, logits, WarpState(base.anchor, rigid, objects), pos - source

    def _check_raw(self, raw: Sequence[Tensor]) -> None:
        n = len(self.activations)
        if len(raw) != n + len(self.extra_channels):
            raise ConfigError(
                f"output mode {self.mode!r} expects {n + len(self.extra_channels)} head outputs, "
                f"got {len(raw)}"
            )

    def forward(self, raw: Sequence[Tensor], last: Tensor | None) -> tuple[Tensor, Tensor]:
        """One step's prediction.

        Args:
            raw: the heads' pre-activation outputs, one ``(B, C_k, H, W)`` per configured head,
                then one per :attr:`extra_channels`.
            last: ``(B, C_in, H, W)``, the frame fed at this step (needed unless ``direct``); in
                ``warp`` it is taken as ground truth and moved by the learned motion of one step
                (the rollouts call :meth:`warp_step` with the accumulated state instead).

        Returns:
            ``(pred, logits)``, each ``(B, sum C_k, H, W)`` over the configured heads: ``pred``
            the outputs (probabilities except under an identity head, in ``direct`` and under the
            ``additive`` bound), ``logits`` the pre-activation values: the raw outputs in
            ``direct``; in the anchored modes the raw correction for identity heads and the
            anchored logits for sigmoid / softmax heads (``activation(logits) == pred``).
        """
        self._check_raw(raw)
        n = len(self.activations)
        if not self.anchored:
            outs = [_activate(act, z) for act, z in zip(self.activations, raw)]
            return torch.cat(outs, dim=1), torch.cat(list(raw), dim=1)
        if last is None:
            raise ConfigError(f"output mode {self.mode!r} needs the fed frame (last=...)")
        if self.mode == "warp":
            pred, logits, _, _ = self.warp_step(raw, self.start(last))
            return pred, logits
        sizes = [len(ch) for ch in self.head_channels]
        return self._corrected(raw[:n], list(self.anchors(last).split(sizes, dim=1)))

    def _corrected(self, raw: Sequence[Tensor], anchors: Sequence[Tensor]) -> tuple[Tensor, Tensor]:
        """The anchors of the configured heads moved by their bounded corrections ``raw``."""
        outs, logits = [], []
        for act, z, a in zip(self.activations, raw, anchors):
            if act == "identity":
                outs.append(bounded_residual(a, z, self.bound))
                logits.append(z)
            elif act == "sigmoid":
                a = a.clamp(_EPS, 1 - _EPS)
                zl = torch.log(a) - torch.log1p(-a) + z
                outs.append(torch.sigmoid(zl))
                logits.append(zl)
            else:  # softmax
                zl = torch.log(a + _EPS) + z
                outs.append(torch.softmax(zl, dim=1))
                logits.append(zl)
        return torch.cat(outs, dim=1), torch.cat(logits, dim=1)


def _activate(activation: str, logits: Tensor) -> Tensor:
    if activation == "sigmoid":
        return torch.sigmoid(logits)
    if activation == "softmax":
        return torch.softmax(logits, dim=1)
    return logits


def build_output_mode(
    mode: str,
    activations: Sequence[str],
    head_channels: Sequence[Sequence[str]],
    input_channels: Sequence[str],
    *,
    bound: str = "gated",
    max_flow: float = 4.0,
    resample: str = "bilinear",
    future_poses: bool = False,
    cell_size: float = 1 / 3,
    object_flow: bool = True,
) -> OutputMode:
    """The :class:`OutputMode` of heads with these activations and channel names (``bound``,
    ``max_flow``, ``resample``, ``future_poses``, ``cell_size``, ``object_flow``: see
    :class:`OutputMode`).

    Raises:
        ConfigError: unknown ``mode`` / ``bound`` (listing the valid ones), or an anchored mode
            whose input has no occupancy channel (the anchor is the fed occupancy frame).
    """
    inputs = list(input_channels)
    if mode not in OUTPUT_MODES:
        raise unknown_name("model.output", mode, list(OUTPUT_MODES))
    if mode != "direct" and OCCUPANCY not in inputs:
        raise ConfigError(
            f"model.output {mode!r} anchors on the fed occupancy frame, but the input channels "
            f"{inputs} hold no {OCCUPANCY!r}"
        )
    index = inputs.index(OCCUPANCY) if OCCUPANCY in inputs else 0
    return OutputMode(
        mode, activations, head_channels, index, bound=bound, max_flow=max_flow,
        resample=resample, future_poses=future_poses, cell_size=cell_size,
        object_flow=object_flow,
    )  # fmt: skip
