"""One tester over every entry of the metric registry (torchmetrics' ``_class_test`` pattern).

For each :data:`~ogm_lightning.metrics.METRICS` entry, its ``metric_class`` built with the
entry's settings, on tiny random inputs shaped from the names of its ``update`` arguments:

- per-batch accumulation equals one pass over the same sequences;
- every state is a sum (``dist_reduce_fx`` ``sum``), and the sum of two halves' states computes
  what one pass does: the DDP all-reduce is exact;
- pickling and a ``state_dict`` round trip (states are not persistent by default) keep the value;
- NaN input is a :class:`~ogm_lightning.errors.ShapeError` naming the NaN count.

A metric registered later is tested without editing this file.
"""

from __future__ import annotations

import inspect
import pickle
import warnings
from collections.abc import Mapping
from typing import Any

import pytest
import torch
from torchmetrics import Metric
from torchmetrics.utilities.data import dim_zero_sum

from ogm_lightning.errors import ShapeError
from ogm_lightning.metrics import METRICS, MetricInfo
from ogm_lightning.metrics.occupancy_flow import FlowOptions

B, T, H, W = 4, 2, 12, 12
"""Sequences, future steps, grid size: tiny, so every entry runs in well under a second."""


def _build(info: MetricInfo) -> Metric:
    """The entry's metric: ``steps`` for the pooled occupancy-flow metrics, the ``group`` their
    step kernel scores, and the occupied category as objects (the inputs carry no semantics
    unless ``update`` takes them)."""
    params = inspect.signature(info.metric_class.__init__).parameters
    kwargs: dict[str, Any] = {}
    if "steps" in params:
        kwargs["steps"] = T
    if "group" in params and info.step_kernel is not None:
        kwargs["group"] = getattr(info.step_kernel(FlowOptions()), "group", "all")
    return info.metric_class(**kwargs)


def _inputs(metric: Metric, seed: int = 0) -> dict[str, torch.Tensor]:
    """Keyword inputs of ``metric.update``, by argument name: grid pairs ``(B, T, 1, H, W)`` (or
    ``(B, T, H, W)`` for the pooled metrics), occupancy targets in {0, 0.5, 1} so that every
    category and object occurs, ``semantics`` ``(B, T, 1, 3, H, W)``, ``observed`` masks and
    backward flows ``(B, T, 2, H, W)`` in cells."""
    g = torch.Generator().manual_seed(seed)
    pooled = "steps" in inspect.signature(type(metric).__init__).parameters
    grid = (B, T, H, W) if pooled else (B, T, 1, H, W)

    def occupancy() -> torch.Tensor:
        return torch.randint(0, 3, grid, generator=g).float() / 2

    make = {
        "preds": lambda: torch.rand(grid, generator=g),
        "pred_occ": lambda: torch.rand(grid, generator=g),
        "target": occupancy,
        "true_occ": occupancy,
        "true_origin_occ": occupancy,
        "semantics": lambda: (torch.rand((B, T, 1, 3, H, W), generator=g) > 0.8).float(),
        "observed": lambda: torch.rand(grid, generator=g) > 0.5,
        "pred_flow": lambda: 2 * torch.randn((B, T, 2, H, W), generator=g),
        "true_flow": lambda: 2 * torch.randn((B, T, 2, H, W), generator=g),
    }
    names = [n for n in inspect.signature(metric.update).parameters if n != "self"]
    return {n: make[n]() for n in names}


def _rows(x: dict[str, torch.Tensor], rows: slice) -> dict[str, torch.Tensor]:
    return {k: v[rows] for k, v in x.items()}


def _computed(metric: Metric) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # compute() on a restored metric with no update count
        return metric.compute()


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Nested dicts of tensors equal to float64 rounding, NaN where the other has NaN."""
    if isinstance(a, Mapping):
        assert isinstance(b, Mapping) and a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}/{k}")
        return
    torch.testing.assert_close(a, b, equal_nan=True, msg=lambda m: f"{where}: {m}")


ENTRIES = list(METRICS)


@pytest.mark.parametrize("name", ENTRIES)
def test_per_batch_accumulation_equals_one_pass(name: str) -> None:
    x = _inputs(_build(METRICS[name]))
    one = _build(METRICS[name])
    one.update(**x)
    batched = _build(METRICS[name])
    for i in range(B):
        batched.update(**_rows(x, slice(i, i + 1)))
    _assert_same(batched.compute(), one.compute(), name)


@pytest.mark.parametrize("name", ENTRIES)
def test_summed_states_of_two_halves_equal_one_pass(name: str) -> None:
    """What DDP does: each rank's states summed (``dist_reduce_fx``), then ``compute``. (The
    states themselves may differ: the flow-grounded metrics count the batches whose origin has a
    positive cell, and read only whether that count is positive.)"""
    x = _inputs(_build(METRICS[name]))
    one = _build(METRICS[name])
    one.update(**x)
    halves = [_build(METRICS[name]) for _ in range(2)]
    halves[0].update(**_rows(x, slice(0, B // 2)))
    halves[1].update(**_rows(x, slice(B // 2, B)))
    merged = _build(METRICS[name])
    assert merged._defaults, f"{name}: a metric without states"
    for state in merged._defaults:
        assert merged._reductions[state] is dim_zero_sum, f"{name}.{state} is not summed"
        setattr(merged, state, getattr(halves[0], state) + getattr(halves[1], state))
    merged._update_count = 2
    _assert_same(merged.compute(), one.compute(), name)


@pytest.mark.parametrize("name", ENTRIES)
def test_pickle_and_state_dict_round_trip(name: str) -> None:
    m = _build(METRICS[name])
    assert m.state_dict() == {}, "states are not persistent by default"
    m.update(**_inputs(m))
    expected = m.compute()
    _assert_same(_computed(pickle.loads(pickle.dumps(m))), expected, f"{name} pickled")
    m.persistent(True)
    restored = _build(METRICS[name])
    restored.persistent(True)
    restored.load_state_dict(m.state_dict())
    _assert_same(_computed(restored), expected, f"{name} state_dict")


@pytest.mark.parametrize("name", ENTRIES)
def test_nan_input_is_a_shape_error(name: str) -> None:
    m = _build(METRICS[name])
    x = _inputs(m)
    first = next(iter(x))
    x[first] = x[first].clone()
    x[first].view(-1)[5] = float("nan")
    with pytest.raises(ShapeError, match="NaN"):
        m.update(**x)
