"""Dempster–Shafer masses, combination, ageing, pignistic transform, grid fusion, frame transforms."""

from __future__ import annotations

import numpy as np
import pytest

from ogm_lightning.channels import CHANNEL_INDEX
from ogm_lightning.data.dempster_shafer import (
    FREE,
    OCC,
    OMEGA,
    PEDESTRIAN,
    STATIC,
    VEHICLE,
    EvidentialFuser,
    belief,
    decide,
    dempster_combine,
    discount,
    evidential_grid,
    fuse_sequence,
    label_codes,
    masses,
    pignistic,
    plausibility,
    ray_cells,
    resample_masses,
    to_channels,
    vacuous,
)
from ogm_lightning.data.geometry import (
    cell_centres,
    grid_to_metric,
    metric_to_grid,
    relative_pose,
    se2_compose,
    se2_inverse,
    se2_matrix,
    to_local,
    to_parent,
)
from ogm_lightning.errors import ConfigError, DataError, ShapeError


def cell_of(x: float, y: float, n: int = 128, cell: float = 1 / 3) -> tuple[int, int]:
    r, c = np.floor(metric_to_grid(np.array([x, y]), n, cell)).astype(int)
    return int(r), int(c)


# --- the study's Table 1.1: m(E) = 0.7, m(Ω) = 0.3 ------------------------------------------------


def test_study_example_belief_plausibility() -> None:
    m = masses(0.7, 0.0)
    assert m[OMEGA] == pytest.approx(0.3)
    assert belief(m, "∅") == 0 and plausibility(m, "∅") == 0
    assert belief(m, "E") == pytest.approx(0.7) and plausibility(m, "E") == pytest.approx(1.0)
    assert belief(m, "O") == pytest.approx(0.0) and plausibility(m, "O") == pytest.approx(0.3)
    assert belief(m, "Ω") == pytest.approx(1.0) and plausibility(m, "Ω") == pytest.approx(1.0)
    assert pignistic(m) == pytest.approx(0.15)  # 0 + 0.3 / 2


def test_dempster_hand_worked() -> None:
    m1 = masses(0.7, 0.0)  # free 0.7, Ω 0.3
    m2 = masses(0.2, 0.6)  # free 0.2, occ 0.6, Ω 0.2
    out, k = dempster_combine(m1, m2, return_conflict=True)
    # K = 0.7 * 0.6 = 0.42; m(F) = (0.14 + 0.14 + 0.06) / 0.58, m(O) = 0.18 / 0.58, m(Ω) = 0.06 / 0.58
    assert k == pytest.approx(0.42)
    np.testing.assert_allclose(out, [0.34 / 0.58, 0.18 / 0.58, 0.06 / 0.58])
    assert out.sum() == pytest.approx(1.0)


def test_dempster_agreeing_sources_reinforce() -> None:
    out = dempster_combine(masses(0.0, 0.95), masses(0.0, 0.95))
    np.testing.assert_allclose(out, [0.0, 1 - 0.05**2, 0.05**2])


def test_dempster_commutative_and_associative() -> None:
    rng = np.random.default_rng(0)
    raw = rng.dirichlet(np.ones(3), size=(3, 50))
    a, b, c = raw
    np.testing.assert_allclose(dempster_combine(a, b), dempster_combine(b, a), atol=1e-12)
    np.testing.assert_allclose(
        dempster_combine(dempster_combine(a, b), c),
        dempster_combine(a, dempster_combine(b, c)),
        atol=1e-10,
    )


def test_vacuous_is_identity() -> None:
    rng = np.random.default_rng(1)
    m = rng.dirichlet(np.ones(3), size=(8, 8))
    np.testing.assert_allclose(dempster_combine(m, vacuous((8, 8))), m, atol=1e-12)
    np.testing.assert_allclose(dempster_combine(vacuous((8, 8)), m), m, atol=1e-12)


def test_total_conflict_is_vacuous() -> None:
    out, k = dempster_combine(masses(1.0, 0.0), masses(0.0, 1.0), return_conflict=True)
    assert k == pytest.approx(1.0)
    np.testing.assert_array_equal(out, [0.0, 0.0, 1.0])


