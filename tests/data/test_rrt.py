"""RRT* planner: collision-free, crossing, near-optimal, deterministic; the free-space lookup
agrees with the rasteriser that draws the body."""

from __future__ import annotations

import numpy as np
import pytest

from ogm_lightning.data.worlds.raster import rect_masks
from ogm_lightning.data.worlds.rrt import FreeSpace, interpolate_path, path_length, rrt_star

N = 128
BODY = 4


def wall_with_gap(gap: tuple[int, int] | None = (60, 72)) -> np.ndarray:
    """A 28-row wall across the grid (rows 50..77) with an optional column gap."""
    occ = np.zeros((N, N), dtype=bool)
    occ[50:78, :] = True
    if gap is not None:
        occ[50:78, gap[0] : gap[1]] = False
    return occ


def body_overlaps(path: np.ndarray, occ: np.ndarray, size: int, spacing: float = 0.05) -> bool:
    """Rasterise the bare body densely along every segment; True if any cell hits an obstacle
    or the body leaves the grid."""
    length = path_length(path)
    pts = interpolate_path(path, np.linspace(0.0, length, int(length / spacing) + 2))
    bodies = np.concatenate([pts - size / 2, np.full_like(pts, size)], axis=1)
    masks = rect_masks(occ.shape, bodies)
    inside = masks.sum(axis=(1, 2)) == size * size
    return bool((masks & occ).any() or not inside.all())


@pytest.mark.parametrize("seed", range(6))
def test_path_crosses_the_wall_through_the_gap_without_collision(seed: int) -> None:
    occ = wall_with_gap()
    start, goal = np.array([20.0, 20.0]), np.array([110.0, 100.0])
    path = rrt_star(
        start, goal, occ, np.random.default_rng(seed), max_iter=800, body_size=BODY, clearance=1
    )
    assert path is not None
    assert path.ndim == 2 and path.shape[1] == 2 and path.dtype == np.float64
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    assert not body_overlaps(path, occ, BODY)
    # It crosses: the rows go from above the wall to below it, through the gap's columns.
    rows = interpolate_path(path, np.linspace(0, path_length(path), 2000))
    in_wall = rows[(rows[:, 0] > 50) & (rows[:, 0] < 78)]
    assert len(in_wall) > 0 and np.all((in_wall[:, 1] > 60) & (in_wall[:, 1] < 72))


def test_path_cost_close_to_the_shortest_detour() -> None:
    occ = wall_with_gap()
    start, goal = (20.0, 20.0), (110.0, 100.0)
    # A feasible hand-made detour through the gap's centre line; the true optimum is a bit
    # shorter (it hugs the gap's corner), so near-optimal plans come out below it.
    reference = path_length(np.array([start, (48.0, 66.0), (80.0, 66.0), goal]))
    straight = float(np.hypot(90.0, 80.0))
    costs = []
    for seed in range(5):
        path = rrt_star(
            start, goal, occ, np.random.default_rng(seed), max_iter=800, body_size=BODY, clearance=1
        )
        assert path is not None
        costs.append(path_length(path))
    assert min(costs) >= straight  # a path through the wall cannot beat the straight line
    assert max(costs) <= 1.03 * reference


def test_open_space_paths_are_nearly_straight() -> None:
    occ = np.zeros((N, N), dtype=bool)
    start, goal = (5.0, 5.0), (120.0, 120.0)
    path = rrt_star(start, goal, occ, np.random.default_rng(0), max_iter=300, body_size=BODY)
    assert path is not None
    assert path_length(path) <= 1.03 * np.hypot(115.0, 115.0)
    # Within one edge of reach the straight segment is returned directly.
    short = rrt_star((10.0, 10.0), (15.0, 20.0), occ, np.random.default_rng(0), body_size=BODY)
    assert short is not None and len(short) == 2


