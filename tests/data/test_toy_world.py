"""The toy (parked-car) world, its registry, and the raster helpers it draws with."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, STORAGE_SCALE
from ogm_lightning.data.worlds import WORLDS, build_world, world_params
from ogm_lightning.data.worlds.raster import (
    cell_range,
    disc_mask,
    polygon_mask,
    rect_mask,
    rect_masks,
    rotated_rect_mask,
)
from ogm_lightning.data.worlds.rrt import interpolate_path, path_length
from ogm_lightning.data.worlds.toy import (
    ToyWorldParams,
    generate_toy_sequence,
    render_toy_scene,
    sample_toy_scene,
    toy_recording,
    walker_positions,
)
from ogm_lightning.errors import ConfigError

SEEDS = range(12)
V = CHANNEL_INDEX["vehicle"]
P = CHANNEL_INDEX["pedestrian"]


@pytest.fixture(scope="module")
def sequences() -> dict[int, np.ndarray]:
    return {s: generate_toy_sequence(np.random.default_rng(s), 30) for s in SEEDS}


# --- format -------------------------------------------------------------------------------------


def test_shape_dtype_and_values(sequences: dict[int, np.ndarray]) -> None:
    for x in sequences.values():
        assert x.shape == (30, len(CHANNELS), 128, 128) and x.dtype == np.uint8
        assert set(np.unique(x)) <= {0, STORAGE_SCALE}
    x = generate_toy_sequence(np.random.default_rng(0), 3, grid_size=96, frame_interval=0.1)
    assert x.shape == (3, 7, 96, 96)


def test_semantic_channels_are_one_hot_and_match_occupancy(
    sequences: dict[int, np.ndarray],
) -> None:
    for x in sequences.values():
        sem = x[:, 1:].astype(np.int64)
        np.testing.assert_array_equal(sem.sum(axis=1), STORAGE_SCALE)
        for name in ("cyclist", "unknown", "static"):  # static: nothing but cars and people here
            assert not x[:, CHANNEL_INDEX[name]].any()
        occupied = (x[:, V] > 0) | (x[:, P] > 0)
        np.testing.assert_array_equal(x[:, 0] > 0, occupied)
        np.testing.assert_array_equal(x[:, CHANNEL_INDEX["free"]] > 0, ~occupied)
        assert x[:, V].any() and x[:, P].any()


def test_street_objects_fill_the_static_channel() -> None:
    x = generate_toy_sequence(np.random.default_rng(3), 4, street_objects=(2, 3))
    static = x[:, CHANNEL_INDEX["static"]] > 0
    assert static.any()
    np.testing.assert_array_equal(x[:, 0] > 0, (x[:, V] > 0) | (x[:, P] > 0) | static)
    np.testing.assert_array_equal(x[:, 1:].astype(int).sum(axis=1), STORAGE_SCALE)


# --- determinism --------------------------------------------------------------------------------


def test_same_seed_same_bytes_and_seeds_differ(sequences: dict[int, np.ndarray]) -> None:
    again = generate_toy_sequence(np.random.default_rng(5), 30)
    assert again.tobytes() == sequences[5].tobytes()
    assert sequences[5].tobytes() != sequences[6].tobytes()


def test_manifest_params_round_trip_through_json() -> None:
    params = json.loads(json.dumps(world_params("toy")))  # ranges come back as lists
    a = generate_toy_sequence(np.random.default_rng(1), 5, **params)
    b = generate_toy_sequence(np.random.default_rng(1), 5)
    assert a.tobytes() == b.tobytes()


# --- scene content ------------------------------------------------------------------------------


def test_parked_vehicles_are_about_40_by_25_cells() -> None:
    p = ToyWorldParams(vehicle_rows=(1, 1), road_orientation="horizontal")
    for seed in range(5):
        scene = sample_toy_scene(np.random.default_rng(seed), params=p)
        heights, lengths = scene.vehicles[:, 2], scene.vehicles[:, 3]
        assert np.all((heights >= 23) & (heights <= 27)) and np.all(
            (lengths >= 37) & (lengths <= 43)
        )
        # Rendered: every vehicle not cut by the border is one blob of about that size.
        vehicle = (
            render_toy_scene(scene, walker_positions(scene, 1, frame_interval=1, cell_size=1 / 3))[
                0, V
            ]
            > 0
        )
        labels, count = ndimage.label(vehicle)
        assert count >= 2
        for sl in ndimage.find_objects(labels):
            h, w = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
            if sl[1].start > 0 and sl[1].stop < 128:
                assert 23 <= h <= 28 and 37 <= w <= 44


def test_static_pedestrians_stand_along_the_vehicles_outer_lines() -> None:
    for seed in range(8):
        scene = sample_toy_scene(np.random.default_rng(seed))
        top, bottom = scene.block
        for row0, _, h, w in scene.static_pedestrians:
            assert 3 <= h == w <= 5
            gap = top - (row0 + h) if row0 < top else row0 - bottom
            assert 1 <= gap <= 5


def test_vertical_road_is_the_transposed_horizontal_one() -> None:
    h = generate_toy_sequence(np.random.default_rng(4), 6, road_orientation="horizontal")
    v = generate_toy_sequence(np.random.default_rng(4), 6, road_orientation="vertical")
    np.testing.assert_array_equal(v, h.swapaxes(-1, -2))
    both = {sample_toy_scene(np.random.default_rng(s)).vertical for s in SEEDS}
    assert both == {True, False}  # "random" gives both orientations


@pytest.mark.parametrize("seed", range(10))
def test_walker_crosses_to_the_other_side_without_touching_anything(seed: int) -> None:
    scene = sample_toy_scene(np.random.default_rng(seed))
    top, bottom = scene.block
    (r0, _), (r1, _) = scene.path[0], scene.path[-1]
    assert (r0 < top and r1 > bottom) or (r0 > bottom and r1 < top)
    # The continuous motion (crossing and walk-on), rasterised every 0.1 cells, never overlaps
    # a vehicle or a static pedestrian.
    s = scene.walker_size
    length = min(path_length(scene.route), 400.0)
    pts = interpolate_path(scene.route, np.arange(0.0, length, 0.1))
    bodies = rect_masks(
        scene.obstacles.shape, np.concatenate([pts - s / 2, np.full_like(pts, s)], 1)
    )
    assert not (bodies & scene.obstacles).any()


def walker_centres(x: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Centroid of the moving pedestrian per frame (cells that differ from the static ones),
    and whether its whole body is visible."""
    static = (x[:, P] > 0).all(axis=0)  # static pedestrians never move
    moving = (x[:, P] > 0) & ~static
    centres = np.array(
        [np.argwhere(m).mean(axis=0) if m.any() else (np.nan, np.nan) for m in moving]
    )
    full = moving.sum(axis=(1, 2)) == size * size
    return centres, full


