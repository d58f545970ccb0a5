"""The true flow and instance grids of the driving readers (``prepare nuscenes|av2|waymo|kitti
--flow true``), against the fixture world's own motion computed by hand: a car moving 1 m per
frame has 3 cells of flow on 1/3 m cells, a parked box moves with the static world, a pedestrian
that appears has no motion of its own, the observed / occluded codes, the CLI, bad inputs."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fixtures"))

from driving_world import World  # noqa: E402
from make_av2 import make_av2  # noqa: E402
from make_kitti import make_kitti  # noqa: E402
from make_nuscenes import make_nuscenes  # noqa: E402
from make_waymo import make_waymo  # noqa: E402

from ogm_lightning.data.format import (  # noqa: E402
    OBJECT_NONE,
    OBJECT_OBSERVED,
    OBJECT_OCCLUDED,
    load_manifest,
    observed_codes,
    open_array,
    open_split,
)
from ogm_lightning.data.sources import FusionOptions, import_driving  # noqa: E402
from ogm_lightning.data.sources.box_flow import BoxFlow  # noqa: E402
from ogm_lightning.data.sources.driving import Sweep  # noqa: E402
from ogm_lightning.data.validate import validate_dataset  # noqa: E402
from ogm_lightning.errors import DataError  # noqa: E402

MAKERS = {"nuscenes": make_nuscenes, "av2": make_av2, "waymo": make_waymo, "kitti": make_kitti}
# one recording of at least WINDOW frames per source
SIZE = {
    "nuscenes": {"scenes": 1, "duration": 1.0},
    "av2": {"logs": 1, "sweeps": 9},
    "waymo": {"segments": 1, "frames": 9},
    "kitti": {"drives": 1, "sweeps": 9},
}
FRAME_DT = {"nuscenes": 0.1, "av2": 0.1, "waymo": 0.1, "kitti": 0.1037}  # s between frames
SENSOR_XY = {"nuscenes": (0.94, 0.0), "av2": (1.35, 0.0), "waymo": (1.43, 0.0), "kitti": (0.0, 0.0)}
GRID, CELL, WINDOW = 128, 1 / 3, 8
APPEARS = 0.5  # s: the pedestrian's first box, frame 5 of every source
MARGIN = 0.02  # m: cells whose centre is this close to a box edge are not tested
TOL = 0.02  # cells (float16 storage, OXTS digits)


def _convert(source: str, tmp: Path, **world: float) -> Path:
    root = MAKERS[source](tmp / "raw", world_fields=world, **SIZE[source])
    out = import_driving(
        source,
        root,
        tmp / "ds",
        fractions={"train": 1.0},
        window_lengths={"train": WINDOW},
        fusion=FusionOptions(grid_size=GRID, cell_size=CELL),
        flow=True,
        workers=0,
        progress=False,
    )
    validate_dataset(out)  # the strict validator of ``data check``, values included
    return out


def _centres() -> np.ndarray:
    """``(H, W, 2)`` grid-frame ``(x, y)`` of the cell centres, from the grid convention."""
    rows, cols = np.meshgrid(np.arange(GRID) + 0.5, np.arange(GRID) + 0.5, indexing="ij")
    return np.stack([(cols - GRID / 2) * CELL, (GRID / 2 - rows) * CELL], -1)


def _rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


class Truth:
    """The fixture world's grids and boxes, frame by frame, computed from its definition."""

    def __init__(self, source: str, **fields: float) -> None:
        self.world, self.source = World(0, **fields), source
        self.dt = FRAME_DT[source]

    def grid(self, j: int) -> tuple[np.ndarray, float]:
        """World position ``(2,)`` and heading of frame ``j``'s grid (the LiDAR's x, y)."""
        ex, ey, eyaw = self.world.ego(j * self.dt)
        return np.array([ex, ey]) + _rot(eyaw) @ np.array(SENSOR_XY[self.source]), float(eyaw)

    def world_points(self, j: int) -> np.ndarray:
        """``(H, W, 2)`` world positions of frame ``j``'s cell centres."""
        origin, yaw = self.grid(j)
        return _centres() @ _rot(yaw).T + origin

    def box(self, j: int, kind: str) -> dict | None:
        return next((b for b in self.world.boxes(j * self.dt) if b["kind"] == kind), None)

    def inside(self, j: int, box: dict, margin: float) -> np.ndarray:
        """``(H, W)`` bool: cell centres of frame ``j`` inside ``box``'s footprint shrunk by
        ``margin`` metres (grown, for a negative margin)."""
        local = (self.world_points(j) - box["centre"][:2]) @ _rot(box["yaw"])
        half = box["size"][:2] / 2 - margin
        return (np.abs(local[..., 0]) <= half[0]) & (np.abs(local[..., 1]) <= half[1])

    def flow(self, j: int, moved: np.ndarray) -> np.ndarray:
        """``(2, H, W)`` backward flow of frame ``j`` for content that moved by ``moved`` ``(2,)``
        world metres since frame ``j - 1``: where each cell centre lay in the grid of ``j - 1``."""
        origin, yaw = self.grid(j - 1)
        before = (self.world_points(j) - moved - origin) @ _rot(yaw)  # grid frame of j - 1
        # (x, y) -> (col, row): col = x / cell + W / 2, row = H / 2 - y / cell
        now = _centres()
        return np.stack(
            [(now[..., 0] - before[..., 0]) / CELL, -(now[..., 1] - before[..., 1]) / CELL]
        )

    def motion(self, j: int, kind: str) -> np.ndarray:
        """World displacement ``(2,)`` of ``kind``'s box from frame ``j - 1`` to ``j``."""
        return self.box(j, kind)["centre"][:2] - self.box(j - 1, kind)["centre"][:2]


