"""The commander: arming, modes and failsafes, with PX4's semantics, in sim time.

Each step the commander takes the navigation state, decides what the vehicle should be
doing (arming state, mode, failsafe) and hands the controllers an
:class:`ActuatorIntent`. Requests from outside (MAVLink commands) are method calls that
answer with a :class:`CommandResult`; a refusal always carries a reason.

Failsafes, each timed on the vehicle clock (copter action / rover action):

- offboard setpoints older than COM_OF_LOSS_T: HOLD, then after COM_FAIL_ACT_T the
  COM_OBL_RC_ACT action (LAND) / HOLD (stopped);
- position invalid for COM_POS_FS_DELAY (GPS lost): LAND without position / HOLD;
- estimator unhealthy: LAND without position / HOLD;
- geofence breach (arena box, altitude above home): GF_ACTION (HOLD);
- battery below BAT_CRIT_THR: RTL; below BAT_EMERGEN_THR: LAND / HOLD.

Crashes (:meth:`Commander.crashed`): the firmware reports motors that stopped in flight (a
copter's crash) or a bumper that touched (a rover's); the commander says so (a CRITICAL
STATUSTEXT "Crash detected: ..."). A crashed copter takes no further failsafe action
(its motors are gone) and, once its land detector sees it on the ground, disarms after
COM_DISARM_LAND whatever the mode, as PX4's auto-disarm does; a rover stands at its
bumper and keeps its failsafes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
    Takeoff,
    return_to_launch,
)
from autopilot.mission import MissionExecutor, MissionItem
from autopilot.modes import AVAILABLE_MODES, FlightMode, VehicleKind
from autopilot.params import check_params, param
from autopilot.setpoints import ActuatorIntent, NavState, TrajectorySetpoint

Vector3 = NDArray[np.float64]


class Severity(IntEnum):
    """MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class FailsafeAction(IntEnum):
    """Actions a failsafe may take (the values of COM_OBL_RC_ACT and GF_ACTION)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 4


@dataclass(frozen=True)
class CommanderParams:
    """Arming, failsafe and geofence settings (PX4 names; values our defaults)."""

    offboard_loss_timeout_s: float = param(
        1.0, unit="s", min=0.05, max=60.0, doc="Offboard setpoint stream lost after this.",
        name="COM_OF_LOSS_T",
    )  # fmt: skip
    offboard_loss_action: int = param(
        int(FailsafeAction.LAND), unit="", min=0, max=4,
        doc="Action after offboard loss, once the hold delay has passed (2 hold, 3 RTL, "
        "4 land).", name="COM_OBL_RC_ACT",
    )  # fmt: skip
    failsafe_hold_s: float = param(
        5.0, unit="s", min=0.0, max=25.0, doc="Hold this long before a delayed action.",
        name="COM_FAIL_ACT_T",
    )  # fmt: skip
    position_loss_delay_s: float = param(
        1.0, unit="s", min=0.0, max=100.0, doc="Position invalid this long: failsafe.",
        name="COM_POS_FS_DELAY",
    )  # fmt: skip
    disarm_after_land_s: float = param(
        2.0, unit="s", min=0.0, max=20.0, doc="Disarm this long after landing (0: never).",
        name="COM_DISARM_LAND",
    )  # fmt: skip
    disarm_preflight_s: float = param(
        10.0, unit="s", min=0.0, max=60.0,
        doc="Disarm if armed this long on the ground without taking off (0: never).",
        name="COM_DISARM_PRFLT",
    )  # fmt: skip
    geofence_action: int = param(
        int(FailsafeAction.HOLD), unit="", min=0, max=4,
        doc="Action on a geofence breach (1 warn, 2 hold, 3 RTL, 4 land).", name="GF_ACTION",
    )  # fmt: skip
    geofence_predict: bool = param(
        True, unit="", doc="Act on where the vehicle would stop, not only where it is.",
        name="GF_PREDICT",
    )  # fmt: skip
    geofence_brake_decel_mps2: float = param(
        1.0, unit="m/s^2", min=0.1, max=20.0,
        doc="Deceleration assumed for the predicted stopping point (with the attitude "
        "loop's lag, a hold from 1 m/s stops about 0.5 m on).",
    )  # fmt: skip
    geofence_max_altitude_m: float = param(
        0.0, unit="m", min=0.0, max=10_000.0,
        doc="Highest allowed altitude above home (0: no limit).", name="GF_MAX_VER_DIST",
    )  # fmt: skip
    battery_critical: float = param(
        0.07, unit="", min=0.0, max=0.5, doc="Critical charge: RTL.", name="BAT_CRIT_THR"
    )
    battery_emergency: float = param(
        0.05, unit="", min=0.0, max=0.5, doc="Emergency charge: land.", name="BAT_EMERGEN_THR"
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The answer to a request: accepted, or refused with a reason."""

    accepted: bool
    reason: str = ""

    @classmethod
    def ok(cls) -> CommandResult:
        return cls(True)

    @classmethod
    def refuse(cls, reason: str) -> CommandResult:
        return cls(False, reason)


