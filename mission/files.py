"""Mission files: QGroundControl ``.plan``, ``QGC WPL 110`` waypoint lists, TOML goal lists.

All three read into one :class:`Mission`, a list of :class:`Waypoint` s as MAVLink
holds them (MAV_CMD, MAV_FRAME, param1–7), and write from it. A mission goes to the
vehicle either as the autopilot's local-NED :class:`~autopilot.mission.MissionItem` s
(:meth:`Mission.to_mission_items`, via the same conversion and checks as an upload over
the mission protocol, or :meth:`Mission.to_wire_items` for the upload itself), or to the
policy as a list of local-NED goals to fly one after another (:meth:`Mission.to_goals`).

Formats (:func:`read_mission` and :func:`write_mission` choose by suffix):

``.plan`` (QGroundControl's JSON plan, file version 1, mission version 2)
    ``mission.items`` are ``SimpleItem`` s: ``command``, ``frame``, ``params`` (seven
    numbers, ``null`` for NaN: param1–4, latitude/x, longitude/y, altitude/z),
    ``autoContinue``; ``doJumpId``, ``Altitude``, ``AltitudeMode`` and
    ``AMSLAltAboveTerrain`` are QGC's editing aids and are written but not read (the
    frame and params[6] say what the vehicle flies). ``ComplexItem`` s (survey, corridor
    and structure scans) are refused: QGC expands them into simple items only on upload.
    ``plannedHomePosition`` is [lat deg, lon deg, alt AMSL m]; ``firmwareType`` must be
    12 (PX4) or 0 (generic), ``vehicleType`` 2 (quadrotor, "copter") or 10 (ground rover,
    "rover"). A non-empty ``geoFence`` or ``rallyPoints`` is refused, since navstack
    stores neither (the autopilot answers their upload MAV_MISSION_UNSUPPORTED).
``.waypoints``, ``.wpl``, ``.txt`` (``QGC WPL 110``)
    The header line, then one item a line, twelve fields separated by tabs (any
    whitespace is accepted): INDEX CURRENT_WP COORD_FRAME COMMAND PARAM1 PARAM2 PARAM3
    PARAM4 LAT LON ALT AUTOCONTINUE; INDEX counts from 0; blank lines and lines starting
    with ``#`` are skipped; ``nan`` is NaN. Item 0 is the home position, not a mission
    item, as ArduPilot, MAVProxy and QGC's export write it (PX4 numbers from the first
    real item instead): a NAV_WAYPOINT in MAV_FRAME_GLOBAL with the home's latitude,
    longitude and altitude AMSL, or at latitude = longitude = 0 when no home is known.
    ``home_item=False`` reads and writes files without it. CURRENT_WP is written 1 on the
    home item and 0 elsewhere, and ignored when read (a mission starts at its first item).
``.toml`` (navstack's goal list, local NED, for the policy)::

        vehicle = "copter"   # optional: "copter" (the default) or "rover"
        world = "aerial-train"  # optional: the world the goals are meant for
        takeoff_alt = 1.5    # optional, copter only: climb to this height first [m]

        [[goal]]
        north = 2.0          # [m]
        east = -1.0          # [m]
        up = 1.5             # height above the ground (NED z = -up) [m]; a copter needs
                             # it, a rover may leave it out (keep its height)

    Each goal is a NAV_WAYPOINT in MAV_FRAME_LOCAL_NED with no hold, the default
    acceptance radius and yaw along the track; ``takeoff_alt`` is a leading NAV_TAKEOFF.

A file that cannot be read raises :class:`MissionFileError`, whose message names the
file, where (``line 4``, ``mission.items[2].params[6]``, ``goal[1].north``) and why.
Each format keeps only what it has room for: a mission written to another format and
read back equals the original in the fields that format holds (vehicle and speeds in a
``.plan``; vehicle and world in a ``.toml``; neither in a ``QGC WPL`` file).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tomli_w
from numpy.typing import NDArray

from autopilot.geodesy import GeoReference
from autopilot.mavlink import mavlink
from autopilot.mavlink.missions import INT32_MAX, ItemError, WireItem, item_from_wire
from autopilot.mission import POSITION_COMMANDS, MissionCommand, MissionItem

Vehicle = Literal["copter", "rover"]
VEHICLES: tuple[Vehicle, ...] = ("copter", "rover")
_VEHICLES_BY_NAME: dict[str, Vehicle] = {v: v for v in VEHICLES}

QGC_CRUISE_SPEED_M_S = 15.0
"""QGroundControl's default planned cruise speed (fixed wing, rover) [m/s]."""
QGC_HOVER_SPEED_M_S = 5.0
"""QGroundControl's default planned multicopter speed [m/s]."""

