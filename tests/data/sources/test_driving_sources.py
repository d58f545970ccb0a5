"""Driving-data sources (nuscenes, av2, waymo, kitti): geometry against the fixture world, class
maps, the ground / height filter, box labels, resampling, bad inputs, resumption, and the CLI
(convert -> data check -> fit) on generated fixtures in the formats' on-disk layouts."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_MODEL

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fixtures"))

from driving_world import WALL_Y, World, se3, to_frame  # noqa: E402
from make_av2 import CUBOIDS, make_av2  # noqa: E402
from make_kitti import make_kitti  # noqa: E402
from make_nuscenes import make_nuscenes  # noqa: E402
from make_waymo import make_waymo  # noqa: E402

from ogm_lightning.channels import CHANNEL_INDEX, STORAGE_SCALE  # noqa: E402
from ogm_lightning.data.dempster_shafer import (  # noqa: E402
    LABEL_CODES,
    PEDESTRIAN,
    STATIC,
    VEHICLE,
)
from ogm_lightning.data.format import load_manifest, open_array, open_split  # noqa: E402
from ogm_lightning.data.geometry import relative_pose, se2_compose  # noqa: E402
from ogm_lightning.data.sources import SOURCES, FusionOptions, import_driving  # noqa: E402
from ogm_lightning.data.sources.driving import (  # noqa: E402
    frame_segments,
    label_points,
    load_card,
    resolve_class_map,
)
from ogm_lightning.data.sources.rigid import (  # noqa: E402
    check_ego_rotation,
    quaternion_matrices,
    quaternion_matrix,
    slerp,
    transform_points,
)
from ogm_lightning.errors import ConfigError, DataError  # noqa: E402

MAKERS = {"nuscenes": make_nuscenes, "av2": make_av2, "waymo": make_waymo, "kitti": make_kitti}
SENSOR_XY = {"nuscenes": (0.94, 0.0), "av2": (1.35, 0.0), "waymo": (1.43, 0.0), "kitti": (0.0, 0.0)}
PERIOD = {"nuscenes": 0.05, "av2": 0.1, "waymo": 0.1, "kitti": 0.1037}


@pytest.fixture(scope="module")
def roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("driving")
    return {name: make(base / name) for name, make in MAKERS.items()}


def _scenes(source: str, root: Path):
    cm = resolve_class_map(load_card(source))
    src = SOURCES[source]
    return src.read(root, class_map=cm, scenes=None, version=src.default_version)


# ---------------------------------------------------------------------------------------------
# Rigid transforms against scipy
# ---------------------------------------------------------------------------------------------


def _matrix_by_formula(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z), written out."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quaternion_and_slerp_match_the_formula_and_scipy_slerp() -> None:
    from scipy.spatial.transform import Rotation, Slerp

    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        ref = _matrix_by_formula(q)
        np.testing.assert_allclose(quaternion_matrix(q, where="q"), ref, atol=1e-12)
        np.testing.assert_allclose(quaternion_matrices(q[None], where="q")[0], ref, atol=1e-12)
        q1 = rng.normal(size=4)
        q1 /= np.linalg.norm(q1)
        t = float(rng.uniform())
        rots = Rotation.from_quat(np.array([[*q[1:], q[0]], [*q1[1:], q1[0]]]))
        ref = Slerp([0.0, 1.0], rots)([t]).as_matrix()[0]
        np.testing.assert_allclose(quaternion_matrix(slerp(q, q1, t), where="s"), ref, atol=1e-9)
    # a table at once: rows of quaternions, each with its own fraction
    q0, q1 = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    q0 /= np.linalg.norm(q0, axis=1, keepdims=True)
    q1 /= np.linalg.norm(q1, axis=1, keepdims=True)
    q1[:5] = q0[:5]  # equal ends: the linear branch
    ts = rng.uniform(size=50)
    got = quaternion_matrices(slerp(q0, q1, ts), where="table")
    for a, b, t, g in zip(q0, q1, ts, got):
        rots = Rotation.from_quat(np.array([[*a[1:], a[0]], [*b[1:], b[0]]]))
        np.testing.assert_allclose(g, Slerp([0.0, 1.0], rots)([t]).as_matrix()[0], atol=1e-9)
    # t = 0 and t = 1 are the ends (the result keeps q0's sign, and q1's up to sign)
    np.testing.assert_allclose(slerp(q0, q1, np.zeros(50)), q0, atol=1e-9)
    ends = slerp(q0, q1, np.ones(50))
    np.testing.assert_allclose(np.abs((ends * q1).sum(axis=1)), 1.0, atol=1e-9)
    assert ((slerp(q0, q1, ts) * q0).sum(axis=1) >= 0).all()
    assert slerp(q0[:0], q1[:0], ts[:0]).shape == (0, 4)
    with pytest.raises(DataError, match="row 3"):
        quaternion_matrices(np.concatenate([q0[:3], [[1.0, 0.5, 0.0, 0.0]]]), where="table")


def test_quaternion_order_handedness_and_units_errors() -> None:
    with pytest.raises(DataError, match="norm"):
        quaternion_matrix([1.0, 0.2, 0.0, 0.0], where="pose")
    yaw = 0.7
    wxyz = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    check_ego_rotation(quaternion_matrix(wxyz, where="ok"), where="ok")
    xyzw = [wxyz[1], wxyz[2], wxyz[3], wxyz[0]]  # read in the wrong order: a half-turn roll
    with pytest.raises(DataError, match="quaternion order"):
        check_ego_rotation(quaternion_matrix(xyzw, where="bad"), where="bad")
    with pytest.raises(DataError, match="left-handed"):
        check_ego_rotation(np.diag([1.0, -1.0, 1.0]), where="mirror")
    with pytest.raises(DataError, match="orthonormal"):
        check_ego_rotation(np.eye(3) * 1000.0, where="scaled")


# ---------------------------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------------------------


def test_label_points_matches_brute_force() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(-6, 6, (400, 3))
    boxes = np.array([[0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.5], [1.0, 0.5, 0.2, 1.0, 1.0, 3.0, -1.0]])
    classes = np.array([VEHICLE, PEDESTRIAN], np.int8)
    got = label_points(pts, boxes, classes)
    for p, g in zip(pts, got):
        want = STATIC
        for (cx, cy, cz, length, width, height, yaw), c in zip(boxes, classes):
            d = p - [cx, cy, cz]
            lx = np.cos(yaw) * d[0] + np.sin(yaw) * d[1]
            ly = -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]
            if abs(lx) <= length / 2 and abs(ly) <= width / 2 and abs(d[2]) <= height / 2:
                want = c if want == STATIC or c == PEDESTRIAN else want
        assert g == want


def test_frame_segments() -> None:
    t = np.arange(31) * 0.05 + 1e9
    (seg,) = frame_segments(t, 0.1, where="x")
    assert seg.tolist() == list(range(0, 31, 2))
    gap = np.delete(t, [10, 11, 12])  # a 0.2 s hole
    segs = frame_segments(gap, 0.1, where="x")
    assert len(segs) == 2 and np.all(np.diff(gap[segs[0]]) < 0.11)
    with pytest.raises(DataError, match="out of order"):
        frame_segments(t[[0, 2, 1, 3]], 0.1, where="timestamps.txt")
    with pytest.raises(DataError, match="unit"):
        frame_segments(np.arange(10) * 100_000.0, 0.1, where="us-as-s")
    with pytest.raises(DataError, match="empty scene"):
        frame_segments(np.zeros(0), 0.1, where="x")
    with pytest.raises(ConfigError, match="shorter than the sweep period"):
        frame_segments(np.arange(10) * 0.1, 0.05, where="x")


def test_class_maps_cover_the_formats_and_name_unknowns(tmp_path: Path) -> None:
    for source in ("nuscenes", "av2", "waymo", "kitti"):
        card = load_card(source)
        assert set(card["class_map"].values()) <= {"vehicle", "pedestrian", "cyclist", "static"}
        assert card["ego_vehicle"]["length_m"] > 3.5 and card["licence"]
    assert len(load_card("av2")["class_map"]) == 30
    for source in ("nuscenes", "av2"):  # devices without a rider: a class, of mapped categories
        card = load_card(source)
        assert set(card["unridden"].values()) <= set(LABEL_CODES)
        assert set(card["unridden"]) <= set(card["class_map"])
        for device, riders in card.get("riders", {}).items():
            assert device in card["unridden"] and set(riders) <= set(card["class_map"])
    root = make_av2(tmp_path / "a", logs=1, sweeps=3)
    ann = next((root / "train").iterdir()) / "annotations.feather"
    import pyarrow as pa
    from pyarrow import feather

    t = feather.read_table(ann)
    cats = pa.array(["HOVERBOARD"] * t.num_rows)
    feather.write_feather(
        t.set_column(t.column_names.index("category"), "category", cats), str(ann)
    )
    with pytest.raises(DataError, match="HOVERBOARD.*extra_classes"):
        import_driving(
            "av2", root, tmp_path / "o", workers=0, progress=False, fractions={"train": 1.0}
        )
    out = import_driving(
        "av2",
        root,
        tmp_path / "o2",
        extra_classes={"HOVERBOARD": "cyclist"},
        workers=0,
        progress=False,
        fractions={"train": 1.0},
        window_lengths={"train": 3},
    )
    assert load_manifest(out).extra["data_card"]["class_map"]["HOVERBOARD"] == "cyclist"


# ---------------------------------------------------------------------------------------------
# Geometry against the fixture world, per source
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("source", list(MAKERS))
def test_wall_stays_fixed_in_the_world(source: str, roots: dict[str, Path]) -> None:
    """The wall's returns, mapped by the ego poses, land on the wall fixed in the world; in the
    ego frame they move by exactly the ego's motion."""
    scenes = _scenes(source, roots[source])
    assert len(scenes) == 2
    for k, scene in enumerate(scenes):
        world = World(k)
        wall = world.wall_points()
        times = scene.times()
        for i, sw in zip((0, 5), scene.sweeps([0, 5])):
            t = times[i] - times[0]
            assert abs(t - i * PERIOD[source]) < 1e-5
            ex, ey, eyaw = world.ego(i * PERIOD[source])
            truth_ego = se3(ex, ey, 0.0, eyaw)
            world_pts = transform_points(sw.ego_pose, sw.points)
            if source == "kitti":  # the world origin is the first GPS fix
                first = next(scene.sweeps([0])).ego_pose
                world_pts = world_pts - first[:3, 3] + se3(*world.ego(0.0)[:2], 1.73, 0)[:3, 3]
                truth_ego[2, 3] = 1.73  # the Velodyne frame is the ego frame
            if source == "waymo":  # range-image pixels quantise the directions
                from scipy.spatial import cKDTree

                d, _ = cKDTree(wall).query(world_pts)
                local = to_frame(se3(*world.start[:2], 0.0, world.start[2]), world_pts)
                on_wall = np.abs(local[:, 1] - WALL_Y) < 0.05
                assert on_wall.sum() >= 100 and np.median(d[on_wall]) < 0.05
                continue
            tol = 1e-2 if source == "av2" else 1e-4  # av2 stores float16 coordinates
            np.testing.assert_allclose(world_pts[:150], wall, atol=tol)
            np.testing.assert_allclose(sw.points[:150], to_frame(truth_ego, wall), atol=tol)


