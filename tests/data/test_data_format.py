"""On-disk format, atomic writing, validation and the DataModule."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import REPO

from ogm_lightning.channels import CHANNELS, STORAGE_SCALE
from ogm_lightning.data import (
    DatasetWriter,
    OGMDataModule,
    SyntheticConfig,
    generate_dataset,
    load_manifest,
    open_split,
    validate_dataset,
)
from ogm_lightning.data.generate import plan_splits
from ogm_lightning.errors import ConfigError, DataError


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(src, dst)
    return dst


def _edit_manifest(root: Path, **changes) -> None:
    raw = json.loads((root / "manifest.json").read_text())
    raw.update(changes)
    (root / "manifest.json").write_text(json.dumps(raw))


def test_generated_dataset_matches_manifest(tiny_dataset: Path) -> None:
    m = validate_dataset(tiny_dataset)
    assert m.channels == CHANNELS
    assert {s: i.num_sequences for s, i in m.splits.items()} == {
        "train": 6,
        "val": 4,
        "test": 4,
        "test_long": 4,
    }
    assert m.splits["test_long"].sequence_length == 20
    arr = open_split(m, "train")
    assert arr.dtype == np.uint8 and arr.shape == (6, 10, 7, 128, 128)
    assert m.generator["name"] == "toy" and m.seed == 3


def test_class_counts_equal_a_recount(tiny_dataset: Path) -> None:
    m = load_manifest(tiny_dataset)
    for split in m.splits:
        arr = np.asarray(open_split(m, split))
        for ci, name in enumerate(m.channels[1:], start=1):
            present = arr[:, :, ci] > STORAGE_SCALE // 2
            c = m.class_counts[split][name]
            assert c["cells"] == int(present.sum())
            assert c["frames"] == int(present.any(axis=(2, 3)).sum())
            assert c["samples"] == int(present.any(axis=(1, 2, 3)).sum())
        occ = arr[:, :, 0] / STORAGE_SCALE
        assert m.class_counts[split]["occupied"]["cells"] == int((occ >= 2 / 3).sum())


def test_generation_is_deterministic_and_independent_of_workers(tmp_path: Path) -> None:
    cfg = SyntheticConfig(world="toy", train=3, val=3, test=3, test_long=1, seed=11)
    a = generate_dataset(cfg, tmp_path / "a", workers=0, progress=False)
    b = generate_dataset(cfg, tmp_path / "b", workers=2, progress=False)
    for split in ("train", "val", "test", "test_long"):
        assert (a / f"{split}.npy").read_bytes() == (b / f"{split}.npy").read_bytes()
    c = generate_dataset(
        SyntheticConfig(world="toy", train=3, val=3, test=3, test_long=1, seed=12),
        tmp_path / "c",
        workers=0,
        progress=False,
    )
    assert (a / "train.npy").read_bytes() != (c / "train.npy").read_bytes()


def test_plan_scales_to_num_sequences() -> None:
    plan = plan_splits(SyntheticConfig(num_sequences=50).resolved())
    assert plan.num_recordings == 50
    full = plan_splits(SyntheticConfig().resolved())
    assert {r[0]: r[4] for r in full.rows} == {
        "train": 300,
        "val": 40,
        "test": 100,
        "test_long": 100,
    }


def test_interrupted_writer_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "half"
    with pytest.raises(RuntimeError, match="boom"):
        with DatasetWriter(
            out, frame_interval=1.0, cell_size=0.3, generator={"name": "x"}, grid_shape=(4, 4)
        ) as w:
            w.create_split("train", 2, 3)
            w.write("train", 0, np.zeros((3, 7, 4, 4), np.uint8))
            raise RuntimeError("boom")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_incomplete_split(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="never written"):
        with DatasetWriter(
            tmp_path / "d", frame_interval=1.0, cell_size=0.3, generator={}, grid_shape=(4, 4)
        ) as w:
            w.create_split("train", 2, 3)
            w.write("train", 0, np.zeros((3, 7, 4, 4), np.uint8))
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    ("corrupt", "match"),
    [
        (lambda r: (r / "manifest.json").unlink(), "manifest.json: missing"),
        (lambda r: (r / "manifest.json").write_text("{not json"), "not valid JSON"),
        (lambda r: _edit_manifest(r, format_version=99), "format_version 99"),
        (lambda r: _edit_manifest(r, channels=["occupancy", "bogus"]), "unknown names"),
        (lambda r: (r / "val.npy").unlink(), "val.npy: missing"),
        (lambda r: _edit_manifest(r, grid_shape=[64, 64]), "disagrees"),
        (
            lambda r: (r / "train.npy").write_bytes((r / "train.npy").read_bytes()[:5000]),
            "truncated",
        ),
    ],
)
def test_validator_cases(tiny_dataset: Path, tmp_path: Path, corrupt, match: str) -> None:
    root = _copy(tiny_dataset, tmp_path)
    corrupt(root)
    with pytest.raises(DataError, match=match):
        validate_dataset(root)


def test_validator_missing_split_in_manifest(tiny_dataset: Path, tmp_path: Path) -> None:
    root = _copy(tiny_dataset, tmp_path)
    raw = json.loads((root / "manifest.json").read_text())
    del raw["splits"]["test_long"]
    (root / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(DataError, match="split 'test_long' is missing"):
        validate_dataset(root, splits=["train", "test_long"])


def _poke(root: Path, split: str, index: tuple, value: int) -> None:
    arr = np.load(root / f"{split}.npy", mmap_mode="r+")
    arr[index] = value
    arr.flush()


def test_validator_values_out_of_range(tiny_dataset: Path, tmp_path: Path) -> None:
    root = _copy(tiny_dataset, tmp_path)
    _poke(root, "val", (2, 3, 0, 5, 6), 255)
    with pytest.raises(
        DataError,
        match=r"outside \[0, 1\] at sequence 2, frame 3, channel 'occupancy', cell \(5, 6\)",
    ):
        validate_dataset(root)


def test_validator_semantic_not_one_hot(tiny_dataset: Path, tmp_path: Path) -> None:
    root = _copy(tiny_dataset, tmp_path)
    _poke(root, "train", (1, 0, 4, 7, 7), STORAGE_SCALE)  # a second class in one cell
    with pytest.raises(
        DataError,
        match=r"not one-hot \(exactly one class per cell\) at sequence 1, frame 0, cell \(7, 7\)",
    ):
        validate_dataset(root)


def test_validator_sequences_too_short(tiny_dataset: Path) -> None:
    with pytest.raises(DataError, match="needs 25"):
        validate_dataset(tiny_dataset, min_length={"test_long": 25})


def test_datamodule_batches(tiny_dataset: Path) -> None:
    dm = OGMDataModule(
        root=str(tiny_dataset), batch_size=4, target_channels=["occupancy", "vehicle"]
    )
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    x, y = batch.inputs, batch.target
    assert batch.eval is None
    assert x.shape == (4, 10, 1, 128, 128) and y.shape == (4, 10, 2, 128, 128)
    assert x.dtype == torch.float32 and 0 <= x.min() and x.max() <= 1
    torch.testing.assert_close(x[:, :, 0], y[:, :, 0])
    dm.setup("test")
    # test batches also carry the evaluation-only channels: by default the three dynamic classes
    # of a data set with semantics, whatever the heads predict
    x, y, extra = next(iter(dm.test_dataloader()))[:3]
    assert x.shape[1] == 20
    assert dm.eval_channels_in_use == ["vehicle", "pedestrian", "cyclist"]
    assert extra.shape == (4, 20, 3, 128, 128)
    torch.testing.assert_close(extra[:, :, 0], y[:, :, 1])  # vehicle: also the second target


def test_datamodule_workers_share_the_memmap(tiny_dataset: Path) -> None:
    dm = OGMDataModule(root=str(tiny_dataset), batch_size=2, num_workers=2)
    dm.setup("fit")
    ds = dm.train_dataloader().dataset
    _ = ds[0]
    import pickle

    state = pickle.dumps(ds)
    assert len(state) < 10_000  # no array inside
    batches = list(dm.val_dataloader())
    assert sum(b[0].shape[0] for b in batches) == 4


def test_datamodule_bad_options(tiny_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        OGMDataModule(root=str(tmp_path / "nope"))
    with pytest.raises(ConfigError, match="unknown channel 'bogus'"):
        OGMDataModule(root=str(tiny_dataset), target_channels=["bogus"])
    dm = OGMDataModule(root=str(tiny_dataset), context=8, horizon=5)
    with pytest.raises(DataError, match="context \\+ horizon needs 13"):
        dm.setup("fit")
    with pytest.raises(DataError, match="not an ogm_lightning data set"):
        OGMDataModule(root=str(tmp_path)).setup("fit")


def test_datamodule_generates_default_set_into_cache(tmp_path: Path) -> None:
    syn = SyntheticConfig(world="toy", train=2, val=1, test=1, test_long=1, seed=5)
    dm = OGMDataModule(synthetic=syn, cache_dir=str(tmp_path), generation_workers=0)
    dm.prepare_data()
    assert (dm.dataset_dir / "manifest.json").is_file()
    mtime = (dm.dataset_dir / "train.npy").stat().st_mtime_ns
    dm2 = OGMDataModule(synthetic=syn, cache_dir=str(tmp_path), generation_workers=0)
    dm2.prepare_data()  # reused, not regenerated
    assert (dm2.dataset_dir / "train.npy").stat().st_mtime_ns == mtime


# ------------------------------------------------------------------ ego footprint in the manifest


def _box_by_definition(
    shape: tuple[int, int], length: float, width: float, cell: float
) -> tuple[int, int, int, int]:
    """Half-open (row0, row1, col0, col1) of the cells whose centre lies within length/2 along the
    columns and width/2 along the rows of the grid centre (brute force over every cell)."""
    h, w = shape
    rows = [r for r in range(h) if abs((r + 0.5 - h / 2) * cell) <= width / 2]
    cols = [c for c in range(w) if abs((c + 0.5 - w / 2) * cell) <= length / 2]
    return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1


def test_ego_round_trip_world_manifest_ego_for(tmp_path: Path) -> None:
    from ogm_lightning.callbacks import _common as common

    cfg = SyntheticConfig(
        world="evidential", train=1, val=1, test=1, test_long=1, grid_size=32, seed=1,
        recording_frames=20, world_params={"ego_length": 3.0, "ego_width": 1.4, "warmup_frames": 0},
    )  # fmt: skip
    root = generate_dataset(cfg, tmp_path / "ev", workers=1)
    raw = json.loads((root / "manifest.json").read_text())
    assert raw["ego"] == {"length_m": 3.0, "width_m": 1.4}
    m = load_manifest(root)
    assert m.ego == (3.0, 1.4)
    expected = _box_by_definition((32, 32), 3.0, 1.4, 1 / 3)
    assert common.ego_for(m, "auto") == expected == common.ego_for(m, True)
    assert common.ego_for(m, False) is None
    mask = m.ego_mask()  # what the object metrics leave out
    box = np.zeros((32, 32), dtype=bool)
    box[expected[0] : expected[1], expected[2] : expected[3]] = True
    assert mask is not None and mask.dtype == torch.bool and (mask.numpy() == box).all()
    # The footprint painted into the grids is the one the manifest states: occupancy 1, vehicle.
    r0, r1, c0, c1 = expected
    train = open_split(m, "train")
    assert (train[:, :, 0, r0:r1, c0:c1] == STORAGE_SCALE).all()
    assert (train[:, :, CHANNELS.index("vehicle"), r0:r1, c0:c1] == STORAGE_SCALE).all()


def test_ego_null_for_toy_and_required_in_the_manifest(tiny_dataset: Path, tmp_path: Path) -> None:
    from ogm_lightning.callbacks import _common as common
    from ogm_lightning.channels import DEFAULT_EGO_FOOTPRINT_M

    m = load_manifest(tiny_dataset)  # the toy world: no ego vehicle
    assert json.loads(m.path.read_text())["ego"] is None and m.ego is None
    assert m.ego_mask() is None
    assert common.ego_for(m, "auto") is None
    length, width = DEFAULT_EGO_FOOTPRINT_M
    assert common.ego_for(m, True) == _box_by_definition(m.grid_shape, length, width, m.cell_size)
    old = _copy(tiny_dataset, tmp_path)
    raw = json.loads((old / "manifest.json").read_text())
    del raw["ego"]
    (old / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(DataError, match="missing field 'ego'"):
        load_manifest(old)
    for bad in ({"length_m": 4.0}, {"length_m": -1.0, "width_m": 2.0}, [4.6, 1.9]):
        _edit_manifest(old, ego=bad)
        with pytest.raises(DataError, match="ego"):
            load_manifest(old)


def test_writer_rejects_bad_ego(tmp_path: Path) -> None:
    for bad in ((0.0, 1.0), (4.0,), "big"):
        with pytest.raises(ConfigError, match="ego_footprint"):
            DatasetWriter(
                tmp_path / "x", frame_interval=1.0, cell_size=1.0, generator={}, ego_footprint=bad
            )


# ------------------------------------------------------------------ leftovers of a killed run

_KILLED_WRITER = """
import sys, time
import numpy as np
from ogm_lightning.data import DatasetWriter
with DatasetWriter(sys.argv[1], grid_shape=(8, 8), frame_interval=1.0, cell_size=1.0,
                   generator={"name": "test"}) as w:
    w.create_split("train", 2, 3)
    w.write("train", 0, np.zeros((3, 7, 8, 8), np.uint8))
    print("written", flush=True)
    time.sleep(60)
