"""Simulated 2-D LiDAR: intersections, occlusion, classes, noise / dropout, and the grid it makes."""

from __future__ import annotations

import numpy as np
import pytest

from ogm_lightning.channels import CHANNEL_INDEX
from ogm_lightning.data.dempster_shafer import (
    CYCLIST,
    PEDESTRIAN,
    STATIC,
    VEHICLE,
    EvidentialFuser,
    decide,
    evidential_grid,
)
from ogm_lightning.data.geometry import metric_to_grid
from ogm_lightning.data.worlds.lidar import (
    Lidar2D,
    LidarConfig,
    Shapes,
    cast_rays,
    discs,
    polygons,
    rectangle_corners,
    rectangles,
    transform_shapes,
    walls,
)
from ogm_lightning.errors import ConfigError


def cell_of(x: float, y: float) -> tuple[int, int]:
    r, c = np.floor(metric_to_grid(np.array([x, y]))).astype(int)
    return int(r), int(c)


def test_ranges_to_box_disc_and_wall() -> None:
    shapes = Shapes.concat(
        [
            rectangles(10.0, 0.0, 0.0, 4.0, 2.0, VEHICLE),
            discs([0.0], [5.0], [0.5], PEDESTRIAN),
            walls(np.array([[[-10.0, -3.0], [10.0, -3.0]]]), STATIC),
        ]
    )
    ranges, labels = cast_rays(
        np.array([0.0, np.pi / 2, -np.pi / 2, np.pi]), shapes, max_range=30.0
    )
    np.testing.assert_allclose(ranges[:3], [8.0, 4.5, 3.0], atol=1e-5)
    assert labels.tolist() == [VEHICLE, PEDESTRIAN, STATIC, 0]
    assert np.isinf(ranges[3])


def test_occlusion_nearest_hit_wins() -> None:
    near = rectangles(6.0, 0.0, 0.0, 1.0, 1.0, CYCLIST)
    far = rectangles(12.0, 0.0, 0.0, 2.0, 6.0, VEHICLE)
    ranges, labels = cast_rays(np.array([0.0]), Shapes.concat([far, near]))
    assert ranges[0] == pytest.approx(5.5) and labels[0] == CYCLIST


def test_back_faces_and_rotation() -> None:
    # A rotated square: the ray must stop at the near face, not the far one (back-face culling).
    sq = rectangles(8.0, 0.0, np.pi / 4, 2.0, 2.0, VEHICLE)
    ranges, _ = cast_rays(np.array([0.0]), sq)
    assert ranges[0] == pytest.approx(8.0 - np.sqrt(2.0), abs=1e-5)
    corners = rectangle_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    assert corners.shape == (4, 2)
    # Polygon given clockwise is reoriented, so it is still hit from outside.
    tri = polygons([np.array([[5.0, -1.0], [5.0, 1.0], [7.0, 0.0]])[::-1]], [STATIC])
    assert cast_rays(np.array([0.0]), tri)[0][0] == pytest.approx(5.0, abs=1e-5)


def test_max_range_and_sensor_pose() -> None:
    box = rectangles(40.0, 0.0, 0.0, 2.0, 2.0, VEHICLE)
    lidar = Lidar2D(angular_resolution_deg=1.0, max_range=30.0)
    ret = lidar.scan(box, (0.0, 0.0, 0.0))
    assert not ret.hit.any() and len(ret.no_hit_angles()) == 360
    # Sensor moved to x = 20 and turned around: the box is behind it (angle pi), 19 m away.
    ret = lidar.scan(box, (20.0, 0.0, np.pi))
    k = np.argmin(np.abs(np.abs(ret.angles) - np.pi))
    assert ret.hit[k] and ret.ranges[k] == pytest.approx(19.0, abs=1e-4)
    pts = ret.points()
    assert pts.shape[1] == 2 and (pts[:, 0] < 0).all()  # behind in the sensor frame
    moved = transform_shapes(box, np.array([20.0, 0.0, np.pi]))
    np.testing.assert_allclose(moved.segments.reshape(-1, 2)[:, 0].max(), -19.0, atol=1e-9)


def test_noise_and_dropout() -> None:
    wall = walls(np.array([[[10.0, -50.0], [10.0, 50.0]]]), STATIC)
    lidar = Lidar2D(LidarConfig(angular_resolution_deg=0.5, range_noise_std=0.05, dropout=0.2))
    ret = lidar.scan(wall, (0.0, 0.0, 0.0), np.random.default_rng(0))
    assert 0.1 < 1 - ret.valid.mean() < 0.3
    ahead = np.abs(ret.angles) < 0.05
    err = ret.ranges[ahead] - 10.0 / np.cos(ret.angles[ahead])
    assert 0.02 < err.std() < 0.1
    with pytest.raises(ConfigError):
        lidar.scan(wall, (0.0, 0.0, 0.0))  # noise without an rng
    with pytest.raises(ConfigError):
        LidarConfig(dropout=1.0)


def test_scan_grid_box_free_before_unknown_behind() -> None:
    box = rectangles(10.0, 0.0, 0.0, 4.0, 2.0, VEHICLE)
    ret = Lidar2D().scan(box, (0.0, 0.0, 0.0))
    scan = ret.to_scan()
    g = evidential_grid(scan.points, scan.labels, no_hit_angles=scan.no_hit_angles, max_range=35.0)
    d = decide(g.masses)
    assert d[cell_of(5.0, 0.1)] == 0  # in front of the box: free
    assert d[cell_of(8.05, 0.1)] == 1 and g.labels[cell_of(8.05, 0.1)] == VEHICLE  # its face
    assert d[cell_of(10.0, 0.1)] == 2  # inside: unknown
    assert d[cell_of(15.0, 0.1)] == 2  # behind: occluded
    assert d[cell_of(15.0, 5.0)] == 0  # beside it, nothing in range: free up to max range
    fuser = EvidentialFuser()
    fuser.update(scan.points, scan.labels, no_hit_angles=scan.no_hit_angles)
    ch = fuser.channels()
    assert ch[CHANNEL_INDEX["unknown"]][cell_of(15.0, 0.1)] == 1
    assert ch[CHANNEL_INDEX["vehicle"]][cell_of(8.05, 0.1)] == 1
    assert ch[0][cell_of(15.0, 0.1)] == pytest.approx(0.5)