# Boxes each format annotates for the world's kinds: (class, size scale, z offset as a fraction of
# the height). av2 splits a ridden bicycle into its BICYCLE and BICYCLIST cuboids; Waymo and KITTI
# have no box for a parked bicycle.
_AV2_CLASS = {"REGULAR_VEHICLE": "vehicle", "PEDESTRIAN": "pedestrian", "BICYCLIST": "cyclist"}
TRUE_BOXES = {
    "nuscenes": {
        k: [(c, (1, 1, 1), 0.0)]
        for k, c in [
            ("vehicle", "vehicle"),
            ("pedestrian", "pedestrian"),
            ("cyclist", "cyclist"),
            ("parked", "static"),
        ]
    },
    "av2": {
        kind: [
            ("static" if kind == "parked" else _AV2_CLASS.get(cat, "cyclist"), scale, dz)
            for cat, scale, dz in cuboids
        ]
        for kind, cuboids in CUBOIDS.items()
    },
    "waymo": {k: [(k, (1, 1, 1), 0.0)] for k in ("vehicle", "pedestrian", "cyclist")},
    "kitti": {k: [(k, (1, 1, 1), 0.0)] for k in ("vehicle", "pedestrian", "cyclist")},
}


@pytest.mark.parametrize("source", list(MAKERS))
def test_boxes_match_the_world(source: str, roots: dict[str, Path]) -> None:
    """Every reader's ego-frame boxes against the fixture's own truth: centre to a cell, size,
    yaw to 5 degrees (boxes at least 1 m long), class; with headings far from the world's x axis,
    object yaws spread over the circle and rotated sensor mounts."""
    cell = 1 / 3
    for k, scene in enumerate(_scenes(source, roots[source])):
        world = World(k)
        picks = [0, 3, 7, 12]
        for i, sw in zip(picks, scene.sweeps(picks)):
            t = i * PERIOD[source]
            ex, ey, eyaw = world.ego(t)
            ego = se3(ex, ey, 1.73 if source == "kitti" else 0.0, eyaw)
            want = []
            for b in world.boxes(t):
                for cls, scale, dz in TRUE_BOXES[source].get(b["kind"], []):
                    c = b["centre"] + [0.0, 0.0, dz * b["size"][2]]
                    want.append(
                        (cls, to_frame(ego, c[None])[0], b["size"] * scale, b["yaw"] - eyaw)
                    )
            assert len(sw.boxes) == len(want), (source, k, i)
            for cls, c, size, yaw in want:
                j = int(np.argmin(np.linalg.norm(sw.boxes[:, :3] - c, axis=1)))
                got = sw.boxes[j]
                where = (source, k, i, cls)
                assert np.linalg.norm(got[:3] - c) < cell, where
                np.testing.assert_allclose(got[3:6], size, atol=1e-4, err_msg=str(where))
                if size[0] >= 1.0:
                    d = (got[6] - yaw + np.pi) % (2 * np.pi) - np.pi
                    assert abs(d) < np.radians(5), (where, np.degrees(d))
                assert sw.classes[j] == LABEL_CODES[cls], where


