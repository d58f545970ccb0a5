"""The evidential traffic world: an ego vehicle on a street, a simulated 2-D LiDAR, and
Dempster–Shafer grids with semantic channels, like the study's Waymo-derived data.

Scene (world frame: the street runs along ``+x``, its centre line is ``y = 0``, right-hand traffic)
----------------------------------------------------------------------------------------------------
From the centre line outward on each side: 1–2 driving lanes, an optional parking lane with parked
vehicles, a sidewalk with poles and trees on its curb side, and building fronts (with gaps, fences
and an occasional side street). The ego drives in an eastbound lane (``-y`` side) at a varying speed,
sometimes changing lanes. Other vehicles drive in both directions at their own speeds: platoons per
lane, vehicles following the ego in its lane, vehicles overtaking the ego through the other lane and
vehicles turning off into a side street. Pedestrians walk along the sidewalks (some stand) and a few
cross the street on RRT* paths around parked cars (as in the toy world); cyclists ride at the road
edge. Every object carries its class; agents that would collide are removed from the whole sequence
(the ego wins, then parked cars, pedestrians, cyclists, moving vehicles in order of creation), so
objects never overlap and never pop in or out.

Sensing and fusion
------------------
Per frame a 360° LiDAR on the ego (:class:`~ogm_lightning.data.lidar.Lidar2D`) is cast against every
shape; the returns are fused by :class:`~ogm_lightning.data.evidential.EvidentialFuser` (discount,
Dempster's rule, pignistic occupancy, semantic decision rule, ego footprint painted ``vehicle``).
``warmup_frames`` scans are fused before the first emitted frame so that frame already shows the
accumulated evidence of a short history instead of a single scan.

Class frequencies follow the spirit of the study's Table 5.1 (Waymo): free space and unknown cover
most cells, vehicles and static objects a few percent, pedestrians and cyclists are rare
(pedestrians appear in roughly half of the sequences, cyclists in a fifth; cyclists are about three
times as frequent as in Waymo so that a 50-sequence data set reliably contains the class).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, DEFAULT_EGO_FOOTPRINT_M
from ogm_lightning.data.evidential import (
    CYCLIST,
    PEDESTRIAN,
    STATIC,
    VEHICLE,
    EvidentialFuser,
    to_storage,
)
from ogm_lightning.data.lidar import Lidar2D, LidarConfig, Shapes, discs, rectangles, walls
from ogm_lightning.data.rrt import interpolate_path, rrt_star
from ogm_lightning.data.worlds._params import coerce_ranges, param_error
from ogm_lightning.errors import ConfigError

__all__ = [
    "EvidentialWorldParams",
    "EvidentialScene",
    "sample_scene",
    "generate_evidential_sequence",
]


@dataclass(frozen=True)
class EvidentialWorldParams:
    """Parameters of the evidential traffic world. Lengths in metres, speeds in m/s, ranges
    ``(lo, hi)`` sampled uniformly (integer ranges inclusive), rates are Poisson means per sequence.

    Attributes:
        lanes_per_direction: driving lanes each way (integer range).
        lane_width: width of a driving lane.
        parking_prob: probability that a side of the street has a parking lane.
        parking_fill: fraction of a parking lane's length taken by parked vehicles.
        sidewalk_width: sidewalk width.
        building_setback: distance from the sidewalk's outer edge to the building fronts.
        building_length: length of a building front along the street.
        building_gap: gap between buildings (a gap of at least 2 m gets a fence with
            probability ``fence_prob``).
        fence_prob: probability that a building gap is closed by a fence (a wall segment).
        hedge_prob: probability that an unfenced building gap holds a row of bushes.
        side_street_prob: probability of a side street (a junction) in the scene.
        side_street_width: width of a side street.
        pole_spacing: distance between poles / trees on the curb side of the sidewalk.
        ego_speed: initial ego speed.
        ego_max_accel: bound of the ego's (piecewise constant) acceleration, m/s².
        ego_lane_change_prob: probability of an ego lane change (two-lane roads only).
        traffic_gap: gap between consecutive vehicles of a lane platoon (bumper to bumper).
        traffic_speed: base speed of a lane platoon.
        follower_prob: probability of a vehicle ahead of / behind the ego in its lane.
        overtaker_prob: probability of a vehicle overtaking the ego via the other lane.
        turn_off_prob: per side street direction, probability that a vehicle turns into it.
        truck_prob: probability that a moving vehicle is a truck / bus.
        pedestrian_rate: groups of pedestrians walking on the sidewalks near the ego.
        pedestrian_group: people per sidewalk group (integer range).
        standing_prob: probability that a sidewalk pedestrian stands still.
        crossing_rate: pedestrians crossing the street.
        walking_speed: pedestrian speed.
        cyclist_rate: cyclists at the road edge near the ego.
        cyclist_speed: cyclist speed.
        angular_resolution_deg, max_range, range_noise_std, dropout: LiDAR (see
            :class:`~ogm_lightning.data.lidar.LidarConfig`).
        occupied_mass, free_mass, discount_factor: evidential sensor model and ageing.
        resample: carrying the grid between frames: ``"nearest"`` or ``"bilinear"``.
        warmup_frames: scans fused before the first emitted frame.
        ego_length, ego_width: ego footprint (painted ``vehicle``).
        rrt_max_iter: RRT* budget of a crossing path.
    """

    lanes_per_direction: tuple[int, int] = (1, 2)
    lane_width: tuple[float, float] = (3.2, 3.7)
    parking_prob: float = 0.6
    parking_fill: tuple[float, float] = (0.3, 0.85)
    sidewalk_width: tuple[float, float] = (2.0, 4.5)
    building_setback: tuple[float, float] = (0.0, 4.0)
    building_length: tuple[float, float] = (6.0, 30.0)
    building_gap: tuple[float, float] = (0.0, 10.0)
    fence_prob: float = 0.4
    hedge_prob: float = 0.5
    side_street_prob: float = 0.4
    side_street_width: tuple[float, float] = (8.0, 12.0)
    pole_spacing: tuple[float, float] = (8.0, 25.0)
    ego_speed: tuple[float, float] = (0.0, 14.0)
    ego_max_accel: float = 1.5
    ego_lane_change_prob: float = 0.15
    traffic_gap: tuple[float, float] = (6.0, 45.0)
    traffic_speed: tuple[float, float] = (5.0, 15.0)
    follower_prob: float = 0.6
    overtaker_prob: float = 0.5
    turn_off_prob: float = 0.5
    truck_prob: float = 0.1
    pedestrian_rate: float = 0.8
    pedestrian_group: tuple[int, int] = (1, 3)
    standing_prob: float = 0.2
    crossing_rate: float = 0.15
    walking_speed: tuple[float, float] = (0.9, 1.7)
    cyclist_rate: float = 0.25
    cyclist_speed: tuple[float, float] = (3.0, 7.0)
    angular_resolution_deg: float = 0.5
    max_range: float = 35.0
    range_noise_std: float = 0.03
    dropout: float = 0.01
    occupied_mass: float = 0.95
    free_mass: float = 0.95
    discount_factor: float = 0.9
    resample: str = "nearest"
    warmup_frames: int = 5
    ego_length: float = DEFAULT_EGO_FOOTPRINT_M[0]
    ego_width: float = DEFAULT_EGO_FOOTPRINT_M[1]
    rrt_max_iter: int = 150

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> ConfigError:
            return param_error(self, "evidential", name, expected)

        coerce_ranges(self, "evidential")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(f.default, tuple):
                continue
            if f.name.endswith("_prob") or f.name == "dropout":
                if not 0.0 <= v <= 1.0:
                    raise bad(f.name, "a probability in [0, 1]")
            elif f.name.endswith("_rate") and v < 0:
                raise bad(f.name, "a rate >= 0")
        if self.lanes_per_direction[0] < 1 or self.lanes_per_direction[1] > 3:
            raise bad("lanes_per_direction", "a range within [1, 3]")
        for name in (
            "lane_width",
            "building_length",
            "side_street_width",
            "pole_spacing",
            "walking_speed",
            "cyclist_speed",
            "traffic_speed",
        ):
            if getattr(self, name)[0] <= 0:
                raise bad(name, "a range of positive values")
        if self.resample not in ("nearest", "bilinear"):
            raise bad("resample", "'nearest' or 'bilinear'")
        if self.warmup_frames < 0 or self.rrt_max_iter < 1:
            raise ConfigError("warmup_frames must be >= 0 and rrt_max_iter >= 1")
        if self.ego_length <= 0 or self.ego_width <= 0:
            raise ConfigError("ego_length and ego_width must be > 0")
        LidarConfig(self.angular_resolution_deg, self.max_range, self.range_noise_std, self.dropout)

    def ego_footprint(self) -> tuple[float, float]:
        """The ego vehicle's ``(length, width)`` in metres (written to the manifest's ``ego``)."""
        return (float(self.ego_length), float(self.ego_width))


# ------------------------------------------------------------------------------------------------
# Scene description
# ------------------------------------------------------------------------------------------------


@dataclass
class EvidentialScene:
    """A sampled scene: static shapes plus agent trajectories over ``T`` time steps.

    Attributes:
        static: shapes that never move (buildings, fences, poles, parked vehicles).
        ego: ``(T, 3)`` ego poses ``(x, y, yaw)``.
        poses: ``(A, T, 3)`` agent poses.
        sizes: ``(A, 2)`` length and width (discs: diameter twice).
        is_disc: ``(A,)`` pedestrians are discs, the rest oriented rectangles.
        labels: ``(A,)`` class codes.
        parked: ``(P, 5)`` parked vehicles ``(x, y, yaw, length, width)`` (also in ``static``).
    """

    static: Shapes
    ego: np.ndarray
    poses: np.ndarray
    sizes: np.ndarray
    is_disc: np.ndarray
    labels: np.ndarray
    parked: np.ndarray

    def shapes_at(self, k: int) -> Shapes:
        """All shapes at time step ``k``."""
        parts = [self.static]
        rect = ~self.is_disc
        if rect.any():
            p, s = self.poses[rect, k], self.sizes[rect]
            parts.append(rectangles(p[:, 0], p[:, 1], p[:, 2], s[:, 0], s[:, 1], self.labels[rect]))
        if self.is_disc.any():
            p, s = self.poses[self.is_disc, k], self.sizes[self.is_disc]
            parts.append(discs(p[:, 0], p[:, 1], s[:, 0] / 2, self.labels[self.is_disc]))
        return Shapes.concat(parts)


class _Agents:
    """Accumulates candidate agents in priority order."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.poses: list[np.ndarray] = []
        self.sizes: list[tuple[float, float]] = []
        self.is_disc: list[bool] = []
        self.labels: list[int] = []

    def add(
        self, poses: np.ndarray, length: float, width: float, label: int, disc: bool = False
    ) -> None:
        self.poses.append(np.asarray(poses, dtype=np.float64).reshape(self.steps, 3))
        self.sizes.append((length, width))
        self.is_disc.append(disc)
        self.labels.append(label)


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _ui(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(int(r[0]), int(r[1]) + 1))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _speed_profile(
    rng: np.random.Generator, t: np.ndarray, v0: float, max_accel: float, v_max: float
) -> np.ndarray:
    """Piecewise-constant acceleration (one random switch), speeds clipped to ``[0, v_max]``."""
    a1, a2 = rng.uniform(-max_accel, max_accel, 2)
    t_switch = rng.uniform(t[0], t[-1]) if len(t) > 1 else t[0]
    acc = np.where(t < t_switch, a1, a2)
    dt = np.diff(t, prepend=t[0])
    return np.clip(v0 + np.cumsum(acc * dt), 0.0, v_max)


