"""Study tables: rendering, CSV round trip, joining runs with per-cent changes (hand-made case)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import pytest
import torch

from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.metrics import build_metric_collection
from ogm_lightning.report import (
    MetricTable,
    curves_csv,
    format_change,
    format_stat,
    join_reports,
    print_table,
    read_table,
    write_curves,
    write_table,
)

# Table 4.2 of the study (L1 and SSIM rows, occupancy), MSE unscaled.
STUDY = {
    "l1": {
        5: {
            "mse": (1.64e-2, 1.07e-2),
            "is": (1.029, 0.764),
            "ap": (0.948, 0.050),
            "accuracy": (0.924, 0.040),
        },
        15: {
            "mse": (3.38e-2, 2.44e-2),
            "is": (2.630, 2.282),
            "ap": (0.903, 0.098),
            "accuracy": (0.862, 0.088),
        },
    },
    "ssim": {
        5: {
            "mse": (1.57e-2, 1.10e-2),
            "is": (0.949, 0.716),
            "ap": (0.951, 0.049),
            "accuracy": (0.923, 0.046),
        },
        15: {
            "mse": (3.21e-2, 2.40e-2),
            "is": (2.091, 1.178),
            "ap": (0.905, 0.104),
            "accuracy": (0.867, 0.086),
        },
    },
}


def result_for(run: str, channels=("occupancy",)) -> dict:
    horizons = {}
    for h, metrics in STUDY[run].items():
        for ch in channels:
            for m, (mean, std) in metrics.items():
                horizons[(h, ch, m)] = {
                    "mean": torch.tensor(mean, dtype=torch.float64),
                    "std": torch.tensor(std, dtype=torch.float64),
                    "value": torch.tensor(mean, dtype=torch.float64),
                    "n": torch.tensor(1405.0, dtype=torch.float64),
                }
    return {"horizons": horizons, "steps": {}}


def test_single_table_rendering() -> None:
    table = MetricTable.from_results(result_for("l1", channels=("occupancy", "vehicle")))
    assert [(r.horizon, r.channel) for r in table.entries] == [
        (5, "occupancy"),
        (5, "vehicle"),
        (15, "occupancy"),
        (15, "vehicle"),
    ]
    md = table.to_markdown()
    assert md.splitlines()[0] == "| Horizon | Channel | MSE (×10⁻²) ↓ | IS ↓ | AP ↑ | Accuracy ↑ |"
    assert (
        "| T = 5 | occupancy | 1.64 ± 1.07 | 1.029 ± 0.764 | 0.948 ± 0.050 | 0.924 ± 0.040 |" in md
    )
    text = str(table)
    assert "T = 15" in text and "3.38 ± 2.44" in text and "2.630 ± 2.282" in text
    rich_table = table.to_rich(title="test")
    assert len(rich_table.rows) == 4 and len(rich_table.columns) == 6
    buf = io.StringIO()
    print_table(table, title="L1", file=buf)  # not a terminal: plain text, no wrapping
    assert buf.getvalue().startswith("L1\n") and "T = 15   occupancy" in buf.getvalue()


def test_model_and_baseline_in_one_table(tmp_path: Path) -> None:
    table = MetricTable.from_results(
        {"predrnnpp": result_for("ssim"), "persistence": result_for("l1")}
    )
    assert [(r.horizon, r.run) for r in table.entries] == [
        (5, "predrnnpp"),
        (5, "persistence"),
        (15, "predrnnpp"),
        (15, "persistence"),
    ]
    head = table.headline()
    assert head["predrnnpp/T15/occupancy/is"] == 2.091
    assert head["persistence/T5/occupancy/mse"] == 1.64e-2
    assert table.columns()[:4] == ["run", "horizon", "channel", "mse_mean"]
    assert table.rows()[0][:4] == ["predrnnpp", 5, "occupancy", 1.57e-2]
    paths = write_table(table, tmp_path / "tables")
    assert [p.name for p in paths] == ["metrics.csv", "metrics.md"]
    # A run directory whose table sits in tables/ and holds the model and the baseline.
    cmp = join_reports([tmp_path], names=["ssim"], baseline="ssim/persistence")
    assert {r.run for r in cmp.entries} == {"ssim", "ssim/persistence"}
    row = next(r for r in cmp.entries if r.run == "ssim" and r.horizon == 15)
    assert format_change(row.change["is"]) == "−20.5 %"


def test_csv_is_machine_readable_and_round_trips(tmp_path: Path) -> None:
    table = MetricTable.from_results({"l1": result_for("l1")})
    csv_path, md_path = write_table(table, tmp_path / "run")
    assert md_path.read_text().startswith("| Horizon |")
    rows = list(csv.DictReader(io.StringIO(csv_path.read_text())))
    assert len(rows) == 2 and rows[0]["run"] == "l1" and rows[1]["horizon"] == "15"
    assert float(rows[0]["mse_mean"]) == 1.64e-2  # unscaled, full precision
    assert int(rows[0]["ap_n"]) == 1405
    back = read_table(tmp_path / "run")
    assert back.entries[1].stats["is"] == (2.630, 2.282, 1405)
    assert back.rows() == table.rows()


def test_join_reports_percentages(tmp_path: Path) -> None:
    for run in ("l1", "ssim"):
        write_table(MetricTable.from_results(result_for(run)), tmp_path / run)
    cmp = join_reports(
        [tmp_path / "l1", tmp_path / "ssim"], baseline="l1", out_dir=tmp_path / "cmp"
    )
    assert [(r.horizon, r.run) for r in cmp.entries] == [
        (5, "l1"),
        (5, "ssim"),
        (15, "l1"),
        (15, "ssim"),
    ]
    ssim15 = cmp.entries[3]
    # The study's headline numbers: IS -20.5 %, MSE -5.0 %, Accuracy +0.6 % at T = 15.
    assert ssim15.change["is"] == pytest.approx(100 * (2.091 - 2.630) / 2.630)
    assert format_change(ssim15.change["is"]) == "−20.5 %"
    assert format_change(ssim15.change["mse"]) == "−5.0 %"
    assert format_change(ssim15.change["accuracy"]) == "+0.6 %"
    assert format_change(cmp.entries[1].change["ap"]) == "+0.3 %"  # T = 5
    assert all(v is None for v in cmp.entries[0].change.values())  # the baseline itself
    md = (tmp_path / "cmp" / "comparison.md").read_text()
    assert "| T = 15 | occupancy | ssim | 3.21 ± 2.40 (−5.0 %) | 2.091 ± 1.178 (−20.5 %) |" in md
    assert "(baseline)" in md
    rows = list(csv.DictReader(io.StringIO((tmp_path / "cmp" / "comparison.csv").read_text())))
    assert len(rows) == 4 and rows[3]["run"] == "ssim"
    assert float(rows[3]["is_change_pct"]) == pytest.approx(-20.494, abs=1e-3)
    assert rows[0]["is_change_pct"] == ""
    assert "−20.5 %" in str(cmp)
    # Baseline by index; default names from the directories.
    by_index = join_reports([tmp_path / "l1", tmp_path / "ssim"], baseline=1)
    assert by_index.baseline == "ssim"
    assert by_index.entries[2].change["is"] == pytest.approx(100 * (2.630 - 2.091) / 2.091)


def test_join_reports_errors(tmp_path: Path) -> None:
    write_table(MetricTable.from_results(result_for("l1")), tmp_path / "a")
    with pytest.raises(DataError, match="no metrics table"):
        join_reports([tmp_path / "a", tmp_path / "missing"])
    with pytest.raises(ConfigError, match="unknown baseline 'x'"):
        join_reports([tmp_path / "a"], baseline="x")
    with pytest.raises(ConfigError, match="distinct"):
        join_reports([tmp_path / "a", tmp_path / "a"])
    with pytest.raises(ConfigError, match="2 names for 1 runs"):
        join_reports([tmp_path / "a"], names=["x", "y"])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "metrics.csv").write_text("run,horizon\nx,5\n")
    with pytest.raises(DataError, match="missing column"):
        join_reports([tmp_path / "bad"])


def test_format_helpers() -> None:
    assert format_stat("mse", 0.0164, 0.0107) == "1.64 ± 1.07"
    assert format_stat("ap", math.nan, math.nan) == "nan ± nan"
    # a pooled occupancy-flow metric has one value and no spread over sequences
    assert format_stat("occupancy_auc", 0.51449, math.nan) == "0.514"
    flow = MetricTable.from_results(
        {"m": {(5, "occupancy", "occupancy_auc"): {"mean": 0.5, "std": math.nan, "n": 3}}},
        metrics=["occupancy_auc"],
    )
    assert "no spread over sequences" in flow.to_markdown() and "±" not in flow.to_markdown()
    assert format_change(None) == "—"


def test_from_a_real_collection(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    target = torch.tensor([0.0, 0.5, 1.0])[torch.randint(0, 3, (2, 3, 1, 8, 8), generator=g)]
    coll = build_metric_collection(["occupancy"], horizons=(1, 3))
    coll.update(target.clone(), target)  # a perfect prediction
    result = coll.compute()
    write_table(MetricTable.from_results({"perfect": result}), tmp_path)
    for r in read_table(tmp_path).entries:
        assert r.stats["mse"][0] == 0 and r.stats["is"][0] == 0 and r.stats["accuracy"][0] == 1
    path = write_curves({"perfect": result}, tmp_path)
    curves = list(csv.DictReader(io.StringIO(path.read_text())))
    assert len(curves) == 5 * 3 and curves[0]["step"] == "1" and curves[0]["run"] == "perfect"
    assert curves_csv(result).splitlines()[1].startswith(",occupancy,mse,1,")


def _with_extra(run: str, recall: float, blur: float) -> dict:
    result = result_for(run)
    for h in (5, 15):
        for m, mean, n in (("object_recall", recall, 1200.0), ("blur", blur, 1405.0)):
            result["horizons"][(h, "occupancy", m)] = {
                "mean": torch.tensor(mean, dtype=torch.float64),
                "std": torch.tensor(0.1, dtype=torch.float64),
                "value": torch.tensor(mean, dtype=torch.float64),
                "n": torch.tensor(n, dtype=torch.float64),
            }
    return result


def test_extra_table_is_printed_written_read_and_joined(tmp_path: Path) -> None:
    from ogm_lightning.report import EXTRA_TITLE, build_tables

    table = build_tables({"l1": _with_extra("l1", 0.8, 0.2)})
    assert table.metrics == ("mse", "is", "ap", "accuracy")
    assert table.extra is not None and table.extra.metrics == ("object_recall", "blur")
    # object recall is undefined for sequences without objects: its n is shown next to it
    assert table.extra.header()[2:] == ["Run", "Obj. recall (%) ↑", "n", "Blur (%) ↓"]
    assert table.extra.cells()[0][3:] == ["80.0 ± 10.0", "1200", "20.0 ± 10.0"]
    assert "l1/T15/occupancy/object_recall" in table.headline()
    buf = io.StringIO()
    print_table(table, file=buf)
    text = buf.getvalue()
    assert text.index("Accuracy ↑") < text.index(EXTRA_TITLE) < text.index("Obj. recall")
    assert str(table).count("mean ± std over sequences") == 2
    paths = write_table(table, tmp_path / "l1" / "tables")
    assert [p.name for p in paths] == [
        "metrics.csv",
        "metrics.md",
        "metrics_extra.csv",
        "metrics_extra.md",
    ]
    back = read_table(tmp_path / "l1")
    assert back.extra is not None and back.extra.rows() == table.extra.rows()
    write_table(build_tables({"ssim": _with_extra("ssim", 0.6, 0.3)}), tmp_path / "ssim")
    cmp = join_reports([tmp_path / "l1", tmp_path / "ssim"], out_dir=tmp_path / "cmp")
    row = next(r for r in cmp.extra.entries if r.run == "ssim" and r.horizon == 5)
    assert row.change["object_recall"] == pytest.approx(-25.0)
    assert row.change["blur"] == pytest.approx(50.0)
    assert (tmp_path / "cmp" / "comparison_extra.md").is_file()
    # a metric subset goes to whichever table holds it
    sub = join_reports([tmp_path / "l1", tmp_path / "ssim"], metrics=["mse", "blur"])
    assert sub.metrics == ("mse",) and sub.extra.metrics == ("blur",)
    only = join_reports([tmp_path / "l1", tmp_path / "ssim"], metrics=["blur"])
    assert only.metrics == ("blur",) and only.extra is None
    with pytest.raises(ConfigError, match="unknown metric"):
        join_reports([tmp_path / "l1"], metrics=["nope"])