# ---------------------------------------------------------------------------------------------
# Conversion: classes at the right cells, ego motion, data card
# ---------------------------------------------------------------------------------------------


def _grid_cells(xy: np.ndarray, size: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.floor(size / 2 - xy[:, 1] / cell).astype(int),
        np.floor(xy[:, 0] / cell + size / 2).astype(int),
    )


@pytest.mark.parametrize("source", list(MAKERS))
def test_converted_grids_put_classes_and_the_wall_in_place(
    source: str, roots: dict[str, Path], tmp_path: Path
) -> None:
    size, cell = 96, 1 / 3
    scenes = [s.name for s in _scenes(source, roots[source])]
    out = import_driving(
        source,
        roots[source],
        tmp_path / "ds",
        split_of={n: "train" for n in scenes},
        window_lengths={"train": 16},
        fusion=FusionOptions(grid_size=size),
        workers=0,
        progress=False,
    )
    m = load_manifest(out)
    card = m.extra["data_card"]
    assert card["source"] == source and card["scenes"] == scenes and card["frame_interval"] == 0.1
    assert card["licence"] and card["ego_vehicle"]["model"] and m.semantic_available
    data = open_split(m, "train")
    assert data.shape[:2] == (2, 16)
    sx, sy = SENSOR_XY[source]
    # every frame's grid pose (the LiDAR's x, y with the ego's heading), relative to the first
    # frame's (KITTI's fixed frame starts at its first GPS fix)
    assert m.arrays == ("poses",)
    poses = open_array(m, "train", "poses")
    for k in range(2):
        world = World(k)
        step = PERIOD[source] if source != "nuscenes" else 0.1
        truth = np.array([se2_compose(world.ego(f * step), [sx, sy, 0.0]) for f in range(16)])
        np.testing.assert_allclose(
            relative_pose(poses[k, 0], poses[k]), relative_pose(truth[0], truth), atol=1e-4
        )
    for k in range(2):
        world = World(k)
        for f in (3, 12):
            t = f * (PERIOD[source] if source != "nuscenes" else 0.1)
            ego = world.ego(t)
            grid_pose = se3(*ego[:2], 0.0, ego[2]) @ se3(sx, sy, 0.0, 0.0)
            frame = data[k, f]
            boxes = {b["kind"]: b for b in world.boxes(t)}
            for b in boxes.values():
                ch = CHANNEL_INDEX[b["class"]]
                c = to_frame(grid_pose, b["centre"][None])[0]
                r, col = _grid_cells(c[None, :2], size, cell)
                # the box's returns carry its class in the cells around its centre (a parked
                # bicycle: static)
                win = frame[ch, max(0, r[0] - 8) : r[0] + 9, max(0, col[0] - 8) : col[0] + 9]
                assert (win > STORAGE_SCALE // 2).sum() >= 2, (source, k, f, b["kind"])
            # no road-user class far from its boxes (or the ego footprint): the parked bicycle's
            # cells (over 10 m from the cyclist) are not cyclist; fused cells trail a moving box
            for kind, reach in (("pedestrian", 2.5), ("cyclist", 4.0)):
                rows, cols = np.nonzero(frame[CHANNEL_INDEX[kind]] > STORAGE_SCALE // 2)
                centres = np.stack(
                    [(cols + 0.5 - size / 2) * cell, (size / 2 - rows - 0.5) * cell], -1
                )
                at = to_frame(grid_pose, boxes[kind]["centre"][None])[0]
                assert len(rows) and np.hypot(*(centres - at[:2]).T).max() < reach, (source, kind)
            # the wall (static, fixed in the world) sits where the ego motion puts it
            rows, cols = np.nonzero(frame[CHANNEL_INDEX["static"]] > STORAGE_SCALE // 2)
            centres = np.stack(
                [
                    (cols + 0.5 - size / 2) * cell,
                    (size / 2 - rows - 0.5) * cell,
                    np.zeros(len(rows)),
                ],
                -1,
            )
            start = se3(*world.start[:2], 0.0, world.start[2])
            local = to_frame(start, transform_points(grid_pose, centres))
            for kind, reach in (("parked", 1.5), ("cyclist", 4.0)):  # static returns of bicycles
                at = to_frame(start, boxes[kind]["centre"][None])[0]
                local = local[np.hypot(*(local[:, :2] - at[:2]).T) > reach]
            assert len(local) >= 20
            assert np.mean(np.abs(local[:, 1] - WALL_Y) < 1.0) > 0.9, (source, k, f)


def test_ground_and_canopy_returns_are_removed(roots: dict[str, Path], tmp_path: Path) -> None:
    """With the filter off, ground and canopy returns become occupied static cells."""
    kw = dict(
        split_of={"scene-0001": "train", "scene-0002": "val"},
        window_lengths={"train": 16, "val": 16},
        fusion=FusionOptions(grid_size=96),
        workers=0,
        progress=False,
    )
    on = open_split(
        load_manifest(import_driving("nuscenes", roots["nuscenes"], tmp_path / "on", **kw)), "train"
    )
    off = open_split(
        load_manifest(
            import_driving(
                "nuscenes",
                roots["nuscenes"],
                tmp_path / "off",
                **{**kw, "fusion": FusionOptions(grid_size=96, z_limits=(-9.0, 9.0))},
            )
        ),
        "train",
    )
    s = CHANNEL_INDEX["static"]
    assert (off[:, :, s] > 127).sum() > 2 * (on[:, :, s] > 127).sum()


def test_without_annotations_semantics_are_absent(tmp_path: Path) -> None:
    root = make_av2(tmp_path / "lidar", logs=1, sweeps=6, annotations=False)
    out = import_driving(
        "av2",
        root / "train",
        tmp_path / "o",
        fractions={"train": 1.0},
        window_lengths={"train": 6},
        fusion=FusionOptions(grid_size=32),
        workers=0,
        progress=False,
    )
    m = load_manifest(out)
    assert not m.semantic_available and m.extra["data_card"]["semantic_available"] is False
    data = open_split(m, "train")
    assert data[:, :, 1:].max() == 0 and data[:, :, 0].max() == STORAGE_SCALE


def test_resumes_where_it_stopped(
    roots: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ogm_lightning.data.sources.nuscenes import NuScenesScene

    kw = dict(
        split_of={"scene-0001": "train", "scene-0002": "val"},
        window_lengths={"train": 8, "val": 8},
        fusion=FusionOptions(grid_size=32),
        workers=0,
        progress=False,
    )
    fresh = import_driving("nuscenes", roots["nuscenes"], tmp_path / "fresh", **kw)
    original = NuScenesScene.sweeps
    calls: list[str] = []

    def failing(self, indices):
        calls.append(self.name)
        if self.name == "scene-0002":
            raise KeyboardInterrupt  # killed while converting the second scene
        return original(self, indices)

    monkeypatch.setattr(NuScenesScene, "sweeps", failing)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        import_driving("nuscenes", roots["nuscenes"], out, **kw)
    assert not out.exists()  # never a half-written data set
    assert (tmp_path / ".ds.parts").is_dir()
    calls.clear()
    monkeypatch.setattr(
        NuScenesScene, "sweeps", lambda self, idx: (calls.append(self.name), original(self, idx))[1]
    )
    import_driving("nuscenes", roots["nuscenes"], out, **kw)
    assert calls == ["scene-0002"]  # the first scene was not converted again
    assert not (tmp_path / ".ds.parts").exists()
    for split in ("train", "val"):
        np.testing.assert_array_equal(
            open_split(load_manifest(out), split), open_split(load_manifest(fresh), split)
        )


def test_worker_processes_give_the_same_data(roots: dict[str, Path], tmp_path: Path) -> None:
    kw = dict(
        split_of={"scene-0001": "train", "scene-0002": "val"},
        window_lengths={"train": 8, "val": 8},
        fusion=FusionOptions(grid_size=32),
        progress=False,
    )
    a = import_driving("nuscenes", roots["nuscenes"], tmp_path / "a", workers=0, **kw)
    b = import_driving("nuscenes", roots["nuscenes"], tmp_path / "b", workers=2, **kw)
    np.testing.assert_array_equal(
        open_split(load_manifest(a), "train"), open_split(load_manifest(b), "train")
    )


# ---------------------------------------------------------------------------------------------
# Bad input through the CLI: one message naming the file, exit 2
# ---------------------------------------------------------------------------------------------


def _cli(argv: list[str], capsys: pytest.CaptureFixture) -> tuple[int, str]:
    from ogm_lightning.cli import main

    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def _bad_nuscenes(tmp: Path, change: str) -> Path:
    # scene 3 heads 63 deg from the world's x: a yaw read in the wrong order tilts it that far
    root = make_nuscenes(
        tmp / change,
        scenes=3 if change == "quaternion" else 1,
        duration=0.5,
        quaternion_order="xyzw" if change == "quaternion" else "wxyz",
    )
    if change == "table":
        (root / "v1.0-mini" / "ego_pose.json").unlink()
    elif change == "corrupt":
        next((root / "sweeps" / "LIDAR_TOP").iterdir()).write_bytes(b"\x00" * 7)
    elif change == "order":
        t = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
        lidar = [r for r in t if r["calibrated_sensor_token"] == "cs_lidar"]
        lidar[3]["timestamp"], lidar[4]["timestamp"] = lidar[4]["timestamp"], lidar[3]["timestamp"]
        (root / "v1.0-mini" / "sample_data.json").write_text(json.dumps(t))
    elif change == "empty":
        t = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
        (root / "v1.0-mini" / "sample_data.json").write_text(
            json.dumps([r for r in t if r["calibrated_sensor_token"] != "cs_lidar"])
        )
    return root


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("table", r"ego_pose\.json: missing nuScenes table"),
        ("corrupt", r"\.pcd\.bin: 7 bytes is not a \.pcd\.bin"),
        ("order", r"timestamps out of order"),
        ("empty", r"empty scene"),
        ("quaternion", r"quaternion order"),
    ],
)
def test_bad_nuscenes_input_gives_one_message(
    change: str, message: str, tmp_path: Path, capsys
) -> None:
    root = _bad_nuscenes(tmp_path, change)
    pick = ["--scenes", "[scene-0003]"] if change == "quaternion" else []
    rc, err = _cli(
        [
            "prepare",
            "nuscenes",
            str(root),
            str(tmp_path / "o"),
            *pick,
            "--progress",
            "false",
            "--workers",
            "0",
            "--fractions",
            "{train: 1}",
            "--fusion.grid_size",
            "16",
            "--window_lengths.train",
            "2",
        ],
        capsys,
    )
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "o").exists()


def test_bad_input_of_the_other_sources(tmp_path: Path, capsys) -> None:
    base = [
        "--progress",
        "false",
        "--workers",
        "0",
        "--fractions",
        "{train: 1}",
        "--fusion.grid_size",
        "16",
        "--window_lengths.train",
        "2",
    ]
    # av2: an empty log; poses in millimetres
    root = make_av2(tmp_path / "av2", logs=1, sweeps=3)
    log = next((root / "train").iterdir())
    for f in (log / "sensors" / "lidar").iterdir():
        f.unlink()
    rc, err = _cli(["prepare", "av2", str(root), str(tmp_path / "o1"), *base], capsys)
    assert rc == 2 and "empty log" in err and str(log) in err
    root = make_av2(tmp_path / "mm", logs=1, sweeps=3, translation_scale=1000.0)
    rc, err = _cli(["prepare", "av2", str(root), str(tmp_path / "o2"), *base], capsys)
    assert rc == 2 and "m/s" in err and "metres" in err
    # waymo: a left-handed extrinsic; a missing component
    root = make_waymo(tmp_path / "wl", segments=1, frames=3, left_handed=True)
    rc, err = _cli(["prepare", "waymo", str(root), str(tmp_path / "o3"), *base], capsys)
    assert rc == 2 and "left-handed" in err and "lidar_calibration" in err
    root = make_waymo(tmp_path / "wm", segments=1, frames=3)
    (
        root
        / "training"
        / "vehicle_pose"
        / next((root / "training" / "vehicle_pose").iterdir()).name
    ).unlink()
    rc, err = _cli(["prepare", "waymo", str(root), str(tmp_path / "o4"), *base], capsys)
    assert rc == 2 and "vehicle_pose" in err and "missing component file" in err
    # kitti: truncated .bin; timestamps out of order
    root = make_kitti(tmp_path / "k", drives=1, sweeps=4)
    drive = next((root / "2011_09_26").glob("*_sync"))
    (drive / "velodyne_points" / "data" / "0000000002.bin").write_bytes(b"\x00" * 10)
    rc, err = _cli(["prepare", "kitti", str(root), str(tmp_path / "o5"), *base], capsys)
    assert rc == 2 and "0000000002.bin" in err and "corrupt" in err
    root = make_kitti(tmp_path / "k2", drives=1, sweeps=4)
    ts = next((root / "2011_09_26").glob("*_sync")) / "velodyne_points" / "timestamps.txt"
    lines = ts.read_text().splitlines()
    lines[1], lines[2] = lines[2], lines[1]
    ts.write_text("\n".join(lines) + "\n")
    rc, err = _cli(["prepare", "kitti", str(root), str(tmp_path / "o6"), *base], capsys)
    assert rc == 2 and "timestamps out of order" in err and "timestamps.txt" in err


# ---------------------------------------------------------------------------------------------
# The CLI end to end: convert -> data check -> fit
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "source",
    [
        pytest.param("nuscenes", marks=pytest.mark.slow),
        pytest.param("av2", marks=pytest.mark.slow),
        pytest.param("waymo", marks=pytest.mark.slow),
        pytest.param("kitti", marks=pytest.mark.slow),
    ],
)
def test_cli_convert_check_and_train(source: str, tmp_path: Path, capsys) -> None:
    from helpers import run_cli

    # 3 scenes of 4 s: train, val (4 windows of 10 frames, the sequences the callbacks show) and
    # test_long (2 windows of 20 frames)
    size = {
        "nuscenes": {"scenes": 3, "duration": 4.0},
        "av2": {"logs": 3, "sweeps": 41},
        "waymo": {"segments": 3, "frames": 41},
        "kitti": {"drives": 3, "sweeps": 41},
    }[source]
    root = MAKERS[source](tmp_path / "raw", **size)
    from ogm_lightning.cli import main

    out = tmp_path / "ds"
    assert (
        main(
            [
                "prepare",
                source,
                str(root),
                str(out),
                "--fusion.grid_size",
                "32",
                "--window_lengths",
                "{train: 10, val: 10, test: 10, test_long: 20}",
                "--fractions",
                "{train: 1, val: 1, test_long: 1}",
                "--workers",
                "0",
                "--progress",
                "false",
            ]
        )
        == 0
    )
    assert "wrote" in capsys.readouterr().out
    assert main(["data", "check", str(out)]) == 0 and "OK" in capsys.readouterr().out
    assert main(["data", "stats", str(out)]) == 0
    stats = capsys.readouterr().out
    assert "vehicle" in stats and "pedestrian" in stats
    tiny = [a for a in TINY_MODEL if "patch_size" not in a] + ["--model.backbone.patch_size=4"]
    run_cli(
        "fit",
        f"--data.root={out}",
        *tiny,
        "--trainer.fast_dev_run=true",
        f"--run_dir={tmp_path / 'r'}",
        cwd=tmp_path,
    )