def test_blocked_wall_and_colliding_endpoints_give_none() -> None:
    blocked = wall_with_gap(None)
    assert (
        rrt_star(
            (20.0, 20.0),
            (110.0, 100.0),
            blocked,
            np.random.default_rng(0),
            max_iter=300,
            body_size=BODY,
        )
        is None
    )
    # A gap narrower than the body (+ clearance) is as good as no gap.
    narrow = wall_with_gap((60, 64))
    assert (
        rrt_star(
            (20.0, 62.0),
            (110.0, 62.0),
            narrow,
            np.random.default_rng(0),
            max_iter=300,
            body_size=BODY,
            clearance=1,
        )
        is None
    )
    # Start inside an obstacle, goal outside the grid.
    assert (
        rrt_star(
            (60.0, 20.0), (110.0, 100.0), wall_with_gap(), np.random.default_rng(0), body_size=BODY
        )
        is None
    )
    assert (
        rrt_star(
            (20.0, 20.0), (127.5, 100.0), wall_with_gap(), np.random.default_rng(0), body_size=BODY
        )
        is None
    )


def test_same_seed_same_path_and_rng_drives_variety() -> None:
    occ = wall_with_gap()
    a = rrt_star(
        (20.0, 20.0), (110.0, 100.0), occ, np.random.default_rng(7), max_iter=400, body_size=BODY
    )
    b = rrt_star(
        (20.0, 20.0), (110.0, 100.0), occ, np.random.default_rng(7), max_iter=400, body_size=BODY
    )
    c = rrt_star(
        (20.0, 20.0), (110.0, 100.0), occ, np.random.default_rng(8), max_iter=400, body_size=BODY
    )
    assert a is not None and b is not None and c is not None
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_is_free_callback() -> None:
    space = FreeSpace(wall_with_gap(), body_size=BODY, clearance=1)
    path = rrt_star(
        (20.0, 20.0),
        (110.0, 100.0),
        space,
        np.random.default_rng(0),
        max_iter=800,
        bounds=space.bounds,
    )
    assert path is not None and not body_overlaps(path, wall_with_gap(), BODY)
    with pytest.raises(ValueError, match="bounds"):
        rrt_star((20.0, 20.0), (110.0, 100.0), space, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rewire_radius"):
        rrt_star(
            (20.0, 20.0),
            (110.0, 100.0),
            wall_with_gap(),
            np.random.default_rng(0),
            step=8,
            rewire_radius=4,
        )


@pytest.mark.parametrize(("size", "clearance"), [(1, 0), (4, 0), (5, 1), (3, 2)])
def test_free_space_matches_the_rasterised_body(size: int, clearance: int) -> None:
    rng = np.random.default_rng(size * 10 + clearance)
    occ = rng.random((40, 50)) < 0.02
    space = FreeSpace(occ, body_size=size, clearance=clearance)
    # Include exact ties (half-integer lower edges), where rounding conventions differ.
    pts = np.concatenate(
        [rng.uniform(-3, 53, (3000, 2)), rng.integers(0, 50, (500, 2)) + 0.5 * (size % 2)]
    )
    free = space(pts)
    grown = size + 2 * clearance
    bodies = np.concatenate([pts - size / 2, np.full_like(pts, size)], axis=1)
    margins = np.concatenate([pts - size / 2 - clearance, np.full_like(pts, grown)], axis=1)
    inside = rect_masks(occ.shape, bodies).sum(axis=(1, 2)) == size * size
    hits = (rect_masks(occ.shape, margins) & occ).any(axis=(1, 2))
    np.testing.assert_array_equal(free, inside & ~hits)
    np.testing.assert_array_equal([space.free_point(r, c) for r, c in pts[:300]], free[:300])


def test_interpolate_path_constant_speed_and_clamping() -> None:
    path = np.array([[0.0, 0.0], [0.0, 10.0], [5.0, 10.0]])
    pts = interpolate_path(path, np.arange(0.0, 21.0, 3.0))
    steps = np.linalg.norm(np.diff(pts[:6], axis=0), axis=1)
    # Straight runs move exactly 3 cells; the step over the corner cuts the bend.
    np.testing.assert_allclose(steps[[0, 1, 2, 4]], 3.0)
    assert steps[3] < 3.0
    np.testing.assert_array_equal(pts[-1], [5.0, 10.0])  # past the end: stays at the goal
    np.testing.assert_array_equal(interpolate_path(path, -1.0), [0.0, 0.0])
