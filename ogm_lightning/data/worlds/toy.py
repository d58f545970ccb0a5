"""The study's synthetic "parked cars" world: a pedestrian crossing a road between parked vehicles.

Thesis section 4.1.4: 128x128 binary OGM sequences of a straight road (horizontal or vertical)
with a random number of parked vehicles (~40x25 cells) in its centre, static pedestrians (~4x4
cells) standing along the outer lines of the vehicles, and one dynamic pedestrian who starts
on one outer sidewalk and crosses between the vehicles to the other side along an RRT* path.

Layout across the road (drawn for a horizontal road, transposed for a vertical one), from the
centre line outward on each side::

    vehicle rows | static_offset | static pedestrians (curb strip) | ... | outer sidewalk lane

The dynamic pedestrian walks on the outer sidewalk lane, which lies beyond the curb strip, so
walking on along it after the crossing can never run into a static pedestrian. Every row of
vehicles leaves one common gap (the "crossing gap") so a crossing always exists; the other
gaps are random and may or may not be wide enough.

Choices where the study is silent:

* ``static`` channel: empty by default (the study's scenes hold nothing but vehicles and
  pedestrians, and parked cars are still the vehicle class). ``street_objects > 0`` adds small
  round objects (posts, bins) on the curb strip that fill the ``static`` channel.
* after arrival the pedestrian walks on along the outer sidewalk, away from where it came from,
  at the same speed (``after_arrival="walk_on"``, default; it may leave the grid), or stands
  still at the goal (``"stay"``). Walking on keeps every 10-frame window of a 30-frame
  sequence dynamic.
* sizes are in cells as in the study (so they do not change with ``cell_size``); only the
  walking speed is physical (m/s, converted with ``cell_size`` and ``frame_interval``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, STORAGE_DTYPE, STORAGE_SCALE
from ogm_lightning.data.raster import disc_mask, rect_mask, rect_masks
from ogm_lightning.data.rrt import interpolate_path, rrt_star
from ogm_lightning.data.worlds._params import coerce_ranges, param_error
from ogm_lightning.errors import ConfigError

__all__ = [
    "ToyWorldParams",
    "ToyScene",
    "sample_toy_scene",
    "render_toy_scene",
    "walker_positions",
    "generate_toy_sequence",
]

_ORIENTATIONS = ("random", "horizontal", "vertical")
_AFTER_ARRIVAL = ("walk_on", "stay")
_MAX_SCENE_ATTEMPTS = 8


@dataclass(frozen=True)
class ToyWorldParams:
    """Parameters of the parked-car world. Lengths in cells, ranges ``(lo, hi)`` sampled uniformly
    (integer ranges inclusive). The defaults reproduce the study's toy data set.

    Attributes:
        road_orientation: ``"random"`` (horizontal or vertical, 50/50), ``"horizontal"``, ``"vertical"``.
        road_shift: maximal offset of the road centre line from the grid centre.
        vehicle_rows: number of parallel rows of parked vehicles (integer range).
        vehicle_length: vehicle extent along the road.
        vehicle_width: vehicle extent across the road.
        vehicle_gap: free space between consecutive vehicles of a row.
        vehicle_jitter: maximal sideways offset of a vehicle from its row's centre line.
        row_gap: free space between adjacent rows (beyond the jitter allowance).
        crossing_gap: width of the gap that every row leaves at the same place, so a crossing
            always exists (must fit the widest pedestrian plus its clearance).
        static_pedestrians: static pedestrians per side (integer range).
        pedestrian_size: side of a pedestrian's square body (integer range, static and dynamic).
        static_offset: distance of a static pedestrian from the outer line of the vehicles.
        sidewalk_offset: distance of the outer sidewalk lane (the dynamic pedestrian's centre
            line at start and goal) from the outer line of the vehicles.
        crossing_spread: maximal along-road distance of start and goal from the crossing gap.
        walking_speed: dynamic pedestrian speed, m/s (constant within a sequence).
        after_arrival: ``"walk_on"`` along the sidewalk or ``"stay"`` at the goal.
        clearance: cells the dynamic pedestrian keeps from every obstacle.
        street_objects: round static objects per side on the curb strip (integer range; fills
            the ``static`` channel; ``(0, 0)`` as in the study).
        street_object_radius: their radius.
        rrt_max_iter: RRT* iteration budget (more gives straighter paths).
        rrt_step: RRT* steer length.
        rrt_rewire_radius: RRT* choose-parent / rewire neighbourhood.
        rrt_goal_bias: probability of sampling the goal.
    """

    road_orientation: str = "random"
    road_shift: float = 8.0
    vehicle_rows: tuple[int, int] = (1, 2)
    vehicle_length: tuple[float, float] = (37.0, 43.0)
    vehicle_width: tuple[float, float] = (23.0, 27.0)
    vehicle_gap: tuple[float, float] = (3.0, 24.0)
    vehicle_jitter: float = 1.0
    row_gap: tuple[float, float] = (0.0, 3.0)
    crossing_gap: tuple[float, float] = (12.0, 20.0)
    static_pedestrians: tuple[int, int] = (0, 4)
    pedestrian_size: tuple[int, int] = (3, 5)
    static_offset: tuple[float, float] = (1.0, 5.0)
    sidewalk_offset: tuple[float, float] = (14.0, 22.0)
    crossing_spread: float = 24.0
    walking_speed: tuple[float, float] = (1.2, 1.6)
    after_arrival: str = "walk_on"
    clearance: int = 1
    street_objects: tuple[int, int] = (0, 0)
    street_object_radius: tuple[float, float] = (1.0, 2.0)
    rrt_max_iter: int = 300
    rrt_step: float = 8.0
    rrt_rewire_radius: float = 16.0
    rrt_goal_bias: float = 0.1

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> ConfigError:
            return param_error(self, "toy", name, expected)

        coerce_ranges(self, "toy")
        if self.road_orientation not in _ORIENTATIONS:
            raise bad("road_orientation", f"one of {', '.join(_ORIENTATIONS)}")
        if self.after_arrival not in _AFTER_ARRIVAL:
            raise bad("after_arrival", f"one of {', '.join(_AFTER_ARRIVAL)}")
        for name in ("vehicle_length", "vehicle_width", "walking_speed", "street_object_radius"):
            if getattr(self, name)[0] <= 0:
                raise bad(name, "a range of positive values")
        if self.vehicle_rows[0] < 1 or self.pedestrian_size[0] < 1:
            raise bad("vehicle_rows" if self.vehicle_rows[0] < 1 else "pedestrian_size", "lo >= 1")
        if self.clearance < 0 or self.road_shift < 0 or self.crossing_spread < 0:
            raise ConfigError(
                "toy world parameters clearance, road_shift, crossing_spread must be >= 0, got "
                f"{self.clearance}, {self.road_shift}, {self.crossing_spread}"
            )
        if self.crossing_gap[0] < self.pedestrian_size[1] + 2 * self.clearance + 2:
            raise bad(
                "crossing_gap",
                f"lo >= largest pedestrian_size + 2 * clearance + 2 = "
                f"{self.pedestrian_size[1] + 2 * self.clearance + 2} so a crossing always exists",
            )
        if self.sidewalk_offset[0] < self.min_sidewalk_offset:
            raise bad(
                "sidewalk_offset",
                f"lo >= {self.min_sidewalk_offset:g} (beyond the curb strip of static pedestrians "
                "and street objects, plus the walker's half size and clearance)",
            )
        if self.rrt_max_iter < 1 or self.rrt_step <= 0 or self.rrt_rewire_radius < self.rrt_step:
            raise ConfigError(
                "toy world RRT* parameters: need rrt_max_iter >= 1, rrt_step > 0, "
                f"rrt_rewire_radius >= rrt_step; got {self.rrt_max_iter}, {self.rrt_step}, "
                f"{self.rrt_rewire_radius}"
            )
        if not 0 <= self.rrt_goal_bias <= 1:
            raise bad("rrt_goal_bias", "a probability in [0, 1]")

    @property
    def curb_strip(self) -> float:
        """Outer edge of the curb strip (static pedestrians, street objects) from the vehicles."""
        return max(
            self.static_offset[1] + self.pedestrian_size[1],
            self.static_offset[1] + 2 * self.street_object_radius[1],
        )

    @property
    def min_sidewalk_offset(self) -> float:
        """Smallest lane offset at which a walker on the lane keeps clear of the curb strip."""
        return self.curb_strip + self.clearance + self.pedestrian_size[1] / 2 + 0.5  # 0.5: snapping

    def ego_footprint(self) -> None:
        """The toy world has no ego vehicle: the manifest's ``ego`` is ``null``."""
        return None