def test_cli_convert_and_check(roots: dict[str, Path], tmp_path: Path, capsys) -> None:
    """The CLI in-process (the default run; training through the CLI is the slow test above)."""
    from ogm_lightning.cli import main

    for source in MAKERS:
        out = tmp_path / source
        argv = [
            "prepare",
            source,
            str(roots[source]),
            str(out),
            "--fusion.grid_size",
            "32",
            "--window_lengths.train",
            "4",
            "--fractions",
            "{train: 1}",
            "--workers",
            "0",
            "--progress",
            "false",
        ]
        assert main(argv) == 0, capsys.readouterr().err
        assert main(["data", "check", str(out)]) == 0
        assert "OK" in capsys.readouterr().out
        assert load_manifest(out).extra["data_card"]["source"] == source


def test_points_z_filter(tmp_path: Path) -> None:
    from ogm_lightning.data.sources import read_point_cloud_recording

    pts = np.array([[5.0, 0.0, -1.8], [5.0, 1.0, 0.0], [5.0, 2.0, 2.5], [6.0, 0.0, -1.0]])
    np.savez(tmp_path / "r.npz", points=pts, frame_index=np.zeros(4, int), poses=np.zeros((1, 3)))
    _, frames, _ = read_point_cloud_recording(tmp_path / "r.npz")
    np.testing.assert_array_equal(frames[0], [[5.0, 1.0], [6.0, 0.0]])  # ground and overhang gone
    _, frames, _ = read_point_cloud_recording(tmp_path / "r.npz", z_limits=None)
    assert len(frames[0]) == 4


