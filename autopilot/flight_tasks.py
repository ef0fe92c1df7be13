"""Flight tasks: what each mode and mission item asks of the controllers.

After PX4's flight tasks: a task turns the navigation state into a
:class:`TrajectorySetpoint` each step and says when it is done. Modes and mission items
are built from the same few tasks, so a mission's LAND item lands exactly as LAND mode
does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autopilot.params import check_params, param, param_specs
from autopilot.setpoints import NavState, TrajectorySetpoint, Vec3

Vector3 = NDArray[np.float64]


@dataclass(frozen=True)
class NavigatorParams:
    """Speeds and tolerances of the automatic modes (PX4 names and meanings)."""

    takeoff_altitude_m: float = param(
        2.5, unit="m", min=0.3, max=100.0, doc="Takeoff altitude above home.",
        name="MIS_TAKEOFF_ALT",
    )  # fmt: skip
    takeoff_speed_mps: float = param(
        1.5, unit="m/s", min=0.3, max=5.0, doc="Takeoff climb rate.", name="MPC_TKO_SPEED"
    )
    climb_acceleration_mps2: float = param(
        4.0, unit="m/s^2", min=0.5, max=15.0,
        doc="Largest upward acceleration of automatic flight: the rate at which a takeoff's "
        "climb-rate setpoint rises to MPC_TKO_SPEED.", name="MPC_ACC_UP_MAX",
    )  # fmt: skip
    land_speed_mps: float = param(
        0.7, unit="m/s", min=0.2, max=3.0, doc="Final descent rate.", name="MPC_LAND_SPEED"
    )
    acceptance_radius_m: float = param(
        0.3, unit="m", min=0.05, max=20.0, doc="Waypoint acceptance radius (horizontal).",
        name="NAV_ACC_RAD",
    )  # fmt: skip
    altitude_acceptance_m: float = param(
        0.2, unit="m", min=0.05, max=10.0, doc="Altitude acceptance of takeoff and waypoints.",
        name="NAV_MC_ALT_RAD",
    )  # fmt: skip
    cruise_speed_mps: float = param(
        1.0, unit="m/s", min=0.1, max=20.0,
        doc="Speed of automatic flight between points (PX4's default is 5 m/s, for fields; "
        "ours suits a 10 m arena).", name="MPC_XY_CRUISE",
    )  # fmt: skip
    acceleration_mps2: float = param(
        1.0, unit="m/s^2", min=0.1, max=15.0,
        doc="Acceleration of automatic flight when it slows down at a point.",
        name="MPC_ACC_HOR",
    )  # fmt: skip
    return_altitude_m: float = param(
        3.0, unit="m", min=0.5, max=100.0, doc="RTL: climb at least to this above home.",
        name="RTL_RETURN_ALT",
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_params(self)


MAX_CRUISE_SPEED_MPS: float = next(
    float(spec.maximum or math.inf)
    for spec in param_specs(NavigatorParams)
    if spec.name == "cruise_speed_mps"
)
"""The fastest cruise speed that may be asked for [m/s]: MPC_XY_CRUISE's upper limit."""


class CruiseSpeed:
    """The speed of automatic flight between points, as PX4's navigator keeps it
    (``Navigator::get_cruising_speed``): the default unless MAV_CMD_DO_CHANGE_SPEED (a
    command or a mission item) asked for another.

    The default is MPC_XY_CRUISE for a copter; a rover's guidance uses RD_MISS_SPD_DEF.
    The commander's is shared with the missions and returns it flies, and :class:`GoTo`
    reads it at each step, so that a change applies to the leg being flown, as PX4's
    missions do; a reposition may travel at a speed of its own.
    """

    def __init__(self, override_mps: float | None = None) -> None:
        self.override_mps = override_mps
        """The speed asked for [m/s]; ``None`` for the default."""

    def of(self, params: NavigatorParams) -> float:
        """The copter's cruise speed now [m/s]."""
        return params.cruise_speed_mps if self.override_mps is None else self.override_mps


class FlightTask(Protocol):
    """One piece of automatic flight."""

    def update(self, nav: NavState) -> TrajectorySetpoint:
        """The setpoint for this step."""
        ...

    @property
    def done(self) -> bool:
        """The task has achieved what it was for."""
        ...


def _vector(*values: float) -> Vector3:
    return np.array(values, dtype=np.float64)


def _vec3(values: Vector3) -> Vec3:
    return float(values[0]), float(values[1]), float(values[2])