@dataclass
class ToyScene:
    """One sampled scene in the horizontal frame (road along the column axis).

    Attributes:
        grid_size: side ``N`` of the square grid.
        vertical: transpose everything when rendering (road along the row axis).
        vehicles: ``(V, 4)`` rectangles ``(row0, col0, height, width)``; may reach past the border.
        static_pedestrians: ``(P, 4)`` rectangles.
        street_objects: ``(S, 3)`` discs ``(row, col, radius)``.
        walker_size: side of the dynamic pedestrian's body, cells.
        path: ``(K, 2)`` RRT* path ``(row, col)`` from start (one sidewalk) to goal (the other).
        route: ``(K', 2)`` the full route walked: the path, plus the walk-on leg if any.
        speed: walking speed, m/s.
        block: ``(top, bottom)`` rows of the outer lines of the vehicle rows.
        obstacles: ``(N, N)`` bool, everything the walker must avoid (horizontal frame).
    """

    grid_size: int
    vertical: bool
    vehicles: np.ndarray
    static_pedestrians: np.ndarray
    street_objects: np.ndarray
    walker_size: int
    path: np.ndarray
    route: np.ndarray
    speed: float
    block: tuple[float, float]
    obstacles: np.ndarray = field(repr=False)


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _integer(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(int(r[0]), int(r[1]) + 1))