def test_nuscenes_boxes_match_the_devkit(roots: dict[str, Path]) -> None:
    """Where the official devkit is installed: its interpolated sweep boxes (``get_boxes``) equal
    ours, in the global frame."""
    pytest.importorskip("nuscenes")
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version="v1.0-mini", dataroot=str(roots["nuscenes"]), verbose=False)
    (scene,) = [s for s in _scenes("nuscenes", roots["nuscenes"]) if s.name == "scene-0001"]
    records = [
        r
        for r in nusc.sample_data
        if r["calibrated_sensor_token"] == "cs_lidar" and r["token"].startswith("sd0_")
    ]
    records = sorted(records, key=lambda r: r["timestamp"])[: len(scene.times())]
    for i, (rec, sw) in enumerate(zip(records, scene.sweeps(range(len(records))))):
        theirs = sorted((tuple(b.center) for b in nusc.get_boxes(rec["token"])), key=lambda c: c[0])
        ours = sorted(
            (
                tuple(transform_points(sw.ego_pose, sw.boxes[:, :3])[j])
                for j in range(len(sw.boxes))
            ),
            key=lambda c: c[0],
        )
        np.testing.assert_allclose(
            np.array(ours), np.array(theirs), atol=1e-6, err_msg=f"sweep {i}"
        )


