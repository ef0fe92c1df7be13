"""Worlds as data: arenas, obstacles and the rules for sampling starts and goals.

A world is a square arena with walls at ±``half_size`` in x (north) and y (east), vertical
extruded obstacles (cylinders and yaw-rotated boxes) standing on the ground (NED z = 0,
so an obstacle of height h spans z ∈ [−h, 0]), and spawn rules. The four worlds of the
paper ship as TOML files in ``sitl/worlds/``; :func:`procedural_world` generates seeded
random ones.

The schema of a world file (all lengths in metres)::

    name = "aerial-train"
    robot = "aerial"                 # "aerial" or "terrestrial"
    description = "…"

    [arena]
    half_size = 5.0                  # walls at ±half_size
    height = 5.0                     # wall height

    [spawn]
    clearance = 1.0                  # starts/goals this far from obstacles and walls
    min_start_goal = 3.0             # start-goal distance at least this
    altitude = [0.5, 4.0]            # aerial only: start and goal heights above ground

Starts and goals are drawn in free space (the rules above) unless the spawn table fixes
them, as the paper authors' worlds do (see ``docs/worlds.md``)::

    [spawn.start]                    # every episode starts here
    position = [1.6, -1.6]           # north, east [m]
    yaw = -4.0                       # [rad]
    altitude = 2.5                   # aerial only [m]

    goals = [[0.5, -1.0], [0.0, -0.8]]   # each episode's goal: one of these, uniformly; or
    [[spawn.goal_region]]                # a region, uniformly, then a uniform point in it; or
    north = [-1.9, 1.9]
    east = [1.5, 1.9]
    [spawn.goal_grid]                    # a point of a grid, drawn again while excluded
    north = [0.0, 3.9]
    east = [-3.9, 4.0]
    altitude = [0.5, 3.9]
    step = 0.1
    obstacle_box = 1.0               # not within this box (half-width) of an obstacle centre,
    start_box = 0.6                  # of the start,
    previous_goal_box = 1.0          # or of the previous goal

    [[obstacle]]
    shape = "cylinder"               # or "box"
    center = [2.0, 2.0]              # x (north), y (east)
    radius = 0.6                     # cylinder only
    size = [0.5, 0.5]                # box only: full extent along its own x and y
    yaw = 0.0                        # box only [rad]
    height = 5.0                     # optional; default: the wall height
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tomli_w
from numpy.typing import NDArray

from autopilot.modes import VehicleKind

Robot = Literal["aerial", "terrestrial"]
ROBOTS: tuple[Robot, ...] = ("aerial", "terrestrial")
VEHICLE_ROBOT: dict[VehicleKind, Robot] = {
    VehicleKind.COPTER: "aerial",
    VehicleKind.ROVER: "terrestrial",
}
"""The robot whose worlds each vehicle kind is simulated in: the copter flies the aerial
arenas, the rover drives the terrestrial ones."""
TRAINING_WORLD: dict[Robot, str] = {"aerial": "aerial-train", "terrestrial": "terrestrial-train"}
"""Each robot's training world: the task's and the SITL's default."""

WALL_THICKNESS_M = 0.2
"""Walls are solid slabs this thick outside the arena boundary [m]."""

FREE_SPACE_GRID_M = 0.05
"""Cell size of the grid on which start/goal feasibility is checked [m]."""
MAX_HALF_SIZE_M = 25.0
"""The largest arena a world file may declare [m]: the free-space grid grows with the
square of the arena (1000 × 1000 cells at this size)."""
MAX_GRID_VALUES = 10_000
"""The most values a goal grid may have along one coordinate."""
SPAWN_PAIR_DRAWS = 1000
"""Start/goal pairs a world file's check draws (from a fixed seed) to see that pairs far
enough apart exist; :meth:`World.sample_start_goal` tries ten times as many."""