def _arrays(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = load_manifest(out)
    assert m.arrays == ("poses", "flow", "instances")
    assert m.generator["params"]["flow"] is True
    flow = np.asarray(open_array(m, "train", "flow")[0], dtype=np.float64)
    instances = np.asarray(open_array(m, "train", "instances")[0])
    occupancy = np.asarray(open_split(m, "train")[0, :, 0])
    return flow, instances, occupancy


@pytest.mark.parametrize("ego", ["parked", "driving"])
@pytest.mark.parametrize("source", list(MAKERS))
def test_a_car_moving_1_m_per_frame_has_3_cells_of_flow(
    source: str, ego: str, tmp_path: Path
) -> None:
    """The car moves 1 m per frame along the ego's start heading. With the ego parked, its cells
    have the flow (3, 0) cells and every other cell none; with the ego driving on its arc, every
    cell has the hand-computed flow (the car's cells 3 cells off the static world's). Frame 0
    opens the recording: no flow."""
    fields = {"vehicle_speed": 1.0 / FRAME_DT[source], "pedestrian_from": APPEARS}
    if ego == "parked":
        fields.update(speed=0.0, yaw_rate=0.0)
    flow, instances, _ = _arrays(_convert(source, tmp_path, **fields))
    truth = Truth(source, **fields)
    assert np.abs(flow[0]).max() == 0.0
    car_id = None
    for j in range(1, WINDOW):
        car = truth.inside(j, truth.box(j, "vehicle"), MARGIN)
        assert car.sum() >= 40, (j, car.sum())  # the 4.2 x 1.8 m box is on the grid
        off = np.ones_like(car)
        for b in truth.world.boxes(j * truth.dt):
            off &= ~truth.inside(j, b, -MARGIN)
        moved = truth.motion(j, "vehicle")
        np.testing.assert_allclose(np.linalg.norm(moved), 1.0, atol=1e-9)
        want_car, want_static = truth.flow(j, moved), truth.flow(j, np.zeros(2))
        np.testing.assert_allclose(flow[j][:, car], want_car[:, car], atol=TOL, err_msg=f"{j}")
        np.testing.assert_allclose(flow[j][:, off], want_static[:, off], atol=TOL)
        own = np.linalg.norm(flow[j][:, car] - want_static[:, car], axis=0)
        np.testing.assert_allclose(own, 3.0, atol=TOL)  # 1 m on 1/3 m cells
        if ego == "parked":
            np.testing.assert_allclose(flow[j][0, car], 3.0, atol=TOL)
            np.testing.assert_allclose(flow[j][1, car], 0.0, atol=TOL)
            assert np.abs(flow[j][:, off]).max() <= TOL
        ids = np.unique(instances[j][car])
        assert len(ids) == 1 and ids[0] > 0 and car_id in (None, ids[0]), (j, ids)
        car_id = ids[0]
        assert (instances[j][off] == 0).all()


@pytest.mark.parametrize("source", list(MAKERS))
def test_static_boxes_and_a_new_track_move_with_the_world(source: str, tmp_path: Path) -> None:
    """The ego drives; the car is parked (speed 0), so its cells have the static world's flow;
    the pedestrian appears at frame 5: there its cells have no motion of their own (the static
    world's flow, as a world's objects have in the first frame), from frame 6 its own walk.
    Observed / occluded: the car is seen in every context, the pedestrian is occluded for a
    context ending before it appears and observed for one ending after."""
    fields = {"vehicle_speed": 0.0, "pedestrian_from": APPEARS}
    flow, instances, occupancy = _arrays(_convert(source, tmp_path, **fields))
    truth = Truth(source, **fields)
    first = next(j for j in range(WINDOW) if truth.box(j, "pedestrian") is not None)
    assert first == 5
    car_id = int(np.unique(instances[1][truth.inside(1, truth.box(1, "vehicle"), MARGIN)])[0])
    ped_id = None
    for j in range(1, WINDOW):
        car = truth.inside(j, truth.box(j, "vehicle"), MARGIN)
        still = truth.flow(j, np.zeros(2))
        np.testing.assert_allclose(flow[j][:, car], still[:, car], atol=TOL, err_msg=f"{j}")
        ped = truth.box(j, "pedestrian")
        assert (ped is None) == (j < first)
        if ped is None:
            assert set(np.unique(instances[j]).tolist()) <= {0, *np.unique(instances[1])}
            continue
        cells = truth.inside(j, ped, MARGIN)
        assert cells.sum() >= 1
        ids = np.unique(instances[j][cells])
        assert len(ids) == 1 and ids[0] not in (0, car_id) and ped_id in (None, ids[0])
        ped_id = int(ids[0])
        assert ped_id not in instances[first - 1]
        moved = np.zeros(2) if j == first else truth.motion(j, "pedestrian")
        if j > first:
            np.testing.assert_allclose(np.linalg.norm(moved), truth.dt, atol=1e-9)  # 1 m/s
        want = truth.flow(j, moved)
        np.testing.assert_allclose(flow[j][:, cells], want[:, cells], atol=TOL, err_msg=f"{j}")
    assert ped_id is not None
    before = observed_codes(instances, occupancy, context=first)  # ends at frame first - 1
    after = observed_codes(instances, occupancy, context=first + 2)
    for codes in (before, after):
        assert (codes[instances == car_id] == OBJECT_OBSERVED).all()
        assert (codes[instances == 0] == OBJECT_NONE).all()
    assert (before[instances == ped_id] == OBJECT_OCCLUDED).all()
    assert (after[instances == ped_id] == OBJECT_OBSERVED).all()


def test_a_gap_opens_a_recording_without_flow(tmp_path: Path) -> None:
    """KITTI frame 4 dropped: the drive is two recordings; the first frame of each has no flow
    (no previous frame), the next ones the ego's and the car's motion."""
    root = make_kitti(tmp_path / "k", drives=1, sweeps=9, dropped=(4,))
    out = import_driving(
        "kitti",
        root,
        tmp_path / "ds",
        fractions={"train": 1.0},
        window_lengths={"train": 4},
        fusion=FusionOptions(grid_size=32),
        flow=True,
        workers=0,
        progress=False,
    )
    m = load_manifest(out)
    flow = np.asarray(open_array(m, "train", "flow"), dtype=np.float64)
    assert flow.shape == (2, 4, 2, 32, 32)  # frames 0-3, then 5-8
    for w in range(2):
        assert np.abs(flow[w, 0]).max() == 0.0
        assert np.abs(flow[w, 1:]).max(axis=(1, 2, 3)).min() > 0.5


def _sweep(boxes: list[list[float]], tracks: list[str] | None, pose=(0.0, 0.0, 0.0)) -> Sweep:
    x, y, yaw = pose
    m = np.eye(4)
    m[:2, :2] = _rot(yaw)
    m[:2, 3] = x, y
    return Sweep(
        np.zeros((0, 3)),
        np.zeros(3),
        m,
        np.array(boxes, dtype=np.float64).reshape(-1, 7),
        np.zeros(len(boxes), np.int8),
        "sweep.bin",
        tracks=None if tracks is None else np.array(tracks),
    )


def _se2(x: float, y: float, yaw: float) -> np.ndarray:
    m = np.eye(3)
    m[:2, :2] = _rot(yaw)
    m[:2, 2] = x, y
    return m


def test_box_flow_matches_a_brute_force_with_rotation() -> None:
    """A box that turns and moves while the ego turns and moves, against a loop over the cells
    with homogeneous matrices: each cell centre inside the box at ``t`` is carried into the box
    at ``t - 1`` and into the grid of ``t - 1``."""
    n, cell = 24, 0.5
    ego0, ego1 = (3.0, -2.0, 0.4), (3.8, -1.5, 0.55)
    box0 = [2.5, 0.5, 0.8, 4.0, 2.0, 1.5, -0.3]  # ego frame of t - 1
    box1 = [2.0, 1.0, 0.8, 4.0, 2.0, 1.5, 0.1]  # ego frame of t
    bf = BoxFlow(n, cell, where="scene")
    bf(_sweep([box0], ["car"], ego0), np.array(ego0))
    flow, instances = bf(_sweep([box1], ["car"], ego1), np.array(ego1))
    world_grid0, world_grid1 = _se2(*ego0), _se2(*ego1)
    world_box0 = world_grid0 @ _se2(box0[0], box0[1], box0[6])
    world_box1 = world_grid1 @ _se2(box1[0], box1[1], box1[6])
    carry = np.linalg.inv(world_grid0) @ world_box0 @ np.linalg.inv(world_box1) @ world_grid1
    hits = 0
    for r in range(n):
        for c in range(n):
            p = np.array([(c + 0.5 - n / 2) * cell, (n / 2 - r - 0.5) * cell, 1.0])
            local = np.linalg.inv(_se2(box1[0], box1[1], box1[6])) @ p
            inside = abs(local[0]) <= 2.0 and abs(local[1]) <= 1.0
            q = carry @ p if inside else np.linalg.inv(world_grid0) @ world_grid1 @ p
            want = [(p[0] - q[0]) / cell, -(p[1] - q[1]) / cell]
            np.testing.assert_allclose(flow[:, r, c], want, atol=1e-4)
            assert instances[r, c] == (1 if inside else 0)
            hits += inside
    assert hits >= 20


def test_box_flow_ids_and_bad_tracks() -> None:
    """Ids follow the tracks (first sight, kept across recordings of a scene); boxes without
    track ids or with a track twice in a sweep are refused, naming the sweep."""
    bf = BoxFlow(16, 0.5, where="scene")
    a, b = [1.0, 0.0, 0.5, 2.0, 1.0, 1.0, 0.0], [-2.0, 2.0, 0.5, 1.0, 1.0, 1.0, 0.0]
    _, inst = bf(_sweep([a], ["x"]), np.zeros(3))
    assert set(np.unique(inst).tolist()) == {0, 1}
    bf.start_recording()
    flow, inst = bf(_sweep([b, a], ["y", "x"]), np.zeros(3))
    assert set(np.unique(inst).tolist()) == {0, 1, 2} and np.abs(flow).max() == 0.0
    assert bf.ids == {"x": 1, "y": 2}
    with pytest.raises(DataError, match=r"sweep\.bin: the boxes carry no track ids"):
        bf(_sweep([a], None), np.zeros(3))
    with pytest.raises(DataError, match=r"sweep\.bin: track ids \['x'\] appear twice"):
        bf(_sweep([a, b], ["x", "x"]), np.zeros(3))


def test_flow_needs_tracked_boxes(tmp_path: Path) -> None:
    root = make_av2(tmp_path / "lidar", logs=1, sweeps=4, annotations=False)
    with pytest.raises(DataError, match=r"no box annotations, so no true flow"):
        import_driving(
            "av2",
            root / "train",
            tmp_path / "o",
            fractions={"train": 1.0},
            window_lengths={"train": 4},
            fusion=FusionOptions(grid_size=16),
            flow=True,
            workers=0,
            progress=False,
        )


def test_cli_prepare_with_flow_then_data_check(tmp_path: Path, capsys) -> None:
    """``prepare waymo ... --flow true`` writes the arrays, ``data check`` accepts them; without
    the flag the data set has poses only; ``prepare points --flow true`` is refused."""
    from ogm_lightning.cli import main

    root = make_waymo(tmp_path / "raw", segments=1, frames=4)
    base = [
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
    out = tmp_path / "flow"
    assert main(["prepare", "waymo", str(root), str(out), *base, "--flow", "true"]) == 0
    assert main(["data", "check", str(out)]) == 0 and "OK" in capsys.readouterr().out
    m = load_manifest(out)
    assert m.arrays == ("poses", "flow", "instances")
    assert np.abs(np.asarray(open_array(m, "train", "flow"), dtype=np.float64)).max() > 0.5
    assert np.asarray(open_array(m, "train", "instances")).max() > 0
    plain = tmp_path / "plain"
    assert main(["prepare", "waymo", str(root), str(plain), *base]) == 0
    assert load_manifest(plain).arrays == ("poses",)
    np.savez(
        tmp_path / "r.npz",
        points=np.array([[5.0, 0.0, 0.0]]),
        frame_index=np.zeros(1, int),
        poses=np.zeros((4, 3)),
    )
    capsys.readouterr()
    rc = main(
        ["prepare", "points", str(tmp_path / "r.npz"), str(tmp_path / "p"), *base, "--flow", "true"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "so no true flow" in err and "Traceback" not in err, err