@dataclass(frozen=True, slots=True)
class StatusText:
    """A message for the ground station (MAVLink STATUSTEXT)."""

    time_us: int
    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class Failsafe:
    """The failsafe in effect."""

    reason: str
    since_us: int


@dataclass(frozen=True, slots=True)
class GeofenceBox:
    """The horizontal inclusion area, e.g. an arena minus a margin [m]."""

    north_min: float
    north_max: float
    east_min: float
    east_max: float

    def contains(self, position_ned: Vector3) -> bool:
        north, east = float(position_ned[0]), float(position_ned[1])
        return self.north_min <= north <= self.north_max and self.east_min <= east <= self.east_max


class LandDetector:
    """On the ground or in the air (PX4's multicopter land detector, simplified).

    Landed: the thrust has fallen below 30 % of hover thrust while the vertical speed
    is under 0.25 m/s, for 1 s: on the ground the velocity loop winds the thrust down,
    in the air it never can. Or, as PX4 decides when it cannot trust the vertical speed,
    the thrust has stayed that low for 8 s (LOW_THRUST_ALONE_S): a vehicle whose motors
    stopped falls and lies still, and the estimate shaken by the impact takes a while to
    settle. Airborne again once 0.5 m above where it last stood. Height above home is not
    used: it is only as good as the estimate was when home was set. A rover is always
    landed.
    """

    TRIGGER_S = 1.0
    LOW_THRUST = 0.3
    LOW_THRUST_ALONE_S = 8.0
    CLIMB_M = 0.5

    def __init__(self, ground_vehicle: bool) -> None:
        self._ground = ground_vehicle
        self.landed = True
        self._ground_z: float | None = None
        self._calm_since_us: int | None = None
        self._low_thrust_since_us: int | None = None

    def update(self, nav: NavState) -> bool:
        if self._ground:
            return True
        z = float(nav.position_ned[2])
        if self.landed:
            if self._ground_z is None or nav.thrust_ratio < self.LOW_THRUST:
                self._ground_z = z  # follow the estimate while standing
            self.landed = self._ground_z - z < self.CLIMB_M
            self._calm_since_us = self._low_thrust_since_us = None
            return self.landed
        low_thrust = nav.thrust_ratio < self.LOW_THRUST
        calm = low_thrust and abs(nav.velocity_ned[2]) < 0.25
        self._calm_since_us = _since(self._calm_since_us, calm, nav.time_us)
        self._low_thrust_since_us = _since(self._low_thrust_since_us, low_thrust, nav.time_us)
        calm_long = (
            self._calm_since_us is not None
            and nav.time_us - self._calm_since_us >= self.TRIGGER_S * 1e6
        )
        low_long = (
            self._low_thrust_since_us is not None
            and nav.time_us - self._low_thrust_since_us >= self.LOW_THRUST_ALONE_S * 1e6
        )
        if calm_long or low_long:
            self.landed = True
            self._ground_z = z
        return self.landed


def _since(start_us: int | None, holds: bool, now_us: int) -> int | None:
    """When a condition that holds now began (``None`` while it does not hold)."""
    if not holds:
        return None
    return now_us if start_us is None else start_us


def _speed_refusal(speed_mps: float | None) -> CommandResult | None:
    if speed_mps is None or 0 < speed_mps <= MAX_CRUISE_SPEED_MPS:
        return None
    return CommandResult.refuse(f"speed {speed_mps} m/s out of range (0, {MAX_CRUISE_SPEED_MPS:g}]")