"""


def test_rerun_after_sigkill_removes_the_leftover_temporary(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "data"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(out)], stdout=subprocess.PIPE, env=env, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "written"
        live = list(tmp_path.glob(".data.tmp-*"))
        assert len(live) == 1
        # A second writer while the first is alive leaves its temporary alone.
        from ogm_lightning.data.writer import remove_stale_temporaries

        assert remove_stale_temporaries(out) == [] and live[0].is_dir()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert not out.exists() and live[0].is_dir()  # no half data set, but a leftover
    foreign = tmp_path / ".other.tmp-keep"  # another output's temporary: not touched
    foreign.mkdir()
    with DatasetWriter(
        out, grid_shape=(8, 8), frame_interval=1.0, cell_size=1.0, generator={"name": "test"}
    ) as w:
        w.create_split("train", 1, 2)
        w.write("train", 0, np.zeros((2, 7, 8, 8), np.uint8))
    assert not live[0].exists()
    assert list(tmp_path.glob(".data.tmp-*")) == []
    assert foreign.is_dir()
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "train.npy"]
    validate_dataset(out, deep=False)  # zeros are no valid one-hot; the header is what counts


# ------------------------------------------------------------------ reading rows without a memory map


def test_npy_rows_match_np_load(tmp_path: Path) -> None:
    from ogm_lightning.data.format import NpyRows

    rng = np.random.default_rng(0)
    for dtype in (np.uint8, np.float32, np.int16):
        x = rng.integers(0, 100, (7, 3, 2, 5)).astype(dtype)
        np.save(tmp_path / "x.npy", x)
        rows = NpyRows(tmp_path / "x.npy")
        assert rows.shape == x.shape and rows.dtype == x.dtype and len(rows) == 7
        for i in (0, 3, 6, -1):
            np.testing.assert_array_equal(rows[i], x[i])
        for a, b in ((0, 7), (2, 5), (5, 100), (4, 4)):
            np.testing.assert_array_equal(rows[a:b], x[a:b])
    with pytest.raises(IndexError):
        rows[7]
    np.save(tmp_path / "f.npy", np.asfortranarray(x))
    with pytest.raises(DataError, match="C-order"):
        NpyRows(tmp_path / "f.npy")
    raw = (tmp_path / "x.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(raw[:-10])
    with pytest.raises(DataError, match="truncated"):
        NpyRows(tmp_path / "t.npy")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_import_arrays_memory_is_flat_in_the_number_of_sequences(tmp_path: Path) -> None:
    """Peak RSS of importing 50 and 500 random 20-frame 64x64 sequences (a subprocess each) differs
    by far less than the 500-sequence data (41 MB in, 41 MB out)."""
    import os
    import subprocess
    import sys

    # VmHWM is the peak RSS of this process image (ru_maxrss would include the forked pytest).
    code = (
        "import sys\n"
        "from ogm_lightning.data.sources import import_arrays\n"
        "import_arrays(sys.argv[1], sys.argv[2], channels=['occupancy'], scale=255)\n"
        "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    rng = np.random.default_rng(0)
    peaks = {}
    for n in (50, 500):
        src = tmp_path / f"in{n}.npy"
        np.save(src, rng.integers(0, 256, (n, 20, 1, 64, 64), dtype=np.uint8))
        out = subprocess.run(
            [sys.executable, "-c", code, str(src), str(tmp_path / f"out{n}")],
            env=env, capture_output=True, text=True, check=True,
        )  # fmt: skip
        peaks[n] = int(out.stdout.split()[-1]) / 1024  # MiB (reported in KiB)
        assert validate_dataset(tmp_path / f"out{n}").splits["train"].num_sequences == n * 8 // 10
    assert peaks[500] - peaks[50] < 10, peaks


def test_split_frames_one_definition(tiny_dataset: Path) -> None:
    from ogm_lightning.callbacks import _common as common

    dm = OGMDataModule(root=str(tiny_dataset), context=3, horizon=2, test_horizon=4, batch_size=2)
    dm.setup("fit")
    # By definition: train/val windows are context + horizon, test/long ones context + test_horizon.
    assert [dm.split_frames(s) for s in ("train", "val", "test", "test_long")] == [5, 5, 7, 7]
    assert [dm.stage_frames(s) for s in ("fit", "validate", "test", "predict")] == [5, 5, 7, 7]
    assert all(common.split_frames(dm, s) == dm.split_frames(s) for s in ("train", "test_long"))
    assert len(dm.train_dataloader().dataset[0][0]) == 5


def test_open_npy_names_the_file_and_where_it_is_declared(tmp_path):
    from ogm_lightning.data.format import open_npy

    good = tmp_path / "a.npy"
    np.save(good, np.arange(6, dtype=np.uint8).reshape(2, 3))
    arr = open_npy(good, declared_in="M as arrays.a")
    assert isinstance(arr, np.memmap) and arr.tolist() == [[0, 1, 2], [3, 4, 5]]
    with pytest.raises(DataError, match=r"b\.npy: missing \(listed in M as arrays\.b\)"):
        open_npy(tmp_path / "b.npy", declared_in="M as arrays.b")
    cut = tmp_path / "cut.npy"
    cut.write_bytes(good.read_bytes()[:-3])
    with pytest.raises(DataError, match="cut.npy: cannot be memory-mapped, the file is truncated"):
        open_npy(cut, declared_in="M")
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"not an array at all")
    with pytest.raises(DataError, match="junk.npy: cannot be memory-mapped"):
        open_npy(junk, declared_in="M")


# ---------------------------------------------------------------- optional arrays: poses, flow
@pytest.fixture(scope="module")
def toy_flow_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small toy data set with poses, flow and instances (a 1 m/s walker, 1 s frames)."""
    out = tmp_path_factory.mktemp("flow") / "toy_flow"
    cfg = SyntheticConfig(
        world="toy", train=3, val=2, test=1, test_long=1, seed=5, flow=True,
        world_params={"walking_speed": (1.0, 1.0)},
    )  # fmt: skip
    generate_dataset(cfg, out, workers=0, progress=False)
    return out


