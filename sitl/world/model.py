"""The world model: an arena, its obstacles and the rules for its starts and goals.

:class:`World` answers the geometric questions (clearance, free space, whether a point can
be a start or goal) and samples starts and goals; the file format is in
:mod:`sitl.world.files`, seeded random worlds in :mod:`sitl.world.procedural`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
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
        return tomli_w.dumps(world_to_dict(self))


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


def world_to_dict(world: World) -> dict[str, Any]:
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