def _row_of_vehicles(
    rng: np.random.Generator, p: ToyWorldParams, centre: float, gap_lo: float, gap_hi: float, n: int
) -> list[tuple[float, float, float, float]]:
    """Vehicles of one row: outward from the crossing gap ``[gap_lo, gap_hi]`` in both
    directions until past the grid border, with random sizes, gaps and sideways jitter."""
    cars = []
    for direction in (1, -1):
        edge = gap_hi if direction == 1 else gap_lo
        while (edge < n) if direction == 1 else (edge > 0):
            length, width = _uniform(rng, p.vehicle_length), _uniform(rng, p.vehicle_width)
            col0 = edge if direction == 1 else edge - length
            row0 = centre - width / 2 + rng.uniform(-p.vehicle_jitter, p.vehicle_jitter)
            cars.append((row0, col0, width, length))
            edge += direction * (length + _uniform(rng, p.vehicle_gap))
    return cars


def _place_along(
    rng: np.random.Generator, n: int, size: float, taken: list[tuple[float, float]], tries: int = 20
) -> float | None:
    """Start of an item of ``size`` cells along the road, 1 cell away from every interval in
    ``taken`` (which it joins); None when ``tries`` random positions all collide."""
    for _ in range(tries):
        x = float(rng.uniform(0, n - size))
        if all(x + size + 1 <= a or x >= b + 1 for a, b in taken):
            taken.append((x, x + size))
            return x
    return None