AMSL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
"""Global frames whose altitude is above mean sea level."""
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
"""Global frames whose altitude is above home."""
TERRAIN_FRAMES = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
"""Global frames whose altitude is above the terrain (navstack flies none of them)."""
GLOBAL_FRAMES = (*AMSL_FRAMES, *RELATIVE_FRAMES, *TERRAIN_FRAMES)
FILE_FRAMES = (*GLOBAL_FRAMES, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_MISSION)
"""The frames a waypoint may be in."""

WPL_HEADER = "QGC WPL 110"
WPL_COLUMNS = (
    "INDEX",
    "CURRENT_WP",
    "COORD_FRAME",
    "COMMAND",
    "PARAM1",
    "PARAM2",
    "PARAM3",
    "PARAM4",
    "LAT",
    "LON",
    "ALT",
    "AUTOCONTINUE",
)

QGC_FIRMWARE_TYPES = (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_GENERIC)
"""``.plan`` firmwareType values read; 12 (PX4) is written."""
QGC_VEHICLE_TYPES: dict[int, Vehicle] = {
    mavlink.MAV_TYPE_QUADROTOR: "copter",
    mavlink.MAV_TYPE_GROUND_ROVER: "rover",
}
"""``.plan`` vehicleType values and the navstack vehicle each stands for."""
_QGC_ALTITUDE_MODES = (
    dict.fromkeys(RELATIVE_FRAMES, 1)
    | dict.fromkeys(AMSL_FRAMES, 2)
    | dict.fromkeys(TERRAIN_FRAMES, 3)
)
"""QGC's AltitudeMode of each global frame: relative, AMSL, above terrain."""

_GOAL_PARAMS = (0.0, 0.0, 0.0, math.nan)
"""param1–4 of a goal or takeoff: no hold, default acceptance radius, yaw along track."""


class MissionFileError(ValueError):
    """A mission file or mission that cannot be used; the message is ``FILE: WHERE: WHY``."""


def _frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return f"{frame} ({entry.name})" if entry is not None else str(frame)


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@dataclass(frozen=True, eq=False, slots=True)
class Waypoint:
    """One mission item as mission files and MISSION_ITEM_INT hold it.

    Equality treats NaN as equal to NaN (an unset parameter equals an unset parameter).

    Attributes:
        command: the MAV_CMD number (0–65535).
        frame: the MAV_FRAME number, one of :data:`FILE_FRAMES`.
        params: param1–param4 in the command's units, NaN where unset; NAV_WAYPOINT:
            hold time [s], acceptance radius [m] (0: default), pass radius [m], yaw [deg].
        x: param5: latitude [deg] in the global frames, north [m] in
            MAV_FRAME_LOCAL_NED, else the raw value; NaN: none ("here").
        y: param6: longitude [deg], east [m], or the raw value; NaN: none.
        z: param7: altitude [m], AMSL, above home or above terrain by the frame; down [m]
            in MAV_FRAME_LOCAL_NED; NaN: none (a waypoint keeps its altitude).
        autocontinue: go on to the next item once this one is done.
    """

    command: int
    frame: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: bool = True

    def __post_init__(self) -> None:
        params = tuple(float(p) for p in self.params)
        if len(params) != 4:
            raise ValueError(f"params holds param1-4, got {len(params)} values")
        object.__setattr__(self, "params", params)
        for name in ("command", "frame"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("x", "y", "z"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "autocontinue", bool(self.autocontinue))
        if not 0 <= self.command <= 0xFFFF:
            raise ValueError(f"command {self.command} is not a MAV_CMD number (0-65535)")
        if self.frame not in FILE_FRAMES:
            known = ", ".join(_frame_name(f) for f in FILE_FRAMES)
            raise ValueError(f"frame {_frame_name(self.frame)} is not supported (known: {known})")
        values = (*params, self.x, self.y, self.z)
        if any(math.isinf(v) for v in values):
            raise ValueError("params must be finite or NaN")
        if self.frame in GLOBAL_FRAMES:
            if not (math.isnan(self.x) or -90 <= self.x <= 90):
                raise ValueError(f"latitude {self.x} out of range [-90, 90]")
            if not (math.isnan(self.y) or -180 <= self.y <= 180):
                raise ValueError(f"longitude {self.y} out of range [-180, 180]")
        elif any(abs(v) > INT32_MAX for v in self._wire_xy()):
            raise ValueError(f"x, y = {self.x}, {self.y} do not fit MISSION_ITEM_INT")

    def _key(self) -> tuple[Any, ...]:
        return (self.command, self.frame, self.autocontinue, *self.params, self.x, self.y, self.z)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Waypoint):
            return NotImplemented
        return all(_same(a, b) for a, b in zip(self._key(), other._key(), strict=True))

    def __hash__(self) -> int:
        return hash(tuple(None if math.isnan(v) else v for v in self._key()))

    def _wire_xy(self) -> tuple[int, int]:
        if self.frame in GLOBAL_FRAMES:
            scale = 1e7
        elif self.frame == mavlink.MAV_FRAME_LOCAL_NED:
            scale = 1e4
        else:
            scale = 1.0
        x, y = (0 if math.isnan(v) else round(v * scale) for v in (self.x, self.y))
        return x, y

    def to_wire(self) -> WireItem:
        """The MISSION_ITEM_INT fields of this item, ``current`` 0.

        Latitude and longitude go as 1e-7 deg, local north and east as 1e-4 m (navstack's
        and PX4's scaling), other x and y rounded; NaN x and y become 0 (for TAKEOFF and
        LAND in a global frame: no horizontal position).
        """
        x, y = self._wire_xy()
        return WireItem(
            self.frame, self.command, 0, int(self.autocontinue), *self.params, x, y, self.z
        )