# ---------------------------------------------------------------------------------------------
# Waymo per-pixel poses, KITTI dropped frames, malformed records
# ---------------------------------------------------------------------------------------------


def test_waymo_rolling_shutter_correction(tmp_path: Path) -> None:
    """At 15 m/s, with each column captured at its own time in the spin: with the per-pixel poses
    the returns land on the world's points (pixel quantisation only); without them they are off
    by up to speed x half a spin (0.75 m)."""
    import shutil

    from scipy.spatial import cKDTree

    root = make_waymo(tmp_path / "w", segments=1, frames=6, rolling_shutter=True, speed=15.0)
    world = World(0, speed=15.0)

    def errors() -> tuple[list[np.ndarray], list[np.ndarray]]:
        (scene,) = _scenes("waymo", root)
        d, pts = [], []
        for i, sw in zip((0, 5), scene.sweeps([0, 5])):
            truth = np.concatenate(list(world.points(i * 0.1, i).values()))
            d.append(cKDTree(truth).query(transform_points(sw.ego_pose, sw.points))[0])
            pts.append(sw.points)
        return d, pts

    with_pose, a = errors()
    shutil.rmtree(root / "training" / "lidar_pose")
    without, b = errors()
    for dw, dn, pa, pb in zip(with_pose, without, a, b):
        assert np.percentile(dw, 95) < 0.07 and np.median(dw) < 0.03
        assert np.percentile(dn, 95) > 0.4
        shift = np.linalg.norm(pa - pb, axis=1)
        assert 0.6 < shift.max() <= 15.0 * 0.05 + 0.01


