"""navstack's TOML goal lists (``.toml``): local-NED goals for the policy.

::

    vehicle = "copter"   # optional: "copter" (the default) or "rover"
    world = "aerial-train"  # optional: the world the goals are meant for (a name or a
                            # file); each goal must lie in its free space
    takeoff_alt = 1.5    # optional, copter only: climb to this height first [m]

    [[goal]]
    north = 2.0          # [m]
    east = -1.0          # [m]
    up = 1.5             # height above the ground (NED z = -up) [m]; a copter needs
                         # it, a rover may leave it out (keep its height)

Each goal is a NAV_WAYPOINT in MAV_FRAME_LOCAL_NED with no hold, the default acceptance
radius and yaw along the track; ``takeoff_alt`` is a leading NAV_TAKEOFF. A goal list
holds the vehicle and the world besides the goals.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

import tomli_w

from autopilot.mavlink import mavlink
from autopilot.mission import MissionCommand
from autopilot.modes import VehicleKind
from mission.files.fields import Fields
from mission.files.items import VEHICLES, Mission, MissionFileError, Vehicle, Waypoint, frame_name
from sitl.world import VEHICLE_ROBOT, WorldError, load_world

_VEHICLES_BY_NAME: dict[str, Vehicle] = {v: v for v in VEHICLES}
_GOAL_PARAMS = (0.0, 0.0, 0.0, math.nan)
"""param1–4 of a goal or takeoff: no hold, default acceptance radius, yaw along track."""


def parse_goals(text: str, source: str = "<goals>") -> Mission:
    """A :class:`Mission` from a TOML goal list; errors name ``source`` and the field."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionFileError(f"{source}: not valid TOML: {exc}") from None
    f = Fields(source)
    f.reject_unknown(data, {"vehicle", "world", "takeoff_alt", "goal"}, "")
    name = f.text(data.get("vehicle", "copter"), "vehicle")
    if name not in _VEHICLES_BY_NAME:
        raise f.error("vehicle", f"must be one of {', '.join(VEHICLES)}, got {name!r}")
    vehicle = _VEHICLES_BY_NAME[name]
    world = f.text(data["world"], "world") if "world" in data else None
    waypoints = []
    if "takeoff_alt" in data:
        if vehicle != "copter":
            raise f.error("takeoff_alt", f"only a copter takes off, not a {vehicle}")
        altitude = f.number(data["takeoff_alt"], "takeoff_alt")
        if altitude <= 0:
            raise f.error("takeoff_alt", f"must be positive, got {altitude}")
        waypoints.append(_takeoff(altitude))
    goals = f.array(f.get(data, "goal", ""), "goal")
    if not goals:
        raise f.error("goal", "no goals ([[goal]] tables)")
    for i, raw in enumerate(goals):
        where = f"goal[{i}]"
        goal, north, east = f.goal(raw, where)
        if "up" in goal:
            down = -f.number(goal["up"], f"{where}.up")
        elif vehicle == "copter":
            raise f.error(f"{where}.up", "missing (a copter's goal needs a height)")
        else:
            down = math.nan
        try:
            waypoints.append(_goal(north, east, down))
        except ValueError as exc:  # a goal the mission protocol cannot carry
            raise f.error(where, str(exc)) from None
    if world is not None:
        _check_in_world(f, world, waypoints, vehicle)
    return Mission(tuple(waypoints), vehicle, world=world, source=source)


def _check_in_world(f: Fields, name: str, waypoints: list[Waypoint], vehicle: Vehicle) -> None:
    """Refuse a goal (or takeoff height) the goal list's world has no room for."""
    try:
        world = load_world(name)
    except WorldError as exc:
        raise f.error("world", str(exc)) from None
    if world.robot != VEHICLE_ROBOT[VehicleKind(vehicle)]:
        raise f.error(
            "world", f"{world.name} is a world of the {world.robot} robot, not a {vehicle}'s"
        )
    goals = [w for w in waypoints if w.command == MissionCommand.NAV_WAYPOINT]
    for i, goal in enumerate(goals):
        up = None if vehicle != "copter" else -goal.z
        problem = world.point_problem(goal.x, goal.y, up)
        if problem is not None:
            raise f.error(f"goal[{i}]", f"{problem} of {world.name}")
    if len(goals) < len(waypoints):  # the leading takeoff
        height = -waypoints[0].z
        if not height < world.height:
            raise f.error(
                "takeoff_alt", f"{height:g} m is not below the arena's {world.height:g} m"
            )


def _takeoff(altitude: float) -> Waypoint:
    return Waypoint(
        MissionCommand.NAV_TAKEOFF,
        mavlink.MAV_FRAME_LOCAL_NED,
        _GOAL_PARAMS,
        math.nan,
        math.nan,
        -altitude,
    )


def _goal(north: float, east: float, down: float) -> Waypoint:
    return Waypoint(
        MissionCommand.NAV_WAYPOINT, mavlink.MAV_FRAME_LOCAL_NED, _GOAL_PARAMS, north, east, down
    )


def format_goals(mission: Mission) -> str:
    """TOML goal-list text of a mission (vehicle, world, optional takeoff, goals).

    Raises:
        ValueError: naming the first waypoint that is not a goal as the format holds it
            (see the module docstring; :meth:`Mission.to_local_ned` converts global
            frames), or a copter goal without a height.
    """
    data: dict[str, Any] = {"vehicle": mission.vehicle}
    if mission.world is not None:
        data["world"] = mission.world
    waypoints = list(mission.waypoints)
    first = waypoints[0] if waypoints else None
    if first is not None and first.command == MissionCommand.NAV_TAKEOFF:
        height = -first.z
        if mission.vehicle != "copter" or not height > 0 or first != _takeoff(height):
            raise ValueError(
                "waypoints[0]: a goal list's takeoff is a copter's NAV_TAKEOFF in "
                "MAV_FRAME_LOCAL_NED with default params and no horizontal position"
            )
        data["takeoff_alt"] = height
        del waypoints[0]
    offset = len(mission.waypoints) - len(waypoints)
    goals = []
    for i, w in enumerate(waypoints, start=offset):
        if math.isnan(w.x) or math.isnan(w.y) or w != _goal(w.x, w.y, w.z):
            raise ValueError(
                f"waypoints[{i}]: a goal list holds NAV_WAYPOINTs in MAV_FRAME_LOCAL_NED "
                f"with default params, got command {w.command} in frame {frame_name(w.frame)}"
            )
        goal = {"north": w.x, "east": w.y}
        if not math.isnan(w.z):
            goal["up"] = -w.z
        elif mission.vehicle == "copter":
            raise ValueError(f"waypoints[{i}]: a copter's goal needs a height")
        goals.append(goal)
    if not goals:
        raise ValueError("a goal list needs at least one goal")
    data["goal"] = goals
    return tomli_w.dumps(data)