def test_generated_poses_and_manifest_arrays(tiny_dataset: Path, toy_flow_dataset: Path) -> None:
    from ogm_lightning.data import open_array

    m = validate_dataset(tiny_dataset)
    assert m.format_version == 3 and m.arrays == ("poses",)
    assert json.loads((tiny_dataset / "manifest.json").read_text())["arrays"] == ["poses"]
    poses = open_array(m, "train", "poses")
    assert poses.dtype == np.float64 and poses.shape == (6, 10, 3)
    np.testing.assert_array_equal(poses, 0.0)  # the toy grid never moves
    f = validate_dataset(toy_flow_dataset)
    assert f.arrays == ("poses", "flow", "instances")
    flow = open_array(f, "test_long", "flow")
    assert flow.dtype == np.float16 and flow.shape == (1, 20, 2, 128, 128)
    assert open_array(f, "train", "instances").shape == (3, 10, 128, 128)
    with pytest.raises(DataError, match="no optional array 'flow'"):
        open_array(m, "train", "flow")


def test_windows_carry_the_recording_arrays(toy_flow_dataset: Path) -> None:
    """The stored windows are cut from the world's recordings, each array with its frames."""
    from ogm_lightning.data import open_array
    from ogm_lightning.data.generate import _make_recording

    m = load_manifest(toy_flow_dataset)
    cfg = SyntheticConfig(**m.generator["config"])
    seeds = np.random.SeedSequence(cfg.seed).spawn(m.generator["num_recordings"])
    rec = _make_recording(("toy", cfg.world_params, seeds[0], 30, 1.0, 128, 1 / 3, True))
    for w in range(3):  # the first train recording holds train windows 0..2
        cut = slice(10 * w, 10 * w + 10)
        np.testing.assert_array_equal(open_split(m, "train")[w], rec.grids[cut])
        np.testing.assert_array_equal(open_array(m, "train", "instances")[w], rec.instances[cut])
        np.testing.assert_allclose(open_array(m, "train", "flow")[w], rec.flow[cut], atol=2e-3)
    # windows after the first of a recording have the motion since the previous frame
    step = np.hypot(*open_array(m, "train", "flow")[1, 0].astype(np.float64)).max()
    assert 1.0 < step <= 3.0 + 2e-3  # 1 m/s on 1/3 m cells: at most 3 cells a frame