class Commander:
    """Arming, modes, failsafes and the automatic modes of one vehicle."""

    def __init__(
        self,
        kind: VehicleKind,
        params: CommanderParams | None = None,
        navigator: NavigatorParams | None = None,
    ) -> None:
        self.kind = kind
        self.params = params or CommanderParams()
        self.navigator = navigator or NavigatorParams()
        self.geofence: GeofenceBox | None = None
        self.mission: list[MissionItem] = []
        self._ground = kind is VehicleKind.ROVER
        self.cruise = CruiseSpeed()
        """The cruise speed of automatic travel, which DO_CHANGE_SPEED sets."""
        self.restart()

    def restart(self) -> None:
        """Back to the state after power-on (disarmed, landed, HOLD, no home, no offboard
        stream), keeping the parameters, the geofence and the stored mission."""
        self.armed = False
        self.mode = FlightMode.HOLD
        self.failsafe: Failsafe | None = None
        self.home_ned: Vector3 | None = None
        self.cruise.override_mps = None
        self._travel = self.cruise
        self._land_detector = LandDetector(self._ground)
        self._task: FlightTask = Hold(self._ground)
        self._executor: MissionExecutor | None = None
        self._offboard: TrajectorySetpoint | None = None
        self._offboard_time_us: int | None = None
        self._nav: NavState | None = None
        self._events: list[StatusText] = []
        self._armed_since_us = 0
        self._landed_since_us: int | None = None
        self._position_invalid_since_us: int | None = None
        self._delayed_action: tuple[int, FlightMode] | None = None
        self._fence_breached = False
        self._battery_stage = 0
        self._mission_current = 0
        self._took_off = False
        self.crash: str | None = None
        """What crashed the vehicle since it was armed (:meth:`crashed`), ``None`` if
        nothing did."""

    # ------------------------------------------------------------------ state

    @property
    def landed(self) -> bool:
        return self._land_detector.landed

    @property
    def landed_state(self) -> LandedState:
        if self._ground or self.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def travel_speed_mps(self) -> float | None:
        """The speed automatic travel asks for now [m/s]: a DO_CHANGE_SPEED's or a
        reposition's; ``None`` for the default (a rover's guidance reads it)."""
        return self._travel.override_mps

    @property
    def mission_current(self) -> int:
        """The mission item being flown (or next to fly) — MISSION_CURRENT."""
        return self._executor.current if self._executor is not None else self._mission_current

    @property
    def mission_finished(self) -> bool:
        return self._executor is not None and self._executor.finished

    def take_events(self) -> list[StatusText]:
        """Status messages since the last call."""
        events, self._events = self._events, []
        return events

    def take_reached(self) -> list[int]:
        """Mission items completed since the last call — MISSION_ITEM_REACHED."""
        return self._executor.take_reached() if self._executor is not None else []

    def _say(self, severity: Severity, text: str) -> None:
        time_us = self._nav.time_us if self._nav is not None else 0
        self._events.append(StatusText(time_us, severity, text))

    # ------------------------------------------------------------------ requests

    def prearm_failure(self) -> str | None:
        """Why arming would be refused now, ``None`` if every pre-arm check passes."""
        nav = self._nav
        if nav is None:
            return "no navigation state yet"
        if not nav.estimator_healthy:
            return "estimator not healthy"
        if not nav.gps_fix:
            return "no 3D GPS fix"
        if not nav.position_valid:
            return "position estimate not valid"
        if self.geofence is not None and not self.geofence.contains(nav.position_ned):
            return "outside the geofence"
        if nav.battery_remaining <= self.params.battery_critical:
            return "battery critically low"
        return None

    def arm(self, force: bool = False) -> CommandResult:
        """Arm (PX4: refused with a reason unless every pre-arm check passes or forced)."""
        if self.armed:
            return CommandResult.ok()
        failure = self.prearm_failure()
        if failure is not None and not force:
            self._say(Severity.CRITICAL, f"Arming denied: {failure}")
            return CommandResult.refuse(failure)
        if self._nav is None:
            return CommandResult.refuse("no navigation state yet")
        self.armed = True
        self._armed_since_us = self._nav.time_us
        self._landed_since_us = None
        self.home_ned = self._nav.position_ned.copy()
        self.failsafe = None
        self.crash = None
        self._battery_stage = 0
        self._fence_breached = False
        self._delayed_action = None
        self._enter(self.mode, announce=False)
        self._say(Severity.INFO, "Armed")
        return CommandResult.ok()

    def crashed(self, what: str) -> None:
        """The firmware's report of a crash (``what``: how it knows, e.g. "the motors
        stopped in flight"): said once per arming (module docstring). Ignored while
        disarmed."""
        if not self.armed or self.crash is not None:
            return
        self.crash = what
        self.failsafe = None
        self._delayed_action = None
        self._say(Severity.CRITICAL, f"Crash detected: {what}")

    def disarm(self, force: bool = False) -> CommandResult:
        """Disarm; in the air only when forced (PX4's kill)."""
        if not self.armed:
            return CommandResult.ok()
        if not self.landed and not force:
            return CommandResult.refuse("in the air: land first or force")
        self._disarm("Disarmed")
        return CommandResult.ok()

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.failsafe = None
        self._delayed_action = None
        self._say(Severity.INFO, text)

    def set_mode(self, mode: FlightMode) -> CommandResult:
        """Switch mode; OFFBOARD only while a setpoint stream is live."""
        if mode not in AVAILABLE_MODES[self.kind]:
            return CommandResult.refuse(f"{mode.name} is not available on a {self.kind.value}")
        if mode is FlightMode.OFFBOARD and not self._offboard_live():
            return CommandResult.refuse("no offboard setpoint stream")
        if mode is FlightMode.MISSION and not self.mission:
            return CommandResult.refuse("no mission uploaded")
        if mode is FlightMode.TAKEOFF and not self.armed:
            return CommandResult.refuse("not armed")
        if mode is FlightMode.RTL and self.home_ned is None:
            return CommandResult.refuse("no home position")
        self.failsafe = None
        self._delayed_action = None
        self._enter(mode)
        return CommandResult.ok()

    def takeoff(self, altitude_m: float = math.nan) -> CommandResult:
        """Take off to ``altitude_m`` above home (NaN: MIS_TAKEOFF_ALT)."""
        if self._ground:
            return CommandResult.refuse("a rover does not take off")
        if not self.armed:
            return CommandResult.refuse("not armed")
        if not self.landed:
            return CommandResult.refuse("already in the air")
        if not math.isnan(altitude_m) and not 0.3 <= altitude_m <= 100:
            return CommandResult.refuse(f"takeoff altitude {altitude_m} m out of range")
        result = self.set_mode(FlightMode.TAKEOFF)
        if result.accepted and not math.isnan(altitude_m):
            assert self.home_ned is not None
            self._task = Takeoff(self.navigator, float(self.home_ned[2]), altitude_m)
        return result

    def reposition(
        self, target_ned: Vector3, yaw: float = math.nan, speed_mps: float | None = None
    ) -> CommandResult:
        """Go to a point and hold there (MAV_CMD_DO_REPOSITION).

        As in PX4, the go-to travels at ``speed_mps`` if given; otherwise at the cruise
        speed when the vehicle already holds, and at the default one when it comes from
        another mode.
        """
        if not self.armed:
            return CommandResult.refuse("not armed")
        if np.any(np.isinf(target_ned)) or np.any(np.isnan(target_ned[:2])):
            return CommandResult.refuse("invalid target")
        if self.geofence is not None and not self.geofence.contains(target_ned):
            return CommandResult.refuse("target outside the geofence")
        if (refusal := _speed_refusal(speed_mps)) is not None:
            return refusal
        if speed_mps is not None:
            travel = CruiseSpeed(speed_mps)
        else:
            travel = self.cruise if self.mode is FlightMode.HOLD else CruiseSpeed()
        self.failsafe = None
        self._enter(FlightMode.HOLD)
        self._travel = travel
        self._task = GoTo(self.navigator, target_ned, yaw=yaw, ground=self._ground, cruise=travel)
        return CommandResult.ok()

    def change_speed(self, speed_mps: float | None) -> CommandResult:
        """Travel at ``speed_mps`` in the automatic modes from now on, the leg being flown
        included; ``None`` returns to the default (MAV_CMD_DO_CHANGE_SPEED).

        As PX4's navigator, the speed holds until a takeoff, landing, return or mission
        start resets it (a mission then applies its own speed items).
        """
        if (refusal := _speed_refusal(speed_mps)) is not None:
            return refusal
        self.cruise.override_mps = speed_mps
        return CommandResult.ok()

    def set_mission(self, items: list[MissionItem]) -> CommandResult:
        """Replace the stored mission (the caller has checked the whole upload)."""
        for index, item in enumerate(items):
            try:
                item.check()
            except ValueError as exc:
                return CommandResult.refuse(f"item {index}: {exc}")
        if self.mode is FlightMode.MISSION and self.armed:
            return CommandResult.refuse("mission in progress")
        self.mission = list(items)
        self._mission_current = 0
        self._executor = None
        return CommandResult.ok()

    def set_mission_current(self, index: int) -> CommandResult:
        """Make ``index`` the next mission item (MAV_CMD_DO_SET_MISSION_CURRENT)."""
        if not 0 <= index < len(self.mission):
            return CommandResult.refuse(f"no mission item {index}")
        self._mission_current = index
        if self.mode is FlightMode.MISSION and self.armed:
            self._start_mission()
        return CommandResult.ok()

    def offboard_setpoint(self, setpoint: TrajectorySetpoint, time_us: int) -> CommandResult:
        """Take one setpoint of the offboard stream (validated on construction)."""
        self._offboard = setpoint
        self._offboard_time_us = time_us
        return CommandResult.ok()

    # ------------------------------------------------------------------ mode logic

    def _offboard_live(self) -> bool:
        if self._offboard_time_us is None or self._nav is None:
            return False
        age_us = self._nav.time_us - self._offboard_time_us
        return age_us <= self.params.offboard_loss_timeout_s * 1e6

    def _start_mission(self) -> None:
        assert self.home_ned is not None
        self._executor = MissionExecutor(
            self.mission,
            self.navigator,
            self.home_ned,
            ground=self._ground,
            start=self._mission_current,
            takeoff_first=not self._ground and self.landed,
            cruise=self.cruise,
        )

    def _enter(self, mode: FlightMode, announce: bool = True, blind: bool = False) -> None:
        nav = self._nav
        self.mode = mode
        self._executor = None
        self._travel = self.cruise
        if mode in (FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL):
            self.cruise.override_mps = None  # as PX4's takeoff, land and return do
        if mode is FlightMode.TAKEOFF:
            assert self.home_ned is not None
            self._task = Takeoff(
                self.navigator, float(self.home_ned[2]), self.navigator.takeoff_altitude_m
            )
        elif mode is FlightMode.LAND:
            self._task = Land(self.navigator, without_position=blind)
        elif mode is FlightMode.RTL and nav is not None:
            assert self.home_ned is not None
            self._task = return_to_launch(
                self.navigator, nav, self.home_ned, self._ground, self.cruise
            )
        elif mode is FlightMode.MISSION and self.armed:
            self._start_mission()
        else:
            self._task = Hold(self._ground)
        if announce:
            self._say(Severity.INFO, f"Mode {mode.name}")

    def _trigger(self, reason: str, mode: FlightMode, blind: bool = False) -> None:
        if self.failsafe is not None and self.failsafe.reason == reason:
            return
        assert self._nav is not None
        self.failsafe = Failsafe(reason, self._nav.time_us)
        self._delayed_action = None
        self._say(Severity.CRITICAL, f"Failsafe: {reason}, {mode.name}")
        self._enter(mode, announce=False, blind=blind)

    def _land_or_hold(self) -> FlightMode:
        return FlightMode.HOLD if self._ground else FlightMode.LAND

    def _action_mode(self, action: int) -> FlightMode | None:
        if action == FailsafeAction.HOLD:
            return FlightMode.HOLD
        if action == FailsafeAction.RTL:
            return FlightMode.RTL
        if action == FailsafeAction.LAND:
            return self._land_or_hold()
        return None

    def _check_failsafes(self, nav: NavState) -> None:
        p = self.params
        active = self.armed and not (self.landed and not self._ground and self._is_idle())
        if not active or (self.crash is not None and not self._ground):
            return
        # Position: estimator health first, then a lasting loss of GPS-aided position.
        if not nav.estimator_healthy:
            self._trigger("estimator unhealthy", self._land_or_hold(), blind=True)
            return
        if nav.position_valid:
            self._position_invalid_since_us = None
        elif self._position_invalid_since_us is None:
            self._position_invalid_since_us = nav.time_us
        elif nav.time_us - self._position_invalid_since_us >= p.position_loss_delay_s * 1e6:
            self._trigger("position lost (GPS)", self._land_or_hold(), blind=True)
            return
        # Battery: RTL at critical, land at emergency, each once.
        if nav.battery_remaining <= p.battery_emergency and self._battery_stage < 2:
            self._battery_stage = 2
            self._trigger("battery emergency", self._land_or_hold())
            return
        if nav.battery_remaining <= p.battery_critical and self._battery_stage < 1:
            self._battery_stage = 1
            self._trigger("battery critical", FlightMode.RTL)
            return
        self._check_geofence(nav)
        self._check_offboard(nav)

    def _check_geofence(self, nav: NavState) -> None:
        p = self.params
        assert self.home_ned is not None
        position = nav.position_ned.copy()
        if p.geofence_predict:
            # PX4's GF_PREDICT: the breach is where the vehicle would come to rest.
            velocity_xy = nav.velocity_ned[:2]
            speed = float(np.hypot(*velocity_xy))
            position[:2] += velocity_xy * speed / (2 * p.geofence_brake_decel_mps2)
        height = float(self.home_ned[2] - position[2])
        outside = (self.geofence is not None and not self.geofence.contains(position)) or (
            p.geofence_max_altitude_m > 0 and height > p.geofence_max_altitude_m
        )
        if outside and not self._fence_breached:
            self._fence_breached = True
            mode = self._action_mode(p.geofence_action)
            if mode is None:
                if p.geofence_action == FailsafeAction.WARN:
                    self._say(Severity.WARNING, "Geofence breached")
            else:
                self._trigger("geofence breached", mode)
        elif not outside:
            self._fence_breached = False

    def _check_offboard(self, nav: NavState) -> None:
        p = self.params
        if self.mode is FlightMode.OFFBOARD and not self._offboard_live():
            self._trigger("offboard setpoints lost", FlightMode.HOLD)
            delayed = self._action_mode(p.offboard_loss_action)
            if delayed is not None and delayed is not FlightMode.HOLD:
                self._delayed_action = (nav.time_us + round(p.failsafe_hold_s * 1e6), delayed)
        if self._delayed_action is not None and nav.time_us >= self._delayed_action[0]:
            mode = self._delayed_action[1]
            self._delayed_action = None
            self._say(Severity.CRITICAL, f"Failsafe: {mode.name}")
            self._enter(mode, announce=False)

    def _is_idle(self) -> bool:
        """On the ground in a mode that does not ask to leave it."""
        return self.mode in (FlightMode.HOLD, FlightMode.POSCTL, FlightMode.LAND) or (
            self.mode is FlightMode.MISSION and self.mission_finished
        )

    def _auto_disarm(self, nav: NavState) -> None:
        p = self.params
        if self._ground or not self.armed:
            return
        if not self.landed or not (self._is_idle() or self.crash is not None):
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = nav.time_us
        took_off = self._took_off
        delay = p.disarm_after_land_s if took_off else p.disarm_preflight_s
        if delay > 0 and nav.time_us - self._landed_since_us >= delay * 1e6:
            if self.crash is not None:
                self._disarm("Disarmed after the crash: on the ground")
            else:
                self._disarm("Disarmed after landing" if took_off else "Disarmed: no takeoff")

    # ------------------------------------------------------------------ the step

    def update(self, nav: NavState) -> ActuatorIntent:
        """One commander step: failsafes, the active task, the intent for the controllers."""
        self._nav = nav
        was_landed = self.landed
        landed = self._land_detector.update(nav)
        if self.armed and was_landed and not landed:
            self._took_off = True
        if not self.armed:
            self._took_off = False
            return ActuatorIntent(armed=False, setpoint=None)
        self._check_failsafes(nav)
        if self.mode is FlightMode.OFFBOARD and self._offboard is not None:
            setpoint = self._offboard
        elif self._executor is not None:
            setpoint = self._executor.update(nav)
        else:
            setpoint = self._task.update(nav)
            if isinstance(self._task, Takeoff) and self._task.done:
                # PX4 loiters once the takeoff is done, at the altitude it climbed to.
                target = self._task.target_ned
                self._enter(FlightMode.HOLD)
                self._task = Hold(self._ground, at_ned=target)
                setpoint = self._task.update(nav)
        self._auto_disarm(nav)
        if not self.armed:
            return ActuatorIntent(armed=False, setpoint=None)
        idle = not self._ground and self.landed and self._is_idle()
        return ActuatorIntent(armed=True, setpoint=setpoint, idle=idle)
