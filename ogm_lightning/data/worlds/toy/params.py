"""Parameters of the toy (parked cars) world (:class:`ToyWorldParams`)."""

from __future__ import annotations

from dataclasses import dataclass

from ogm_lightning.data.worlds._params import coerce_ranges, param_error
from ogm_lightning.errors import ConfigError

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
