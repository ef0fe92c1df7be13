"""Mission files' shared types: a :class:`Mission` of :class:`Waypoint` s, the frames a
waypoint may be in, and :class:`MissionFileError`.

A waypoint is one mission item as MAVLink holds it (MAV_CMD, MAV_FRAME, param1–7). A
mission goes to the vehicle either as the autopilot's local-NED
:class:`~autopilot.mission.MissionItem` s (:meth:`Mission.to_mission_items`, via the same
conversion and checks as an upload over the mission protocol, or
:meth:`Mission.to_wire_items` for the upload itself), or to the policy as a list of
local-NED goals to fly one after another (:meth:`Mission.to_goals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from autopilot.geodesy import GeoReference
from autopilot.mavlink import mavlink
from autopilot.mavlink.missions import INT32_MAX, ItemError, WireItem, item_from_wire
from autopilot.mission import POSITION_COMMANDS, MissionItem

Vehicle = Literal["copter", "rover"]
VEHICLES: tuple[Vehicle, ...] = ("copter", "rover")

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


class MissionFileError(ValueError):
    """A mission file or mission that cannot be used; the message is ``FILE: WHERE: WHY``."""


def frame_name(frame: int) -> str:
    """A MAV_FRAME number with its name, for messages: ``1 (MAV_FRAME_LOCAL_NED)``."""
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
            known = ", ".join(frame_name(f) for f in FILE_FRAMES)
            raise ValueError(f"frame {frame_name(self.frame)} is not supported (known: {known})")
        values = (*params, self.x, self.y, self.z)
        if any(math.isinf(v) for v in values):
            raise ValueError("params must be finite or NaN")
        if self.frame in GLOBAL_FRAMES:
            if not (math.isnan(self.x) or -90 <= self.x <= 90):
                raise ValueError(f"latitude {self.x} out of range [-90, 90]")
            if not (math.isnan(self.y) or -180 <= self.y <= 180):
                raise ValueError(f"longitude {self.y} out of range [-180, 180]")
        elif any(abs(v) * self._wire_scale() > INT32_MAX for v in (self.x, self.y)):
            raise ValueError(f"x, y = {self.x}, {self.y} do not fit MISSION_ITEM_INT")

    def _key(self) -> tuple[Any, ...]:
        return (self.command, self.frame, self.autocontinue, *self.params, self.x, self.y, self.z)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Waypoint):
            return NotImplemented
        return all(_same(a, b) for a, b in zip(self._key(), other._key(), strict=True))

    def __hash__(self) -> int:
        return hash(tuple(None if math.isnan(v) else v for v in self._key()))

    def _wire_scale(self) -> float:
        """MISSION_ITEM_INT's units of x and y per unit of this frame's."""
        if self.frame in GLOBAL_FRAMES:
            return 1e7
        return 1e4 if self.frame == mavlink.MAV_FRAME_LOCAL_NED else 1.0

    def _wire_xy(self) -> tuple[int, int]:
        scale = self._wire_scale()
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
        keeps the current height (a rover's goals). A goal without a horizontal position
        (NaN x or y: "here" to the autopilot) is refused: the policy has nowhere to go.
        Arguments and errors as :meth:`to_mission_items`, which checks every item.
        """
        items = self.to_mission_items(geo, home_z)
        for i, (waypoint, item) in enumerate(zip(self.waypoints, items, strict=True)):
            if item.command in POSITION_COMMANDS and (
                math.isnan(waypoint.x) or math.isnan(waypoint.y)
            ):
                raise self._error(
                    i, "a goal needs a position: its x/latitude or y/longitude is NaN"
                )
        return [item.position_ned.copy() for item in items if item.command in POSITION_COMMANDS]

    def to_local_ned(self, geo: GeoReference, home_z: float = 0.0) -> Mission:
        """This mission with its global-frame waypoints in MAV_FRAME_LOCAL_NED.

        ``home_z`` is NED z of the home that relative altitudes are above [m]. Raises
        :class:`MissionFileError` for a terrain-relative altitude, which has no fixed z.
        """
        waypoints = []
        for i, w in enumerate(self.waypoints):
            if w.frame in TERRAIN_FRAMES:
                raise self._error(i, f"frame {frame_name(w.frame)} has no fixed altitude")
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
