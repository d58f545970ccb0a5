"""The one rollout every learned backbone shares.

A backbone supplies only its network: a recurrent one a per-step ``step(x, state)`` on the patch
grid (:class:`RecurrentRollout`), a non-recurrent one a ``translate(window)`` that maps ``K``
frames to features of the next ``K`` (:class:`ChunkRollout`). Everything else lives here, once:

* argument checks of ``frames``, ``context`` and ``sampling_mask``;
* which frame a step reads (:meth:`Rollout.step_input`): the ground truth inside the context, the
  predicted input channels (``feedback``) after it, or what a scheduled-sampling mask says;
* the output heads and the turn of their outputs into the step's prediction
  (:meth:`Rollout.emit`, the single place the output mode, ``direct`` / ``residual`` / ``warp``
  of :mod:`~ogm_lightning.models.output_modes`, acts; :meth:`Rollout.emit_warp` in ``warp``);
* in ``warp``, the state that makes every predicted frame one resampling of the last
  ground-truth frame fed before it, the ego motion from optional ego poses
  (:meth:`Rollout.warp_setup`), and the flow of the last forward (:attr:`Rollout.warp_flow`);
* ``return_logits`` and auxiliary losses (:meth:`Rollout.auxiliary_losses`).

Output layout of every backbone: predictions of frames ``1 … T − 1`` for ``T`` input frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.models.ego_motion import (
    CellMap,
    ego_box,
    extrapolate_poses,
    pose_cell_map,
    relative_pose,
)
from ogm_lightning.models.heads import HeadSpec, OutputHeads
from ogm_lightning.models.output_modes import OutputMode, WarpState
from ogm_lightning.models.patches import fold_patches


def check_filter_and_patch(filter_size: int, patch_size: int) -> None:
    """Raise a ConfigError for an even/non-positive ``filter_size`` or a ``patch_size`` < 1."""
    if filter_size < 1 or filter_size % 2 == 0:
        raise ConfigError(f"filter_size must be odd and positive, got {filter_size}")
    if patch_size < 1:
        raise ConfigError(f"patch_size must be >= 1, got {patch_size}")


def check_widths(num_hidden: Sequence[int]) -> list[int]:
    """``num_hidden`` as a list; a ConfigError unless it is a non-empty list of positive widths."""
    widths = list(num_hidden)
    if not widths or any(n < 1 for n in widths):
        raise ConfigError(f"num_hidden must be a non-empty list of positive widths, got {widths}")
    return widths


class Rollout(nn.Module):
    """Base of the learned backbones: heads, feedback, sampling masks, output layout.

    Args:
        in_channels: channels of an input frame (``C_in``).
        out_channels: channels of an output frame (sum over ``heads``).
        patch_size: side of the square patches frames are folded into (space to depth).
        heads: output heads; default one 1×1 convolution with identity activation.
        feedback: indices of output channels fed back as the next input once the context is over
            (default: the first ``in_channels`` outputs).

    Subclasses build their layers, then call :meth:`init_heads` with their ``output`` mode (last,
    so that parameter creation order, and with it the seeded initial weights, is the subclass's
    own).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        patch_size: int,
        heads: Sequence[HeadSpec] | None,
        feedback: Sequence[int] | None,
    ) -> None:
        super().__init__()
        if patch_size < 1:
            raise ConfigError(f"patch_size must be >= 1, got {patch_size}")
        specs = list(heads) if heads is not None else [HeadSpec(out_channels)]
        if sum(h.channels for h in specs) != out_channels:
            raise ConfigError(
                f"out_channels={out_channels} but the heads emit "
                f"{sum(h.channels for h in specs)} channels"
            )
        fb = list(feedback) if feedback is not None else list(range(in_channels))
        if len(fb) != in_channels or any(not 0 <= i < out_channels for i in fb):
            raise ConfigError(
                f"feedback must name {in_channels} output channel(s) in [0, {out_channels}), "
                f"got {fb}"
            )
        self.in_channels, self.out_channels = in_channels, out_channels
        self.patch_size = patch_size
        self.head_specs = specs
        self.register_buffer("feedback_index", torch.tensor(fb, dtype=torch.long), persistent=False)
        self._aux: dict[str, Tensor] = {}
        self.warp_flow: Tensor | None = None
        """``warp``: the flow of the last forward, ``(B, T − 1, 2, H, W)`` in cells: at each
        predicted frame, ``x − source(x)``, the displacement from the cell of the anchor frame
        (the last ground-truth frame fed before it) that the frame reads at cell ``x``, ego
        motion included, channels ``(col, row)``. ``None`` in the other modes."""

    def init_heads(
        self, features: int, patch_size: int | None = None, output: OutputMode | None = None
    ) -> None:
        """Create ``self.heads`` reading ``features`` channels on a grid folded by ``patch_size``
        (default: the backbone's), with the output mode ``output`` (default ``direct``)."""
        p = self.patch_size if patch_size is None else patch_size
        self.heads = OutputHeads(features, self.head_specs, p, mode=output)

    # ------------------------------------------------------------------ shared pieces
    def emit(self, features: Tensor, last: Tensor) -> tuple[Tensor, Tensor]:
        """Turn top features into the step's prediction: the one place the output mode acts.

        Args:
            features: ``(N, F, h, w)`` top features of the predicted frame.
            last: ``(N, C_in, H, W)`` the last frame fed to the network before this prediction
                (the anchor of the ``residual`` and ``warp`` modes).

        Returns:
            ``(prediction, logits)`` each ``(N, out_channels, H, W)``; the prediction is what
            the rollout feeds back (its ``feedback`` channels) and what the model returns.
        """
        return self.heads(features, last=last)

    @property
    def warps(self) -> bool:
        """Whether the output mode is ``warp``."""
        return self.heads.mode.mode == "warp"

    def emit_warp(
        self, features: Tensor, base: WarpState, ego: CellMap | None, box: Tensor | None
    ) -> tuple[Tensor, Tensor, WarpState, Tensor]:
        """``warp``: the step's prediction from top features ``(N, F, h, w)`` and the state of the
        fed frame, moved by ``ego`` (``None``: learned); see
        :meth:`~ogm_lightning.models.output_modes.OutputMode.warp_step`."""
        raw = [h(features) for h in self.heads.heads]
        return self.heads.mode.warp_step(raw, base, ego, box)

    def warp_setup(
        self, frames: Tensor, context: int, poses: Tensor | None
    ) -> tuple[Tensor | None, Tensor]:
        """``warp``: the ego pose of every frame and the ego box.

        Args:
            frames: ``(B, T, C_in, H, W)``.
            context: observed frames.
            poses: ``None`` or ``(B, T_p, 3)`` ego poses ``(x, y, yaw)`` (metres, radians) of the
                frames; the first ``context`` are read, and with the output mode's
                ``future_poses`` the first ``T`` (``T_p ≥ T``), else the future is extrapolated
                at constant velocity and yaw rate.

        Returns:
            ``(track, box)``: ``(B, T, 3)`` poses (``None`` without poses: the ego motion is
            learned) and the ``(B, H, W)`` bool ego box found in the context frames.
        """
        mode = self.heads.mode
        b, t_total = frames.shape[:2]
        box = ego_box(frames[:, :context, mode.anchor_index])
        if poses is None:
            return None, box
        need = t_total if mode.future_poses else context
        if poses.dim() != 3 or poses.shape[0] != b or poses.shape[1] < need or poses.shape[2] != 3:
            what = "future_poses reads every frame's" if mode.future_poses else "the context's"
            raise ShapeError(
                f"poses must be (B={b}, T >= {need}, 3) ({what} poses), got {tuple(poses.shape)}"
            )
        if mode.future_poses:
            return poses[:, :t_total], box
        ctx = poses[:, :context]
        return torch.cat([ctx, extrapolate_poses(ctx, t_total - context)], dim=1), box

    def ego_map(
        self, track: Tensor | None, src: int, dst: Sequence[int], like: Tensor
    ) -> CellMap | None:
        """Cell maps ``(B, len(dst), 2, 2)``, ``(B, len(dst), 2)`` from the frames ``dst`` to the
        frame ``src`` of the pose ``track`` (indices past its end read its last pose), in
        ``like``'s dtype; ``None`` without a track."""
        if track is None:
            return None
        idx = torch.tensor(dst, device=track.device).clamp(max=track.shape[1] - 1)
        target = track.index_select(1, idx)
        rel = relative_pose(track[:, src : src + 1].expand_as(target), target)
        lin, shift = pose_cell_map(rel, self.heads.mode.cell_size)
        return lin.to(like.dtype), shift.to(like.dtype)

    @staticmethod
    def fed_truth(t: int, use_gt: Tensor | None, context: int, b: int, like: Tensor) -> Tensor:
        """``(B,)`` bool: whether step ``t`` reads the ground truth of frame ``t`` (the rule of
        :meth:`step_input`)."""
        if t == 0 or use_gt is None:
            return torch.full((b,), t < context, dtype=torch.bool, device=like.device)
        return use_gt[t - 1].reshape(b)

    def check_inputs(
        self, frames: Tensor, context: int, sampling_mask: Tensor | None
    ) -> Tensor | None:
        """Validate the inputs; returns the mask as bool ``(T − 2, B, 1, 1, 1)`` (or ``None``)."""
        name = type(self).__name__
        if frames.dim() != 5 or frames.shape[2] != self.in_channels:
            raise ShapeError(
                f"{name} expects frames (B, T, {self.in_channels}, H, W), got {tuple(frames.shape)}"
            )
        b, t_total = frames.shape[:2]
        if t_total < 2 or not 1 <= context <= t_total - 1:
            raise ShapeError(
                f"need T >= 2 frames and 1 <= context < T, got T={t_total}, context={context}"
            )
        if sampling_mask is not None and tuple(sampling_mask.shape) != (b, t_total - 2):
            raise ShapeError(
                f"sampling_mask must be ({b}, {t_total - 2}), got {tuple(sampling_mask.shape)}"
            )
        p = self.patch_size
        h_grid, w_grid = frames.shape[-2:]
        if h_grid % p or w_grid % p:
            raise ShapeError(f"grid {h_grid}×{w_grid} is not divisible by patch_size={p}")
        if sampling_mask is None:
            return None
        # (T - 2, B, 1, 1, 1) bool, built once per sequence on the frames' device
        mask = sampling_mask.to(device=frames.device, dtype=torch.bool)
        return mask.T.reshape(-1, b, 1, 1, 1)

    def step_input(
        self, frames: Tensor, t: int, prev: Tensor | None, use_gt: Tensor | None, context: int
    ) -> Tensor:
        """The frame step ``t`` reads, ``(B, C_in, H, W)``.

        ``prev`` is the prediction of frame ``t`` (``(B, out_channels, H, W)``; ``None`` at
        ``t = 0``). With ``use_gt`` (a mask from :meth:`check_inputs`), True at ``[t − 1]`` reads
        the ground truth, False the prediction; without it, ground truth for ``t < context``.
        """
        x = frames[:, t]
        if t == 0:
            return x
        assert prev is not None
        fed = prev.index_select(1, self.feedback_index)
        if use_gt is not None:
            # a select, bit-identical to the blend m * x + (1 - m) * fed of a 0/1 mask
            return torch.where(use_gt[t - 1], x, fed.to(x.dtype))
        return fed if t >= context else x

    def auxiliary_losses(self, preds: Tensor, target: Tensor) -> dict[str, Tensor]:
        """Extra loss terms of the last training forward, already weighted (e.g. PredRNN-V2's
        memory decoupling), plus those computed from ``preds`` and ``target`` (both
        ``(B, T − 1, C, H, W)``). Empty for most backbones; reading them clears them."""
        aux, self._aux = self._aux, {}
        return aux

    def _set_aux(self, name: str, value: Tensor) -> None:
        self._aux[name] = value