def sample_toy_scene(
    rng: np.random.Generator, *, grid_size: int = 128, params: ToyWorldParams | None = None
) -> ToyScene:
    """Sample the static layout and plan the dynamic pedestrian's crossing.

    Raises:
        ConfigError: the grid is too small for the vehicle rows and sidewalks.
        RuntimeError: no crossing could be planned in several fresh scenes (should not happen
            with valid parameters: the crossing gap is always passable).
    """
    p = ToyWorldParams() if params is None else params
    n = int(grid_size)
    s_hi = p.pedestrian_size[1]
    # Half the cross-road extent needed beyond the vehicle block: lane + walker's body.
    outer = p.sidewalk_offset[0] + s_hi / 2 + 1

    def half_block(rows: int) -> float:
        pitch = p.vehicle_width[1] + 2 * p.vehicle_jitter
        return (rows * pitch + (rows - 1) * p.row_gap[1]) / 2

    feasible = [
        r for r in range(p.vehicle_rows[0], p.vehicle_rows[1] + 1) if half_block(r) + outer <= n / 2
    ]
    if not feasible:
        need = 2 * (half_block(p.vehicle_rows[0]) + outer)
        raise ConfigError(
            f"toy world: grid_size={n} is too small for vehicle_rows={p.vehicle_rows}, "
            f"vehicle_width={p.vehicle_width}, sidewalk_offset={p.sidewalk_offset}; "
            f"need grid_size >= {int(np.ceil(need))}"
        )

    for _attempt in range(_MAX_SCENE_ATTEMPTS):
        if p.road_orientation == "random":
            vertical = bool(rng.random() < 0.5)
        else:
            vertical = p.road_orientation == "vertical"
        rows = int(feasible[rng.integers(len(feasible))])
        hb = half_block(rows)
        shift_max = min(p.road_shift, n / 2 - hb - outer)
        centre = n / 2 + rng.uniform(-shift_max, shift_max)
        top, bottom = centre - hb, centre + hb

        # The common crossing gap, away from the border so both sides of it hold vehicles.
        cw = _uniform(rng, p.crossing_gap)
        xc = float(rng.uniform(0.15 * n + cw / 2, 0.85 * n - cw / 2))
        row_gap = _uniform(rng, p.row_gap)
        pitch = p.vehicle_width[1] + 2 * p.vehicle_jitter + row_gap
        vehicles: list[tuple[float, float, float, float]] = []
        for k in range(rows):
            row_centre = top + (p.vehicle_width[1] / 2 + p.vehicle_jitter) + k * pitch
            # Each row widens the common gap a little on its own, so gaps do not line up exactly.
            lo = xc - cw / 2 - rng.uniform(0, 3)
            hi = xc + cw / 2 + rng.uniform(0, 3)
            vehicles += _row_of_vehicles(rng, p, row_centre, lo, hi, n)

        # Curb strip: static pedestrians and street objects, never in front of the crossing gap
        # (people do not stand in the way of the crossing).
        peds: list[tuple[float, float, float, float]] = []
        discs: list[tuple[float, float, float]] = []
        for side in (-1, 1):
            taken = [(xc - cw / 2, xc + cw / 2)]
            line = top if side == -1 else bottom
            for _ in range(_integer(rng, p.static_pedestrians)):
                size = _integer(rng, p.pedestrian_size)
                x = _place_along(rng, n, size, taken)
                if x is None:
                    continue
                off = _uniform(rng, p.static_offset)
                row0 = line - off - size if side == -1 else line + off
                peds.append((row0, x, size, size))
            for _ in range(_integer(rng, p.street_objects)):
                rad = _uniform(rng, p.street_object_radius)
                x = _place_along(rng, n, 2 * rad, taken)
                if x is None:
                    continue
                off = _uniform(rng, p.static_offset) + rad
                discs.append((line + side * off, x + rad, rad))

        veh = np.array(vehicles, dtype=np.float64).reshape(-1, 4)
        ped = np.array(peds, dtype=np.float64).reshape(-1, 4)
        disc = np.array(discs, dtype=np.float64).reshape(-1, 3)
        shape = (n, n)
        obstacles = rect_mask(shape, veh)
        rect_mask(shape, ped, out=obstacles)
        if len(disc):
            disc_mask(shape, disc[:, :2], disc[:, 2], out=obstacles)

        # The walker: start on one outer sidewalk, goal on the other, both near the gap.
        size = _integer(rng, p.pedestrian_size)
        lane_top = top - _uniform(rng, p.sidewalk_offset)
        lane_bottom = bottom + _uniform(rng, p.sidewalk_offset)
        lane_top = max(lane_top, size / 2 + 0.5)  # the body stays inside the grid
        lane_bottom = min(lane_bottom, n - size / 2 - 0.5)
        lo_c, hi_c = size / 2 + 0.5, n - size / 2 - 0.5
        x_start = float(
            np.clip(xc + rng.uniform(-p.crossing_spread, p.crossing_spread), lo_c, hi_c)
        )
        x_goal = float(np.clip(xc + rng.uniform(-p.crossing_spread, p.crossing_spread), lo_c, hi_c))
        if rng.random() < 0.5:
            start, goal = (lane_top, x_start), (lane_bottom, x_goal)
        else:
            start, goal = (lane_bottom, x_start), (lane_top, x_goal)

        # A narrow gap can defeat a small budget: one larger try, then a fresh scene.
        path = None
        for budget in (p.rrt_max_iter, 3 * p.rrt_max_iter):
            path = rrt_star(
                start,
                goal,
                obstacles,
                rng,
                max_iter=budget,
                step=p.rrt_step,
                rewire_radius=p.rrt_rewire_radius,
                goal_bias=p.rrt_goal_bias,
                body_size=size,
                clearance=p.clearance,
            )
            if path is not None:
                break
        if path is None:
            continue

        route = path
        if p.after_arrival == "walk_on":
            # Keep the along-road heading of the crossing; straight across picks a side at random.
            dx = goal[1] - start[1]
            direction = np.sign(dx) if abs(dx) > 1e-9 else (1.0 if rng.random() < 0.5 else -1.0)
            far = np.array([[goal[0], goal[1] + direction * 4.0 * n]])  # well past the border
            route = np.concatenate([path, far], axis=0)

        return ToyScene(
            grid_size=n,
            vertical=vertical,
            vehicles=veh,
            static_pedestrians=ped,
            street_objects=disc,
            walker_size=size,
            path=path,
            route=route,
            speed=_uniform(rng, p.walking_speed),
            block=(top, bottom),
            obstacles=obstacles,
        )
    raise RuntimeError(
        f"toy world: no crossing found in {_MAX_SCENE_ATTEMPTS} scenes; "
        f"raise rrt_max_iter (now {p.rrt_max_iter}) or crossing_gap (now {p.crossing_gap})"
    )