class WorldError(ValueError):
    """A world file or definition that cannot be used; the message names where and why."""


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical cylinder standing on the ground.

    Attributes:
        x, y: centre in NED [m].
        radius: [m].
        height: top at z = −height [m].
    """

    x: float
    y: float
    radius: float
    height: float


@dataclass(frozen=True, slots=True)
class Box:
    """A vertical box standing on the ground, rotated about the vertical axis.

    Attributes:
        x, y: centre in NED [m].
        half_x, half_y: half extents along the box's own axes [m].
        yaw: rotation of the box's x axis from north, clockwise seen from above [rad].
        height: top at z = −height [m].
    """

    x: float
    y: float
    half_x: float
    half_y: float
    yaw: float
    height: float


Obstacle = Cylinder | Box


@dataclass(frozen=True, slots=True)
class FixedStart:
    """The pose every episode of a world starts from.

    Attributes:
        north, east: position in NED [m].
        yaw: heading, clockwise from north seen from above [rad].
        altitude: height above ground [m]; 0 for ground robots.
    """

    north: float
    east: float
    yaw: float
    altitude: float = 0.0

    @property
    def ned(self) -> NDArray[np.float64]:
        """The position in NED [m]."""
        return np.array([self.north, self.east, 0.0]) - (0.0, 0.0, self.altitude)


@dataclass(frozen=True, slots=True)
class GoalRegion:
    """A rectangle goals are drawn in uniformly: north, then east [m]."""

    north: tuple[float, float]
    east: tuple[float, float]


@dataclass(frozen=True, slots=True)
class GoalGrid:
    """Goals on a grid, each coordinate drawn uniformly among its grid values and the point
    drawn again while it lies within a square box (half-width, inclusive) of an obstacle
    centre or of the start, or strictly within one of the previous goal.

    Attributes:
        north, east, altitude: (first, last) grid value of each coordinate [m].
        step: the grid spacing [m].
        obstacle_box, start_box, previous_goal_box: the boxes' half-widths [m].
    """

    north: tuple[float, float]
    east: tuple[float, float]
    altitude: tuple[float, float]
    step: float
    obstacle_box: float
    start_box: float
    previous_goal_box: float

    def values(self, span: tuple[float, float]) -> NDArray[np.float64]:
        """The grid values of one coordinate [m]."""
        count = round((span[1] - span[0]) / self.step) + 1
        values: NDArray[np.float64] = np.round(
            span[0] + self.step * np.arange(count, dtype=np.float64), 9
        )
        return values


@dataclass(frozen=True, slots=True)
class SpawnRules:
    """How starts and goals are drawn in a world.

    By default both are drawn in free space (``clearance``, ``min_start_goal``,
    ``altitude``). ``start`` fixes the start pose instead, and a goal rule — a list of
    ``goals``, ``goal_regions`` or a ``goal_grid`` — draws the goal by that rule; a world
    has at most one goal rule.

    Attributes:
        clearance: minimum distance of a start or goal from obstacles and walls [m].
        min_start_goal: minimum start-to-goal distance (3D for aerial) [m].
        altitude: (low, high) height above ground of starts and goals [m]; ``None`` for
            ground robots.
        start: the fixed start; ``None``: drawn.
        goals: fixed goals (north, east) [m], one chosen uniformly per episode.
        goal_regions: one chosen uniformly per episode, then a uniform point in it.
        goal_grid: goals on a grid with exclusions.
    """

    clearance: float
    min_start_goal: float
    altitude: tuple[float, float] | None
    start: FixedStart | None = None
    goals: tuple[tuple[float, float], ...] = ()
    goal_regions: tuple[GoalRegion, ...] = ()
    goal_grid: GoalGrid | None = None

    @property
    def goal_rule(self) -> str:
        """``"sampled"``, ``"list"``, ``"regions"`` or ``"grid"``."""
        if self.goals:
            return "list"
        if self.goal_regions:
            return "regions"
        return "grid" if self.goal_grid is not None else "sampled"


@dataclass(frozen=True, slots=True)
class ObstacleMotion:
    """All obstacles turning together about a point, from where the file puts them at the
    start of every episode (the walls stand still).

    Attributes:
        north, east: the centre of the turn [m].
        rate_rad_s: the turn rate, clockwise seen from above positive (the NED yaw's
            sense) [rad/s].
    """

    north: float
    east: float
    rate_rad_s: float


@dataclass(frozen=True)
class World:
    """An arena with its obstacles and spawn rules; geometry in the local NED frame.

    ``motion`` turns the obstacles during an episode (:meth:`turned`); ``None``: they
    stand still."""

    name: str
    robot: Robot
    description: str
    half_size: float
    height: float
    obstacles: tuple[Obstacle, ...]
    spawn: SpawnRules
    motion: ObstacleMotion | None = None

    def turned(self, episode_time_s: float) -> World:
        """The world as its moving obstacles stand ``episode_time_s`` [s] into an episode;
        itself when nothing moves."""
        if self.motion is None or episode_time_s == 0.0:
            return self
        m = self.motion
        angle = m.rate_rad_s * episode_time_s
        c, s = math.cos(angle), math.sin(angle)

        def about(x: float, y: float) -> tuple[float, float]:
            dx, dy = x - m.north, y - m.east
            return m.north + c * dx - s * dy, m.east + s * dx + c * dy

        moved: list[Obstacle] = []
        for o in self.obstacles:
            x, y = about(o.x, o.y)
            if isinstance(o, Cylinder):
                moved.append(Cylinder(x, y, o.radius, o.height))
            else:
                moved.append(Box(x, y, o.half_x, o.half_y, o.yaw + angle, o.height))
        return dataclasses.replace(self, obstacles=tuple(moved))

    @property
    def cylinders(self) -> tuple[Cylinder, ...]:
        return tuple(o for o in self.obstacles if isinstance(o, Cylinder))

    @property
    def boxes(self) -> tuple[Box, ...]:
        """The box obstacles, without the walls."""
        return tuple(o for o in self.obstacles if isinstance(o, Box))

    @cached_property
    def walls(self) -> tuple[Box, ...]:
        """The four walls as boxes just outside the arena boundary (N, S, E, W)."""
        h, t = self.half_size, WALL_THICKNESS_M
        long_half = h + t
        return (
            Box(h + t / 2, 0.0, t / 2, long_half, 0.0, self.height),
            Box(-h - t / 2, 0.0, t / 2, long_half, 0.0, self.height),
            Box(0.0, h + t / 2, long_half, t / 2, 0.0, self.height),
            Box(0.0, -h - t / 2, long_half, t / 2, 0.0, self.height),
        )

    def clearance_xy(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Horizontal distance from points (…, 2) to the nearest obstacle or wall [m].

        Negative inside an obstacle or outside the arena. Obstacle heights are ignored:
        this is the footprint view used for spawning and ground robots.
        """
        points = np.asarray(points, dtype=np.float64)
        walls = self.half_size - np.max(np.abs(points), axis=-1)
        result: NDArray[np.float64] = walls
        for cylinder in self.cylinders:
            d = np.hypot(points[..., 0] - cylinder.x, points[..., 1] - cylinder.y)
            result = np.minimum(result, d - cylinder.radius)
        for box in self.boxes:
            result = np.minimum(result, _box_sdf_xy(box, points))
        return result

    def point_problem(self, north: float, east: float, altitude: float | None = None) -> str | None:
        """Why nothing can start or end at (north, east) [m], ``altitude`` [m] above the
        ground (aerial; ``None``: not asked): no finite position, outside the arena,
        inside an obstacle (its footprint), or not between the ground and the arena's
        height. ``None`` if something can."""
        values = (north, east) if altitude is None else (north, east, altitude)
        if not all(math.isfinite(v) for v in values):
            return "not a finite position"
        if max(abs(north), abs(east)) >= self.half_size:
            return f"outside the arena (±{self.half_size:g} m)"
        if float(self.clearance_xy(np.array([north, east]))) < 0:
            return "inside an obstacle"
        if altitude is not None and not 0 < altitude < self.height:
            return f"altitude {altitude:g} m is not between 0 and the arena's {self.height:g} m"
        return None

    @cached_property
    def _clearance_grid(self) -> tuple[NDArray[np.float64], float]:
        """Clearance at the centres of a grid over the arena, and the cell size [m]."""
        n = math.ceil(2 * self.half_size / FREE_SPACE_GRID_M)
        cell = 2 * self.half_size / n
        axis = np.arange(n, dtype=np.float64) * cell + (cell / 2 - self.half_size)
        gx, gy = np.meshgrid(axis, axis, indexing="ij")
        return self.clearance_xy(np.stack([gx, gy], axis=-1)), cell

    def is_clear(self, north: float, east: float, radius: float) -> bool:
        """Whether a disc of ``radius`` at (north, east) touches nothing [m].

        Called every physics step by the vehicles, so it looks the clearance up on a grid
        first (off by at most half a cell diagonal) and computes it exactly only near
        an obstacle.
        """
        grid, cell = self._clearance_grid
        h = self.half_size
        i, j = int((north + h) / cell), int((east + h) / cell)
        n = grid.shape[0]
        if 0 <= i < n and 0 <= j < n and grid[i, j] > radius + cell:
            return True
        return float(self.clearance_xy(np.array([north, east]))) >= radius

    def free_space_mask(self, clearance: float) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Grid cells whose centres lie at least ``clearance`` from everything.

        Returns the boolean mask (rows along x, columns along y) and the cell-centre
        coordinates along one axis [m].
        """
        grid, cell = self._clearance_grid
        axis = np.arange(grid.shape[0], dtype=np.float64) * cell + (cell / 2 - self.half_size)
        return grid >= clearance, axis

    @cached_property
    def spawn_region(self) -> NDArray[np.float64]:
        """Centres (K, 2) of the grid cells where starts and goals may be placed [m].

        The largest connected piece of the free space at the spawn clearance, so every
        start can reach every goal; empty when the world admits no spawn at all.
        """
        mask, axis = self.free_space_mask(self.spawn.clearance)
        ii, jj = np.nonzero(_largest_component(mask))
        return np.stack([axis[ii], axis[jj]], axis=-1)

    def check_feasible(self) -> None:
        """Raise :class:`WorldError` unless starts and goals can be drawn per the rules."""
        region = self.spawn_region
        if len(region) == 0:
            raise WorldError(
                f"world {self.name!r}: spawn.clearance: no free space at the spawn clearance"
            )
        span = np.max(region, axis=0) - np.min(region, axis=0)
        if float(np.hypot(*span)) < self.spawn.min_start_goal:
            raise WorldError(
                f"world {self.name!r}: spawn.min_start_goal: free space too small for "
                f"start-goal distance {self.spawn.min_start_goal} m"
            )

    def sample_start_goal(
        self, rng: np.random.Generator, max_tries: int = 10_000
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Draw a start and a goal in NED [m] (z = −altitude for aerial, 0 for ground).

        Both lie in :attr:`spawn_region` (jittered inside their grid cell and re-checked
        for clearance) and at least ``min_start_goal`` apart.
        """
        region = self.spawn_region
        if len(region) == 0:
            raise WorldError(f"world {self.name!r}: no free space at the spawn clearance")
        for _ in range(max_tries):
            start, goal = self._sample_point(rng, region), self._sample_point(rng, region)
            if start is None or goal is None:
                continue
            if float(np.linalg.norm(goal - start)) >= self.spawn.min_start_goal:
                return start, goal
        raise WorldError(f"world {self.name!r}: no start/goal pair found in {max_tries} tries")

    def spawn_point(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """Where a vehicle stands when it powers on without a start of its own, in NED
        [m]: the world's fixed start, or the start of a drawn start/goal pair
        (:meth:`sample_start_goal`)."""
        if self.spawn.start is not None:
            return self.spawn.start.ned
        start, _ = self.sample_start_goal(rng)
        return start

    def sample_episode(
        self, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Start [m], goal [m] and initial heading [rad] of a new episode.

        Drawn in free space (:meth:`sample_start_goal`, then a heading uniform in
        [−π, π)) unless the spawn rules fix the start; then the goal follows the world's
        goal rule (:meth:`sample_goal`).
        """
        fixed = self.spawn.start
        if fixed is None:
            start, goal = self.sample_start_goal(rng)
            return start, goal, float(rng.uniform(-math.pi, math.pi))
        return fixed.ned, self.sample_goal(rng), fixed.yaw

    def sample_goal(
        self, rng: np.random.Generator, previous_goal: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """A goal in NED [m] by the world's goal rule (a world with a fixed start only);
        ``previous_goal`` is the one a grid keeps away from."""
        spawn, start = self.spawn, self.spawn.start
        if start is None:
            raise WorldError(f"world {self.name!r}: goals alone need a fixed start")
        if spawn.goals:
            north, east = spawn.goals[int(rng.integers(len(spawn.goals)))]
            return np.array([north, east, 0.0])
        if spawn.goal_regions:
            region = spawn.goal_regions[int(rng.integers(len(spawn.goal_regions)))]
            north = float(rng.uniform(*region.north))
            return np.array([north, float(rng.uniform(*region.east)), 0.0])
        grid = spawn.goal_grid
        if grid is None:
            _, goal = self.sample_start_goal(rng)
            return goal
        return _grid_goal(self, grid, start, previous_goal, rng)

    def _sample_point(
        self, rng: np.random.Generator, region: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        centre = region[rng.integers(len(region))]
        xy = centre + rng.uniform(-0.5, 0.5, size=2) * FREE_SPACE_GRID_M
        if float(self.clearance_xy(xy)) < self.spawn.clearance:
            return None
        z = 0.0
        if self.spawn.altitude is not None:
            z = -float(rng.uniform(*self.spawn.altitude))
        return np.array([xy[0], xy[1], z])

    def to_toml(self) -> str:
        """The world as a world file (round-trips through :func:`parse_world`)."""
        return tomli_w.dumps(_world_to_dict(self))


def _grid_goal(
    world: World,
    grid: GoalGrid,
    start: FixedStart,
    previous: NDArray[np.float64] | None,
    rng: np.random.Generator,
    max_tries: int = 100_000,
) -> NDArray[np.float64]:
    norths, easts, altitudes = (grid.values(s) for s in (grid.north, grid.east, grid.altitude))
    centres = [(o.x, o.y) for o in world.obstacles]
    for _ in range(max_tries):
        north = float(norths[rng.integers(len(norths))])
        east = float(easts[rng.integers(len(easts))])
        altitude = float(altitudes[rng.integers(len(altitudes))])
        near_obstacle = any(
            abs(north - x) <= grid.obstacle_box and abs(east - y) <= grid.obstacle_box
            for x, y in centres
        )
        near_start = (
            abs(north - start.north) <= grid.start_box and abs(east - start.east) <= grid.start_box
        )
        near_previous = previous is not None and (
            abs(north - previous[0]) < grid.previous_goal_box
            and abs(east - previous[1]) < grid.previous_goal_box
        )
        if not (near_obstacle or near_start or near_previous):
            return np.array([north, east, -altitude])
    raise WorldError(f"world {world.name!r}: no goal on the grid in {max_tries} tries")


def _box_sdf_xy(box: Box, points: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    dx, dy = points[..., 0] - box.x, points[..., 1] - box.y
    qx = np.abs(c * dx + s * dy) - box.half_x
    qy = np.abs(-s * dx + c * dy) - box.half_y
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    result: NDArray[np.float64] = outside + inside
    return result


def _largest_component(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The largest 4-connected component of a boolean grid (iterative flood fill)."""
    labels = np.zeros(mask.shape, dtype=np.int32)
    best_label, best_size, label = 0, 0, 0
    rows, cols = mask.shape
    for start in zip(*np.nonzero(mask), strict=True):
        if labels[start]:
            continue
        label += 1
        labels[start] = label
        stack, size = [start], 0
        while stack:
            i, j = stack.pop()
            size += 1
            for ni, nj in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= ni < rows and 0 <= nj < cols and mask[ni, nj] and not labels[ni, nj]:
                    labels[ni, nj] = label
                    stack.append((ni, nj))
        if size > best_size:
            best_label, best_size = label, size
    result: NDArray[np.bool_] = labels == best_label if best_size else np.zeros_like(mask)
    return result


# ---------------------------------------------------------------------------- parsing


class _Fields:
    """Typed reads from one TOML table, each failure naming the file and the field."""

    def __init__(self, table: Mapping[str, Any], where: str, source: str) -> None:
        self.table, self.where, self.source = table, where, source

    def error(self, name: str, reason: str) -> WorldError:
        return WorldError(f"{self.source}: {self.where}{name}: {reason}")

    def _get(self, name: str, default: Any) -> Any:
        if name in self.table:
            return self.table[name]
        if default is _REQUIRED:
            raise self.error(name, "missing")
        return default

    def number(
        self, name: str, default: Any = None, *, positive: bool = True, minimum: float = -math.inf
    ) -> float:
        """A finite number; positive, unless ``positive`` is false (then at least
        ``minimum``)."""
        value = self._get(name, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.error(name, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.error(name, f"must be positive, got {value!r}")
        if value < minimum:
            raise self.error(name, f"must be at least {minimum:g}, got {value!r}")
        return float(value)

    def pair(self, name: str, *, required: bool = True) -> tuple[float, float] | None:
        value = self._get(name, _REQUIRED if required else None)
        if value is None:
            return None
        ok = isinstance(value, list) and len(value) == 2
        if not ok or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise self.error(name, f"expected two finite numbers, got {value!r}")
        return float(value[0]), float(value[1])

    def text(self, name: str, default: Any = None) -> str:
        value = self._get(name, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {value!r}")
        return value

    def table_of(self, name: str) -> _Fields:
        value = self._get(name, _REQUIRED)
        if not isinstance(value, dict):
            raise self.error(name, "expected a table")
        return _Fields(value, f"{self.where}{name}.", self.source)

    def reject_unknown(self, known: set[str]) -> None:
        unknown = sorted(set(self.table) - known)
        if unknown:
            raise self.error(unknown[0], f"unknown field (known: {', '.join(sorted(known))})")


_REQUIRED = object()


def parse_world(text: str, source: str = "<string>") -> World:
    """Build a :class:`World` from world-file text; errors name the source and field."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(f"{source}: not valid TOML: {exc}") from exc
    top = _Fields(data, "", source)
    top.reject_unknown({"name", "robot", "description", "arena", "spawn", "obstacle", "motion"})
    robot = top.text("robot")
    if robot not in ROBOTS:
        raise top.error("robot", f"must be one of {', '.join(ROBOTS)}, got {robot!r}")
    arena = top.table_of("arena")
    arena.reject_unknown({"half_size", "height"})
    half_size, height = arena.number("half_size"), arena.number("height")
    if half_size > MAX_HALF_SIZE_M:
        raise arena.error("half_size", f"must be at most {MAX_HALF_SIZE_M:g} m, got {half_size}")
    spawn_fields = top.table_of("spawn")
    spawn_fields.reject_unknown(
        {"clearance", "min_start_goal", "altitude", "start", "goals", "goal_region", "goal_grid"}
    )
    altitude = spawn_fields.pair("altitude", required=robot == "aerial")
    if altitude is not None and not 0 < altitude[0] <= altitude[1] < height:
        raise spawn_fields.error("altitude", f"need 0 < low <= high < arena height, got {altitude}")
    spawn = SpawnRules(
        clearance=spawn_fields.number("clearance", positive=False, minimum=0.0),
        min_start_goal=spawn_fields.number("min_start_goal"),
        altitude=altitude,
        **_fixed_spawn(spawn_fields, robot, half_size, height),
    )
    raw_obstacles = data.get("obstacle", [])
    if not isinstance(raw_obstacles, list):
        raise top.error("obstacle", "expected an array of tables ([[obstacle]])")
    obstacles = tuple(
        _parse_obstacle(raw, f"obstacle[{i}].", source, half_size, height)
        for i, raw in enumerate(raw_obstacles)
    )
    world = World(
        name=top.text("name"),
        robot=robot,
        description=top.text("description", ""),
        half_size=half_size,
        height=height,
        obstacles=obstacles,
        spawn=spawn,
        motion=_motion(top, half_size) if "motion" in data else None,
    )
    start = world.spawn.start
    if start is not None and float(world.clearance_xy(start.ned[:2])) < 0:
        raise WorldError(
            f"{source}: spawn.start.position: {(start.north, start.east)} is inside an obstacle"
        )
    _check_goal_rule(world, source)
    try:
        world.check_feasible()
    except WorldError as exc:
        raise WorldError(f"{source}: {exc}") from exc
    if world.spawn.start is None:
        _check_pairs(world, source)
    return world


def _check_goal_rule(world: World, source: str) -> None:
    """Refuse a fixed goal inside an obstacle, a goal region with no free point and a goal
    grid whose exclusions leave no goal (or none after some goal)."""
    spawn = world.spawn
    for i, (north, east) in enumerate(spawn.goals):
        if float(world.clearance_xy(np.array([north, east]))) < 0:
            raise WorldError(f"{source}: spawn.goals[{i}]: {(north, east)} is inside an obstacle")
    for i, region in enumerate(spawn.goal_regions):
        norths = np.arange(region.north[0], region.north[1] + 1e-9, FREE_SPACE_GRID_M)
        easts = np.arange(region.east[0], region.east[1] + 1e-9, FREE_SPACE_GRID_M)
        points = np.stack(np.meshgrid(norths, easts, indexing="ij"), axis=-1)
        if not np.any(world.clearance_xy(points) >= 0):
            raise WorldError(f"{source}: spawn.goal_region[{i}]: lies inside obstacles")
    grid, start = spawn.goal_grid, spawn.start
    if grid is None or start is None:
        return
    where = f"{source}: spawn.goal_grid"
    spans = (grid.north, grid.east, grid.altitude)
    intervals = max((high - low) / grid.step for low, high in spans)  # may overflow to inf
    if not intervals < MAX_GRID_VALUES:
        raise WorldError(
            f"{where}.step: {grid.step} gives over {MAX_GRID_VALUES} values along a coordinate"
        )
    gn, ge = np.meshgrid(grid.values(grid.north), grid.values(grid.east), indexing="ij")
    allowed = (np.abs(gn - start.north) > grid.start_box) | (
        np.abs(ge - start.east) > grid.start_box
    )
    for o in world.obstacles:
        allowed &= (np.abs(gn - o.x) > grid.obstacle_box) | (np.abs(ge - o.y) > grid.obstacle_box)
    norths, easts = gn[allowed], ge[allowed]
    if len(norths) == 0:
        raise WorldError(f"{where}: every point lies within a box of an obstacle or the start")
    # After goal g the next lies at least previous_goal_box from g along north or east.
    reach = np.maximum(
        np.maximum(norths - norths.min(), norths.max() - norths),
        np.maximum(easts - easts.min(), easts.max() - easts),
    )
    if np.any(reach < grid.previous_goal_box):
        raise WorldError(f"{where}: after some goals no other lies outside previous_goal_box")


def _check_pairs(world: World, source: str) -> None:
    """Refuse a world whose drawn starts and goals are (nearly) never far enough apart."""
    rng = np.random.default_rng(0)
    region = world.spawn_region
    ends = region[rng.integers(len(region), size=(2, SPAWN_PAIR_DRAWS))]
    if world.spawn.altitude is not None:
        heights = rng.uniform(*world.spawn.altitude, size=(2, SPAWN_PAIR_DRAWS, 1))
        ends = np.concatenate([ends, heights], axis=-1)
    if not np.any(np.linalg.norm(ends[1] - ends[0], axis=-1) >= world.spawn.min_start_goal):
        raise WorldError(
            f"{source}: spawn.min_start_goal: none of {SPAWN_PAIR_DRAWS} drawn start/goal "
            f"pairs is {world.spawn.min_start_goal} m apart"
        )


def _fixed_spawn(f: _Fields, robot: str, half_size: float, height: float) -> dict[str, Any]:
    """The optional fixed start and goal rule of a spawn table, as SpawnRules fields."""
    fields: dict[str, Any] = {}
    if "start" in f.table:
        start = f.table_of("start")
        start.reject_unknown({"position", "yaw", "altitude"})
        position = start.pair("position")
        assert position is not None
        _inside(start, "position", position, half_size)
        altitude = 0.0
        if robot == "aerial":
            altitude = start.number("altitude")
            if altitude >= height:
                raise start.error("altitude", f"must be below the arena height {height}")
        fields["start"] = FixedStart(*position, start.number("yaw", 0.0, positive=False), altitude)
    rules = [name for name in ("goals", "goal_region", "goal_grid") if name in f.table]
    if len(rules) > 1:
        raise f.error(rules[1], f"one goal rule per world, not {' and '.join(rules)}")
    if rules and "start" not in fields:
        raise f.error(rules[0], "a goal rule needs a fixed [spawn.start]")
    if "goals" in f.table:
        goals = f.table["goals"]
        if not isinstance(goals, list) or not goals:
            raise f.error("goals", "expected a non-empty array of [north, east] pairs")
        pairs = []
        for i, goal in enumerate(goals):
            item = _Fields({"goal": goal}, f"{f.where}goals[{i}].", f.source)
            pair = item.pair("goal")
            assert pair is not None
            _inside(item, "goal", pair, half_size)
            pairs.append(pair)
        fields["goals"] = tuple(pairs)
    if "goal_region" in f.table:
        regions = f.table["goal_region"]
        if not isinstance(regions, list) or not regions:
            raise f.error("goal_region", "expected an array of tables ([[spawn.goal_region]])")
        parsed = []
        for i, raw in enumerate(regions):
            if not isinstance(raw, dict):
                raise f.error(f"goal_region[{i}]", "expected a table")
            region = _Fields(raw, f"{f.where}goal_region[{i}].", f.source)
            region.reject_unknown({"north", "east"})
            spans = [_span(region, axis, half_size) for axis in ("north", "east")]
            parsed.append(GoalRegion(*spans))
        fields["goal_regions"] = tuple(parsed)
    if "goal_grid" in f.table:
        grid = f.table_of("goal_grid")
        grid.reject_unknown(
            {"north", "east", "altitude", "step", "obstacle_box", "start_box",
             "previous_goal_box"}
        )  # fmt: skip
        if robot != "aerial":
            raise grid.error("altitude", "a goal grid is for aerial worlds")
        altitude_span = grid.pair("altitude")
        assert altitude_span is not None
        if not 0 < altitude_span[0] <= altitude_span[1] < height:
            raise grid.error(
                "altitude", f"need 0 < low <= high < arena height, got {altitude_span}"
            )
        fields["goal_grid"] = GoalGrid(
            north=_span(grid, "north", half_size),
            east=_span(grid, "east", half_size),
            altitude=altitude_span,
            step=grid.number("step"),
            obstacle_box=grid.number("obstacle_box", positive=False, minimum=0.0),
            start_box=grid.number("start_box", positive=False, minimum=0.0),
            previous_goal_box=grid.number("previous_goal_box", positive=False, minimum=0.0),
        )
    return fields


TURNS = {"clockwise": 1.0, "counter-clockwise": -1.0}
"""The sense of a ``[motion]`` turn seen from above, as the sign of its NED yaw rate."""


def _motion(top: _Fields, half_size: float) -> ObstacleMotion:
    f = top.table_of("motion")
    f.reject_unknown({"center", "period_s", "turn"})
    centre = f.pair("center")
    assert centre is not None
    _inside(f, "center", centre, half_size)
    turn = f.text("turn")
    if turn not in TURNS:
        raise f.error("turn", f"must be one of {', '.join(TURNS)}, got {turn!r}")
    return ObstacleMotion(*centre, TURNS[turn] * 2.0 * math.pi / f.number("period_s"))


def _inside(f: _Fields, name: str, point: tuple[float, float], half_size: float) -> None:
    if max(abs(point[0]), abs(point[1])) >= half_size:
        raise f.error(name, f"{point} lies outside the arena (±{half_size} m)")


def _span(f: _Fields, name: str, half_size: float) -> tuple[float, float]:
    span = f.pair(name)
    assert span is not None
    if not -half_size < span[0] <= span[1] < half_size:
        raise f.error(name, f"need −{half_size} < low <= high < {half_size}, got {span}")
    return span


def _parse_obstacle(
    raw: Any, where: str, source: str, half_size: float, arena_height: float
) -> Obstacle:
    if not isinstance(raw, dict):
        raise WorldError(f"{source}: {where.rstrip('.')}: expected a table")
    f = _Fields(raw, where, source)
    shape = f.text("shape")
    centre = f.pair("center")
    assert centre is not None
    height = f.number("height", arena_height)
    if abs(centre[0]) >= half_size or abs(centre[1]) >= half_size:
        raise f.error("center", f"{centre} lies outside the arena (±{half_size} m)")
    if shape == "cylinder":
        f.reject_unknown({"shape", "center", "radius", "height"})
        return Cylinder(centre[0], centre[1], f.number("radius"), height)
    if shape == "box":
        f.reject_unknown({"shape", "center", "size", "yaw", "height"})
        size = f.pair("size")
        assert size is not None
        if min(size) <= 0:
            raise f.error("size", f"must be positive, got {size}")
        yaw = f.number("yaw", 0.0, positive=False)
        return Box(centre[0], centre[1], size[0] / 2, size[1] / 2, yaw, height)
    raise f.error("shape", f"must be 'cylinder' or 'box', got {shape!r}")


def _world_to_dict(world: World) -> dict[str, Any]:
    spawn: dict[str, Any] = {
        "clearance": world.spawn.clearance,
        "min_start_goal": world.spawn.min_start_goal,
    }
    if world.spawn.altitude is not None:
        spawn["altitude"] = list(world.spawn.altitude)
    start = world.spawn.start
    if start is not None:
        spawn["start"] = {"position": [start.north, start.east], "yaw": start.yaw}
        if world.robot == "aerial":
            spawn["start"]["altitude"] = start.altitude
    if world.spawn.goals:
        spawn["goals"] = [list(goal) for goal in world.spawn.goals]
    if world.spawn.goal_regions:
        spawn["goal_region"] = [
            {"north": list(r.north), "east": list(r.east)} for r in world.spawn.goal_regions
        ]
    grid = world.spawn.goal_grid
    if grid is not None:
        spawn["goal_grid"] = {
            "north": list(grid.north), "east": list(grid.east), "altitude": list(grid.altitude),
            "step": grid.step, "obstacle_box": grid.obstacle_box, "start_box": grid.start_box,
            "previous_goal_box": grid.previous_goal_box,
        }  # fmt: skip
    obstacles: list[dict[str, Any]] = []
    for o in world.obstacles:
        if isinstance(o, Cylinder):
            obstacles.append(
                {"shape": "cylinder", "center": [o.x, o.y], "radius": o.radius, "height": o.height}
            )
        else:
            obstacles.append(
                {
                    "shape": "box",
                    "center": [o.x, o.y],
                    "size": [2 * o.half_x, 2 * o.half_y],
                    "yaw": o.yaw,
                    "height": o.height,
                }
            )
    data: dict[str, Any] = {
        "name": world.name,
        "robot": world.robot,
        "description": world.description,
        "arena": {"half_size": world.half_size, "height": world.height},
        "spawn": spawn,
        "obstacle": obstacles,
    }
    m = world.motion
    if m is not None:
        data["motion"] = {
            "center": [m.north, m.east],
            "period_s": 2.0 * math.pi / abs(m.rate_rad_s),
            "turn": "clockwise" if m.rate_rad_s > 0 else "counter-clockwise",
        }
    return data


# ---------------------------------------------------------------------------- registry


def _world_files() -> Iterator[Any]:
    for entry in resources.files("sitl").joinpath("worlds").iterdir():
        if entry.name.endswith(".toml"):
            yield entry


def world_names() -> list[str]:
    """Names of the worlds shipped with navstack."""
    return sorted(entry.name.removesuffix(".toml") for entry in _world_files())


def load_world(name_or_path: str | Path) -> World:
    """A shipped world by name (``aerial-train``) or any world file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        try:
            text = path.read_text()
        except OSError as exc:
            raise WorldError(f"{path}: cannot read: {exc.strerror}") from exc
        return parse_world(text, str(path))
    for entry in _world_files():
        if entry.name == f"{name_or_path}.toml":
            return parse_world(entry.read_text(), f"sitl/worlds/{entry.name}")
    raise WorldError(f"no world named {name_or_path!r} (known: {', '.join(world_names())})")


# ---------------------------------------------------------------------------- procedural


@dataclass(frozen=True, slots=True)
class ProceduralSpec:
    """What a procedural world may contain.

    Attributes:
        robot: which task's arena and spawn rules to use.
        obstacle_count: (min, max) number of obstacles.
        box_fraction: probability that an obstacle is a box rather than a cylinder.
        size: (min, max) cylinder radius or box half extent [m].
        min_gap: minimum horizontal gap between obstacles [m].
    """

    robot: Robot
    obstacle_count: tuple[int, int]
    box_fraction: float
    size: tuple[float, float]
    min_gap: float


PROCEDURAL_DEFAULTS: dict[Robot, ProceduralSpec] = {
    "aerial": ProceduralSpec("aerial", (2, 6), 0.5, (0.3, 0.9), 0.8),
    "terrestrial": ProceduralSpec("terrestrial", (2, 6), 0.5, (0.15, 0.35), 0.35),
}

_ARENAS: dict[Robot, tuple[float, float, SpawnRules]] = {
    "aerial": (5.0, 5.0, SpawnRules(1.0, 3.0, (0.5, 4.0))),
    "terrestrial": (2.5, 0.5, SpawnRules(0.4, 1.0, None)),
}


def procedural_world(
    seed: int, robot: Robot = "aerial", spec: ProceduralSpec | None = None
) -> World:
    """A seeded random world: the task's arena with random cylinders and boxes.

    Obstacles keep ``min_gap`` from each other and from the walls; the draw is repeated
    (deterministically, from the same seed) until the world passes
    :meth:`World.check_feasible`, so starts and goals can always be sampled.
    """
    spec = spec or PROCEDURAL_DEFAULTS[robot]
    half_size, height, spawn = _ARENAS[robot]
    rng = np.random.default_rng(seed)
    for _attempt in range(100):
        count = int(rng.integers(spec.obstacle_count[0], spec.obstacle_count[1] + 1))
        obstacles: list[Obstacle] = []
        for _ in range(200 * count):
            if len(obstacles) == count:
                break
            candidate = _random_obstacle(rng, spec, half_size, height)
            if _fits(candidate, obstacles, spec.min_gap, half_size):
                obstacles.append(candidate)
        world = World(
            name=f"procedural-{robot}-{seed}",
            robot=robot,
            description=f"procedural {robot} world, seed {seed}, {len(obstacles)} obstacles",
            half_size=half_size,
            height=height,
            obstacles=tuple(obstacles),
            spawn=spawn,
        )
        try:
            world.check_feasible()
        except WorldError:
            continue
        return world
    raise WorldError(f"no feasible procedural {robot} world for seed {seed}")


def _random_obstacle(
    rng: np.random.Generator, spec: ProceduralSpec, half_size: float, height: float
) -> Obstacle:
    x, y = rng.uniform(-half_size, half_size, size=2)
    if rng.random() < spec.box_fraction:
        hx, hy = rng.uniform(*spec.size, size=2)
        return Box(float(x), float(y), float(hx), float(hy), float(rng.uniform(0, np.pi)), height)
    return Cylinder(float(x), float(y), float(rng.uniform(*spec.size)), height)


def _footprint_radius(o: Obstacle) -> float:
    return o.radius if isinstance(o, Cylinder) else math.hypot(o.half_x, o.half_y)


def _fits(candidate: Obstacle, placed: list[Obstacle], gap: float, half_size: float) -> bool:
    r = _footprint_radius(candidate)
    if max(abs(candidate.x), abs(candidate.y)) + r + gap > half_size:
        return False
    return all(
        math.hypot(candidate.x - o.x, candidate.y - o.y) >= r + _footprint_radius(o) + gap
        for o in placed
    )