class RecurrentRollout(Rollout):
    """A rollout one frame at a time through a recurrent ``step``.

    Subclasses implement:

    * ``initial_state(batch, h, w, like) -> state`` (``h, w``: the patch grid, ``like``: a tensor
      giving dtype and device);
    * ``step(x, state) -> (features, state)`` with ``x: (B, C_in·p², h, w)`` and ``features``
      ``(B, F, h, w)`` read by the heads;
    * optionally ``finish(state)`` after the last step (e.g. to store an auxiliary loss).
    """

    def initial_state(self, batch: int, h: int, w: int, like: Tensor) -> Any:
        raise NotImplementedError

    def step(self, x: Tensor, state: Any) -> tuple[Tensor, Any]:
        raise NotImplementedError

    def finish(self, state: Any) -> None:
        """Called after the last step of a rollout with its final state."""

    def forward(
        self,
        frames: Tensor,
        context: int,
        *,
        sampling_mask: Tensor | None = None,
        return_logits: bool = False,
        poses: Tensor | None = None,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Roll out the predictor.

        Args:
            frames: ``(B, T, in_channels, H, W)``; the first ``context`` frames are observed, later
                ones are only read where ``sampling_mask`` says so (training). ``T`` may be any
                length ≥ 2, e.g. ``context + 15`` at test time.
            context: number of observed frames (≥ 1).
            sampling_mask: optional bool ``(B, T − 2)``; True at ``[:, t − 1]`` feeds the ground
                truth frame ``t`` as input of step ``t``, False the model's own prediction of it.
                Default: ground truth for ``t < context``, predictions afterwards.
            return_logits: also return the heads' pre-activation outputs.
            poses: optional ``(B, T_p, 3)`` ego poses of the frames (``warp`` moves by them, see
                :meth:`warp_setup`; the other modes ignore them).

        Returns:
            predictions of frames ``1 … T − 1``: ``(B, T − 1, out_channels, H, W)`` (and the logits
            of the same shape when ``return_logits``). In ``warp`` each prediction is one
            resampling of the last ground-truth frame fed before it, and :attr:`warp_flow` holds
            the flow.
        """
        use_gt = self.check_inputs(frames, context, sampling_mask)
        b, t_total = frames.shape[:2]
        p = self.patch_size
        state = self.initial_state(b, frames.shape[-2] // p, frames.shape[-1] // p, frames)
        warp = self.warps
        track, box = self.warp_setup(frames, context, poses) if warp else (None, None)
        outputs, logits, flows = [], [], []
        prev: Tensor | None = None
        moved: WarpState | None = None
        for t in range(t_total - 1):
            x = self.step_input(frames, t, prev, use_gt, context)
            features, state = self.step(fold_patches(x, p), state)
            if warp:
                mode = self.heads.mode
                truth = self.fed_truth(t, use_gt, context, b, x)
                base = mode.start(x) if moved is None else mode.restart(moved, x, truth)
                ego = self.ego_map(track, t, [t + 1], x)
                ego = None if ego is None else (ego[0][:, 0], ego[1][:, 0])
                out, logit, moved, flow = self.emit_warp(features, base, ego, box)
                flows.append(flow)
            else:
                out, logit = self.emit(features, x)
            outputs.append(out)
            logits.append(logit)
            prev = out
        self.finish(state)
        self.warp_flow = torch.stack(flows, dim=1) if warp else None
        preds = torch.stack(outputs, dim=1)
        return (preds, torch.stack(logits, dim=1)) if return_logits else preds


class ChunkRollout(Rollout):
    """A rollout ``K`` frames at a time through a non-recurrent ``translate`` (SimVP, TAU).

    ``translate(window)`` maps a window ``(B, K, C_in, H, W)`` of consecutive frames to features
    ``(B, K, F, h, w)`` of the ``K`` frames after it (``K = context``). The rollout of ``T``
    frames:

    * frames ``1 … K − 1`` (the in-context outputs, scored when ``loss_frames: all``): one chunk
      on a window holding frame 0 ``K`` times, i.e. as if the world had stood still before the
      first observation; its first ``K − 1`` outputs are kept;
    * frames ``K … 2K − 1``: the chunk on frames ``0 … K − 1``;
    * every later chunk reads the ``K`` frames before it, each the ground truth or the model's
      prediction of it by the same rule as a recurrent step (:meth:`Rollout.step_input`), so
      5 → 15 feeds predictions back in three chunks; the last chunk is cut at ``T − 1``.

    Every output depends only on earlier frames, so the rollout is causal too.
    """

    def __init__(self, *args: Any, context: int, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if context < 1:
            raise ConfigError(f"the chunk length (model.context) must be >= 1, got {context}")
        self.context = context

    def translate(self, window: Tensor) -> Tensor:
        raise NotImplementedError

    def chunk(self, window: Tensor, last: Tensor) -> tuple[Tensor, Tensor]:
        """Predictions and logits ``(B, K, out_channels, H, W)`` of the ``K`` frames after
        ``window (B, K, C_in, H, W)``; ``last (B, C_in, H, W)`` is its last frame."""
        b, k = window.shape[:2]
        features = self.translate(window).flatten(0, 1)
        last_k = last.unsqueeze(1).expand(b, k, *last.shape[1:]).flatten(0, 1)
        out, logit = self.emit(features, last_k)
        return out.unflatten(0, (b, k)), logit.unflatten(0, (b, k))

    def chunk_warp(
        self, window: Tensor, base: WarpState, ego: CellMap | None, box: Tensor
    ) -> tuple[Tensor, Tensor, list[WarpState], Tensor]:
        """``warp``: the ``K`` frames after ``window (B, K, C_in, H, W)``, each one resampling of
        the anchor of ``base`` (the state of the window's last frame) by the motion from that
        frame (``ego``: ``(B, K, 2, 2)``, ``(B, K, 2)``, or ``None``: learned). Returns the
        predictions and logits ``(B, K, out_channels, H, W)``, the ``K`` frames' states and their
        flow ``(B, K, 2, H, W)``."""
        b, k = window.shape[:2]
        features = self.translate(window).flatten(0, 1)

        def rep(x: Tensor) -> Tensor:
            return x.unsqueeze(1).expand(b, k, *x.shape[1:]).flatten(0, 1)

        base_k = WarpState(
            rep(base.anchor), (rep(base.rigid[0]), rep(base.rigid[1])), rep(base.objects)
        )
        ego_k = None if ego is None else (ego[0].flatten(0, 1), ego[1].flatten(0, 1))
        out, logit, moved, flow = self.emit_warp(features, base_k, ego_k, rep(box))

        def frame(x: Tensor, j: int) -> Tensor:
            return x.unflatten(0, (b, k))[:, j]

        states = [
            WarpState(
                frame(moved.anchor, j),
                (frame(moved.rigid[0], j), frame(moved.rigid[1], j)),
                frame(moved.objects, j),
            )
            for j in range(k)
        ]
        return (
            out.unflatten(0, (b, k)),
            logit.unflatten(0, (b, k)),
            states,
            flow.unflatten(0, (b, k)),
        )

    def forward(
        self,
        frames: Tensor,
        context: int,
        *,
        sampling_mask: Tensor | None = None,
        return_logits: bool = False,
        poses: Tensor | None = None,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Same contract as :meth:`RecurrentRollout.forward`; ``context`` must equal the chunk
        length the model was built with."""
        use_gt = self.check_inputs(frames, context, sampling_mask)
        k = self.context
        if context != k:
            raise ShapeError(
                f"{type(self).__name__} maps {k} frames to {k} (built with context={k}); "
                f"got context={context}"
            )
        b, t_total = frames.shape[:2]
        warp = self.warps
        track, box = self.warp_setup(frames, context, poses) if warp else (None, None)
        mode = self.heads.mode
        preds: list[Tensor] = []
        logits: list[Tensor] = []
        flows: list[Tensor] = []
        states: list[WarpState] = []  # of the predicted frames 1, 2, ...
        if k > 1:  # frames 1 .. K-1 from a window of frame 0 repeated
            first = frames[:, 0]
            window = first.unsqueeze(1).expand(-1, k, -1, -1, -1)
            if warp:
                ego = self.ego_map(track, 0, list(range(1, k + 1)), first)
                out, logit, st, flow = self.chunk_warp(window, mode.start(first), ego, box)
                states += st[: k - 1]
                flows += flow[:, : k - 1].unbind(1)
            else:
                out, logit = self.chunk(window, first)
            preds += out[:, : k - 1].unbind(1)
            logits += logit[:, : k - 1].unbind(1)
        for start in range(k, t_total, k):  # frames start .. start+K-1
            window = [
                self.step_input(frames, t, preds[t - 1] if t > 0 else None, use_gt, context)
                for t in range(start - k, start)
            ]
            n = min(k, t_total - start)
            if warp:
                fed = start - 1
                last = window[-1]
                truth = self.fed_truth(fed, use_gt, context, b, last)
                base = mode.start(last) if fed == 0 else mode.restart(states[fed - 1], last, truth)
                ego = self.ego_map(track, fed, list(range(start, start + k)), last)
                out, logit, st, flow = self.chunk_warp(torch.stack(window, dim=1), base, ego, box)
                states += st[:n]
                flows += flow[:, :n].unbind(1)
            else:
                out, logit = self.chunk(torch.stack(window, dim=1), window[-1])
            preds += out[:, :n].unbind(1)
            logits += logit[:, :n].unbind(1)
        self.warp_flow = torch.stack(flows, dim=1) if warp else None
        pred = torch.stack(preds, dim=1)
        return (pred, torch.stack(logits, dim=1)) if return_logits else pred
