"""Missions: a list of items flown one after another, as PX4's navigator does.

Items are in the local NED frame; the MAVLink mission protocol converts
``MISSION_ITEM_INT`` (global, relative altitude) to and from this form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from autopilot.flight_tasks import (
    FlightTask,
    GoTo,
    Hold,
    Land,
    NavigatorParams,
    Sequence,
    Takeoff,
    Wait,
    return_to_launch,
)
from autopilot.setpoints import NavState, TrajectorySetpoint

Vector3 = NDArray[np.float64]


class MissionCommand(IntEnum):
    """The MAV_CMD numbers of the items navstack flies."""

    NAV_WAYPOINT = 16
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22


def _nan3() -> Vector3:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class MissionItem:
    """One mission item in local NED.

    Attributes:
        command: what to do.
        position_ned: where [m]. TAKEOFF uses only z (the altitude to climb to; NaN
            for MIS_TAKEOFF_ALT); LAND uses north/east (NaN: land where you are); RTL
            uses nothing. A NaN altitude on a waypoint keeps the current altitude.
        hold_time_s: WAYPOINT: time to hold once reached; LOITER_TIME: time to loiter [s].
        acceptance_radius_m: horizontal acceptance; NaN for NAV_ACC_RAD [m].
        yaw: heading to hold there [rad]; NaN to face the direction of travel.
    """

    command: MissionCommand
    position_ned: Vector3 = field(default_factory=_nan3)
    hold_time_s: float = 0.0
    acceptance_radius_m: float = math.nan
    yaw: float = math.nan

    def check(self) -> None:
        """Raise ValueError for an item that cannot be flown."""
        p = self.position_ned
        if np.any(np.isinf(p)) or not math.isfinite(self.hold_time_s) or self.hold_time_s < 0:
            raise ValueError(f"{self.command.name}: non-finite position or bad hold time")
        needs_position = (MissionCommand.NAV_WAYPOINT, MissionCommand.NAV_LOITER_TIME)
        if self.command in needs_position and np.any(np.isnan(p[:2])):
            raise ValueError(f"{self.command.name}: needs a horizontal position")
        if not (math.isnan(self.acceptance_radius_m) or self.acceptance_radius_m > 0):
            raise ValueError(f"{self.command.name}: acceptance radius must be positive")


class MissionExecutor:
    """Flies the items of a mission in order, from a current item.

    ``reached`` lists the indices of items completed since the last call of
    :meth:`take_reached` (MISSION_ITEM_REACHED); :attr:`current` is MISSION_CURRENT.
    When the last item is done the vehicle holds (PX4 loiters at the last waypoint),
    unless that item landed it. ``takeoff_first``: a copter starting on the ground with
    a mission that does not begin with a takeoff climbs to the first item's altitude
    (or MIS_TAKEOFF_ALT) first, as PX4 does.
    """

    def __init__(
        self,
        items: list[MissionItem],
        params: NavigatorParams,
        home_ned: Vector3,
        ground: bool,
        start: int = 0,
        takeoff_first: bool = False,
    ) -> None:
        if not items:
            raise ValueError("the mission is empty")
        if not 0 <= start < len(items):
            raise ValueError(f"mission item {start} does not exist ({len(items)} items)")
        self.items = items
        self.params = params
        self.home_ned = home_ned
        self.ground = ground
        self.current = start
        self.finished = False
        self._task: FlightTask | None = None
        self._reached: list[int] = []
        self._takeoff_first = takeoff_first

    def take_reached(self) -> list[int]:
        reached, self._reached = self._reached, []
        return reached

    def _task_for(self, item: MissionItem, nav: NavState) -> FlightTask:
        p, params, ground = item.position_ned, self.params, self.ground
        if item.command is MissionCommand.NAV_TAKEOFF:
            if ground:
                return Wait(0.0, ground=True)
            altitude = params.takeoff_altitude_m if math.isnan(p[2]) else self.home_ned[2] - p[2]
            return Takeoff(params, self.home_ned[2], altitude)
        if item.command is MissionCommand.NAV_LAND:
            if ground:
                return Sequence(GoTo(params, p, ground=True), Wait(0.0, ground=True))
            spot = None if np.any(np.isnan(p[:2])) else p[:2].copy()
            if spot is None:
                return Land(params)
            return Sequence(GoTo(params, np.array([*spot, math.nan])), Land(params, spot))
        if item.command is MissionCommand.NAV_RETURN_TO_LAUNCH:
            return return_to_launch(params, nav, self.home_ned, ground)
        goto = GoTo(params, p, item.acceptance_radius_m, item.yaw, ground=ground)
        return Sequence(goto, Wait(item.hold_time_s, ground=ground))

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self.finished:
            assert self._task is not None
            return self._task.update(nav)
        if self._task is None:
            item = self.items[self.current]
            self._task = self._task_for(item, nav)
            if self._takeoff_first and item.command is not MissionCommand.NAV_TAKEOFF:
                z = item.position_ned[2]
                home_z = float(self.home_ned[2])
                altitude = self.params.takeoff_altitude_m if math.isnan(z) else home_z - z
                self._task = Sequence(Takeoff(self.params, home_z, altitude), self._task)
        setpoint = self._task.update(nav)
        if self._task.done:
            self._reached.append(self.current)
            if self.current + 1 < len(self.items):
                self.current += 1
                self._task = self._task_for(self.items[self.current], nav)
                setpoint = self._task.update(nav)
            else:
                self.finished = True
                last = self.items[self.current].command
                if last not in (MissionCommand.NAV_LAND, MissionCommand.NAV_RETURN_TO_LAUNCH):
                    self._task = Hold(self.ground)
                    setpoint = self._task.update(nav)
        return setpoint

    @property
    def landed_by_mission(self) -> bool:
        """The mission ended with a landing (LAND or RTL item, copter)."""
        last = self.items[self.current].command
        landing = (MissionCommand.NAV_LAND, MissionCommand.NAV_RETURN_TO_LAUNCH)
        return self.finished and not self.ground and last in landing
