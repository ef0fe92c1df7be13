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
    MAX_CRUISE_SPEED_MPS,
    CruiseSpeed,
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
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178


SPEED_NO_CHANGE = -1.0
"""DO_CHANGE_SPEED speed (and throttle) that keeps the current one (MAVLink's value)."""
SPEED_DEFAULT = -2.0
"""DO_CHANGE_SPEED speed (and throttle) that returns to the default (MAVLink's value)."""


@dataclass(frozen=True)
class SpeedChange:
    """What a DO_CHANGE_SPEED asks for, in MAVLink's terms (param1 to param3).

    Attributes:
        speed_type: 0 airspeed or 1 ground speed (NaN: unset); a copter without an
            airspeed sensor flies both as ground speed, as PX4 does.
        speed_mps: the new cruise speed [m/s], or :data:`SPEED_NO_CHANGE` or
            :data:`SPEED_DEFAULT`.
        throttle: a fixed-wing setting, kept only to download the item as uploaded:
            :data:`SPEED_NO_CHANGE`, :data:`SPEED_DEFAULT`, 0 or NaN.
    """

    speed_type: float = 1.0
    speed_mps: float = SPEED_NO_CHANGE
    throttle: float = SPEED_NO_CHANGE

    def problem(self) -> tuple[int, str] | None:
        """Why navstack cannot make this change: the MAVLink parameter (1 to 3) at fault
        and the reason; ``None`` if it can."""
        if not (math.isnan(self.speed_type) or self.speed_type in (0.0, 1.0)):
            return 1, f"speed type {self.speed_type}: only air (0) or ground (1) speed"
        speed, top = self.speed_mps, MAX_CRUISE_SPEED_MPS
        if speed not in (SPEED_NO_CHANGE, SPEED_DEFAULT) and not 0 < speed <= top:
            return 2, f"speed {speed} m/s: must be in (0, {top:g}], -1 or -2"
        unchanged = (SPEED_NO_CHANGE, SPEED_DEFAULT, 0.0)
        if not (math.isnan(self.throttle) or self.throttle in unchanged):
            return 3, "a throttle setting is for fixed-wing vehicles"
        return None

    def apply(self, cruise: CruiseSpeed) -> None:
        if self.speed_mps == SPEED_DEFAULT:
            cruise.override_mps = None
        elif self.speed_mps != SPEED_NO_CHANGE:
            cruise.override_mps = self.speed_mps


POSITION_COMMANDS = (
    MissionCommand.NAV_WAYPOINT,
    MissionCommand.NAV_LOITER_UNLIM,
    MissionCommand.NAV_LOITER_TIME,
)
"""The items that go to a horizontal position of their own (the policy's goals)."""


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
        speed: DO_CHANGE_SPEED: the change (``None`` for every other command).
    """

    command: MissionCommand
    position_ned: Vector3 = field(default_factory=_nan3)
    hold_time_s: float = 0.0
    acceptance_radius_m: float = math.nan
    yaw: float = math.nan
    speed: SpeedChange | None = None

    def check(self) -> None:
        """Raise ValueError for an item that cannot be flown."""
        p = self.position_ned
        if np.any(np.isinf(p)) or not math.isfinite(self.hold_time_s) or self.hold_time_s < 0:
            raise ValueError(f"{self.command.name}: non-finite position or bad hold time")
        if self.command in POSITION_COMMANDS and np.any(np.isnan(p[:2])):
            raise ValueError(f"{self.command.name}: needs a horizontal position")
        if not (math.isnan(self.acceptance_radius_m) or self.acceptance_radius_m > 0):
            raise ValueError(f"{self.command.name}: acceptance radius must be positive")
        if (self.speed is not None) != (self.command is MissionCommand.DO_CHANGE_SPEED):
            raise ValueError(f"{self.command.name}: a speed change belongs to DO_CHANGE_SPEED")
        if self.speed is not None and (problem := self.speed.problem()) is not None:
            raise ValueError(f"{self.command.name}: {problem[1]}")


class MissionExecutor:
    """Flies the items of a mission in order, from a current item.

    ``reached`` lists the indices of items completed since the last call of
    :meth:`take_reached` (MISSION_ITEM_REACHED); :attr:`current` is MISSION_CURRENT.
    When the last item is done the vehicle holds (PX4 loiters at the last waypoint),
    unless that item landed it. ``takeoff_first``: a copter starting on the ground with
    a mission that does not begin with a takeoff climbs to the first item's altitude
    (or MIS_TAKEOFF_ALT) first, as PX4 does.

    An unlimited loiter holds at its point for good: it is never reached, and the items
    after it are flown only once the current item is moved on (as in PX4).

    Speed: the mission starts at the default cruise speed with the last DO_CHANGE_SPEED
    before ``start`` applied (PX4 replays the speed items it skipped when a mission is
    resumed); a DO_CHANGE_SPEED item changes ``cruise`` when it is reached and the mission
    goes on at once.
    """

    def __init__(
        self,
        items: list[MissionItem],
        params: NavigatorParams,
        home_ned: Vector3,
        ground: bool,
        start: int = 0,
        takeoff_first: bool = False,
        cruise: CruiseSpeed | None = None,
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
        self.cruise = cruise or CruiseSpeed()
        self.cruise.override_mps = None
        for item in items[:start]:
            if item.speed is not None:
                item.speed.apply(self.cruise)

    def take_reached(self) -> list[int]:
        reached, self._reached = self._reached, []
        return reached

    def _task_for(self, item: MissionItem, nav: NavState) -> FlightTask:
        p, params, ground, cruise = item.position_ned, self.params, self.ground, self.cruise
        if item.speed is not None:  # the last item: the mission ends with it
            item.speed.apply(cruise)
            return Wait(0.0, ground=ground)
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
            goto = GoTo(params, np.array([*spot, math.nan]), cruise=cruise)
            return Sequence(goto, Land(params, spot))
        if item.command is MissionCommand.NAV_RETURN_TO_LAUNCH:
            return return_to_launch(params, nav, self.home_ned, ground, cruise)
        goto = GoTo(params, p, item.acceptance_radius_m, item.yaw, ground=ground, cruise=cruise)
        if item.command is MissionCommand.NAV_LOITER_UNLIM:
            return Sequence(goto, Hold(ground))  # never done, as in PX4: nothing follows
        return Sequence(goto, Wait(item.hold_time_s, ground=ground))

    def _pass_speed_items(self) -> None:
        """Apply the speed items from the current one on and move past them, each reported
        reached at once (they take no time), up to the next item that flies."""
        while (speed := self.items[self.current].speed) is not None:
            if self.current + 1 == len(self.items):
                return  # the last item: its task applies it and ends the mission
            speed.apply(self.cruise)
            self._reached.append(self.current)
            self.current += 1

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self.finished:
            assert self._task is not None
            return self._task.update(nav)
        if self._task is None:
            self._pass_speed_items()
            item = self.items[self.current]
            self._task = self._task_for(item, nav)
            # A speed item is current here only as the last item: nowhere to fly to.
            no_takeoff = (MissionCommand.NAV_TAKEOFF, MissionCommand.DO_CHANGE_SPEED)
            if self._takeoff_first and item.command not in no_takeoff:
                z = item.position_ned[2]
                home_z = float(self.home_ned[2])
                altitude = self.params.takeoff_altitude_m if math.isnan(z) else home_z - z
                self._task = Sequence(Takeoff(self.params, home_z, altitude), self._task)
        setpoint = self._task.update(nav)
        if self._task.done:
            self._reached.append(self.current)
            if self.current + 1 < len(self.items):
                self.current += 1
                self._pass_speed_items()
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
