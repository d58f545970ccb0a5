"""Importers: point-cloud recordings, evidential grid arrays (HDF5 / hickle / npz), plain arrays."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, DEFAULT_EGO_FOOTPRINT_M, STORAGE_SCALE
from ogm_lightning.data.dempster_shafer import fuse_sequence, to_storage
from ogm_lightning.data.format import load_manifest, open_split
from ogm_lightning.data.geometry import to_local
from ogm_lightning.data.sources import (
    IMPORTERS,
    FusionOptions,
    assign_splits,
    import_arrays,
    import_ogm_arrays,
    import_point_clouds,
)
from ogm_lightning.data.validate import validate_dataset
from ogm_lightning.data.worlds.lidar import Lidar2D, Shapes, discs, rectangles
from ogm_lightning.errors import ConfigError, DataError


def test_registry() -> None:
    assert set(IMPORTERS) == {"points", "ogm", "arrays", "nuscenes", "av2", "waymo", "kitti"}


def test_assign_splits() -> None:
    names = [f"r{i}" for i in range(10)]
    s = assign_splits(names, seed=1)
    assert sorted(s) == names
    assert [list(s.values()).count(k) for k in ("train", "val", "test")] == [8, 1, 1]
    assert assign_splits(names, seed=1) == s
    assert set(assign_splits(["a", "b", "c"]).values()) == {"train", "val", "test"}
    with pytest.raises(DataError, match="cannot feed"):
        assign_splits(["a", "b"])
    with pytest.raises(DataError, match="no split"):
        assign_splits(["a", "b"], split_of={"a": "train"})
    with pytest.raises(ConfigError):
        assign_splits(["a"], fractions={"bogus": 1.0})


# --- point clouds -----------------------------------------------------------------------------------


def _recording(
    path: Path, rng: np.random.Generator, frames: int, labels: bool = True
) -> tuple[np.ndarray, list]:
    """A world with a parked car and a pole, scanned from an ego driving along x."""
    world = Shapes.concat(
        [
            rectangles(15.0, 3.0, 0.1, 4.5, 1.9, CHANNEL_INDEX["vehicle"]),
            discs([8.0], [-4.0], [0.3], CHANNEL_INDEX["static"]),
        ]
    )
    lidar = Lidar2D(angular_resolution_deg=1.0, max_range=30.0)
    v = rng.uniform(2.0, 6.0)
    poses = np.array([[v * 0.1 * k, 0.0, 0.01 * k] for k in range(frames)])
    pts, idx, lab, scans = [], [], [], []
    for k, p in enumerate(poses):
        ret = lidar.scan(world, p)
        q = ret.points()
        names = np.where(ret.point_labels() == CHANNEL_INDEX["vehicle"], "car", "pole")
        z = np.full((len(q), 1), 0.5)  # a z column, to be dropped
        pts.append(np.hstack([q, z]))
        idx.append(np.full(len(q), k))
        lab.append(names)
        scans.append((q, names if labels else None))
    arrays = {"points": np.concatenate(pts), "frame_index": np.concatenate(idx), "poses": poses}
    if labels:
        arrays["labels"] = np.concatenate(lab)
    # Frames stored out of order: the importer must not rely on sorted frame_index.
    perm = rng.permutation(len(arrays["points"]))
    for k in ("points", "frame_index", "labels"):
        if k in arrays:
            arrays[k] = arrays[k][perm]
    np.savez(path, **arrays)
    return poses, scans


def test_point_clouds_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    src = tmp_path / "in"
    src.mkdir()
    expected = {}
    for name, n in (("rec_a", 23), ("rec_b", 12), ("rec_c", 10)):
        poses, scans = _recording(src / f"{name}.npz", rng, n)
        expected[name] = to_storage(fuse_sequence(scans, poses))
    out = import_point_clouds(
        src,
        tmp_path / "ds",
        split_of={"rec_a": "train", "rec_b": "val", "rec_c": "test"},
        fusion=FusionOptions(max_range=30.0),
        workers=0,
    )
    m = validate_dataset(out)
    assert m.semantic_available and m.channels == CHANNELS
    assert {k: v.num_sequences for k, v in m.splits.items()} == {"train": 2, "val": 1, "test": 1}
    train = open_split(m, "train")
    np.testing.assert_array_equal(train[0], expected["rec_a"][:10])
    np.testing.assert_array_equal(
        train[1], expected["rec_a"][10:20]
    )  # non-overlapping, same recording
    np.testing.assert_array_equal(open_split(m, "val")[0], expected["rec_b"][:10])
    np.testing.assert_array_equal(open_split(m, "test")[0], expected["rec_c"][:10])
    assert (
        m.class_counts["train"]["vehicle"]["cells"] > 0
        and m.class_counts["train"]["static"]["cells"] > 0
    )
    assert m.extra["recordings"] == {"rec_a": "train", "rec_b": "val", "rec_c": "test"}


def test_point_clouds_without_labels_and_ids(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    for i in range(3):
        _recording(tmp_path / f"r{i}.npz", rng, 10, labels=False)
    m = load_manifest(
        import_point_clouds(
            tmp_path, tmp_path / "ds", window_lengths={"train": 5, "val": 5, "test": 5}
        )
    )
    validate_dataset(m.root)
    assert not m.semantic_available
    arr = open_split(m, "train")
    assert not arr[:, :, 1:].any() and arr[:, :, 0].any()
    # Integer labels with label_names.
    z = dict(np.load(tmp_path / "r0.npz"))
    z["labels"] = np.ones(len(z["points"]), int)
    z["label_names"] = np.array(["unknown", "vehicle"])
    np.savez(tmp_path / "named.npz", **z)
    ds = import_point_clouds([tmp_path / "named.npz"], tmp_path / "ds2", fractions={"train": 1.0})
    assert load_manifest(ds).class_counts["train"]["vehicle"]["cells"] > 0


def test_point_clouds_bad_inputs(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    _recording(tmp_path / "good.npz", rng, 4)
    good = dict(np.load(tmp_path / "good.npz"))

    def bad(name: str, **changes: object) -> Path:
        z = {**good, **changes}
        z = {k: v for k, v in z.items() if v is not None}
        p = tmp_path / f"{name}.npz"
        np.savez(p, **z)
        return p

    cases = [
        (bad("nopts", points=None), r"nopts.npz: missing array 'points'"),
        (bad("noposes", poses=None), r"noposes.npz: missing array 'poses'"),
        (
            bad(
                "nan",
                points=np.where(
                    np.arange(len(good["points"]))[:, None] == 3, np.nan, good["points"]
                ),
            ),
            r"nan.npz: 'points'\[3\] is NaN",
        ),
        (
            bad("frame", frame_index=good["frame_index"] + 10),
            r"frame.npz: 'frame_index'\[0\] = 1\d outside \[0, 4\)",
        ),
        (
            bad(
                "label", labels=np.where(np.arange(len(good["points"])) == 2, "ufo", good["labels"])
            ),
            r"label.npz: 'labels'\[2\]: unknown class name 'ufo'",
        ),
        (bad("pose", poses=np.zeros((4, 2))), r"pose.npz: 'poses' should be \(T, 3\)"),
    ]
    for i, (path, msg) in enumerate(cases):
        with pytest.raises(DataError, match=msg):
            import_point_clouds(
                [path], tmp_path / f"out{i}", fractions={"train": 1.0}, window_lengths={"train": 2}
            )
        assert not (tmp_path / f"out{i}").exists()
    with pytest.raises(DataError, match="no such file"):
        import_point_clouds([tmp_path / "missing.npz"], tmp_path / "o")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match=r"junk.npz: cannot be read"):
        import_point_clouds([tmp_path / "junk.npz"], tmp_path / "o")


# --- evidential grid arrays of the field's code ---------------------------------------------------


def _masses(rng: np.random.Generator, n: int, h: int = 16, w: int = 16) -> np.ndarray:
    raw = rng.dirichlet(np.ones(3), size=(n, h, w))
    return raw[..., [1, 0]]  # [m_occ, m_free]


def test_ogm_hickle_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    xs = {}
    for split, names in (("train", ["a"] * 25 + ["b"] * 12), ("val", ["c"] * 10)):
        x = _masses(rng, len(names)).astype(np.float16)
        xs[split] = x
        # hickle v3 layout: the array as dataset "data_0", the list of names as a string dataset.
        with h5py.File(tmp_path / f"X_{split}.hkl", "w") as f:
            f.create_dataset("data_0", data=x)
        with h5py.File(tmp_path / f"sources_{split}.hkl", "w") as f:
            f.create_dataset("data_0", data=np.array([n.encode() for n in names]))
    m = load_manifest(import_ogm_arrays(tmp_path, tmp_path / "ds"))
    validate_dataset(m.root)
    assert not m.semantic_available and m.channels == CHANNELS
    assert m.arrays == ()  # grids without poses: the manifest says so
    assert json.loads((m.root / "manifest.json").read_text())["arrays"] == []
    assert m.splits["train"].num_sequences == 3  # a: 2 windows, b: 1 window; none crosses a → b
    assert m.splits["val"].num_sequences == 1
    train = open_split(m, "train")
    x = xs["train"].astype(np.float64)
    occ = x[..., 0] + 0.5 * (1 - x[..., 0] - x[..., 1])
    expect = np.rint(occ * STORAGE_SCALE).astype(np.uint8)
    np.testing.assert_array_equal(train[0, :, 0], expect[0:10])
    np.testing.assert_array_equal(train[1, :, 0], expect[10:20])
    np.testing.assert_array_equal(train[2, :, 0], expect[25:35])
    assert not train[:, :, 1:].any()


def test_ogm_hickle4_group_sources_and_probabilities(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, (30, 8, 8, 1))
    names = ["s1"] * 10 + ["s2"] * 10 + ["s3"] * 10
    with h5py.File(tmp_path / "grids.h5", "w") as f:
        f.create_dataset("data", data=x)
        g = f.create_group("sources")  # hickle 4 style: one item per dataset
        for i, n in enumerate(names):
            g.create_dataset(f"data{i}", data=n.encode())
    m = load_manifest(import_ogm_arrays([tmp_path / "grids.h5"], tmp_path / "ds", seed=0))
    validate_dataset(m.root)
    assert {k: v.num_sequences for k, v in m.splits.items()} == {"train": 1, "val": 1, "test": 1}
    got = np.concatenate([open_split(m, s)[0, :, 0] for s in ("train", "val", "test")])
    want = np.rint(x[..., 0] * STORAGE_SCALE).astype(np.uint8)
    rec = m.extra["recordings"]
    order = [next(n for n, s in rec.items() if s == split) for split in ("train", "val", "test")]
    starts = [int(name.split(":s")[1]) - 1 for name in order]
    np.testing.assert_array_equal(got, np.concatenate([want[10 * s : 10 * s + 10] for s in starts]))
    # npz with channels-first masses and a sources key.
    y = np.moveaxis(_masses(rng, 20, 8, 8), -1, 1)
    np.savez(tmp_path / "cf_train.npz", X=y, sources=np.array(["q"] * 20))
    m2 = load_manifest(import_ogm_arrays([tmp_path / "cf_train.npz"], tmp_path / "ds2"))
    assert m2.splits["train"].num_sequences == 2 and m2.grid_shape == (8, 8)


def test_ogm_bad_inputs(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    x = _masses(rng, 12, 8, 8)
    x[7, 2, 3] = [0.8, 0.5]
    np.savez(tmp_path / "over_train.npz", X=x)
    with pytest.raises(
        DataError,
        match=r"over_train.npz: dataset 'X': m_occ \+ m_free = 1.3 > 1 at frame 7, cell \(2, 3\)",
    ):
        import_ogm_arrays([tmp_path / "over_train.npz"], tmp_path / "o1")
    y = _masses(rng, 12, 8, 8)
    y[4, 1, 1, 0] = np.nan
    np.savez(tmp_path / "nan_train.npz", X=y)
    with pytest.raises(DataError, match=r"NaN or Inf at frame 4, cell \(1, 1\)"):
        import_ogm_arrays([tmp_path / "nan_train.npz"], tmp_path / "o2")
    np.savez(tmp_path / "shape_train.npz", X=np.zeros((4, 8, 8, 5)))
    with pytest.raises(DataError, match=r"shape \(4, 8, 8, 5\); expected"):
        import_ogm_arrays([tmp_path / "shape_train.npz"], tmp_path / "o3")
    np.savez(tmp_path / "src_train.npz", X=_masses(rng, 12, 8, 8), sources=np.array(["a"] * 5))
    with pytest.raises(DataError, match="5 recording names for 12 frames"):
        import_ogm_arrays([tmp_path / "src_train.npz"], tmp_path / "o4")
    (tmp_path / "broken.h5").write_bytes(b"nope")
    with pytest.raises(DataError, match="broken.h5: not an HDF5"):
        import_ogm_arrays([tmp_path / "broken.h5"], tmp_path / "o5")
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 6))


# --- plain arrays -------------------------------------------------------------------------------------


def _one_hot_sequences(rng: np.random.Generator, n: int, t: int = 4, hw: int = 8) -> np.ndarray:
    cls = rng.integers(0, 6, (n, t, hw, hw))
    sem = np.moveaxis(np.eye(6)[cls], -1, 2)  # (n, t, 6, H, W)
    occ = rng.uniform(0, 1, (n, t, 1, hw, hw))
    return np.concatenate([occ, sem], axis=2)


def test_arrays_round_trip_reorders(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    x = _one_hot_sequences(rng, 10)  # canonical order
    shuffled = [6, 2, 0, 5, 1, 4, 3]
    names = [CHANNELS[i] for i in shuffled]
    np.save(tmp_path / "x.npy", x[:, :, shuffled].astype(np.float32))
    m = load_manifest(import_arrays(tmp_path / "x.npy", tmp_path / "ds", channels=names))
    validate_dataset(m.root)
    assert m.channels == CHANNELS and m.semantic_available
    assert m.arrays == () and not list(m.root.glob("*.poses.npy"))  # no poses
    got = np.concatenate([open_split(m, s) for s in ("train", "val", "test")])
    np.testing.assert_array_equal(
        got, np.rint(x.astype(np.float32) * STORAGE_SCALE).astype(np.uint8)
    )
    assert {k: v.num_sequences for k, v in m.splits.items()} == {"train": 8, "val": 1, "test": 1}


def test_arrays_uint8_occupancy_only_and_split_keys(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    occ = rng.integers(0, 256, (3, 5, 1, 8, 8)).astype(np.uint8)
    np.savez(tmp_path / "s.npz", train=occ, test_long=occ[:2])
    m = load_manifest(
        import_arrays(tmp_path / "s.npz", tmp_path / "ds", channels=["occupancy"], scale=255)
    )
    validate_dataset(m.root)
    assert m.channels == ("occupancy",) and not m.semantic_available
    assert set(m.splits) == {"train", "test_long"}
    np.testing.assert_array_equal(
        open_split(m, "train"), np.rint(occ / 255 * STORAGE_SCALE).astype(np.uint8)
    )


def test_arrays_bad_inputs(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    x = _one_hot_sequences(rng, 5)
    x[3, 1, 0, 2, 4] = np.inf
    np.save(tmp_path / "inf.npy", x)
    with pytest.raises(
        DataError,
        match=r"inf.npy: NaN or Inf at sequence 3, frame 1, channel 'occupancy', cell \(2, 4\)",
    ):
        import_arrays(tmp_path / "inf.npy", tmp_path / "o1", channels=list(CHANNELS), split="train")
    y = _one_hot_sequences(rng, 5)
    y[2, 0, 0, 1, 1] = 1.5
    np.save(tmp_path / "range.npy", y)
    with pytest.raises(DataError, match=r"value 1.5 outside \[0, 1\] at sequence 2"):
        import_arrays(
            tmp_path / "range.npy", tmp_path / "o2", channels=list(CHANNELS), split="train"
        )
    z = _one_hot_sequences(rng, 5)
    z[1, 2, 3, 0, 0] = 0.5  # a soft label: not one-hot
    np.save(tmp_path / "hot.npy", z)
    with pytest.raises(DataError, match=r"not one-hot.* at sequence 1, frame 2, cell \(0, 0\)"):
        import_arrays(tmp_path / "hot.npy", tmp_path / "o3", channels=list(CHANNELS), split="train")
    np.save(tmp_path / "int.npy", np.zeros((2, 2, 1, 4, 4), np.uint8))
    with pytest.raises(ConfigError, match="needs scale"):
        import_arrays(tmp_path / "int.npy", tmp_path / "o4", channels=["occupancy"], split="train")
    with pytest.raises(ConfigError, match="all six"):
        import_arrays(
            tmp_path / "int.npy", tmp_path / "o5", channels=["occupancy", "vehicle"], scale=1
        )
    with pytest.raises(ConfigError, match="must include 'occupancy'"):
        import_arrays(tmp_path / "int.npy", tmp_path / "o6", channels=["free"], scale=1)
    with pytest.raises(DataError, match=r"1 channels but channels= names 7"):
        import_arrays(tmp_path / "int.npy", tmp_path / "o7", channels=list(CHANNELS), scale=1)
    np.save(tmp_path / "four.npy", np.zeros((2, 2, 4, 4)))
    with pytest.raises(DataError, match=r"four.npy: expected \(N, T, C, H, W\)"):
        import_arrays(tmp_path / "four.npy", tmp_path / "o8", channels=["occupancy"])
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 9))


def test_point_cloud_fusion_matches_frames_world(tmp_path: Path) -> None:
    # The importer's poses are used: a static point seen from a moving ego stays put in the world.
    poses = np.array([[k * 1.0, 0.0, 0.0] for k in range(10)])
    world_pt = np.array([[12.05, 0.05]])
    pts = np.concatenate([to_local(world_pt, p) for p in poses])
    np.savez(
        tmp_path / "one.npz",
        points=pts,
        frame_index=np.arange(10),
        poses=poses,
        labels=np.array(["sign"] * 10),
    )
    m = load_manifest(
        import_point_clouds([tmp_path / "one.npz"], tmp_path / "ds", fractions={"train": 1.0})
    )
    frame = open_split(m, "train")[0, -1]
    assert frame[CHANNEL_INDEX["static"]].sum() == STORAGE_SCALE  # exactly one static cell


# ------------------------------------------------------------------ arrays: --seed shuffles splits


def _indexed_sequences(n: int, t: int = 3, hw: int = 4) -> np.ndarray:
    """uint8 occupancy-only sequences whose every value is the sequence's index (scale 254: stored
    values equal the index), so the imported splits tell which source sequence went where."""
    return np.broadcast_to(
        np.arange(n, dtype=np.uint8)[:, None, None, None, None], (n, t, 1, hw, hw)
    ).copy()


def _split_indices(root: Path) -> dict[str, list[int]]:
    m = load_manifest(root)
    return {s: [int(v) for v in open_split(m, s)[:, 0, 0, 0, 0]] for s in m.splits}


def test_arrays_seed_shuffles_sequences_into_splits(tmp_path: Path) -> None:
    n = 20
    np.save(tmp_path / "x.npy", _indexed_sequences(n))

    def run(name: str, seed: int | None) -> dict[str, list[int]]:
        kw = {"channels": ["occupancy"], "scale": STORAGE_SCALE, "seed": seed}
        return _split_indices(import_arrays(tmp_path / "x.npy", tmp_path / name, **kw))

    blocks = run("none", None)
    assert blocks == {"train": list(range(16)), "val": [16, 17], "test": [18, 19]}  # 0.8/0.1/0.1
    a, again, other = run("a", 5), run("a2", 5), run("b", 6)
    assert a == again  # the same seed gives the same splits
    assert a != other and a != blocks
    # By definition: the split of sequence i is assign_splits' split of recording "i" for that seed.
    expected = assign_splits([str(i) for i in range(n)], seed=5)
    for split, idx in a.items():
        assert idx == sorted(idx)  # array order kept inside a split
        assert all(expected[str(i)] == split for i in idx)
    assert sorted(i for idx in a.values() for i in idx) == list(range(n))  # each exactly once
    assert load_manifest(tmp_path / "a").seed == 5 and load_manifest(tmp_path / "none").seed is None


def test_arrays_seed_and_ego_through_the_cli(tmp_path: Path) -> None:
    from ogm_lightning.cli.project import run_project_command

    np.save(tmp_path / "x.npy", _indexed_sequences(20))
    base = [
        "prepare",
        "arrays",
        str(tmp_path / "x.npy"),
        "--channels",
        "[occupancy]",
        "--scale",
        "254",
    ]
    assert run_project_command([*base, str(tmp_path / "s"), "--seed", "5"]) == 0
    api = import_arrays(
        tmp_path / "x.npy", tmp_path / "api", channels=["occupancy"], scale=254, seed=5
    )
    assert _split_indices(tmp_path / "s") == _split_indices(api)
    assert run_project_command([*base, str(tmp_path / "n")]) == 0
    assert _split_indices(tmp_path / "n")["train"] == list(range(16))  # no --seed: blocks
    assert load_manifest(tmp_path / "n").ego == DEFAULT_EGO_FOOTPRINT_M
    assert run_project_command([*base, str(tmp_path / "e"), "--ego_footprint", "[3, 1.5]"]) == 0
    assert load_manifest(tmp_path / "e").ego == (3.0, 1.5)
    assert run_project_command([*base, str(tmp_path / "z"), "--ego_footprint", "null"]) == 0
    assert load_manifest(tmp_path / "z").ego is None


def test_importers_write_the_ego_footprint(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    src = tmp_path / "in"
    src.mkdir()
    _recording(src / "rec_a.npz", rng, 10)
    out = import_point_clouds(
        src,
        tmp_path / "p",
        split_of={"rec_a": "train"},
        fusion=FusionOptions(grid_size=32),
        ego_footprint=(3.0, 1.4),
    )
    m = load_manifest(out)
    assert m.ego == (3.0, 1.4)
    # The painted footprint is that box: cell centres within 1.5 m along x and 0.7 m along y.
    c = (np.arange(32) + 0.5 - 16) / 3
    rows, cols = np.flatnonzero(np.abs(c) <= 0.7), np.flatnonzero(np.abs(c) <= 1.5)
    veh = open_split(m, "train")[0, :, CHANNEL_INDEX["vehicle"]]
    assert (veh[:, rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] == STORAGE_SCALE).all()
    none = import_point_clouds(
        src,
        tmp_path / "p0",
        split_of={"rec_a": "train"},
        fusion=FusionOptions(grid_size=32),
        ego_footprint=None,
    )
    assert load_manifest(none).ego is None
    np.save(
        tmp_path / "g.npy",
        _masses(rng, 12)[None].astype(np.float32)[:, :, :, :, :1].transpose(0, 1, 4, 2, 3),
    )
    assert load_manifest(
        import_arrays(
            tmp_path / "g.npy",
            tmp_path / "a",
            channels=["occupancy"],
            split="train",
            ego_footprint=(5.0, 2.0),
        )
    ).ego == (5.0, 2.0)
    with pytest.raises(ConfigError, match="ego_footprint"):
        import_arrays(
            tmp_path / "g.npy",
            tmp_path / "b",
            channels=["occupancy"],
            split="train",
            ego_footprint=(5.0, 0.0),
        )


def test_point_clouds_resume_and_use_workers(tmp_path: Path, monkeypatch) -> None:
    """The points import is the driving sources' conversion: a killed run resumes with the
    recordings that have no part yet, and worker processes give the same data."""
    from ogm_lightning.data.sources.points import PointCloudRecording

    rng = np.random.default_rng(9)
    src = tmp_path / "in"
    src.mkdir()
    for name in ("rec_a", "rec_b", "rec_c"):
        _recording(src / f"{name}.npz", rng, 6)
    kw = dict(
        split_of={"rec_a": "train", "rec_b": "val", "rec_c": "test"},
        window_lengths={"train": 3, "val": 3, "test": 3},
        fusion=FusionOptions(grid_size=24),
        progress=False,
    )
    fresh = load_manifest(import_point_clouds(src, tmp_path / "fresh", workers=0, **kw))
    parallel = load_manifest(import_point_clouds(src, tmp_path / "par", workers=2, **kw))
    original = PointCloudRecording.sweeps
    calls: list[str] = []

    def failing(self, indices):
        calls.append(self.name)
        if self.name == "rec_b":
            raise KeyboardInterrupt  # killed while converting the second recording
        return original(self, indices)

    monkeypatch.setattr(PointCloudRecording, "sweeps", failing)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        import_point_clouds(src, out, workers=0, **kw)
    assert not out.exists() and (tmp_path / ".ds.parts").is_dir()
    calls.clear()
    monkeypatch.setattr(
        PointCloudRecording,
        "sweeps",
        lambda self, idx: (calls.append(self.name), original(self, idx))[1],
    )
    resumed = load_manifest(import_point_clouds(src, out, workers=0, **kw))
    assert calls == ["rec_b", "rec_c"]  # rec_a was not fused again
    assert not (tmp_path / ".ds.parts").exists()
    for split in ("train", "val", "test"):
        want = open_split(fresh, split)
        np.testing.assert_array_equal(open_split(parallel, split), want)
        np.testing.assert_array_equal(open_split(resumed, split), want)
    assert resumed.extra["data_card"]["source"] == "points"