def _write_array(root: Path, split: str, name: str, values: np.ndarray) -> None:
    np.save(root / f"{split}.{name}.npy", values)


@pytest.mark.parametrize(
    ("corrupt", "match"),
    [
        (lambda r: _edit_manifest(r, arrays=["poses", "speed"]), "distinct names of"),
        (lambda r: _edit_manifest(r, arrays=["flow"]), "come together"),
        (lambda r: _edit_manifest(r, arrays="poses"), "field 'arrays' should be list"),
        (lambda r: (r / "val.poses.npy").unlink(), r"val\.poses\.npy: missing"),
        (lambda r: _write_array(r, "val", "poses", np.zeros((4, 9, 3))), r"shape \(4, 9, 3\)"),
        (lambda r: _write_array(r, "val", "poses", np.zeros((4, 10, 3), np.float32)), "float64"),
        (
            lambda r: _write_array(r, "val", "poses", np.full((4, 10, 3), np.nan)),
            r"not finite at sequence 0, frame 0",
        ),
        (
            lambda r: _write_array(r, "val", "poses", np.full((4, 10, 3), np.pi)),
            r"yaw 3.14159 outside \[-pi, pi\) at sequence 0, frame 0",
        ),
    ],
)
def test_validator_optional_arrays(tiny_dataset: Path, tmp_path: Path, corrupt, match) -> None:
    root = _copy(tiny_dataset, tmp_path)
    corrupt(root)
    with pytest.raises(DataError, match=match):
        validate_dataset(root)


