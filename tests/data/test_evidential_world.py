"""The evidential traffic world: output format, classes, determinism, parameters."""

from __future__ import annotations

import numpy as np
import pytest

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, SEMANTIC_CLASSES, STORAGE_SCALE
from ogm_lightning.data.dempster_shafer import CYCLIST, PEDESTRIAN, VEHICLE
from ogm_lightning.data.worlds.evidential import (
    EvidentialWorldParams,
    _collides,
    generate_evidential_sequence,
    sample_scene,
)
from ogm_lightning.errors import ConfigError


def test_shapes_dtype_one_hot_and_categories() -> None:
    x = generate_evidential_sequence(np.random.default_rng(0), 12)
    assert x.shape == (12, len(CHANNELS), 128, 128) and x.dtype == np.uint8
    sem = x[:, 1:]
    assert set(np.unique(sem).tolist()) <= {0, STORAGE_SCALE}
    np.testing.assert_array_equal((sem == STORAGE_SCALE).sum(axis=1), 1)
    occ = x[:, 0].astype(np.float64) / STORAGE_SCALE
    # The first frame already shows free, unknown and occupied space (warm-up scans).
    first = occ[0]
    assert (first < 1 / 3).mean() > 0.1
    assert ((first >= 1 / 3) & (first < 2 / 3)).mean() > 0.1
    assert (first >= 2 / 3).mean() > 0.002
    # The ego footprint in the centre is an occupied vehicle.
    assert (x[:, 0, 62:66, 62:66] == STORAGE_SCALE).all()
    assert (x[:, CHANNEL_INDEX["vehicle"], 62:66, 62:66] == STORAGE_SCALE).all()


def test_same_seed_same_bytes() -> None:
    a = generate_evidential_sequence(np.random.default_rng(7), 6)
    b = generate_evidential_sequence(np.random.default_rng(7), 6)
    c = generate_evidential_sequence(np.random.default_rng(8), 6)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_all_six_classes_over_a_few_sequences() -> None:
    seeds = np.random.SeedSequence(2024).spawn(24)
    present = np.zeros(len(SEMANTIC_CLASSES), bool)
    cells = np.zeros(len(SEMANTIC_CLASSES))
    for s in seeds:
        x = generate_evidential_sequence(np.random.default_rng(s), 20)
        counts = (x[:, 1:] == STORAGE_SCALE).sum(axis=(0, 2, 3))
        present |= counts > 0
        cells += counts
    assert present.all(), dict(zip(SEMANTIC_CLASSES, cells.tolist()))
    frac = dict(zip(SEMANTIC_CLASSES, cells / cells.sum()))
    # Realistic proportions (Table 5.1 of the study): free / unknown dominate, VRUs are rare.
    assert frac["free"] > 0.2 and frac["unknown"] > 0.3
    assert frac["pedestrian"] < 0.005 and frac["cyclist"] < 0.005
    assert frac["vehicle"] > frac["pedestrian"] and frac["static"] > frac["cyclist"]


def test_scene_agents_never_overlap() -> None:
    p = EvidentialWorldParams()
    t = np.arange(-5, 30) * 0.1
    for seed in range(4):
        scene = sample_scene(np.random.default_rng(seed), t, p)
        assert set(np.unique(scene.labels).tolist()) <= {VEHICLE, PEDESTRIAN, CYCLIST}
        ego = (scene.ego, p.ego_length, p.ego_width, False)
        agents = [
            (scene.poses[i], *scene.sizes[i], bool(scene.is_disc[i]))
            for i in range(len(scene.labels))
        ]
        for i, a in enumerate(agents):
            assert not _collides(a, ego)
            for b in agents[i + 1 :]:
                assert not _collides(a, b)


