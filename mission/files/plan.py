"""QGroundControl's ``.plan`` (JSON plan, file version 1, mission version 2).

``mission.items`` are ``SimpleItem`` s: ``command``, ``frame``, ``params`` (seven numbers,
``null`` for NaN: param1–4, latitude/x, longitude/y, altitude/z), ``autoContinue``;
``doJumpId``, ``Altitude``, ``AltitudeMode`` and ``AMSLAltAboveTerrain`` are QGC's
editing aids and are written but not read (the frame and params[6] say what the vehicle
flies). ``ComplexItem`` s (survey, corridor and structure scans) are refused: QGC expands
them into simple items only on upload. ``plannedHomePosition`` is [lat deg, lon deg, alt
AMSL m]; ``firmwareType`` must be 12 (PX4) or 0 (generic), ``vehicleType`` 2 (quadrotor,
"copter") or 10 (ground rover, "rover"). A non-empty ``geoFence`` or ``rallyPoints`` is
refused, since navstack stores neither (the autopilot answers their upload
MAV_MISSION_UNSUPPORTED). A plan holds the vehicle and QGC's planned speeds besides the
items; it needs a home.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from autopilot.mavlink import mavlink
from mission.files.fields import Fields, join
from mission.files.items import (
    AMSL_FRAMES,
    GLOBAL_FRAMES,
    QGC_CRUISE_SPEED_M_S,
    QGC_HOVER_SPEED_M_S,
    RELATIVE_FRAMES,
    TERRAIN_FRAMES,
    Mission,
    MissionFileError,
    Vehicle,
    Waypoint,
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


def parse_plan(text: str, source: str = "<plan>") -> Mission:
    """A :class:`Mission` from QGroundControl ``.plan`` text; errors name ``source``."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno}, column {exc.colno}"
        raise MissionFileError(f"{source}: {where}: not valid JSON: {exc.msg}") from None
    f = Fields(source)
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


def _speed(f: Fields, m: Mapping[str, Any], key: str, default: float) -> float:
    if key not in m:
        return default
    speed = f.number(m[key], f"mission.{key}")
    if speed <= 0:
        raise f.error(f"mission.{key}", f"must be positive, got {speed}")
    return speed


def _check_empty(
    f: Fields, top: Mapping[str, Any], key: str, lists: tuple[str, ...], why: str
) -> None:
    if key not in top:
        return
    table = f.table(top[key], key)
    for name in lists:
        if name in table and f.array(table[name], f"{key}.{name}"):
            raise f.error(f"{key}.{name}", f"{why}; remove it from the plan")


def _plan_item(f: Fields, raw: Any, where: str) -> Waypoint:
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
        raise f.error(join(where, "type"), f"expected 'SimpleItem', got {kind!r}")
    command = f.integer(f.get(item, "command", where), join(where, "command"))
    frame = f.integer(f.get(item, "frame", where), join(where, "frame"))
    params_where = join(where, "params")
    raw_params = f.array(f.get(item, "params", where), params_where, 7)
    params = [f.number(v, f"{params_where}[{i}]", null=True) for i, v in enumerate(raw_params)]
    autocontinue = f.flag(f.get(item, "autoContinue", where), join(where, "autoContinue"))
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