@pytest.mark.parametrize(("frame_interval", "cell_size"), [(1.0, 1 / 3), (0.5, 1 / 3), (1.0, 0.5)])
def test_walker_moves_speed_times_interval_over_cell_size_per_frame(
    frame_interval: float, cell_size: float
) -> None:
    for seed in range(4):
        rng = np.random.default_rng(seed)
        scene = sample_toy_scene(rng)
        pos = walker_positions(scene, 30, frame_interval=frame_interval, cell_size=cell_size)
        x = render_toy_scene(scene, pos)
        per_frame = scene.speed * frame_interval / cell_size
        assert 1.2 <= scene.speed <= 1.6
        centres, full = walker_centres(x, scene.walker_size)
        ok = full[1:] & full[:-1]
        steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)[ok]
        # Snapping to cells adds up to ~1 cell of noise per step; corners cut a little.
        assert np.all(steps <= per_frame + 1.5)
        assert abs(np.median(steps) - per_frame) <= 1.0


def test_after_arrival_stay_or_walk_on() -> None:
    kw = {"frame_interval": 1.0}
    stay = generate_toy_sequence(np.random.default_rng(2), 60, after_arrival="stay", **kw)
    walk = generate_toy_sequence(np.random.default_rng(2), 60, **kw)
    np.testing.assert_array_equal(stay[-1], stay[-2])  # 60 s is ample to cross, then it stands
    assert not np.array_equal(walk[-1], stay[-1])  # walk_on keeps going along the sidewalk
    # Crossing frames are identical: the choice only changes what happens after arrival.
    np.testing.assert_array_equal(walk[:3], stay[:3])


# --- parameters and registry --------------------------------------------------------------------


def test_bad_parameters_raise_config_errors() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="unknown toy world parameter.*nope.*valid"):
        generate_toy_sequence(rng, 2, nope=1)
    with pytest.raises(ConfigError, match="vehicle_length"):
        generate_toy_sequence(rng, 2, vehicle_length=(40, 30))
    with pytest.raises(ConfigError, match="after_arrival"):
        generate_toy_sequence(rng, 2, after_arrival="fly")
    with pytest.raises(ConfigError, match="crossing_gap"):
        generate_toy_sequence(rng, 2, crossing_gap=(4, 6))
    with pytest.raises(ConfigError, match="grid_size=48 is too small"):
        generate_toy_sequence(rng, 2, grid_size=48)
    with pytest.raises(ConfigError, match="num_frames"):
        generate_toy_sequence(rng, 0)


def test_registry() -> None:
    assert WORLDS["toy"] is toy_recording and build_world("toy") is toy_recording
    with pytest.raises(ConfigError, match="unknown world 'nope'.*toy"):
        build_world("nope")
    with pytest.raises(ConfigError, match="toy"):
        world_params("nope")
    assert world_params("toy")["vehicle_length"] == [37.0, 43.0]


# --- raster helpers -----------------------------------------------------------------------------


