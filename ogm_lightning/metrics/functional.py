"""Functional forms of the OGM metrics (pure torch, CPU and GPU, no Python loop over cells).

Every function takes grids ``(..., H, W)`` with values in [0, 1] and returns one value per grid
``(...)`` unless stated otherwise. Category convention (study section 3.4.3), with thresholds
``(low, high)``:

* 0 = free      ``p < low``
* 1 = unknown   ``low <= p < high``
* 2 = occupied  ``p >= high``

The occupancy-flow metrics' functional forms (per step over every cell of a batch) live in
:mod:`.functional_flow` and are part of this namespace too: :func:`occupancy_auc`,
:func:`pooled_soft_iou`, :func:`flow_epe`, :func:`flow_grounded_auc`,
:func:`flow_grounded_soft_iou`, with :func:`flow_origins` and :func:`warp_origin`.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics._checks import DEFAULT_THRESHOLDS, check_pair, check_thresholds
from ogm_lightning.metrics.functional_flow import (  # noqa: F401 (this namespace)
    flow_epe,
    flow_grounded_auc,
    flow_grounded_soft_iou,
    flow_origins,
    occupancy_auc,
    pooled_soft_iou,
    warp_origin,
)

EmptySource = Literal["zero", "penalty"]
EmptyTarget = Literal["skip", "penalty"]
NoPositive = Literal["skip", "zero"]

# Cells per chunk of the distance transform: bounds the peak memory of image similarity to a few
# hundred MiB whatever the batch (2**21 cells = 128 grid pairs of 128 x 128).
_IS_CHUNK_CELLS = 2**21


def categorize(x: Tensor, thresholds: tuple[float, float] = DEFAULT_THRESHOLDS) -> Tensor:
    """Category of every cell: 0 free (``x < low``), 1 unknown, 2 occupied (``x >= high``).

    Args:
        x: grids ``(..., H, W)``, values in [0, 1].
        thresholds: ``(low, high)``.

    Returns:
        ``int8`` tensor of the same shape with values in {0, 1, 2}.
    """
    low, high = thresholds
    return (x >= low).to(torch.int8) + (x >= high).to(torch.int8)


def _running_min(x: Tensor, dim: int) -> Tensor:
    """Inclusive prefix minimum along ``dim`` by doubling (Hillis-Steele).

    ``ceil(log2 n)`` element-wise minima over shifted views: unlike ``torch.cummin`` (which also
    builds an index tensor and is slow along a strided dimension) every step is a contiguous,
    vectorised operation on CPU and GPU, and no transpose is needed for the column pass.
    """
    n = x.shape[dim]
    x = x.clone()
    k = 1
    while k < n:
        head = x.narrow(dim, k, n - k)
        # torch.minimum reads both views before copy_ writes: no aliasing hazard.
        head.copy_(torch.minimum(head, x.narrow(dim, 0, n - k)))
        k *= 2
    return x


def _min_plus_abs(f: Tensor, dim: int) -> Tensor:
    """``h(i) = min_k f(k) + |i - k|`` along ``dim`` (exact 1-D L1 distance transform).

    Split at ``k <= i`` and ``k >= i``: ``min_{k<=i} (f(k) - k) + i`` is a running minimum, and
    ``min_{k>=i} (f(k) + k) - i`` a running minimum from the other end, so two prefix minima
    replace the sequential recurrence of the classic two-pass chamfer algorithm.
    """
    n = f.shape[dim]
    shape = [1] * f.ndim
    shape[dim] = n
    idx = torch.arange(n, device=f.device, dtype=f.dtype).view(shape)
    fwd = _running_min(f - idx, dim) + idx
    bwd = _running_min((f + idx).flip(dim), dim).flip(dim) - idx
    return torch.minimum(fwd, bwd)


def _scan_rows(f: Tensor) -> Tensor:
    """In place: ``f(i) <- min(f(i), f(i -+ 1) + 1)`` down then up along dim -2.

    The classic two-pass recurrence, exact for the 1-D L1 transform; each step is one vectorised
    operation over every grid and column at once (a loop over the H rows, never over cells).
    """
    h = f.shape[-2]
    for i in range(1, h):
        row = f[..., i, :]
        torch.minimum(row, f[..., i - 1, :] + 1, out=row)
    for i in range(h - 2, -1, -1):
        row = f[..., i, :]
        torch.minimum(row, f[..., i + 1, :] + 1, out=row)
    return f


DistanceMethod = Literal["auto", "scan", "doubling"]


def l1_distance_transform(mask: Tensor, *, method: DistanceMethod = "auto") -> Tensor:
    """Exact Manhattan (city-block) distance from every cell to the nearest ``True`` cell.

    The L1 distance is separable: ``D(i, j) = min_k |i - k| + min_l (|j - l| + f(k, l))`` with
    ``f = 0`` on the sites, so a 1-D transform along the rows followed by one along the columns is
    exact (not a chamfer approximation). Two equivalent 1-D kernels:

    * ``"scan"``: the two-pass recurrence, H (or W) steps each vectorised over all grids; least
      memory traffic, the fastest on CPU;
    * ``"doubling"``: running minima by doubling, ``log2`` steps over whole tensors; few kernel
      launches, the fastest on GPU.

    ``"auto"`` picks ``scan`` on CPU and ``doubling`` elsewhere.

    Args:
        mask: ``bool`` tensor ``(..., H, W)``; all leading dimensions are independent grids.
        method: ``"auto"``, ``"scan"`` or ``"doubling"``.

    Returns:
        integer tensor ``(..., H, W)`` (``int16`` when the values fit, else ``int32``). For a
        grid without any ``True`` cell every value is at least ``2 (H + W)``, a sentinel larger
        than any distance: callers must treat empty grids themselves.
    """
    h, w = mask.shape[-2:]
    # A finite sentinel keeps integer arithmetic exact; sentinel - index stays > H + W, so it
    # never wins a minimum against a real site. int16 halves the memory traffic (the transform
    # is bandwidth-bound) whenever sentinel + index cannot overflow.
    big = 4 * (h + w)
    dtype = torch.int16 if big + max(h, w) < torch.iinfo(torch.int16).max else torch.int32
    f = (~mask).to(dtype) * big
    if method == "auto":
        method = "scan" if f.device.type == "cpu" else "doubling"
    if method == "doubling":
        f = _min_plus_abs(f, dim=-1)
        return _min_plus_abs(f, dim=-2)
    if method != "scan":
        raise ConfigError(
            f"l1_distance_transform: unknown method {method!r}; valid: auto, scan, doubling"
        )
    # Scan along contiguous rows only: transpose for the pass along W, then back.
    f = _scan_rows(f.transpose(-1, -2).contiguous())
    return _scan_rows(f.transpose(-1, -2).contiguous())


def image_similarity(
    preds: Tensor,
    target: Tensor,
    *,
    thresholds: tuple[float, float] = DEFAULT_THRESHOLDS,
    empty_target: EmptyTarget = "skip",
    empty_source: EmptySource = "zero",
    chunk_size: int | None = None,
    validate_args: bool = True,
) -> Tensor:
    """Image Similarity of Birk & Carpin per grid pair (lower is better, 0 for equal maps).

    ``IS(m1, m2) = sum_c d(m1, m2, c) + d(m2, m1, c)`` where ``d(m1, m2, c)`` is the mean over the
    cells of category ``c`` in ``m1`` of the Manhattan distance (in cells) to the nearest cell of
    category ``c`` in ``m2`` (study eq. 3.13-3.14), ``m1 = preds``, ``m2 = target``.

    The equations are undefined for a category missing from a map (0/0 when the source lacks it,
    a minimum over an empty set when the other map does); the study states no rule. Two options
    choose one:

    * ``empty_target``: a category the **target** lacks.

      - ``"skip"`` (default): the category is dropped from both directions. This is the only
        convention that yields the study's toy-world IS values (Table 4.1: 1.4-31 on binary
        targets that never contain the unknown category).
      - ``"penalty"``: the direction pred -> target scores ``H + W`` when the prediction has the
        category, and the direction target -> pred follows ``empty_source``.

    * ``empty_source``: any remaining direction whose source map lacks the category (with
      ``empty_target="skip"`` only the prediction can still lack it).

      - ``"zero"`` (default): that direction contributes 0. A category the prediction lacks but
        the target has then costs ``H + W`` once (the direction target -> pred).
      - ``"penalty"``: that direction also scores ``H + W``.

    A direction whose source has the category but the other map has none scores ``H + W``.
    ``empty_target="penalty", empty_source="penalty"`` with the thresholds ``(0.20, 0.85)``
    (:data:`~ogm_lightning.metrics.PUBLIC_CODE_THRESHOLDS`) is the public OGM metric code
    (*Occupancy-Grid-Metrics*, ``computeSimilarityMetric``): every category missing from either
    map costs ``2 (H + W)``, so on a binary target every IS is at least ``2 (H + W)``, a perfect
    prediction's included. ``empty_target="penalty", empty_source="zero"`` scores ``H + W`` for
    any frame whose prediction has one cell in a category the target lacks.

    Args:
        preds, target: grids ``(..., H, W)`` with values in [0, 1].
        thresholds: ``(low, high)`` category thresholds; the study's ``(1/3, 2/3)`` by default,
            the public code's ``(0.20, 0.85)`` is
            :data:`~ogm_lightning.metrics.PUBLIC_CODE_THRESHOLDS`.
        empty_target: ``"skip"`` or ``"penalty"`` (see above).
        empty_source: ``"zero"`` or ``"penalty"`` (see above).
        chunk_size: grid pairs per distance-transform chunk (memory bound); default keeps
            about 2M cells per chunk.
        validate_args: check shapes, the [0, 1] range, NaN and the options.

    Returns:
        ``float64`` tensor ``(...)``: one IS per grid pair, in cells, in ``[0, 6 (H + W)]``.
    """
    if validate_args:
        thresholds = check_thresholds("image_similarity", thresholds)
        preds, target = check_pair("image_similarity", preds, target)
        check_is_conventions("image_similarity", empty_target, empty_source)
    lead = preds.shape[:-2]
    h, w = preds.shape[-2:]
    p = categorize(preds, thresholds).reshape(-1, h, w)
    t = categorize(target, thresholds).reshape(-1, h, w)
    n = p.shape[0]
    if chunk_size is None:
        chunk_size = max(1, _IS_CHUNK_CELLS // (h * w))
    out = torch.empty(n, dtype=torch.float64, device=preds.device)
    for start in range(0, n, chunk_size):
        stop = min(n, start + chunk_size)
        out[start:stop] = _image_similarity_categories(
            p[start:stop], t[start:stop], empty_target, empty_source
        ).sum(dim=(1, 2))
    return out.reshape(lead)


def check_is_conventions(name: str, empty_target: str, empty_source: str) -> None:
    """Validate the absent-category options of :func:`image_similarity`.

    Raises:
        ConfigError: naming ``name`` and the offending option.
    """
    if empty_target not in ("skip", "penalty"):
        raise ConfigError(
            f"{name}: empty_target must be 'skip' or 'penalty'; got {empty_target!r}"
        )
    if empty_source not in ("zero", "penalty"):
        raise ConfigError(f"{name}: empty_source must be 'zero' or 'penalty'; got {empty_source!r}")


def _image_similarity_categories(
    p: Tensor, t: Tensor, empty_target: EmptyTarget, empty_source: EmptySource
) -> Tensor:
    """Directed mean distances ``(N, 2, 3)``: [n, 0, c] = d(pred, target, c), [n, 1, c] the other way.

    ``p`` and ``t`` are category maps ``(N, H, W)`` (int8).
    """
    h, w = p.shape[-2:]
    cats = torch.arange(3, device=p.device, dtype=p.dtype).view(1, 3, 1, 1, 1)
    masks = torch.stack((p, t), dim=1).unsqueeze(1) == cats  # (N, 3 categories, 2 maps, H, W)
    # int32 accumulators reduce about twice as fast as int64 on CPU; a per-grid distance sum is at
    # most H W (H + W), so int64 is only needed for grids of about 800 x 800 and more.
    acc = torch.int32 if h * w * (h + w) < 2**31 else torch.int64
    counts = masks.flatten(-2).sum(-1, dtype=acc).to(torch.int64)  # (N, 3, 2)
    # A distance map is only read when the category occurs in both maps (otherwise the direction
    # scores 0 or H + W): skipping the others saves a third or more of the work on binary
    # semantic channels, whose targets never hold the unknown category.
    both = (counts > 0).all(dim=-1)  # (N, 3)
    pairs = masks[both]  # (M, 2, H, W)
    dist = l1_distance_transform(pairs)
    # Direction a -> b reads b's distance map at a's cells: swap the map axis.
    pair_sums = (pairs * dist.flip(1)).flatten(-2).sum(-1, dtype=acc).to(torch.int64)
    sums = torch.zeros_like(counts)
    sums[both] = pair_sums
    sums, counts = sums.transpose(1, 2), counts.transpose(1, 2)  # (N, 2 directions, 3)
    other_counts = counts.flip(1)
    d = sums.to(torch.float64) / counts.clamp_min(1).to(torch.float64)
    penalty = torch.full_like(d, float(h + w))
    d = torch.where(other_counts == 0, penalty, d)
    empty_value = penalty if empty_source == "penalty" else torch.zeros_like(d)
    d = torch.where(counts == 0, empty_value, d)
    if empty_target == "skip":
        target_lacks = counts[:, 1:2] == 0  # (N, 1, 3): direction 1's source is the target
        d = torch.where(target_lacks, torch.zeros_like(d), d)
    return d


def squared_error_sum(preds: Tensor, target: Tensor) -> Tensor:
    """Sum of squared errors per grid ``(...)`` in ``float64`` (divide by ``H * W`` for MSE)."""
    diff = preds.to(torch.float64) - target.to(torch.float64)
    return (diff * diff).sum(dim=(-2, -1))


def mse(preds: Tensor, target: Tensor, *, validate_args: bool = True) -> Tensor:
    """Mean squared error per grid (study eq. 3.12): ``(..., H, W) -> (...)`` float64."""
    if validate_args:
        preds, target = check_pair("mse", preds, target)
    h, w = preds.shape[-2:]
    return squared_error_sum(preds, target) / (h * w)


def accuracy(
    preds: Tensor,
    target: Tensor,
    *,
    thresholds: tuple[float, float] = DEFAULT_THRESHOLDS,
    validate_args: bool = True,
) -> Tensor:
    """Share of cells whose category (free / unknown / occupied) matches the target's, per grid.

    ``(..., H, W) -> (...)`` float64 in [0, 1] (study eq. 3.18).
    """
    if validate_args:
        thresholds = check_thresholds("accuracy", thresholds)
        preds, target = check_pair("accuracy", preds, target)
    h, w = preds.shape[-2:]
    same = categorize(preds, thresholds) == categorize(target, thresholds)
    return same.sum(dim=(-2, -1), dtype=torch.int64).to(torch.float64) / (h * w)


def bin_thresholds(n: int, *, device: torch.device | None = None, dtype=torch.float32) -> Tensor:
    """The ``n`` score thresholds of binned AP: ``linspace(0, 1, n)``, as torchmetrics uses.

    Built in ``float32`` first (torchmetrics' default dtype) so that comparisons with
    ``float64`` scores give the same bins as torchmetrics.
    """
    return torch.linspace(0, 1, n, device=device).to(dtype)


def pr_histograms(scores: Tensor, positive: Tensor, thresholds: Tensor) -> Tensor:
    """Per-row histograms of scores over the threshold grid, split by label.

    Args:
        scores: ``(N, M)`` predicted scores.
        positive: ``(N, M)`` bool labels.
        thresholds: ``(K,)`` sorted thresholds.

    Returns:
        ``float64`` ``(N, 2 (K + 1))``: ``[:, :K+1]`` negatives, ``[:, K+1:]`` positives; bin ``b``
        holds scores with exactly ``b`` thresholds ``<= score``, so ``score >= thresholds[k]``
        exactly when ``b > k`` (the comparison torchmetrics' binned curve makes).
    """
    k = thresholds.numel()
    bins = torch.searchsorted(thresholds.to(scores.dtype), scores.contiguous(), right=True)
    index = bins + positive.to(bins.dtype) * (k + 1)
    hist = torch.zeros(scores.shape[0], 2 * (k + 1), dtype=torch.int64, device=scores.device)
    hist.scatter_add_(1, index, torch.ones_like(index))
    return hist.to(torch.float64)


def average_precision_from_histograms(hist: Tensor, *, no_positive: NoPositive = "skip") -> Tensor:
    """Binned AP from histograms ``(..., 2 (K + 1))`` (see :func:`pr_histograms`) -> ``(...)``.

    Uses torchmetrics' definition of the binned curve: for every threshold ``k`` precision
    ``P_k = TP_k / (TP_k + FP_k)`` (0 when nothing is predicted positive) and recall
    ``R_k = TP_k / #positives``, the point ``(R=0, P=1)`` appended, and
    ``AP = sum_n (R_n - R_{n-1}) P_n`` (study eq. 3.15), the step-wise area under the curve.

    Rows without any positive have no defined AP: NaN with ``no_positive="skip"`` (callers leave
    them out of means), 0 with ``"zero"`` (what torchmetrics and scikit-learn return).
    """
    half = hist.shape[-1] // 2
    # Counts are integers: cumulate them as int64, which is exact and, unlike a floating cumsum,
    # allowed on CUDA under torch.use_deterministic_algorithms (Trainer(deterministic=True)).
    counts = hist.to(torch.int64)
    neg, pos = counts[..., :half], counts[..., half:]
    # TP_k = #positives in bins b > k, k = 0..K-1: reversed cumulative sums, first bin dropped.
    tp = pos.flip(-1).cumsum(-1).flip(-1)[..., 1:].to(torch.float64)
    fp = neg.flip(-1).cumsum(-1).flip(-1)[..., 1:].to(torch.float64)
    n_pos = pos.sum(-1, keepdim=True).to(torch.float64)
    predicted = tp + fp
    precision = torch.where(predicted > 0, tp / predicted.clamp_min(1), torch.zeros_like(tp))
    recall = torch.where(n_pos > 0, tp / n_pos.clamp_min(1), torch.zeros_like(tp))
    one = torch.ones_like(precision[..., :1])
    precision = torch.cat((precision, one), dim=-1)
    recall = torch.cat((recall, torch.zeros_like(one)), dim=-1)
    ap = -((recall[..., 1:] - recall[..., :-1]) * precision[..., :-1]).sum(-1)
    empty = torch.full_like(ap, float("nan") if no_positive == "skip" else 0.0)
    return torch.where(n_pos[..., 0] > 0, ap, empty)


def average_precision_exact(
    scores: Tensor, positive: Tensor, *, no_positive: NoPositive = "skip"
) -> Tensor:
    """Exact AP over all distinct scores (torchmetrics / scikit-learn definition).

    Scores are sorted in decreasing order; at every distinct score ``s_n`` precision and recall
    of the decision ``score >= s_n`` give ``AP = sum_n (R_n - R_{n-1}) P_n`` with ``R_0 = 0``.

    Args:
        scores: any shape, flattened.
        positive: bool labels of the same shape.
        no_positive: ``"skip"`` -> NaN, ``"zero"`` -> 0 when there is no positive.

    Returns:
        ``float64`` scalar tensor.
    """
    s = scores.reshape(-1).to(torch.float64)
    y = positive.reshape(-1).to(torch.int64)  # int64 cumsum: exact and deterministic on CUDA
    n_pos = int(y.sum())
    if n_pos == 0:
        return torch.tensor(
            float("nan") if no_positive == "skip" else 0.0, dtype=torch.float64, device=s.device
        )
    order = torch.argsort(s, descending=True, stable=True)
    s, y = s[order], y[order]
    # Last index of every run of tied scores: the curve only has a point per distinct score.
    last = torch.nonzero(s[1:] != s[:-1]).reshape(-1)
    last = torch.cat((last, torch.tensor([s.numel() - 1], device=s.device)))
    tp_count = torch.cumsum(y, 0)[last]
    fp = (last + 1 - tp_count).to(torch.float64)
    tp = tp_count.to(torch.float64)
    precision = tp / (tp + fp)
    recall = tp / n_pos
    prev = torch.cat((torch.zeros(1, dtype=recall.dtype, device=recall.device), recall[:-1]))
    return ((recall - prev) * precision).sum()