def test_validator_flow_values(toy_flow_dataset: Path, tmp_path: Path) -> None:
    root = _copy(toy_flow_dataset, tmp_path)
    flow = np.load(root / "val.flow.npy")
    flow[1, 3, 1, 7, 9] = np.inf
    np.save(root / "val.flow.npy", flow)
    with pytest.raises(DataError, match=r"flow_y inf at sequence 1, frame 3, cell \(7, 9\)"):
        validate_dataset(root)
    validate_dataset(root, deep=False)  # the header is fine
    flow[1, 3, 1, 7, 9] = 500.0  # beyond one grid side per frame
    np.save(root / "val.flow.npy", flow)
    with pytest.raises(DataError, match="beyond 128 cells"):
        validate_dataset(root)


def test_writer_optional_arrays(tmp_path: Path) -> None:
    seq = np.zeros((2, len(CHANNELS), 4, 4), np.uint8)
    seq[:, 1] = STORAGE_SCALE  # free everywhere: one-hot
    kw = dict(grid_shape=(4, 4), frame_interval=1.0, cell_size=1.0, generator={"name": "t"})
    with pytest.raises(DataError, match="come together"):
        DatasetWriter(tmp_path / "a", arrays=("flow",), **kw)
    with pytest.raises(DataError, match=r"declares the optional arrays \['poses'\], got \[\]"):
        with DatasetWriter(tmp_path / "b", arrays=("poses",), **kw) as w:
            w.create_split("train", 1, 2)
            w.write("train", 0, seq)
    with pytest.raises(DataError, match=r"'poses' should have shape \(2, 3\)"):
        with DatasetWriter(tmp_path / "c", arrays=("poses",), **kw) as w:
            w.create_split("train", 1, 2)
            w.write("train", 0, seq, poses=np.zeros((3, 3)))
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
    poses = np.array([[1.0, 2.0, 0.5], [1.5, 2.0, -3.0]])
    with DatasetWriter(tmp_path / "d", arrays=("poses",), ego_footprint=None, **kw) as w:
        w.create_split("train", 1, 2)
        w.create_split("val", 1, 2)
        w.write("train", 0, seq, poses=poses)
        w.write("val", 0, seq, poses=poses)
    m = validate_dataset(tmp_path / "d")
    np.testing.assert_array_equal(np.load(tmp_path / "d" / "train.poses.npy")[0], poses)
    with DatasetWriter(tmp_path / "e", ego_footprint=None, **kw) as w:
        w.create_split("train", 1, 2)
        w.write("train", 0, seq)
    assert load_manifest(tmp_path / "e").arrays == () and m.arrays == ("poses",)