def test_rects_integer_exact_clipped_and_union() -> None:
    m = rect_mask((10, 12), [[2, 3, 4, 5]])
    assert m.sum() == 20 and m[2:6, 3:8].all()
    clipped = rect_mask((10, 12), [[-2, 10, 5, 5]])
    assert clipped.sum() == 3 * 2 and clipped[:3, 10:].all()
    rects = np.array([[2, 3, 4, 5], [5, 6, 3, 3], [-1, -1, 2, 2]], dtype=float)
    np.testing.assert_array_equal(rect_mask((10, 12), rects), rect_masks((10, 12), rects).any(0))
    assert rect_mask((4, 4), np.zeros((0, 4))).sum() == 0


def test_cell_range_keeps_integer_sizes_at_any_offset() -> None:
    lo = np.random.default_rng(0).uniform(-5, 5, 1000)
    start, stop = cell_range(lo, 4)
    np.testing.assert_array_equal(stop - start, 4)
    assert np.all(np.abs(start + 2 - (lo + 2)) <= 0.5 + 1e-12)  # snapped to the nearest cells


def test_rotated_rects_discs_polygons() -> None:
    shape = (40, 50)
    box = [[10.0, 12.0, 6.0, 14.0]]  # row0, col0, height, width
    centre, size = [[13.0, 19.0]], [[14.0, 6.0]]  # (length along heading, width)
    np.testing.assert_array_equal(
        rotated_rect_mask(shape, centre, size, [0.0]), rect_mask(shape, box)
    )
    quarter = rotated_rect_mask(shape, centre, size, [np.pi / 2])
    assert quarter.sum() == 84 and np.ptp(np.argwhere(quarter)[:, 0]) == 13  # now 14 rows tall
    tilted = rotated_rect_mask(shape, [[20.0, 25.0]], [[20.0, 8.0]], [0.6])
    assert abs(int(tilted.sum()) - 160) <= 12
    disc = disc_mask(shape, [[20.0, 25.0], [0.0, 0.0]], [5.0, 2.0])
    assert abs(int(disc[10:, 10:].sum()) - np.pi * 25) <= 6 and disc[0, 0]
    square = polygon_mask(shape, [np.array([[10, 12], [10, 26], [16, 26], [16, 12]], float)])
    np.testing.assert_array_equal(square, rect_mask(shape, box))
    tri = polygon_mask(shape, [[[0.0, 0.0], [0.0, 40.0], [30.0, 0.0]]])
    assert abs(int(tri.sum()) - 600) <= 25
    with pytest.raises(ValueError):
        polygon_mask(shape, [[[0.0, 0.0], [1.0, 1.0]]])


@pytest.mark.parametrize("orientation", ["horizontal", "vertical"])
def test_toy_recording_poses_flow_and_instances(orientation: str) -> None:
    """A walker at 1 m/s, 1 s per frame, 1/3 m cells moves 3 cells per frame: its cells carry
    its displacement since the previous frame, every other cell none (the grid never moves)."""
    kw = dict(road_orientation=orientation, walking_speed=(1.0, 1.0), frame_interval=1.0)
    rec = toy_recording(np.random.default_rng(6), 12, flow=True, **kw)
    plain = toy_recording(np.random.default_rng(6), 12, **kw)
    np.testing.assert_array_equal(rec.grids, plain.grids)  # flow draws nothing
    np.testing.assert_array_equal(
        rec.grids, generate_toy_sequence(np.random.default_rng(6), 12, **kw)
    )
    assert plain.flow is None and plain.instances is None
    np.testing.assert_array_equal(rec.poses, np.zeros((12, 3)))
    assert rec.flow.shape == (12, 2, 128, 128) and rec.flow.dtype == np.float32
    assert rec.instances.shape == (12, 128, 128) and rec.instances.dtype == np.uint16
    # the walker's centre, independently: the scene and route again from the same seed
    scene = sample_toy_scene(
        np.random.default_rng(6),
        params=ToyWorldParams(**{k: v for k, v in kw.items() if k != "frame_interval"}),
    )
    pos = walker_positions(scene, 12, frame_interval=1.0, cell_size=1 / 3)
    if scene.vertical:
        pos = pos[:, ::-1]
    walker_id = rec.instances.max()
    moving = np.abs(rec.flow).sum(axis=1) > 0
    assert not moving[0].any()  # no earlier frame: zero flow
    steps = []
    for t in range(1, 12):
        on = rec.instances[t] == walker_id
        assert on.any() and (moving[t] <= on).all()  # flow only on the walker
        d_row, d_col = pos[t] - pos[t - 1]
        np.testing.assert_allclose(rec.flow[t, 0][on], d_col, atol=1e-5)
        np.testing.assert_allclose(rec.flow[t, 1][on], d_row, atol=1e-5)
        steps.append(np.hypot(d_row, d_col))
    assert max(steps) == pytest.approx(3.0, abs=1e-6) and max(steps) <= 3.0 + 1e-6
    # the instances are the pedestrian and vehicle cells of the stored grids
    objects = (rec.grids[:, V] > 0) | (rec.grids[:, P] > 0)
    np.testing.assert_array_equal(rec.instances > 0, objects)