def test_discount_and_pignistic() -> None:
    m = masses(0.0, 0.95)
    d = discount(m, 0.9)
    np.testing.assert_allclose(d, [0.0, 0.855, 0.145])
    assert pignistic(vacuous(())) == pytest.approx(0.5)
    assert pignistic(masses(1.0, 0.0)) == pytest.approx(0.0)
    assert pignistic(masses(0.0, 1.0)) == pytest.approx(1.0)
    np.testing.assert_allclose(discount(m, 1.0), m)
    np.testing.assert_allclose(discount(m, 0.0), [0, 0, 1])
    with pytest.raises(ConfigError):
        discount(m, 1.5)


def test_decide_rule() -> None:
    m = np.stack(
        [masses(0.6, 0.1), masses(0.1, 0.6), masses(0.3, 0.3), vacuous(()), masses(0.5, 0.1)]
    )
    np.testing.assert_array_equal(decide(m), [0, 1, 2, 2, 0])
    assert decide(masses(0.45, 0.1)) == 2  # m(F) = m(Ω): a tie is unknown


def test_bad_masses() -> None:
    with pytest.raises(ShapeError):
        masses(0.7, 0.5)
    with pytest.raises(ShapeError):
        dempster_combine(np.zeros((4, 2)), np.zeros((4, 2)))


# --- grid traversal -------------------------------------------------------------------------------


def test_ray_cells_match_dense_sampling() -> None:
    rng = np.random.default_rng(2)
    h = w = 32
    origin = (13.3, 17.8)
    ends = rng.uniform(-10, 42, (40, 2))
    t = np.linspace(0, 1, 40001)[1:-1]
    for e in ends:
        got = np.zeros(h * w, bool)
        got[ray_cells(origin, e[None], np.ones(1), (h, w))] = True
        p = np.asarray(origin) + t[:, None] * (e - np.asarray(origin))
        p = p[(p[:, 0] >= 0) & (p[:, 0] < h) & (p[:, 1] >= 0) & (p[:, 1] < w)]
        f = np.floor(p).astype(int)
        ref = np.zeros(h * w, bool)
        ref[f[:, 0] * w + f[:, 1]] = True
        # Dense sampling can only miss slivers, never invent cells.
        assert not (ref & ~got).any()
        assert (got & ~ref).sum() <= 1


def _traverse(origin: tuple[float, float], end: np.ndarray, h: int, w: int) -> set[int]:
    """Reference: one ray's cells by stepping from grid line to grid line (Amanatides–Woo)."""
    (r, c), (er, ec) = origin, end
    dr, dc = er - r, ec - c
    # the start cell: the one the ray leaves into when the origin is on a grid line
    cells = {int(np.floor(r + 1e-9 * np.sign(dr))) * w + int(np.floor(c + 1e-9 * np.sign(dc)))}
    ts = []
    for o, d, axis in ((r, dr, 0), (c, dc, 1)):
        if d == 0:
            continue
        k = np.floor(o) + 1 if d > 0 else np.ceil(o) - 1
        while 0 < (k - o) / d < 1:
            ts.append(((k - o) / d, axis, int(k) if d > 0 else int(k) - 1))
            k += 1 if d > 0 else -1
    for t, axis, idx in ts:
        rr = idx if axis == 0 else int(np.floor(r + t * dr))
        cc = idx if axis == 1 else int(np.floor(c + t * dc))
        if 0 <= rr < h and 0 <= cc < w:
            cells.add(rr * w + cc)
    return cells