def test_ego_flow_is_the_static_world_motion() -> None:
    """Driving 1 m forward moves the static world 3 cells back (1/3 m cells); turning left by
    90 degrees about the grid centre rotates it, checked against the rotated cell centres."""
    from ogm_lightning.data import ego_flow

    f = ego_flow(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), (6, 8), 1 / 3)
    np.testing.assert_allclose(f[0], -3.0, atol=1e-9)
    np.testing.assert_allclose(f[1], 0.0, atol=1e-9)
    f = ego_flow(np.array([5.0, 5.0, 0.0]), np.array([5.0, 5.0, np.pi / 2]), (4, 4), 1.0)
    # cell (row 0, col 3) has its centre at ego (x, y) = (1.5, 1.5); at t - 1 (yaw 0) that point
    # was at (-1.5, 1.5): column 0.5, row 0.5
    assert f[:, 0, 3].tolist() == pytest.approx([3.5 - 0.5, 0.5 - 0.5])


def test_datamodule_serves_poses_flow_and_observed(toy_flow_dataset: Path) -> None:
    from ogm_lightning.data import SequenceBatch, open_array

    dm = OGMDataModule(root=str(toy_flow_dataset), batch_size=2, context=5, horizon=5)
    dm.setup("fit")
    assert dm.arrays_in_use == ["poses", "flow", "observed"]
    batch = next(iter(dm.val_dataloader()))
    assert isinstance(batch, SequenceBatch) and batch.eval is None
    assert batch.poses.shape == (2, 10, 3) and batch.poses.dtype == torch.float32
    assert batch.flow.shape == (2, 10, 2, 128, 128) and batch.flow.dtype == torch.float32
    assert batch.observed.shape == (2, 10, 128, 128) and batch.observed.dtype == torch.uint8
    m = dm.manifest
    np.testing.assert_allclose(
        batch.flow.numpy(), open_array(m, "val", "flow")[:2].astype(np.float32)
    )
    # observed, by definition: the ids with an occupied cell in frame 4
    inst = np.asarray(open_array(m, "val", "instances")[:2])
    occ = open_split(m, "val")[:2, :, 0]
    for b in range(2):
        seen = {int(i) for i in inst[b, 4][occ[b, 4] >= 2 / 3 * STORAGE_SCALE]} - {0}
        want = np.where(inst[b] == 0, 0, np.where(np.isin(inst[b], list(seen)), 1, 2))
        np.testing.assert_array_equal(batch.observed[b].numpy(), want)
    assert (batch.observed == 1).any()
    none = OGMDataModule(root=str(toy_flow_dataset), batch_size=2, arrays=[])
    none.setup("fit")
    b = next(iter(none.train_dataloader()))
    assert b.poses is None and b.flow is None and b.observed is None