@dataclass(frozen=True, slots=True)
class Mission:
    """A mission as the files hold it, and what they say about the flight.

    Attributes:
        waypoints: the items in flight order (a ``QGC WPL`` file's home item is not one).
        vehicle: which vehicle flies it.
        home: the planned home: latitude [deg], longitude [deg], altitude AMSL [m]; None
            when the file has none.
        world: the name or file of the world it is meant for (``.toml`` files).
        cruise_speed_m_s: QGC's planned cruise speed (fixed wing, rover) [m/s].
        hover_speed_m_s: QGC's planned multicopter speed [m/s].
        source: where it was read from, for messages; not part of equality.
    """

    waypoints: tuple[Waypoint, ...]
    vehicle: Vehicle = "copter"
    home: tuple[float, float, float] | None = None
    world: str | None = None
    cruise_speed_m_s: float = QGC_CRUISE_SPEED_M_S
    hover_speed_m_s: float = QGC_HOVER_SPEED_M_S
    source: str = field(default="<mission>", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", tuple(self.waypoints))
        if self.vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {', '.join(VEHICLES)}, got {self.vehicle!r}")
        if self.home is not None:
            home = tuple(float(v) for v in self.home)
            if len(home) != 3 or not all(math.isfinite(v) for v in home):
                raise ValueError(f"home must be three finite numbers, got {self.home!r}")
            if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
                raise ValueError(f"home latitude/longitude {home[:2]} out of range")
            object.__setattr__(self, "home", home)
        for name in ("cruise_speed_m_s", "hover_speed_m_s"):
            speed = getattr(self, name)
            if not (math.isfinite(speed) and speed > 0):
                raise ValueError(f"{name} must be positive, got {speed!r}")

    def _error(self, index: int, reason: str) -> MissionFileError:
        return MissionFileError(f"{self.source}: waypoints[{index}]: {reason}")

    def to_wire_items(self) -> list[WireItem]:
        """The MISSION_ITEM_INT fields to upload, in order (see :meth:`Waypoint.to_wire`)."""
        return [w.to_wire() for w in self.waypoints]

    def to_mission_items(self, geo: GeoReference, home_z: float = 0.0) -> list[MissionItem]:
        """The autopilot's local-NED items, converted and checked as an upload would be.

        Args:
            geo: the geodetic origin of the local NED frame.
            home_z: NED z of the home that relative altitudes are above [m]; 0 is the
                ground.

        Raises:
            MissionFileError: naming the waypoint and why navstack cannot fly it
                (unsupported command or frame, bad parameter).
        """
        items = []
        for i, wire in enumerate(self.to_wire_items()):
            try:
                items.append(item_from_wire(wire, geo, home_z))
            except ItemError as exc:
                raise self._error(i, exc.reason) from None
        return items

    def to_goals(self, geo: GeoReference, home_z: float = 0.0) -> list[NDArray[np.float64]]:
        """The local-NED positions [m] of the waypoint and loiter items.

        These are the goals for the policy to fly one after another. TAKEOFF, LAND and
        RETURN_TO_LAUNCH items are left out (they are the autopilot's to fly), and so are
        DO_CHANGE_SPEED items (the policy sets its own pace); a NaN z
        keeps the current height (a rover's goals). Arguments and errors as
        :meth:`to_mission_items`, which checks every item.
        """
        items = self.to_mission_items(geo, home_z)
        return [item.position_ned.copy() for item in items if item.command in POSITION_COMMANDS]

    def to_local_ned(self, geo: GeoReference, home_z: float = 0.0) -> Mission:
        """This mission with its global-frame waypoints in MAV_FRAME_LOCAL_NED.

        ``home_z`` is NED z of the home that relative altitudes are above [m]. Raises
        :class:`MissionFileError` for a terrain-relative altitude, which has no fixed z.
        """
        waypoints = []
        for i, w in enumerate(self.waypoints):
            if w.frame in TERRAIN_FRAMES:
                raise self._error(i, f"frame {_frame_name(w.frame)} has no fixed altitude")
            if w.frame not in GLOBAL_FRAMES:
                waypoints.append(w)
                continue
            down = (home_z if w.frame in RELATIVE_FRAMES else geo.alt_m) - w.z
            north = east = math.nan
            if not (math.isnan(w.x) or math.isnan(w.y)):
                north, east, _ = geo.to_ned(w.x, w.y, geo.alt_m)
            waypoints.append(replace(w, frame=mavlink.MAV_FRAME_LOCAL_NED, x=north, y=east, z=down))
        return replace(self, waypoints=tuple(waypoints))

    def to_global(self, geo: GeoReference, home_z: float = 0.0) -> Mission:
        """This mission with its MAV_FRAME_LOCAL_NED waypoints in GLOBAL_RELATIVE_ALT.

        Altitudes become heights above a home at NED z ``home_z`` [m] (0: the ground);
        a mission without a home gets that one, at ``geo``'s latitude and longitude.
        """
        waypoints = []
        for w in self.waypoints:
            if w.frame != mavlink.MAV_FRAME_LOCAL_NED:
                waypoints.append(w)
                continue
            lat = lon = math.nan
            if not (math.isnan(w.x) or math.isnan(w.y)):
                lat, lon, _ = geo.to_geodetic(np.array([w.x, w.y, 0.0]))
            waypoints.append(
                replace(
                    w,
                    frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    x=lat,
                    y=lon,
                    z=home_z - w.z,
                )
            )
        home = self.home or (geo.lat_deg, geo.lon_deg, geo.alt_m - home_z)
        return replace(self, waypoints=tuple(waypoints), home=home)


# ---------------------------------------------------------------------------- reading aids


class _Fields:
    """Typed reads from JSON or TOML values, each failure naming the file and field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, where: str, reason: str) -> MissionFileError:
        return MissionFileError(f"{self.source}: {where or 'top level'}: {reason}")

    def table(self, value: Any, where: str) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.error(where, f"expected an object/table, got {type(value).__name__}")
        return value

    def get(self, table: Mapping[str, Any], key: str, where: str) -> Any:
        if key not in table:
            raise self.error(_join(where, key), "missing")
        return table[key]

    def integer(self, value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(where, f"expected an integer, got {value!r}")
        return value

    def number(self, value: Any, where: str, *, null: bool = False) -> float:
        if value is None and null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = "a number or null" if null else "a number"
            raise self.error(where, f"expected {kind}, got {value!r}")
        if not math.isfinite(value):
            raise self.error(where, f"must be finite, got {value!r}")
        return float(value)

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.error(where, f"expected a string, got {value!r}")
        return value

    def array(self, value: Any, where: str, length: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.error(where, f"expected an array, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(where, f"expected {length} values, got {len(value)}")
        return value

    def reject_unknown(self, table: Mapping[str, Any], known: set[str], where: str) -> None:
        unknown = sorted(set(table) - known)
        if unknown:
            known_list = ", ".join(sorted(known))
            raise self.error(_join(where, unknown[0]), f"unknown field (known: {known_list})")


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


# ---------------------------------------------------------------------------- .plan


def parse_plan(text: str, source: str = "<plan>") -> Mission:
    """A :class:`Mission` from QGroundControl ``.plan`` text; errors name ``source``."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno}, column {exc.colno}"
        raise MissionFileError(f"{source}: {where}: not valid JSON: {exc.msg}") from None
    f = _Fields(source)
    top = f.table(data, "")
    if f.get(top, "fileType", "") != "Plan":
        raise f.error("fileType", f"expected 'Plan', got {top['fileType']!r}")
    if f.integer(f.get(top, "version", ""), "version") != 1:
        raise f.error("version", f"plan file version {top['version']} is not supported (1)")
    if "groundStation" in top:
        f.text(top["groundStation"], "groundStation")
    _check_empty(f, top, "geoFence", ("polygons", "circles"), "navstack has no geofence")
    _check_empty(f, top, "rallyPoints", ("points",), "navstack has no rally points")
    m = f.table(f.get(top, "mission", ""), "mission")
    if f.integer(f.get(m, "version", "mission"), "mission.version") != 2:
        raise f.error("mission.version", f"mission version {m['version']} is not supported (2)")
    firmware = f.integer(f.get(m, "firmwareType", "mission"), "mission.firmwareType")
    if firmware not in QGC_FIRMWARE_TYPES:
        raise f.error(
            "mission.firmwareType",
            f"{firmware} is not PX4 (12) or generic (0); other firmware reads items differently",
        )
    vehicle_type = f.integer(f.get(m, "vehicleType", "mission"), "mission.vehicleType")
    if vehicle_type not in QGC_VEHICLE_TYPES:
        raise f.error(
            "mission.vehicleType",
            f"{vehicle_type} is neither a quadrotor (2) nor a ground rover (10)",
        )
    cruise = _speed(f, m, "cruiseSpeed", QGC_CRUISE_SPEED_M_S)
    hover = _speed(f, m, "hoverSpeed", QGC_HOVER_SPEED_M_S)
    raw_home = f.array(f.get(m, "plannedHomePosition", "mission"), "mission.plannedHomePosition", 3)
    lat, lon, alt = (
        f.number(v, f"mission.plannedHomePosition[{i}]") for i, v in enumerate(raw_home)
    )
    items = f.array(f.get(m, "items", "mission"), "mission.items")
    waypoints = tuple(_plan_item(f, raw, f"mission.items[{i}]") for i, raw in enumerate(items))
    vehicle = QGC_VEHICLE_TYPES[vehicle_type]
    try:
        return Mission(waypoints, vehicle, (lat, lon, alt), None, cruise, hover, source)
    except ValueError as exc:
        raise f.error("mission.plannedHomePosition", str(exc)) from None


def _speed(f: _Fields, m: Mapping[str, Any], key: str, default: float) -> float:
    if key not in m:
        return default
    speed = f.number(m[key], f"mission.{key}")
    if speed <= 0:
        raise f.error(f"mission.{key}", f"must be positive, got {speed}")
    return speed


def _check_empty(
    f: _Fields, top: Mapping[str, Any], key: str, lists: tuple[str, ...], why: str
) -> None:
    if key not in top:
        return
    table = f.table(top[key], key)
    for name in lists:
        if name in table and f.array(table[name], f"{key}.{name}"):
            raise f.error(f"{key}.{name}", f"{why}; remove it from the plan")


def _plan_item(f: _Fields, raw: Any, where: str) -> Waypoint:
    item = f.table(raw, where)
    kind = f.get(item, "type", where)
    if kind == "ComplexItem":
        complex_type = item.get("complexItemType", "?")
        raise f.error(
            where,
            f"complex item {complex_type!r} is not supported: only SimpleItems "
            "(QGC turns surveys and scans into simple items only on upload)",
        )
    if kind != "SimpleItem":
        raise f.error(_join(where, "type"), f"expected 'SimpleItem', got {kind!r}")
    command = f.integer(f.get(item, "command", where), _join(where, "command"))
    frame = f.integer(f.get(item, "frame", where), _join(where, "frame"))
    params_where = _join(where, "params")
    raw_params = f.array(f.get(item, "params", where), params_where, 7)
    params = [f.number(v, f"{params_where}[{i}]", null=True) for i, v in enumerate(raw_params)]
    autocontinue = f.get(item, "autoContinue", where)
    if not isinstance(autocontinue, bool):
        raise f.error(_join(where, "autoContinue"), f"expected true or false, got {autocontinue!r}")
    p = params
    try:
        return Waypoint(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6], autocontinue)
    except ValueError as exc:
        raise f.error(where, str(exc)) from None