def test_kitti_dropped_frames_cut_the_recording(tmp_path: Path) -> None:
    """Frames 5-8 lack their Velodyne files and timestamp lines (as drive 0009's 177-180): the
    drive converts, poses and tracklets are taken by frame number, and the gap cuts it in two."""
    root = make_kitti(tmp_path / "k", drives=1, sweeps=16, dropped=(5, 6, 7, 8))
    (scene,) = _scenes("kitti", root)
    times = scene.times()
    assert len(times) == 12
    world = World(0)
    frames = [0, 1, 2, 3, 4, 9, 10, 11, 12, 13, 14, 15]
    first = next(scene.sweeps([0])).ego_pose
    for j, sw in zip(range(12), scene.sweeps(range(12))):
        t = frames[j] * 0.1037
        ex, ey, eyaw = world.ego(t)
        assert abs(times[j] - times[0] - t) < 1e-5
        want = se3(ex, ey, 1.73, eyaw)
        got = sw.ego_pose.copy()
        got[:3, 3] += se3(*world.ego(0.0)[:2], 1.73, 0.0)[:3, 3] - first[:3, 3]
        np.testing.assert_allclose(got, want, atol=1e-4)  # OXTS lat / lon: 12 digits
        car = to_frame(want, world.boxes(t)[0]["centre"][None])[0]
        assert np.linalg.norm(sw.boxes[:, :3] - car, axis=1).min() < 1e-3
    segs = frame_segments(times, 0.1, where=scene.where)
    assert [len(s) for s in segs] == [5, 7]


def test_malformed_records_give_one_message(tmp_path: Path, capsys) -> None:
    base = [
        "--progress",
        "false",
        "--workers",
        "0",
        "--fractions",
        "{train: 1}",
        "--fusion.grid_size",
        "16",
        "--window_lengths.train",
        "2",
    ]
    for field, value, message in (
        ("size", [1.8, 4.2], r"'size' \(width, length, height\): expected 3 finite numbers"),
        ("translation", [100.0, 50.0], r"'translation' \(metres\): expected 3 finite numbers"),
        ("size", [1.8, -4.2, 1.5], r"'size' should be positive"),
    ):
        root = make_nuscenes(tmp_path / f"n-{field}-{len(value)}", scenes=1, duration=0.5)
        table = root / "v1.0-mini" / "sample_annotation.json"
        rows = json.loads(table.read_text())
        rows[1][field] = value
        table.write_text(json.dumps(rows))
        rc, err = _cli(
            ["prepare", "nuscenes", str(root), str(tmp_path / "o"), *base], capsys
        )
        assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        import re

        assert re.search(message, err) and "sample_annotation.json" in err, err
    # a Waymo file with an intact footer and a corrupt data page
    root = make_waymo(tmp_path / "wc", segments=1, frames=3)
    lidar = next((root / "training" / "lidar").iterdir())
    raw = bytearray(lidar.read_bytes())
    raw[200:4200] = bytes(4000)
    lidar.write_bytes(bytes(raw))
    rc, err = _cli(["prepare", "waymo", str(root), str(tmp_path / "ow"), *base], capsys)
    assert rc == 2 and "Traceback" not in err and "corrupt Parquet data" in err, err
    assert lidar.name in err