class Hold:
    """Hold a position (by default where the vehicle was when the task started) and the
    heading it had then.

    A ground vehicle holds by stopping (zero velocity, heading held).
    """

    def __init__(self, ground: bool = False, at_ned: Vector3 | None = None) -> None:
        self._ground = ground
        self._at = at_ned
        self._setpoint: TrajectorySetpoint | None = None

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self._setpoint is None:
            if self._ground:
                self._setpoint = TrajectorySetpoint(velocity=(0.0, 0.0, 0.0), yaw_rad=nav.yaw)
            else:
                at = nav.position_ned if self._at is None else self._at
                self._setpoint = TrajectorySetpoint(position_ned=_vec3(at), yaw_rad=nav.yaw)
        return self._setpoint

    @property
    def done(self) -> bool:
        return False  # holding is never finished


class Takeoff:
    """Climb straight up to ``altitude_m`` above ``home_z`` at the takeoff speed.

    As PX4's takeoff, the climb rate is limited to MPC_TKO_SPEED: the vertical setpoint is a
    climb rate, raised from zero at MPC_ACC_UP_MAX to MPC_TKO_SPEED and lowered near the
    target to :attr:`APPROACH_GAIN` × the height still to climb (the vertical position
    loop's MPC_Z_P default), so that the vehicle closes on the altitude exponentially and
    stops there; the horizontal position is held. The task is done within NAV_MC_ALT_RAD
    of the altitude, where the hold that follows asks for about the climb rate the task
    was asking for. (Position and feed-forward together, as before, climbed at the sum of
    the two, about twice MPC_TKO_SPEED, and overshot.)
    """

    APPROACH_GAIN = 2.0
    BRAKE_DECEL_MPS2 = 1.0

    def __init__(self, params: NavigatorParams, home_z: float, altitude_m: float) -> None:
        self._params = params
        self._target_z = home_z - altitude_m
        self._anchor: Vector3 | None = None
        self._rate = 0.0  # climb-rate setpoint [m/s], upwards positive
        self._last_us = 0
        self._yaw = math.nan
        self._done = False

    def update(self, nav: NavState) -> TrajectorySetpoint:
        p = self._params
        if self._anchor is None:
            self._anchor, self._yaw = nav.position_ned[:2].copy(), nav.yaw
            self._last_us = nav.time_us
        dt = max(0.0, (nav.time_us - self._last_us) * 1e-6)
        self._last_us = nav.time_us
        remaining = float(nav.position_ned[2]) - self._target_z  # height still to climb
        if abs(remaining) <= p.altitude_acceptance_m:
            self._done = True
        ramp = self._rate + p.climb_acceleration_mps2 * dt
        self._rate = max(
            -p.land_speed_mps, min(p.takeoff_speed_mps, ramp, self._approach_rate(remaining))
        )
        return TrajectorySetpoint(
            position_ned=(self._anchor[0], self._anchor[1], math.nan),
            velocity=(math.nan, math.nan, -self._rate),
            yaw_rad=self._yaw,
        )

    def _approach_rate(self, remaining: float) -> float:
        """The climb rate [m/s] that stops the climb at the target from ``remaining`` [m]
        below it: braking at BRAKE_DECEL, the last part exponentially (APPROACH_GAIN)."""
        k, a = self.APPROACH_GAIN, self.BRAKE_DECEL_MPS2
        if remaining <= 2.0 * a / (k * k):
            return k * remaining
        return math.sqrt(2.0 * a * remaining)

    @property
    def done(self) -> bool:
        return self._done

    @property
    def target_ned(self) -> Vector3 | None:
        """Where the climb ends, once the task has started."""
        if self._anchor is None:
            return None
        return _vector(self._anchor[0], self._anchor[1], self._target_z)


class Land:
    """Descend at the landing speed over the current (or a given) spot until landed.

    ``without_position``: descend blind (velocity only), what PX4 does when it has lost
    its position estimate.
    """

    def __init__(
        self,
        params: NavigatorParams,
        spot_ne: Vector3 | None = None,
        without_position: bool = False,
    ) -> None:
        self._params = params
        self._spot = spot_ne
        self._blind = without_position
        self._yaw = math.nan
        self._done = False

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self._spot is None:
            self._spot = nav.position_ned[:2].copy()
        if math.isnan(self._yaw):
            self._yaw = nav.yaw
        self._done = nav.landed
        descent = self._params.land_speed_mps
        if self._blind:
            return TrajectorySetpoint(velocity=(0.0, 0.0, descent), yaw_rad=self._yaw)
        return TrajectorySetpoint(
            position_ned=(self._spot[0], self._spot[1], math.nan),
            velocity=(math.nan, math.nan, descent),
            yaw_rad=self._yaw,
        )

    @property
    def done(self) -> bool:
        return self._done