def test_moving_ego_and_parameters() -> None:
    # An empty, static world but a moving ego: only buildings, no agents.
    x = generate_evidential_sequence(
        np.random.default_rng(3),
        5,
        pedestrian_rate=0.0,
        crossing_rate=0.0,
        cyclist_rate=0.0,
        follower_prob=0.0,
        overtaker_prob=0.0,
        turn_off_prob=0.0,
        traffic_gap=[1000.0, 1000.0],
        parking_prob=0.0,
        ego_speed=[10.0, 10.0],
        grid_size=64,
        cell_size=0.5,
        resample="bilinear",
    )
    assert x.shape == (5, 7, 64, 64)
    assert not (x[:, CHANNEL_INDEX["pedestrian"]] | x[:, CHANNEL_INDEX["cyclist"]]).any()
    with pytest.raises(ConfigError, match="unknown evidential world parameter"):
        generate_evidential_sequence(np.random.default_rng(0), 3, wings=2)
    with pytest.raises(ConfigError, match="cyclist_rate"):
        EvidentialWorldParams(cyclist_rate=-1.0)
    with pytest.raises(ConfigError, match="lane_width"):
        EvidentialWorldParams(lane_width=(4.0, 3.0))
    with pytest.raises(ConfigError):
        generate_evidential_sequence(np.random.default_rng(0), 0)


# ---------------------------------------------------------------- poses, flow and instances
def _box_mask(pose_in_ego: np.ndarray, length: float, width: float) -> np.ndarray:
    """Cells of a 64 x 64, 1/3 m grid whose centre lies in a box given in the ego frame."""
    from ogm_lightning.data.geometry import rectangle_mask

    return rectangle_mask(length, width, grid_size=64, cell_size=1 / 3, pose=pose_in_ego)


@pytest.mark.parametrize(
    ("ego_prev", "ego", "box_prev", "box", "expected"),
    [
        # a box moving 1 m per frame along x, the ego standing: 3 cells of flow at 1/3 m
        ((0, 0, 0), (0, 0, 0), (4, 2, 0), (5, 2, 0), (3.0, 0.0)),
        # the box moving 1 m towards -y (the ego's right): 3 cells towards larger rows
        ((0, 0, 0), (0, 0, 0), (4, 2, 0), (4, 1, 0), (0.0, 3.0)),
        # ego and box both driving 1 m along x: the box stays put in the ego-centred grid
        ((0, 0, 0), (1, 0, 0), (4, 2, 0), (5, 2, 0), (0.0, 0.0)),
    ],
)
def test_objects_flow_known_motion(ego_prev, ego, box_prev, box, expected) -> None:
    from ogm_lightning.data.worlds.evidential.flow import objects_flow

    ego_prev, ego, box_prev, box = (np.array(v, float) for v in (ego_prev, ego, box_prev, box))
    flow, inst = objects_flow(
        ego_prev, ego, [(box_prev, box, 3.0, 2.0, False)], grid_size=64, cell_size=1 / 3
    )
    on = _box_mask(box - [*ego[:2], 0], 3.0, 2.0)
    np.testing.assert_array_equal(inst, on.astype(np.uint16))
    np.testing.assert_allclose(flow[0][on], expected[0], atol=1e-6)
    np.testing.assert_allclose(flow[1][on], expected[1], atol=1e-6)
    # off the box: the static world, moved by the ego alone (-3 columns per metre driven)
    ego_dx = (ego - ego_prev)[0]
    np.testing.assert_allclose(flow[0][~on], -3.0 * ego_dx, atol=1e-6)
    np.testing.assert_allclose(flow[1][~on], 0.0, atol=1e-6)