def test_datamodule_poses_relative_to_the_first_frame(tiny_dataset: Path, tmp_path: Path) -> None:
    from ogm_lightning.data.geometry import relative_pose

    root = _copy(tiny_dataset, tmp_path)
    rng = np.random.default_rng(0)
    poses = np.load(root / "val.poses.npy")
    poses[..., :2] = rng.uniform(-500, 500, poses[..., :2].shape)
    poses[..., 2] = rng.uniform(-np.pi, np.pi, poses[..., 2].shape)
    np.save(root / "val.poses.npy", poses)
    dm = OGMDataModule(root=str(root), batch_size=4)
    dm.setup("fit")
    assert dm.arrays_in_use == ["poses"]
    got = next(iter(dm.val_dataloader())).poses
    np.testing.assert_allclose(got[:, 0].numpy(), 0.0, atol=1e-6)
    for b in range(4):
        ref = relative_pose(poses[b, 0], poses[b])
        np.testing.assert_allclose(got[b].numpy(), ref, atol=1e-4)


def test_datamodule_arrays_option_errors(tiny_dataset: Path) -> None:
    with pytest.raises(ConfigError, match="data.arrays should be distinct names"):
        OGMDataModule(root=str(tiny_dataset), arrays=["speed"])
    dm = OGMDataModule(root=str(tiny_dataset), arrays=["poses", "flow"])
    with pytest.raises(DataError, match=r"data.arrays \['flow'\] need the optional arrays"):
        dm.setup("fit")


def test_collate_keeps_none_fields() -> None:
    from ogm_lightning.data import SequenceBatch, collate_sequences

    a = SequenceBatch(torch.zeros(3, 1, 2, 2), torch.ones(3, 1, 2, 2), poses=torch.zeros(3, 3))
    b = collate_sequences([a, a])
    assert b.inputs.shape == (2, 3, 1, 2, 2) and b.poses.shape == (2, 3, 3)
    assert b.eval is None and b.flow is None and b.observed is None
    with pytest.raises(DataError, match="'poses' is missing in some items"):
        collate_sequences([a, a._replace(poses=None)])
