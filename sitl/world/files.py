"""World files: the TOML schema of the package's docstring, read with every value checked
for its meaning, and the worlds that ship in ``sitl/worlds/``."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sitl.world.model import (
    FREE_SPACE_GRID_M,
    MAX_GRID_VALUES,
    MAX_HALF_SIZE_M,
    ROBOTS,
    SPAWN_PAIR_DRAWS,
    Box,
    Cylinder,
    FixedStart,
    GoalGrid,
    GoalRegion,
    Obstacle,
    ObstacleMotion,
    SpawnRules,
    World,
    WorldError,
)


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