# ---------------------------------------------------------------------------------------------
# Real data, opt-in: the Argoverse 2 log shipped in the av2-api tests
# ---------------------------------------------------------------------------------------------

_AV2_LOG = "tests/unit/test_data/sensor/val/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


@pytest.fixture(scope="module")
def av2_api_log() -> Path:
    """The real val log of a local av2-api checkout (``OGM_AV2_API_DIR``; skipped without it). Its
    data (CC BY-NC-SA 4.0) are read from there, never copied into this repository."""
    import os

    base = os.environ.get("OGM_AV2_API_DIR")
    if not base:
        pytest.skip("set OGM_AV2_API_DIR to a checkout of argoverse/av2-api to run")
    log = Path(base) / _AV2_LOG
    if not log.is_dir():
        pytest.skip(f"{log}: not in this av2-api checkout")
    return log


def test_real_av2_boxes_hold_the_published_point_counts(av2_api_log: Path) -> None:
    from pyarrow import feather

    (scene,) = _scenes("av2", av2_api_log.parent)
    ann = feather.read_table(av2_api_log / "annotations.feather")
    ts = ann.column("timestamp_ns").to_numpy()
    published = ann.column("num_interior_pts").to_numpy()
    stamps = np.rint(scene.times() * 1e9).astype(np.int64)
    checked = 0
    for t, sw in zip(stamps, scene.sweeps(range(len(stamps)))):
        rows = np.flatnonzero(np.abs(ts - t) < 1000)
        assert len(sw.boxes) == len(rows) > 0
        for b, n in zip(sw.boxes, published[rows]):
            d = sw.points - b[:3]
            c, s = np.cos(b[6]), np.sin(b[6])
            local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], -1)
            inside = (np.abs(local) <= b[3:6] / 2).all(axis=1)
            assert int(inside.sum()) == int(n), (int(t), b.tolist())
            checked += 1
    assert checked == 162


def test_real_av2_labelled_cells_sit_in_their_boxes(av2_api_log: Path, tmp_path: Path) -> None:
    """The first frame (no history): every road-user cell lies in a box of its class (within a
    cell's diagonal); the log's bicycles are all parked (no BICYCLIST), so no cell is cyclist."""
    size, cell = 128, 1 / 3
    out = import_driving(
        "av2",
        av2_api_log.parent,
        tmp_path / "ds",
        fractions={"train": 1.0},
        window_lengths={"train": 2},
        workers=0,
        progress=False,
    )
    data = open_split(load_manifest(out), "train")
    (scene,) = _scenes("av2", av2_api_log.parent)
    sw = next(scene.sweeps([0]))
    frame = data[0, 0]
    assert (data[0, :, CHANNEL_INDEX["cyclist"]] > STORAGE_SCALE // 2).sum() == 0
    for name, code in (("vehicle", VEHICLE), ("pedestrian", PEDESTRIAN)):
        rows, cols = np.nonzero(frame[CHANNEL_INDEX[name]] > STORAGE_SCALE // 2)
        xy = np.stack([(cols + 0.5 - size / 2) * cell, (size / 2 - rows - 0.5) * cell], -1)
        xy = xy + sw.sensor[:2]
        footprint = (np.abs(xy[:, 0] - sw.sensor[0]) < 2.5) & (
            np.abs(xy[:, 1] - sw.sensor[1]) < 1.0
        )
        xy = xy[~footprint]  # the ego, painted as a vehicle
        assert len(xy) > 0
        boxes = sw.boxes[sw.classes == code]
        ok = np.zeros(len(xy), bool)
        for b in boxes:
            d = xy - b[:2]
            c, s = np.cos(b[6]), np.sin(b[6])
            lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
            ok |= (np.abs(lx) <= b[3] / 2 + cell) & (np.abs(ly) <= b[4] / 2 + cell)
        assert ok.all(), (name, xy[~ok][:5].tolist())


def test_av2_rider_overlap() -> None:
    """A device is ridden when a rider cuboid overlaps it at the same timestamp (rotated
    rectangles, heights), not when the rider is elsewhere or at another time."""
    from ogm_lightning.data.sources.av2 import ridden

    bike = [0.0, 0.0, 0.5, 1.8, 0.6, 1.0, 0.0]
    boxes = np.array(
        [
            bike,
            [0.2, 0.1, 0.9, 0.8, 0.6, 1.7, 0.3],  # 0: the rider on the bike
            bike,
            [0.0, 1.2, 0.9, 0.8, 0.6, 1.7, 0.0],  # 2: a rider beside it, 0.6 m apart
            bike,
            [1.1, 0.75, 0.9, 0.8, 0.2, 1.7, np.pi / 4],  # 4: corners near, no overlap
            bike,
            [0.0, 0.0, 0.9, 0.8, 0.6, 1.7, 0.0],  # 6: the rider, one frame later
            [3.0, 0.0, 0.5, 1.8, 0.6, 1.0, np.pi / 2],
            [3.0, 0.8, 0.9, 0.4, 0.4, 1.7, 0.0],  # 8: turned bike, rider over its end
        ]
    )
    cats = np.array(["BICYCLE", "BICYCLIST"] * 5)
    ts = np.array([0, 0, 1, 1, 2, 2, 3, 4, 5, 5])
    got = ridden(boxes, cats, ts, {"BICYCLE": ["BICYCLIST"]})
    assert got.tolist() == [True, False, False, False, False, False, False, False, True, False]