def test_ray_cells_equal_the_union_of_per_ray_traversals() -> None:
    rng = np.random.default_rng(5)
    h, w = 40, 36
    for trial in range(6):
        origin = (20.0, 18.0) if trial % 2 else tuple(rng.uniform(2, 34, 2))
        n = [3, 40, 400][trial % 3]
        a = rng.uniform(-np.pi, np.pi, n)
        r = np.where(rng.uniform(size=n) < 0.5, rng.uniform(0.2, 8, n), rng.uniform(8, 60, n))
        ends = np.stack([origin[0] + r * np.cos(a), origin[1] + r * np.sin(a)], -1)
        if trial % 2 == 0:  # ends on grid lines and corners (as float16 returns give)
            ends = np.concatenate([ends, np.floor(ends[: n // 2])])
            ends[::3, 1] = np.round(ends[::3, 1])
        if trial % 2:  # rays along the grid lines through the origin (floor convention)
            axis = [[0, 7.5], [0, -30.2], [4.2, 0], [-50, 0]]
            ends = np.concatenate([ends, np.asarray(origin) + np.array(axis)])
        want = set().union(*(_traverse(origin, e, h, w) for e in ends))
        got = ray_cells(origin, ends, np.ones(len(ends)), (h, w))
        assert set(got.tolist()) == want, trial


def test_scan_free_before_hit_unknown_behind() -> None:
    # Points on the front face (x = 8 m) of a wall-like object straight ahead.
    ys = np.linspace(-1.0, 1.0, 21)
    pts = np.stack([np.full_like(ys, 8.0), ys], -1)
    g = evidential_grid(pts, ["vehicle"] * len(pts))
    d = decide(g.masses)
    assert d[cell_of(4.0, 0.0)] == 0  # before the hit: free
    assert d[cell_of(8.0, 0.0)] == 1  # the hit: occupied
    assert g.labels[cell_of(8.0, 0.0)] == VEHICLE
    assert d[cell_of(12.0, 0.0)] == 2  # behind: unknown
    assert d[cell_of(-5.0, 3.0)] == 2  # no ray there
    m = g.masses[cell_of(8.0, 0.0)]
    np.testing.assert_allclose(m[[FREE, OCC, OMEGA]], [0.0, 0.95, 0.05])


def test_no_hit_rays_free_to_max_range() -> None:
    a = 0.05
    g = evidential_grid(np.zeros((0, 2)), no_hit_angles=np.array([a]), max_range=10.0)
    d = decide(g.masses)
    assert d[cell_of(9.5 * np.cos(a), 9.5 * np.sin(a))] == 0
    assert d[cell_of(10.5 * np.cos(a), 10.5 * np.sin(a))] == 2


def test_label_priority_and_codes() -> None:
    pts = np.array([[5.0, 0.05], [5.05, 0.1]])
    g = evidential_grid(pts, ["pole", "person"])
    assert g.labels[cell_of(5.0, 0.05)] == PEDESTRIAN
    np.testing.assert_array_equal(label_codes(["car", "bicycle", "unlabelled"]), [2, 4, STATIC])
    np.testing.assert_array_equal(label_codes(np.array([0, 2, 5, -1])), [STATIC, 2, 5, STATIC])
    with pytest.raises(DataError, match=r"labels\[1\]"):
        label_codes(["car", "spaceship"])
    with pytest.raises(DataError, match="unknown class code 9"):
        label_codes(np.array([2, 9]))


# --- frames and fusion ------------------------------------------------------------------------------


def test_frame_transform_round_trip() -> None:
    rng = np.random.default_rng(3)
    pose = np.array([12.0, -3.0, 0.7])
    pts = rng.normal(size=(20, 2)) * 10
    np.testing.assert_allclose(to_local(to_parent(pts, pose), pose), pts, atol=1e-12)
    a, b = np.array([1.0, 2.0, 0.3]), np.array([-4.0, 5.0, -2.0])
    np.testing.assert_allclose(se2_compose(se2_inverse(a), a), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(se2_compose(a, relative_pose(a, b)), b, atol=1e-12)
    m = se2_matrix(a) @ se2_matrix(b)
    c = se2_compose(a, b)
    np.testing.assert_allclose(m, se2_matrix(c), atol=1e-12)
    rc = metric_to_grid(pts)
    np.testing.assert_allclose(grid_to_metric(rc), pts, atol=1e-12)
    # Orientation: ahead is to the right (columns grow), left is up (rows shrink).
    assert cell_of(5.0, 0.1)[1] > 64 and cell_of(0.1, 5.0)[0] < 64
    assert cell_centres(4, 1.0)[0, 0].tolist() == [-1.5, 1.5]


def test_resample_translation_moves_content() -> None:
    m = vacuous((128, 128))
    r, c = cell_of(5.1, 2.1)
    m[r, c] = masses(0.0, 0.95)
    # The ego moved 1 m forward: the object is now 4.1 m ahead.
    out, _ = resample_masses(m, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(out[cell_of(4.1, 2.1)], [0.0, 0.95, 0.05])
    # After a 90° turn to the left the object (ahead, to the left) lies ahead-right at (2.1, -5.1).
    out, _ = resample_masses(m, np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(out[cell_of(2.1, -5.1)], [0.0, 0.95, 0.05])
    out_b, _ = resample_masses(m, np.array([1.0, 0.0, 0.0]), mode="bilinear")
    np.testing.assert_allclose(out_b.sum(-1), 1.0)
    assert out_b[..., OCC].sum() == pytest.approx(0.95, rel=1e-6)


def test_fuser_tracks_static_object_while_moving() -> None:
    # A static box 10 m ahead of the start, ego drives 0.5 m per frame and turns slightly.
    poses = np.array([[0.5 * k, 0.0, 0.02 * k] for k in range(6)])
    scans = []
    ys = np.linspace(-1.0, 1.0, 41)
    world_face = np.stack([np.full_like(ys, 10.0), ys], -1)
    for p in poses:
        scans.append((to_local(world_face, p), ["static"] * len(ys)))
    frames = fuse_sequence(scans, poses, ego_footprint=(4.6, 1.9))
    assert frames.shape == (6, 7, 128, 128)
    last = frames[-1]
    face = cell_of(*to_local(np.array([10.0, 0.0]), poses[-1]))
    assert last[0][face] > 0.9
    assert last[CHANNEL_INDEX["static"]][face] == 1.0
    # Semantic channels one-hot everywhere; the ego footprint is an occupied vehicle.
    np.testing.assert_array_equal(last[1:].sum(0), 1.0)
    assert last[0][64, 64] == 1.0 and last[CHANNEL_INDEX["vehicle"]][64, 64] == 1.0
    # Free evidence accumulates before the face: more certain than one scan.
    mid = cell_of(*to_local(np.array([7.0, 0.0]), poses[-1]))
    assert last[0][mid] < 0.05 / 2 + 1e-6


def test_fuser_moving_object_clears() -> None:
    fuser = EvidentialFuser(ego_footprint=None)
    fuser.update(np.array([[6.0, 0.0]]), ["vehicle"])
    cell = cell_of(6.0, 0.0)
    assert fuser.state.masses[cell][OCC] == pytest.approx(0.95)
    # The object has gone: rays now pass through the cell to a wall behind it.
    for _ in range(3):
        fuser.update(np.array([[12.0, 0.0]]), ["static"])
    ch = fuser.channels()
    assert ch[0][cell] < 0.2
    assert ch[CHANNEL_INDEX["free"]][cell] == 1.0


def test_to_channels_one_hot() -> None:
    m = np.stack([masses(0.9, 0.0), masses(0.0, 0.9), vacuous(()), masses(0.0, 0.9)]).reshape(
        2, 2, 3
    )
    labels = np.array([[0, 0], [0, PEDESTRIAN]], np.int8)
    ch = to_channels(m, labels)
    assert ch[CHANNEL_INDEX["free"], 0, 0] == 1
    assert ch[CHANNEL_INDEX["static"], 0, 1] == 1  # occupied without a class → static
    assert ch[CHANNEL_INDEX["unknown"], 1, 0] == 1
    assert ch[CHANNEL_INDEX["pedestrian"], 1, 1] == 1
    np.testing.assert_array_equal(ch[1:].sum(0), 1)


def test_fuse_sequence_bad_inputs() -> None:
    with pytest.raises(ShapeError):
        fuse_sequence([np.zeros((1, 2))], np.zeros((1, 2)))
    with pytest.raises(ShapeError):
        fuse_sequence([np.zeros((1, 2))] * 2, np.zeros((1, 3)))
    with pytest.raises(ShapeError):
        evidential_grid(np.zeros((3, 4)))
    with pytest.raises(ConfigError):
        EvidentialFuser(discount_factor=2.0)
