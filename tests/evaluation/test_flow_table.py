"""The occupancy-flow table: the warp's per-step flow against a known shift, the ego-motion
baseline's flow against the data set's ego flow, the table's rows, the predictions' optional
arrays, and ``test`` == ``score`` through the CLI on a synthetic set with a true flow."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY_MODEL

from ogm_lightning.errors import DataError


def _positions(h: int, w: int) -> torch.Tensor:
    cols = torch.arange(w, dtype=torch.float64).view(1, w).expand(h, w)
    rows = torch.arange(h, dtype=torch.float64).view(h, 1).expand(h, w)
    return torch.stack((cols, rows))


# ------------------------------------------------------------------ the warp's flow
def test_per_step_flow_of_a_constant_shift_and_its_sign_against_the_metrics() -> None:
    from ogm_lightning.evaluation import per_step_flow
    from ogm_lightning.metrics.functional_flow import warp_origin

    h, w, steps = 12, 14, 4
    shift = torch.tensor([2.0, -1.0], dtype=torch.float64)  # (col, row) per step
    # the warp's accumulated flow: frame k reads the anchor at x - (k + 1) * shift
    cumulative = torch.stack(
        [((k + 1) * shift).view(2, 1, 1).expand(2, h, w) for k in range(steps)]
    )[None]
    per_step = per_step_flow(cumulative)
    assert torch.allclose(per_step, shift.view(1, 1, 2, 1, 1).expand_as(per_step), atol=1e-9)
    # the data convention moves content by +shift; the metrics' backward flow is its negation:
    # warping the previous frame by it gives the next one (torch.roll as the reference)
    frame = torch.zeros(1, 1, h, w, dtype=torch.float64)
    frame[0, 0, 4:7, 3:6] = 1.0
    moved = torch.roll(frame, shifts=(-1, 2), dims=(2, 3))
    warped = warp_origin(frame, -per_step[:, :1])
    assert torch.allclose(warped, moved, atol=1e-9)


def test_per_step_flow_of_a_varying_field_solves_the_fixed_point() -> None:
    from ogm_lightning.evaluation import per_step_flow

    h = w = 16
    pos = _positions(h, w)
    d0 = 0.05 * (pos - 7.5)  # a smooth, contracting field
    d1 = d0 + torch.tensor([1.0, 0.5], dtype=torch.float64).view(2, 1, 1)
    out = per_step_flow(torch.stack((d0, d1))[None], iterations=30)
    y = pos - out[0, 1]
    # brute force: y − D0(y) must be the anchor point x − D1(x), D0 linear so exact at y
    d0_y = 0.05 * (y - 7.5)
    inside = (y[0] >= 0) & (y[0] <= w - 1) & (y[1] >= 0) & (y[1] <= h - 1)
    err = (y - d0_y - (pos - d1)).abs()[:, inside]
    assert err.max() < 1e-6


# ------------------------------------------------------------------ the ego-motion flow
def test_ego_motion_flow_is_the_negated_ego_flow_of_the_extrapolated_poses() -> None:
    from ogm_lightning.data.format import ego_flow
    from ogm_lightning.models.ego_motion import ego_motion_flow, extrapolate_poses

    tau, horizon, h, w, cell = 4, 3, 20, 24, 0.5
    t = torch.arange(tau, dtype=torch.float64)
    yaw = 0.05 * t
    poses = torch.stack((1.2 * t, 0.3 * t, yaw), dim=-1)[None]  # (1, τ, 3)
    context = torch.zeros(1, tau, 1, h, w, dtype=torch.float64)
    flow = ego_motion_flow(context, horizon, poses=poses, cell_size=cell)
    assert flow.shape == (1, horizon, 2, h, w)
    future = extrapolate_poses(poses, horizon)[0].numpy()
    previous = np.concatenate((poses[0, -1:].numpy(), future[:-1]))
    ref = np.stack([ego_flow(a, b, (h, w), cell) for a, b in zip(previous, future)])
    np.testing.assert_allclose(flow[0].numpy(), -ref, atol=1e-6)


def test_ego_motion_flow_without_poses_is_the_estimated_shift_and_zero_in_the_box() -> None:
    from ogm_lightning.models.ego_motion import ego_motion_flow

    h = w = 24
    frames = torch.zeros(1, 3, 1, h, w)
    for k in range(3):  # a block moving one column to the left per frame
        frames[0, k, 0, 5:10, 12 - k : 16 - k] = 1.0
    box = torch.zeros(h, w, dtype=torch.bool)
    box[0, 0] = True
    flow = ego_motion_flow(frames, 2, ego_mask=box, subcell=False)
    # content moves by -1 column per step: it came from x + 1 (backward convention)
    assert torch.allclose(flow[0, :, 0][:, ~box], torch.ones(2, int((~box).sum())))
    assert torch.allclose(flow[0, :, 1], torch.zeros(2, h, w))
    assert flow[0, :, :, 0, 0].abs().max() == 0


# ------------------------------------------------------------------ the table's rows
def _batch(b: int = 2, t: int = 8, h: int = 16, w: int = 16, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    target = (torch.rand(b, t, 1, h, w, generator=g) > 0.8).float()
    preds = torch.rand(b, t - 1, 1, h, w, generator=g)
    flow = torch.randn(b, t, 2, h, w, generator=g)
    observed = torch.randint(0, 3, (b, t, h, w), generator=g).to(torch.uint8)
    warp = torch.randn(b, t - 1, 2, h, w, generator=g) * 0.3
    return preds, target, flow, observed, warp


def _evaluator(**kw):
    from ogm_lightning.evaluation import EvalSpec, TestEvaluator

    spec = EvalSpec(["occupancy"], metrics=["mse"], horizons=[2, 4])
    kw = {"flow_table": True, **kw}
    return TestEvaluator(spec, context=3, baselines=["persistence", "ego_motion"], **kw)


def test_flow_table_rows_and_a_backbone_without_a_flow() -> None:
    preds, target, flow, observed, warp = _batch()
    ev = _evaluator()
    ev.update(preds, target, warp_flow=None, flow=flow, observed=observed)
    rows, table = ev.flow_report("model")
    assert list(rows) == ["model", "persistence", "ego_motion"] and table is not None
    got = {r: {m for (_, _, m) in res["horizons"]} for r, res in rows.items()}
    assert "flow_epe" not in got["model"] and "flow_grounded_auc" not in got["model"]
    assert {"occupancy_auc", "pooled_soft_iou", "occupancy_auc_observed"} <= got["model"]
    assert {"flow_epe", "flow_grounded_auc"} <= got["persistence"] == got["ego_motion"]
    lines = table.to_csv().splitlines()  # the model's flow cells are NaN (n 0), the rest filled
    model_line = next(line for line in lines if line.startswith("model,")).split(",")
    assert model_line[-3:] == ["nan", "nan", "0"] and float(model_line[3]) > 0
    # with the warp's flow the model has every metric
    ev = _evaluator()
    ev.update(preds, target, warp_flow=warp, flow=flow, observed=observed)
    rows, _ = ev.flow_report("model")
    assert {m for (_, _, m) in rows["model"]["horizons"]} == got["persistence"]


def test_flow_table_without_a_true_flow_skips_the_epe_and_can_be_switched_off() -> None:
    preds, target, _, _, warp = _batch()
    ev = _evaluator()
    ev.update(preds, target, warp_flow=warp)
    rows, _ = ev.flow_report("m")
    names = {m for (_, _, m) in rows["m"]["horizons"]}
    assert "flow_epe" not in names and "occupancy_auc_observed" not in names
    assert "flow_grounded_auc" in names
    ev = _evaluator(flow_table=False)
    ev.update(preds, target, warp_flow=warp)
    assert ev.flow_report("m") == ({}, None)


def test_flow_table_persistence_row_against_the_functional_forms() -> None:
    from ogm_lightning.metrics import functional_flow as FF

    preds, target, flow, observed, warp = _batch(b=3, seed=4)
    ev = _evaluator()
    ev.update(preds, target, warp_flow=warp, flow=flow, observed=observed)
    rows, _ = ev.flow_report("m")
    truth = target[:, 3:7, 0]
    persist = target[:, 2:3, 0].expand_as(truth)  # the last context frame, 0/1 already
    ref_auc = FF.mean_over_steps(FF._auc_steps(persist.double(), truth.double(), 0.0, 100))
    got = rows["persistence"]["horizons"][(4, "occupancy", "occupancy_auc")]["mean"]
    assert float(got) == pytest.approx(float(ref_auc), abs=1e-9)
    # zero flow: the EPE is the mean norm of the true flow on the moving object cells
    true = -flow[:, 3:7] * (truth > 0).unsqueeze(2)
    norms = true.norm(dim=2)
    per_step = [norms[:, k][norms[:, k] > 0].mean() for k in range(4)]
    got = rows["persistence"]["horizons"][(4, "occupancy", "flow_epe")]["mean"]
    assert float(got) == pytest.approx(float(torch.stack(per_step).mean()), rel=1e-6)


def test_object_truth_prefers_the_classes_and_else_the_occupied_category() -> None:
    from ogm_lightning.evaluation import object_truth, predicted_objects, semantic_source

    target = torch.tensor([0.2, 0.5, 0.7, 1.0]).view(1, 4, 1, 1, 1)
    truth = object_truth([], ["occupancy"], target, None)
    assert truth.flatten().tolist() == [0.0, 0.0, 1.0, 1.0]
    extra = torch.rand(1, 4, 2, 3, 3)
    _, places = semantic_source(["occupancy"], ["vehicle", "pedestrian"])
    truth = object_truth(places, ["occupancy"], torch.zeros(1, 4, 1, 3, 3), extra)
    assert torch.equal(truth, extra.amax(dim=2))
    preds = torch.rand(1, 4, 2, 3, 3)
    # classes read from the evaluation-only channels: the model's occupancy channel scores them
    occ = predicted_objects(places, ["occupancy"], ["occupancy", "free"], preds)
    assert torch.equal(occ, preds[:, :, 0])


# ------------------------------------------------------------------ the predictions' arrays
def test_predictions_store_and_validate_the_optional_arrays(tmp_path: Path) -> None:
    from ogm_lightning.data.predictions import (
        PredictionsWriter,
        load_predictions,
        validate_predictions,
    )

    n, tau, hz, h, w = 3, 2, 3, 4, 5
    rng = np.random.default_rng(0)
    arrays = {
        "flow": rng.normal(size=(n, hz, 2, h, w)).astype(np.float32),
        "true_flow": rng.normal(size=(n, hz, 2, h, w)).astype(np.float32),
        "observed": rng.integers(0, 3, size=(n, hz, h, w)).astype(np.uint8),
        "poses": rng.normal(size=(n, tau + hz, 3)).astype(np.float32),
    }
    out = tmp_path / "p"
    wr = PredictionsWriter(out, num_sequences=n, channels=["occupancy"], context=tau,
                           horizon=hz, grid_shape=(h, w), optional=list(arrays))  # fmt: skip
    wr.create()
    with pytest.raises(DataError, match="no 'poses'"):
        wr.write([0], preds=np.zeros((1, hz, 1, h, w)), target=np.zeros((1, hz, 1, h, w)),
                 **{k: v[:1] for k, v in arrays.items() if k != "poses"})  # fmt: skip
    wr.write(np.arange(n), preds=np.zeros((n, hz, 1, h, w)), target=np.zeros((n, hz, 1, h, w)),
             **arrays)  # fmt: skip
    wr.finalize()
    p = load_predictions(out)
    assert set(p.optional) == set(arrays) and p.manifest.optional == tuple(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(np.asarray(p.optional[k]), v)
    assert validate_predictions(out).optional == tuple(arrays)
    bad = np.load(out / "observed.npy", mmap_mode="r+")
    bad[1, 0, 0, 0] = 3
    bad.flush()
    del bad
    with pytest.raises(DataError, match="observed.npy: sequence 1: .*codes 0, 1 or 2"):
        validate_predictions(out)
    flow = np.load(out / "flow.npy", mmap_mode="r+")
    flow[2, 0, 0, 0, 0] = np.nan
    flow.flush()
    del flow
    np.save(out / "observed.npy", arrays["observed"])
    with pytest.raises(DataError, match="flow.npy: sequence 2: .*finite"):
        validate_predictions(out)


# ------------------------------------------------------------------ test == score, the CLI
def _rows(path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with open(path, newline="") as f:
        return {(r["horizon"], r["channel"], r["run"]): r for r in csv.DictReader(f)}


def _same(a_path: Path, b_path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    a, b = _rows(a_path), _rows(b_path)
    assert set(a) == set(b) and a
    for key, row in a.items():
        for col, value in row.items():
            if col in ("run", "horizon", "channel"):
                continue
            x, y = float(value), float(b[key][col])
            assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-5, abs=1e-9), (
                a_path.name,
                key,
                col,
                x,
                y,
            )
    return a


def test_occupancy_flow_table_in_test_and_score_through_the_cli(tmp_path: Path) -> None:
    from ogm_lightning.cli import main

    ds = tmp_path / "ds"
    assert main(["prepare", "synthetic", str(ds), "--cfg.world", "evidential", "--cfg.train", "2",
                 "--cfg.val", "2", "--cfg.test", "2", "--cfg.test_long", "2",
                 "--cfg.grid_size", "32", "--cfg.flow", "true", "--workers", "0"]) == 0  # fmt: skip
    common = [f"--data.root={ds}", *TINY_MODEL, "--trainer.logger=false", "--model.output=warp",
              "--trainer.callbacks=[]"]  # fmt: skip
    run = tmp_path / "run"
    assert main(["fit", *common, "--trainer.max_epochs=1", "--trainer.limit_train_batches=1",
                 f"--run_dir={run}"]) == 0  # fmt: skip
    ckpt = run / "checkpoints" / "last.ckpt"
    assert main(["test", *common, f"--ckpt_path={ckpt}", f"--run_dir={tmp_path / 'test'}"]) == 0
    assert main(["predict", *common, f"--ckpt_path={ckpt}",
                 "--trainer.callbacks+=ogm_lightning.callbacks.PredictionWriter",
                 "--trainer.callbacks.preds_dtype=float32",
                 f"--run_dir={tmp_path / 'pred'}"]) == 0  # fmt: skip
    pred = tmp_path / "pred" / "predictions"
    assert {"flow.npy", "true_flow.npy", "observed.npy", "poses.npy"} <= {
        p.name for p in pred.iterdir()
    }
    assert main(["data", "check", str(pred)]) == 0
    out = tmp_path / "scored"
    assert main(["score", str(pred), "--out", str(out)]) == 0
    rows = _same(tmp_path / "test" / "tables" / "metrics_occupancy_flow.csv",
                 out / "metrics_occupancy_flow.csv")  # fmt: skip
    runs = list(dict.fromkeys(r for (_, _, r) in rows))
    assert runs[1:] == ["persistence", "ego_motion"] and len(runs) == 3
    from ogm_lightning.metrics import metric_names

    header = set(next(iter(rows.values())))
    # every occupancy-flow metric, the model's flow ones included (a warp model)
    assert {f"{m}_mean" for m in metric_names("occupancy_flow")} <= header
    assert all(math.isfinite(float(r["flow_epe_mean"])) for r in rows.values())
    # the study's table, ego-motion row included (poses in both), is the same too
    study = _same(tmp_path / "test" / "tables" / "metrics.csv", out / "metrics.csv")
    assert any(r == "ego_motion" for (_, _, r) in study)
    assert (out / "metrics_occupancy_flow.md").is_file()