class GoTo:
    """Fly (or drive) to a point in a straight line; altitude NaN keeps the current one.

    A copter follows a point that moves from where the task started towards the target
    at the cruise speed (``cruise``, read at each step; MPC_XY_CRUISE without it), slowing
    so as to stop at the target with MPC_ACC_HOR, with that velocity as feed-forward: it
    flies the line at cruise speed and arrives without overshoot, instead of at whatever
    speed the position loop's limit allows. A ground vehicle is given the target itself:
    the rover's guidance sets its own speed.
    """

    def __init__(
        self,
        params: NavigatorParams,
        target_ned: Vector3,
        acceptance_m: float = math.nan,
        yaw: float = math.nan,
        ground: bool = False,
        cruise: CruiseSpeed | None = None,
    ) -> None:
        self._params = params
        self._cruise = cruise or CruiseSpeed()
        self._target = np.asarray(target_ned, dtype=np.float64).copy()
        self._acceptance = params.acceptance_radius_m if math.isnan(acceptance_m) else acceptance_m
        self._yaw = yaw
        self._ground = ground
        self._start: Vector3 | None = None
        self._last_us = 0
        self._travelled = 0.0
        self._done = False

    @property
    def target_ned(self) -> Vector3:
        return self._target

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self._ground:
            self._target[2] = 0.0
        elif math.isnan(self._target[2]):
            self._target[2] = nav.position_ned[2]
        if self._start is None:
            self._start, self._last_us = nav.position_ned.copy(), nav.time_us
        horizontal = float(np.hypot(*(self._target[:2] - nav.position_ned[:2])))
        vertical = abs(float(self._target[2] - nav.position_ned[2]))
        self._done = horizontal <= self._acceptance and (
            self._ground or vertical <= self._params.altitude_acceptance_m
        )
        yaw = self._yaw
        if math.isnan(yaw) and horizontal > self._acceptance:
            # Face the way you go, as PX4's MPC_YAW_MODE 0 does.
            north, east = self._target[:2] - nav.position_ned[:2]
            yaw = math.atan2(east, north)
        elif math.isnan(yaw):
            yaw = nav.yaw
        if self._ground:
            return TrajectorySetpoint(position_ned=_vec3(self._target), yaw_rad=yaw)
        line = self._target - self._start
        length = float(np.linalg.norm(line))
        remaining = length - self._travelled
        if remaining <= 0.0:
            return TrajectorySetpoint(position_ned=_vec3(self._target), yaw_rad=yaw)
        p = self._params
        speed = min(self._cruise.of(p), math.sqrt(2 * p.acceleration_mps2 * remaining))
        self._travelled = min(
            length, self._travelled + speed * (nav.time_us - self._last_us) * 1e-6
        )
        self._last_us = nav.time_us
        direction = line / length
        carrot = self._start + direction * self._travelled
        velocity = direction * speed
        return TrajectorySetpoint(position_ned=_vec3(carrot), velocity=_vec3(velocity), yaw_rad=yaw)

    @property
    def done(self) -> bool:
        return self._done


class Wait:
    """Hold where the vehicle is for a while."""

    def __init__(self, seconds: float, ground: bool = False) -> None:
        self._hold = Hold(ground)
        self._duration_us = round(seconds * 1e6)
        self._until_us: int | None = None
        self._done = False

    def update(self, nav: NavState) -> TrajectorySetpoint:
        if self._until_us is None:
            self._until_us = nav.time_us + self._duration_us
        self._done = nav.time_us >= self._until_us
        return self._hold.update(nav)

    @property
    def done(self) -> bool:
        return self._done


class Sequence:
    """Tasks one after another; done when the last is."""

    def __init__(self, *tasks: FlightTask) -> None:
        self._tasks = list(tasks)
        self._index = 0

    def update(self, nav: NavState) -> TrajectorySetpoint:
        setpoint = self._tasks[self._index].update(nav)
        while self._tasks[self._index].done and self._index < len(self._tasks) - 1:
            self._index += 1
            setpoint = self._tasks[self._index].update(nav)
        return setpoint

    @property
    def done(self) -> bool:
        return self._index == len(self._tasks) - 1 and self._tasks[-1].done


def return_to_launch(
    params: NavigatorParams,
    nav: NavState,
    home_ned: Vector3,
    ground: bool,
    cruise: CruiseSpeed | None = None,
) -> FlightTask:
    """PX4's RTL: climb to the return altitude if lower, fly home, land (or stop)."""
    if ground:
        return Sequence(GoTo(params, home_ned, ground=True), Hold(ground=True))
    return_z = min(nav.position_ned[2], home_ned[2] - params.return_altitude_m)
    here = nav.position_ned
    return Sequence(
        GoTo(params, _vector(here[0], here[1], return_z), cruise=cruise),
        GoTo(params, _vector(home_ned[0], home_ned[1], return_z), cruise=cruise),
        Land(params, spot_ne=home_ned[:2].copy()),
    )