def _integrate(v: np.ndarray, t: np.ndarray, x0: float = 0.0) -> np.ndarray:
    dt = np.diff(t)
    return x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


def _heading_from_xy(x: np.ndarray, y: np.ndarray, default: float) -> np.ndarray:
    """Yaw along a trajectory (central differences); ``default`` where it barely moves."""
    dx, dy = np.gradient(x), np.gradient(y)
    moving = np.hypot(dx, dy) > 1e-3
    yaw = np.where(moving, np.arctan2(dy, dx), np.nan)
    if np.isnan(yaw).all():
        return np.full_like(x, default)
    # Hold the last heading while stopped.
    idx = np.where(moving, np.arange(len(x)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(moving))
    idx[:first] = first
    return yaw[idx]


def _follow_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses ``(T, 3)`` at arc lengths ``s`` along a dense polyline ``(K, 2)`` (metres)."""
    pts = interpolate_path(path, s)
    ahead = interpolate_path(path, s + 0.25)
    behind = interpolate_path(path, s - 0.25)
    yaw = np.arctan2(ahead[:, 1] - behind[:, 1], ahead[:, 0] - behind[:, 0])
    return np.column_stack([pts, yaw])


def _arc(centre: np.ndarray, radius: float, a0: float, a1: float, step: float = 0.25) -> np.ndarray:
    n = max(2, int(np.ceil(abs(a1 - a0) * radius / step)) + 1)
    a = np.linspace(a0, a1, n)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def _agent_circles(poses: np.ndarray, length: float, width: float, disc: bool) -> np.ndarray:
    """Cover an agent's footprint with circles: ``(T, C, 3)`` ``(x, y, r)``."""
    if disc:
        return np.concatenate(
            [poses[:, None, :2], np.full((len(poses), 1, 1), length / 2)], axis=-1
        )
    n = max(1, int(np.ceil(length / width)))
    offs = (np.arange(n) + 0.5) / n * length - length / 2
    r = np.hypot(length / (2 * n), width / 2)  # circumscribes each slice: never misses an overlap
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * offs[None, :]
    y = poses[:, 1:2] + s * offs[None, :]
    return np.stack([x, y, np.full_like(x, r)], axis=-1)


def _rect_overlap(
    p1: np.ndarray, s1: tuple[float, float], p2: np.ndarray, s2: tuple[float, float]
) -> np.ndarray:
    """Separating-axis test of two oriented rectangles over time: ``(T,)`` bool."""

    def axes(p: np.ndarray) -> list[np.ndarray]:
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        return [np.stack([c, s], -1), np.stack([-s, c], -1)]

    d = p2[:, :2] - p1[:, :2]
    a1, a2 = axes(p1), axes(p2)
    overlap = np.ones(len(p1), bool)
    for ax in a1 + a2:
        r1 = s1[0] / 2 * np.abs((a1[0] * ax).sum(-1)) + s1[1] / 2 * np.abs((a1[1] * ax).sum(-1))
        r2 = s2[0] / 2 * np.abs((a2[0] * ax).sum(-1)) + s2[1] / 2 * np.abs((a2[1] * ax).sum(-1))
        overlap &= np.abs((d * ax).sum(-1)) <= r1 + r2
    return overlap


def _collides(a: tuple, b: tuple) -> bool:
    """Whether two agents ``(poses, length, width, disc)`` overlap at any time step."""
    (pa, la, wa, da), (pb, lb, wb, db) = a, b
    ca, cb = _agent_circles(pa, la, wa, da), _agent_circles(pb, lb, wb, db)
    d = np.hypot(ca[:, :, None, 0] - cb[:, None, :, 0], ca[:, :, None, 1] - cb[:, None, :, 1])
    close = (d < ca[:, :, None, 2] + cb[:, None, :, 2]).any(axis=(1, 2))
    if not close.any():
        return False
    if da or db:
        return True  # circles are exact for discs, and conservative enough for a disc vs a car
    return bool(_rect_overlap(pa[close], (la, wa), pb[close], (lb, wb)).any())


def _resolve_collisions(agents: list[tuple], fixed: list[tuple]) -> list[int]:
    """Indices of ``agents`` kept: each must not overlap ``fixed`` nor any earlier kept agent."""
    kept: list[int] = []
    for i, a in enumerate(agents):
        # Cheap reject: trajectories whose bounding boxes are far apart cannot touch.
        lo_a = a[0][:, :2].min(0) - max(a[1], a[2])
        hi_a = a[0][:, :2].max(0) + max(a[1], a[2])
        ok = True
        for b in fixed + [agents[j] for j in kept]:
            lo_b = b[0][:, :2].min(0) - max(b[1], b[2])
            hi_b = b[0][:, :2].max(0) + max(b[1], b[2])
            if (lo_a > hi_b).any() or (lo_b > hi_a).any():
                continue
            if _collides(a, b):
                ok = False
                break
        if ok:
            kept.append(i)
    return kept


def sample_scene(
    rng: np.random.Generator, t: np.ndarray, p: EvidentialWorldParams
) -> EvidentialScene:
    """Sample a scene whose agents move over the times ``t`` (seconds, ``(T,)``)."""
    steps = len(t)
    n_lanes = _ui(rng, p.lanes_per_direction)
    lane_w = _u(rng, p.lane_width)
    road_half = n_lanes * lane_w

    # --- ego ------------------------------------------------------------------------------------
    v_max = 16.0
    ego_v = _speed_profile(rng, t, _u(rng, p.ego_speed), p.ego_max_accel, v_max)
    ego_x = _integrate(ego_v, t)
    ego_x -= np.interp(0.0, t, ego_x)  # x = 0 at the first emitted frame
    ego_lane = int(rng.integers(n_lanes))  # 0 = next to the centre line
    lane_y = [-(i + 0.5) * lane_w for i in range(n_lanes)]  # eastbound lanes (-y side)
    ego_y = np.full(steps, lane_y[ego_lane])
    if n_lanes > 1 and rng.random() < p.ego_lane_change_prob and ego_v.mean() > 3.0:
        target = ego_lane + (1 if ego_lane == 0 else -1)
        t0 = rng.uniform(t[0] - 2.0, t[-1] - 1.0)
        ego_y = lane_y[ego_lane] + (lane_y[target] - lane_y[ego_lane]) * _smoothstep((t - t0) / 5.0)
    ego = np.column_stack([ego_x, ego_y, _heading_from_xy(ego_x, ego_y, 0.0)])

    x_lo, x_hi = ego_x.min() - 50.0, ego_x.max() + 50.0

    # --- static layout per side -----------------------------------------------------------------
    side_streets: list[tuple[float, float, int]] = []  # (x centre, width, side sign)
    if rng.random() < p.side_street_prob:
        xs = rng.uniform(ego_x[0] - 10.0, ego_x[-1] + 35.0)
        ws = _u(rng, p.side_street_width)
        sides = [int(rng.choice([-1, 1]))] if rng.random() < 0.6 else [-1, 1]
        side_streets = [(xs, ws, sgn) for sgn in sides]

    def in_side_street(x: np.ndarray | float, sgn: int, margin: float = 0.0) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        out = np.zeros(x.shape, bool)
        for xs, ws, s in side_streets:
            if s == sgn:
                out |= np.abs(x - xs) < ws / 2 + margin
        return out

    static_parts: list[Shapes] = []
    parked: list[tuple[float, float, float, float, float]] = []
    sidewalk_y: dict[int, tuple[float, float]] = {}  # side -> (inner edge, outer edge) |y|
    front_y: dict[int, float] = {}  # side -> |y| of the building fronts
    for sgn in (-1, 1):
        parking = rng.random() < p.parking_prob
        curb = road_half + (2.2 if parking else 0.0)
        sw = _u(rng, p.sidewalk_width)
        sidewalk_y[sgn] = (curb, curb + sw)
        front = curb + sw + _u(rng, p.building_setback)
        front_y[sgn] = front
        if parking:
            fill = _u(rng, p.parking_fill)
            x = x_lo + rng.uniform(0.0, 8.0)
            while x < x_hi:
                length = rng.uniform(3.9, 5.2)
                mean_gap = length * (1 - fill) / max(fill, 1e-3)
                cx = x + length / 2
                if not in_side_street(cx, sgn, margin=length / 2 + 1.5):
                    parked.append(
                        (
                            cx,
                            sgn * (road_half + 1.1) + rng.normal(0, 0.1),
                            (0.0 if rng.random() < 0.5 else np.pi) + rng.normal(0, 0.03),
                            length,
                            rng.uniform(1.75, 2.0),
                        )
                    )
                x += length + 0.8 + rng.exponential(mean_gap)
        # Buildings (deep rectangles: their side walls line the side streets) and fences.
        x = x_lo - rng.uniform(0.0, 20.0)
        fronts, depths, xs0, xs1 = [], [], [], []
        while x < x_hi + 20.0:
            length = _u(rng, p.building_length)
            a, b = x, x + length
            for xs, ws, s in side_streets:
                if s == sgn and a < xs + ws / 2 and b > xs - ws / 2:
                    if a < xs - ws / 2:
                        b = xs - ws / 2
                    else:
                        a = max(a, xs + ws / 2)
            if b - a > 1.0:
                xs0.append(a)
                xs1.append(b)
                fronts.append(front + rng.normal(0, 0.3))
                depths.append(rng.uniform(8.0, 15.0))
            gap = _u(rng, p.building_gap)
            if gap >= 2.0 and not in_side_street(b + gap / 2, sgn, 1.0):
                fy = sgn * (front + rng.uniform(-0.3, 0.3))
                if rng.random() < p.fence_prob:
                    static_parts.append(walls(np.array([[[b, fy], [b + gap, fy]]]), STATIC))
                elif rng.random() < p.hedge_prob:
                    n_b = max(1, int(gap / 1.2))
                    bx = b + (np.arange(n_b) + 0.5) * gap / n_b + rng.normal(0, 0.15, n_b)
                    br = rng.uniform(0.4, 0.7, n_b)
                    static_parts.append(
                        discs(bx, fy + sgn * br + rng.normal(0, 0.1, n_b), br, STATIC)
                    )
            x = x + length + gap
        if xs0:
            a, b, f, d = (np.array(v) for v in (xs0, xs1, fronts, depths))
            cy = sgn * (f + d / 2)
            static_parts.append(rectangles((a + b) / 2, cy, 0.0, b - a, d, STATIC))
        # Poles (thin) and trees (thicker) on the curb side of the sidewalk.
        px = x_lo + rng.uniform(0.0, 10.0)
        poles = []
        while px < x_hi:
            if not in_side_street(px, sgn, margin=1.0):
                r = rng.uniform(0.08, 0.2) if rng.random() < 0.6 else rng.uniform(0.25, 0.5)
                poles.append((px, sgn * (curb + 0.5 + rng.uniform(0, 0.2)), r))
            px += _u(rng, p.pole_spacing)
        if poles:
            pa = np.array(poles)
            static_parts.append(discs(pa[:, 0], pa[:, 1], pa[:, 2], STATIC))
    parked_arr = np.array(parked, dtype=np.float64).reshape(-1, 5)
    if len(parked_arr):
        static_parts.append(rectangles(*parked_arr.T, VEHICLE))

    # --- agents, in priority order ----------------------------------------------------------------
    agents = _Agents(steps)
    span = t[-1] - t[0]

    def near_ego_x(spread: float) -> float:
        k = int(rng.integers(steps))
        return float(ego_x[k] + rng.uniform(-spread, spread))

    # Groups of pedestrians walking / standing on the sidewalks near the ego.
    for _ in range(int(rng.poisson(p.pedestrian_rate))):
        sgn = int(rng.choice([-1, 1]))
        inner, outer = sidewalk_y[sgn]
        v = (
            0.0
            if rng.random() < p.standing_prob
            else _u(rng, p.walking_speed) * rng.choice([-1.0, 1.0])
        )
        xg = near_ego_x(25.0) - v * span / 2
        for m in range(_ui(rng, p.pedestrian_group)):
            # Members side by side across the sidewalk, or one behind the other when it is narrow.
            y = sgn * rng.uniform(inner + 0.9, max(inner + 0.9, outer - 0.4))
            x = xg + 0.9 * m * rng.choice([-1.0, 1.0]) + v * (t - t[0])
            d = rng.uniform(0.45, 0.65)
            yaw = np.full(steps, 0.0 if v >= 0 else np.pi)
            agents.add(np.column_stack([x, np.full(steps, y), yaw]), d, d, PEDESTRIAN, disc=True)

    # Pedestrians crossing the street on an RRT* path around parked cars and poles.
    for _ in range(int(rng.poisson(p.crossing_rate))):
        sgn = int(rng.choice([-1, 1]))
        xc = near_ego_x(15.0)
        y0 = sgn * (sidewalk_y[sgn][0] + 1.0)
        y1 = -sgn * (sidewalk_y[-sgn][0] + 1.0)
        start = np.array([xc + rng.uniform(-4, 4), y0])
        goal = np.array([xc + rng.uniform(-4, 4), y1])
        near_parked = (
            parked_arr[np.abs(parked_arr[:, 0] - xc) < 20.0] if len(parked_arr) else parked_arr
        )

        def is_free(pts: np.ndarray, obs: np.ndarray = near_parked) -> np.ndarray:
            if not len(obs):
                return np.ones(len(pts), bool)
            dx = pts[:, None, 0] - obs[None, :, 0]
            dy = pts[:, None, 1] - obs[None, :, 1]
            c, s = np.cos(obs[:, 2]), np.sin(obs[:, 2])
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            inside = (np.abs(lx) < obs[:, 3] / 2 + 0.5) & (np.abs(ly) < obs[:, 4] / 2 + 0.5)
            return ~inside.any(axis=1)

        lo = np.minimum(start, goal) - np.array([8.0, 0.5])
        hi = np.maximum(start, goal) + np.array([8.0, 0.5])
        path = rrt_star(
            start,
            goal,
            is_free,
            rng,
            max_iter=p.rrt_max_iter,
            step=3.0,
            rewire_radius=6.0,
            edge_resolution=0.25,
            bounds=(lo[0], lo[1], hi[0], hi[1]),
        )
        if path is None:
            continue
        direction = rng.choice([-1.0, 1.0])
        path = np.vstack([path, goal + np.array([direction * 40.0, 0.0])])
        v = _u(rng, p.walking_speed)
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        crossing = float(np.linalg.norm(np.diff(path[:-1], axis=0), axis=1).sum())
        s0 = rng.uniform(-0.3 * crossing, 0.8 * crossing) - v * span / 2
        s = np.clip(s0 + v * (t - t[0]), 0.0, length)
        d = rng.uniform(0.45, 0.65)
        agents.add(_follow_path(path, s), d, d, PEDESTRIAN, disc=True)

    # Cyclists at the road edge, with the traffic.
    for _ in range(int(rng.poisson(p.cyclist_rate))):
        sgn = int(rng.choice([-1, 1], p=[0.65, 0.35]))  # more often on the ego's side
        heading = 0.0 if sgn < 0 else np.pi
        v = _u(rng, p.cyclist_speed)
        y = sgn * (road_half - 0.45)
        x0 = near_ego_x(20.0)
        x = x0 + np.cos(heading) * v * (t - t[0] - span / 2)
        agents.add(
            np.column_stack([x, np.full(steps, y), np.full(steps, heading)]), 1.8, 0.6, CYCLIST
        )

    def vehicle_size() -> tuple[float, float]:
        if rng.random() < p.truck_prob:
            return rng.uniform(7.0, 12.0), rng.uniform(2.3, 2.6)
        return rng.uniform(3.9, 5.2), rng.uniform(1.75, 2.05)

    # Vehicles ahead of / behind the ego in its lane, following its speed profile.
    for ahead in (True, False):
        if rng.random() < p.follower_prob:
            length, width = vehicle_size()
            gap = rng.uniform(4.0, 20.0) + (p.ego_length + length) / 2
            dv = rng.uniform(-1.0, 1.0)
            x = ego_x + (gap if ahead else -gap) + dv * (t - t[0])
            y = np.full(steps, lane_y[ego_lane])
            agents.add(np.column_stack([x, y, np.zeros(steps)]), length, width, VEHICLE)

    # A vehicle overtaking the ego through the neighbouring lane.
    if n_lanes > 1 and rng.random() < p.overtaker_prob:
        other = ego_lane + (1 if ego_lane == 0 else -1)
        length, width = vehicle_size()
        dv = rng.uniform(2.0, 6.0)
        rel0 = rng.uniform(-40.0, -5.0)
        rel = rel0 + dv * (t - t[0])
        x = ego_x + rel
        # It is in the ego lane when far behind / far ahead and in the other lane while passing.
        shift = _smoothstep((rel + 25.0) / 12.0) * (1.0 - _smoothstep((rel - 12.0) / 12.0))
        y = lane_y[ego_lane] + (lane_y[other] - lane_y[ego_lane]) * shift
        agents.add(np.column_stack([x, y, _heading_from_xy(x, y, 0.0)]), length, width, VEHICLE)

    # Vehicles turning off into a side street (right turn from the outer lane of their direction).
    for xs, ws, sgn in side_streets:
        if rng.random() >= p.turn_off_prob:
            continue
        length, width = vehicle_size()
        length = min(length, 5.2)
        direction = 1.0 if sgn < 0 else -1.0  # eastbound turns right into -y, westbound into +y
        y_lane = sgn * (n_lanes - 0.5) * lane_w
        x_street_lane = xs - direction * ws / 4  # the side street's lane leading away
        # The arc must end before the building fronts so the car never cuts a corner.
        r = min(rng.uniform(4.5, 7.0), front_y[sgn] - abs(y_lane) - 0.5)
        x_turn = x_street_lane - direction * r  # where the arc starts
        centre = np.array([x_turn, y_lane + sgn * r])
        if direction > 0:
            a0, a1 = np.pi / 2, 0.0
        else:
            a0, a1 = -np.pi / 2, -np.pi
        arc = _arc(centre, r, a0, a1)
        before = np.array([[x_turn - direction * 80.0, y_lane]])
        after = arc[-1] + np.array([0.0, sgn * 60.0])
        path = np.vstack([before, arc, after[None]])
        v = rng.uniform(4.0, 8.0)
        s_turn = 80.0
        t_turn = rng.uniform(t[0], t[-1] + 1.0)
        s = s_turn + v * (t - t_turn)
        agents.add(_follow_path(path, s), length, width, VEHICLE)

    # Lane platoons in every lane of both directions (the ego lane has its followers instead).
    for sgn in (-1, 1):
        heading = 0.0 if sgn < 0 else np.pi
        for lane in range(n_lanes):
            if sgn < 0 and lane == ego_lane:
                continue
            y = sgn * (lane + 0.5) * lane_w
            v_lane = _u(rng, p.traffic_speed)
            travel = v_lane * span
            lo = x_lo - (travel if sgn < 0 else 0.0)
            hi = x_hi + (travel if sgn > 0 else 0.0)
            x = lo + rng.uniform(0.0, 20.0)
            while x < hi:
                length, width = vehicle_size()
                v = v_lane * rng.uniform(0.92, 1.08)
                xs_ = x + length / 2 + np.cos(heading) * v * (t - t[0])
                agents.add(
                    np.column_stack([xs_, np.full(steps, y), np.full(steps, heading)]),
                    length,
                    width,
                    VEHICLE,
                )
                x += length + _u(rng, p.traffic_gap)

    # --- keep agents that stay clear of the ego, the parked cars and each other -------------------
    tuples = [
        (agents.poses[i], *agents.sizes[i], agents.is_disc[i]) for i in range(len(agents.poses))
    ]
    # Agents that never come near the grid are dropped before the pairwise checks (speed).
    reach = p.max_range + 15.0
    visible = [
        i for i, a in enumerate(tuples) if (np.hypot(*(a[0][:, :2] - ego[:, :2]).T) < reach).any()
    ]
    tuples = [tuples[i] for i in visible]
    fixed = [(ego, p.ego_length, p.ego_width, False)]
    fixed += [(np.tile(q[:3], (steps, 1)), q[3], q[4], False) for q in parked_arr]
    kept = [visible[i] for i in _resolve_collisions(tuples, fixed)]
    if kept:
        poses = np.stack([agents.poses[i] for i in kept])
        sizes = np.array([agents.sizes[i] for i in kept], dtype=np.float64)
        is_disc = np.array([agents.is_disc[i] for i in kept], bool)
        labels = np.array([agents.labels[i] for i in kept], np.int8)
    else:
        poses, sizes = np.zeros((0, steps, 3)), np.zeros((0, 2))
        is_disc, labels = np.zeros(0, bool), np.zeros(0, np.int8)
    return EvidentialScene(
        Shapes.concat(static_parts), ego, poses, sizes, is_disc, labels, parked_arr
    )


def generate_evidential_sequence(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 0.1,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    **params: Any,
) -> np.ndarray:
    """One sequence of the evidential traffic world (see the module docstring).

    Args:
        rng: the only source of randomness (same generator state → same bytes).
        num_frames: frames ``T`` emitted (after ``warmup_frames`` fused but not emitted).
        frame_interval: seconds between frames (0.1 s: 10 Hz).
        grid_size: grid side ``N`` in cells (ego-centred, see :mod:`ogm_lightning.data.geometry`).
        cell_size: metres per cell.
        **params: overrides of :class:`EvidentialWorldParams` fields.

    Returns:
        ``(T, 7, N, N)`` uint8 in the channel order of :data:`~ogm_lightning.channels.CHANNELS`:
        channel 0 is ``round(P(O) * 254)``, channels 1–6 one-hot 254 / 0.

    Raises:
        ConfigError: unknown or invalid parameter, or non-positive sizes.
    """
    if int(num_frames) < 1 or frame_interval <= 0 or cell_size <= 0 or int(grid_size) < 1:
        raise ConfigError(
            "evidential world: need num_frames >= 1, frame_interval > 0, cell_size > 0, grid_size >= 1; "
            f"got {num_frames}, {frame_interval}, {cell_size}, {grid_size}"
        )
    valid = [f.name for f in dataclasses.fields(EvidentialWorldParams)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown evidential world parameter(s) {', '.join(unknown)}; valid: {', '.join(valid)}"
        )
    p = EvidentialWorldParams(**params)
    n = int(grid_size)
    steps = int(num_frames) + p.warmup_frames
    t = (np.arange(steps) - p.warmup_frames) * float(frame_interval)
    scene = sample_scene(rng, t, p)
    lidar = Lidar2D(
        LidarConfig(p.angular_resolution_deg, p.max_range, p.range_noise_std, p.dropout)
    )
    fuser = EvidentialFuser(
        grid_size=n,
        cell_size=cell_size,
        discount_factor=p.discount_factor,
        occupied_mass=p.occupied_mass,
        free_mass=p.free_mass,
        max_range=p.max_range,
        resample=p.resample,  # type: ignore[arg-type]
        ego_footprint=p.ego_footprint(),
    )
    out = np.empty((int(num_frames), len(CHANNELS), n, n), dtype=np.uint8)
    for k in range(steps):
        ret = lidar.scan(scene.shapes_at(k), scene.ego[k], rng)
        scan = ret.to_scan()
        fuser.update(scan.points, scan.labels, pose=scene.ego[k], no_hit_angles=scan.no_hit_angles)
        if k >= p.warmup_frames:
            out[k - p.warmup_frames] = to_storage(fuser.channels())
    return out