def test_objects_flow_rotation_against_the_footprints() -> None:
    """A turning, rotating ego and a turning disc and box: every object cell of frame t, moved
    back by its flow, lands in that object's footprint at t - 1 (drawn independently in t - 1's
    grid), and off objects the flow is :func:`ego_flow` of the poses."""
    from ogm_lightning.data.format import ego_flow
    from ogm_lightning.data.geometry import relative_pose, to_local
    from ogm_lightning.data.worlds.evidential.flow import objects_flow

    ego_prev, ego = np.array([0.0, 0.0, 0.3]), np.array([0.8, 0.4, 0.45])
    box_prev, box = np.array([4.0, 3.0, 1.0]), np.array([4.5, 3.6, 1.3])
    disc_prev, disc = np.array([-3.0, -2.0, 0.0]), np.array([-2.2, -2.5, 0.0])
    objects = [(box_prev, box, 3.0, 1.5, False), (disc_prev, disc, 1.2, 1.2, True)]
    flow, inst = objects_flow(ego_prev, ego, objects, grid_size=64, cell_size=1 / 3)
    rows, cols = np.nonzero(inst)
    back_r = rows + 0.5 - flow[1, rows, cols]
    back_c = cols + 0.5 - flow[0, rows, cols]
    # the object's points at t - 1 in t - 1's ego frame: x = (col - 32) / 3, y = (32 - row) / 3
    pts = np.stack([(back_c - 32) / 3, (32 - back_r) / 3], axis=-1)
    for k, (prev, _now, length, width, disc_) in enumerate(objects):
        sel = inst[rows, cols] == k + 1
        assert sel.sum() > 5
        local_pose = relative_pose(ego_prev, prev)
        q = to_local(pts[sel], local_pose)
        if disc_:
            assert (np.hypot(q[:, 0], q[:, 1]) <= length / 2 + 1e-6).all()
        else:
            assert (np.abs(q[:, 0]) <= length / 2 + 1e-6).all()
            assert (np.abs(q[:, 1]) <= width / 2 + 1e-6).all()
    # the footprints at t, drawn by brute force over every cell centre of t's grid
    rr, cc = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5, indexing="ij")
    centres = np.stack([(cc - 32) / 3, (32 - rr) / 3], axis=-1)
    for k, (_prev, now, length, width, disc_) in enumerate(objects):
        q = to_local(centres, relative_pose(ego, now))
        if disc_:
            want = np.hypot(q[..., 0], q[..., 1]) <= length / 2
        else:
            want = (np.abs(q[..., 0]) <= length / 2) & (np.abs(q[..., 1]) <= width / 2)
        np.testing.assert_array_equal(inst == k + 1, want)
    static = inst == 0
    np.testing.assert_allclose(
        flow[:, static], ego_flow(ego_prev, ego, (64, 64), 1 / 3)[:, static], atol=1e-4
    )


def test_recording_poses_flow_and_instances() -> None:
    from ogm_lightning.data.format import ego_flow
    from ogm_lightning.data.worlds import WORLDS

    rec = WORLDS["evidential"](np.random.default_rng(2), 8, flow=True)
    np.testing.assert_array_equal(
        rec.grids, generate_evidential_sequence(np.random.default_rng(2), 8)
    )
    p = EvidentialWorldParams()
    t = (np.arange(8 + p.warmup_frames) - p.warmup_frames) * 0.1
    scene = sample_scene(np.random.default_rng(2), t, p)  # the first draws of the recording
    np.testing.assert_allclose(rec.poses, scene.ego[p.warmup_frames :], atol=1e-12)
    assert rec.poses.dtype == np.float64 and (np.abs(rec.poses[:, 2]) < np.pi).all()
    assert rec.flow.shape == (8, 2, 128, 128) and rec.instances.shape == (8, 128, 128)
    assert rec.instances.max() >= 1
    for k in range(1, 8):
        own = rec.flow[k] - ego_flow(rec.poses[k - 1], rec.poses[k], (128, 128), 1 / 3)
        # the objects' own motion: none off objects
        assert np.abs(own[:, rec.instances[k] == 0]).max() < 1e-3
    # parked vehicles (the first ids) have no motion of their own
    parked = (rec.instances[5] >= 1) & (rec.instances[5] <= len(scene.parked))
    own = rec.flow[5] - ego_flow(rec.poses[4], rec.poses[5], (128, 128), 1 / 3)
    assert np.abs(own[:, parked]).max(initial=0.0) < 1e-3