def walker_positions(
    scene: ToyScene, num_frames: int, *, frame_interval: float, cell_size: float
) -> np.ndarray:
    """``(num_frames, 2)`` centres of the dynamic pedestrian, constant speed along the route.

    Frame ``k`` is at time ``k * frame_interval``; the walker covers
    ``speed * frame_interval / cell_size`` cells per frame.
    """
    per_frame = scene.speed * frame_interval / cell_size
    return interpolate_path(scene.route, np.arange(num_frames) * per_frame)


def render_toy_scene(scene: ToyScene, positions: np.ndarray) -> np.ndarray:
    """Draw the scene with the walker at ``positions`` (``(T, 2)``, horizontal frame).

    Returns:
        ``(T, 7, N, N)`` uint8 in the channel order of :data:`ogm_lightning.channels.CHANNELS`:
        occupancy in {0, 254}; exactly one of the six semantic channels is 254 per cell
        (free, vehicle, pedestrian or static; cyclist and unknown are all zero).
    """
    n = scene.grid_size
    shape = (n, n)
    t = len(positions)
    veh, ped, disc = scene.vehicles, scene.static_pedestrians, scene.street_objects
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if scene.vertical:
        # Swap the coordinates of the shapes rather than transposing the rendered stack:
        # drawing stays contiguous and costs nothing extra.
        veh, ped = veh[:, [1, 0, 3, 2]], ped[:, [1, 0, 3, 2]]
        disc, pos = disc[:, [1, 0, 2]], pos[:, ::-1]
    vehicle = rect_mask(shape, veh)
    pedestrian = rect_mask(shape, ped) & ~vehicle
    static = np.zeros(shape, dtype=bool)
    if len(disc):
        disc_mask(shape, disc[:, :2], disc[:, 2], out=static)
    static &= ~(vehicle | pedestrian)

    s = scene.walker_size
    bodies = np.concatenate([pos - s / 2, np.full((t, 2), float(s))], axis=1)
    walker = rect_masks(shape, bodies)  # (T, N, N)

    ped_t = (pedestrian | walker) & ~vehicle  # priority vehicle > pedestrian > static
    static_t = static & ~ped_t
    occ_t = vehicle | ped_t | static_t

    out = np.zeros((t, len(CHANNELS), n, n), dtype=STORAGE_DTYPE)
    scale = np.uint8(STORAGE_SCALE)
    out[:, CHANNEL_INDEX["occupancy"]] = occ_t * scale
    out[:, CHANNEL_INDEX["free"]] = ~occ_t * scale
    out[:, CHANNEL_INDEX["vehicle"]] = vehicle * scale
    out[:, CHANNEL_INDEX["pedestrian"]] = ped_t * scale
    out[:, CHANNEL_INDEX["static"]] = static_t * scale
    return out


def generate_toy_sequence(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 1.0,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    **params: object,
) -> np.ndarray:
    """One sequence of the parked-car world.

    Args:
        rng: the only source of randomness (same generator state -> same bytes).
        num_frames: frames ``T`` (the study: 30 frames at 1 s).
        frame_interval: seconds between frames.
        grid_size: grid side ``N`` in cells.
        cell_size: metres per cell (converts the walking speed to cells per frame).
        **params: overrides of :class:`ToyWorldParams` fields.

    Returns:
        ``(T, 7, N, N)`` uint8, see :func:`render_toy_scene`.

    Raises:
        ConfigError: unknown or invalid parameter, non-positive sizes, or a grid too small.
    """
    if int(num_frames) < 1 or frame_interval <= 0 or cell_size <= 0 or int(grid_size) < 1:
        raise ConfigError(
            "toy world: need num_frames >= 1, frame_interval > 0, cell_size > 0, grid_size >= 1; "
            f"got {num_frames}, {frame_interval}, {cell_size}, {grid_size}"
        )
    valid = [f.name for f in dataclasses.fields(ToyWorldParams)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown toy world parameter(s) {', '.join(unknown)}; valid: {', '.join(valid)}"
        )
    p = ToyWorldParams(**params)  # type: ignore[arg-type]
    scene = sample_toy_scene(rng, grid_size=int(grid_size), params=p)
    pos = walker_positions(
        scene, int(num_frames), frame_interval=frame_interval, cell_size=cell_size
    )
    return render_toy_scene(scene, pos)