def format_plan(mission: Mission) -> str:
    """QGroundControl ``.plan`` text of a mission (QGC's layout, ``groundStation`` navstack).

    Raises:
        ValueError: the mission has no home (a ``.plan`` needs one; see
            :meth:`Mission.to_global`).
    """
    if mission.home is None:
        raise ValueError("a .plan needs a planned home position; see Mission.to_global")
    vehicle_type = next(t for t, v in QGC_VEHICLE_TYPES.items() if v == mission.vehicle)
    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "navstack",
        "mission": {
            "cruiseSpeed": mission.cruise_speed_m_s,
            "firmwareType": mavlink.MAV_AUTOPILOT_PX4,
            "hoverSpeed": mission.hover_speed_m_s,
            "items": [_plan_json(w, i + 1) for i, w in enumerate(mission.waypoints)],
            "plannedHomePosition": list(mission.home),
            "vehicleType": vehicle_type,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(plan, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _or_null(value: float) -> float | None:
    return None if math.isnan(value) else value


def _plan_json(w: Waypoint, jump_id: int) -> dict[str, Any]:
    item: dict[str, Any] = {
        "autoContinue": w.autocontinue,
        "command": w.command,
        "doJumpId": jump_id,
        "frame": w.frame,
        "params": [_or_null(v) for v in (*w.params, w.x, w.y, w.z)],
        "type": "SimpleItem",
    }
    if w.frame in GLOBAL_FRAMES:
        item["AMSLAltAboveTerrain"] = None
        item["Altitude"] = _or_null(w.z)
        item["AltitudeMode"] = _QGC_ALTITUDE_MODES[w.frame]
    return item


# ---------------------------------------------------------------------------- QGC WPL 110


def parse_wpl(
    text: str, source: str = "<waypoints>", *, home_item: bool = True, vehicle: Vehicle = "copter"
) -> Mission:
    """A :class:`Mission` from ``QGC WPL 110`` text; errors name ``source`` and the line.

    Args:
        text: the file's text.
        source: the file's name, for messages.
        home_item: item 0 is the home position (ArduPilot's convention), not a waypoint.
        vehicle: the vehicle to fly it (the format does not say).
    """
    lines = text.splitlines()
    header = lines[0].strip() if lines else ""
    if header != WPL_HEADER:
        raise MissionFileError(f"{source}: line 1: expected {WPL_HEADER!r}, got {header!r}")
    rows: list[tuple[int, Waypoint]] = []
    for number, line in enumerate(lines[1:], start=2):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            rows.append((number, _wpl_row(stripped, len(rows), f"{source}: line {number}")))
    if not home_item:
        return Mission(tuple(w for _, w in rows), vehicle, source=source)
    if not rows:
        raise MissionFileError(f"{source}: line 1: no item 0 (the home position)")
    number, item = rows.pop(0)
    if item.command != MissionCommand.NAV_WAYPOINT or item.frame != mavlink.MAV_FRAME_GLOBAL:
        raise MissionFileError(
            f"{source}: line {number}: item 0 is the home position: expected command 16 "
            f"(NAV_WAYPOINT) in frame 0 (MAV_FRAME_GLOBAL), got command {item.command} "
            f"in frame {_frame_name(item.frame)}"
        )
    home = None if (item.x, item.y) == (0.0, 0.0) else (item.x, item.y, item.z)
    try:
        return Mission(tuple(w for _, w in rows), vehicle, home, source=source)
    except ValueError as exc:
        raise MissionFileError(f"{source}: line {number}: home: {exc}") from None


def _wpl_row(line: str, index: int, where: str) -> Waypoint:
    fields = line.split()
    if len(fields) != len(WPL_COLUMNS):
        raise MissionFileError(
            f"{where}: expected {len(WPL_COLUMNS)} fields ({' '.join(WPL_COLUMNS)}), "
            f"got {len(fields)}"
        )
    values: list[float] = []
    for column, (name, value) in enumerate(zip(WPL_COLUMNS, fields, strict=True), start=1):
        integer = column <= 4 or column == 12
        try:
            values.append(int(value) if integer else float(value))
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise MissionFileError(
                f"{where}, column {column} ({name}): expected {kind}, got {value!r}"
            ) from None
    seq, current, frame, command, *n, autocontinue = values
    if seq != index:
        raise MissionFileError(f"{where}, column 1 (INDEX): expected {index}, got {seq}")
    for column, flag in ((2, current), (12, autocontinue)):
        if flag not in (0, 1):
            name = WPL_COLUMNS[column - 1]
            raise MissionFileError(
                f"{where}, column {column} ({name}): expected 0 or 1, got {flag}"
            )
    try:
        return Waypoint(
            int(command), int(frame), (n[0], n[1], n[2], n[3]), n[4], n[5], n[6], bool(autocontinue)
        )
    except ValueError as exc:
        raise MissionFileError(f"{where}: {exc}") from None


def format_wpl(mission: Mission, *, home_item: bool = True) -> str:
    """``QGC WPL 110`` text of a mission.

    With ``home_item`` (ArduPilot's convention) item 0 is the home, at latitude =
    longitude = altitude = 0 when the mission has none. Numbers are written in Python's
    shortest exact form (``repr``), so they read back bit for bit. Vehicle, world and
    speeds are not written.
    """
    rows = []
    if home_item:
        lat, lon, alt = mission.home or (0.0, 0.0, 0.0)
        home = Waypoint(
            MissionCommand.NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, (0, 0, 0, 0), lat, lon, alt
        )
        rows.append((home, 1))
    rows += [(w, 0) for w in mission.waypoints]
    lines = [WPL_HEADER]
    for index, (w, current) in enumerate(rows):
        numbers = (repr(v) for v in (*w.params, w.x, w.y, w.z))
        head = (index, current, w.frame, w.command)
        lines.append("\t".join([*map(str, head), *numbers, str(int(w.autocontinue))]))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- .toml goals


def parse_goals(text: str, source: str = "<goals>") -> Mission:
    """A :class:`Mission` from a TOML goal list; errors name ``source`` and the field."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionFileError(f"{source}: not valid TOML: {exc}") from None
    f = _Fields(source)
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
        goal = f.table(raw, where)
        f.reject_unknown(goal, {"north", "east", "up"}, where)
        north = f.number(f.get(goal, "north", where), f"{where}.north")
        east = f.number(f.get(goal, "east", where), f"{where}.east")
        if "up" in goal:
            down = -f.number(goal["up"], f"{where}.up")
        elif vehicle == "copter":
            raise f.error(f"{where}.up", "missing (a copter's goal needs a height)")
        else:
            down = math.nan
        waypoints.append(_goal(north, east, down))
    return Mission(tuple(waypoints), vehicle, world=world, source=source)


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
                f"with default params, got command {w.command} in frame {_frame_name(w.frame)}"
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


# ---------------------------------------------------------------------------- files

_PLAN_SUFFIXES = (".plan",)
_WPL_SUFFIXES = (".waypoints", ".wpl", ".txt")
_GOALS_SUFFIXES = (".toml",)


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    for kind, suffixes in (
        ("plan", _PLAN_SUFFIXES),
        ("wpl", _WPL_SUFFIXES),
        ("goals", _GOALS_SUFFIXES),
    ):
        if suffix in suffixes:
            return kind
    known = ", ".join((*_PLAN_SUFFIXES, *_WPL_SUFFIXES, *_GOALS_SUFFIXES))
    raise MissionFileError(f"{path}: unknown mission file type {suffix!r} (known: {known})")


def read_mission(path: str | Path) -> Mission:
    """Read a mission file, its format chosen by suffix (see the module docstring).

    ``QGC WPL`` files are read with item 0 as home and as a copter's; call
    :func:`parse_wpl` for other choices.
    """
    path = Path(path)
    kind = _kind(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # tolerates a byte-order mark
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise MissionFileError(f"{path}: cannot read: {reason}") from exc
    if kind == "plan":
        return parse_plan(text, str(path))
    if kind == "wpl":
        return parse_wpl(text, str(path))
    return parse_goals(text, str(path))


def write_mission(mission: Mission, path: str | Path) -> None:
    """Write a mission file, its format chosen by suffix (``QGC WPL``: with a home item).

    Raises:
        MissionFileError: an unknown suffix.
        ValueError: a mission the format cannot hold (see :func:`format_plan`,
            :func:`format_goals`).
    """
    path = Path(path)
    kind = _kind(path)
    if kind == "plan":
        text = format_plan(mission)
    elif kind == "wpl":
        text = format_wpl(mission)
    else:
        text = format_goals(mission)
    path.write_text(text, encoding="utf-8")
