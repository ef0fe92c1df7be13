"""What the commander hands the controllers, and what it needs to know of the vehicle.

The commander's flight tasks, the offboard link and the mission all speak
:class:`TrajectorySetpoint`, PX4's ``trajectory_setpoint``; the multirotor cascade
tracks it and the rover's guidance turns it into a speed and a turn rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Vector3 = NDArray[np.float64]
Vec3 = tuple[float, float, float]
VelocityFrame = Literal["ned", "body"]
NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """What the vehicle should do, PX4 ``trajectory_setpoint`` style.

    An axis is position-controlled where ``position_ned`` is finite and velocity-controlled
    where it is NaN (or ``position_ned`` is ``None``); where both are given the velocity is
    a feed-forward. North and east come in pairs. Velocities in the ``"body"`` frame are
    forward/right/down in the heading frame — rotated by the current yaw only, as PX4 does
    for MAVLink's body frames — and re-rotated at every position-loop update, so that a
    forward velocity with a yaw rate flies a curve, the turning of the velocity being fed
    forward as an acceleration; body-frame setpoints cannot control horizontal position.
    Without a heading setpoint the yaw-rate command is integrated into one, following the
    heading's expected response (``MC_YAW_TAU``), so that the heading holds when the rate
    is zero and the yaw loop does not overshoot the rate to catch up with the rate loop.

    Attributes:
        position_ned: position setpoint [m]; NaN components are not controlled.
        velocity: velocity setpoint or feed-forward [m/s]; NaN components are none.
        frame: frame of ``velocity``: ``"ned"`` or ``"body"``.
        yaw_rad: heading setpoint [rad]; ``None`` follows ``yaw_rate_rad_s`` from the
            current heading (0: hold it).
        yaw_rate_rad_s: yaw rate about the NED z axis [rad/s], a feed-forward to
            ``yaw_rad`` when that is given.
    """

    position_ned: Vec3 | None = None
    velocity: Vec3 | None = None
    frame: VelocityFrame = "ned"
    yaw_rad: float | None = None
    yaw_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        # Stored as tuples of floats, whatever sequence (e.g. a numpy array) was given.
        for name in ("position_ned", "velocity"):
            given = getattr(self, name)
            if given is not None:
                if len(given) != 3:
                    raise ValueError(f"{name} needs 3 components, got {given!r}")
                object.__setattr__(self, name, (float(given[0]), float(given[1]), float(given[2])))
        position = self.position_ned or NAN3
        velocity = self.velocity or NAN3
        if any(math.isinf(v) for v in (*position, *velocity)):
            raise ValueError(f"infinite setpoint: {self}")
        for axis in range(3):
            if math.isnan(position[axis]) and math.isnan(velocity[axis]):
                raise ValueError(f"axis {'NED'[axis]} has neither position nor velocity setpoint")
        for pair in (position, velocity):
            if math.isnan(pair[0]) != math.isnan(pair[1]):
                raise ValueError("north and east setpoints must both be given or both NaN")
        if self.frame not in ("ned", "body"):
            raise ValueError(f"unknown velocity frame {self.frame!r}")
        if self.frame == "body" and not math.isnan(position[0]):
            raise ValueError("a body-frame setpoint cannot hold a horizontal position")
        if self.yaw_rad is not None and not math.isfinite(self.yaw_rad):
            raise ValueError(f"yaw setpoint must be finite, got {self.yaw_rad}")
        if not math.isfinite(self.yaw_rate_rad_s):
            raise ValueError(f"yaw rate setpoint must be finite, got {self.yaw_rate_rad_s}")


@dataclass(frozen=True, slots=True)
class ActuatorIntent:
    """The commander's word to the controllers for one control step.

    Attributes:
        armed: motors may run; disarmed means motors stopped.
        setpoint: the motion target while armed, ``None`` when disarmed.
        idle: armed but on the ground with motors at idle (before takeoff, after
            touchdown): the controllers output idle thrust, not a hold.
    """

    armed: bool
    setpoint: TrajectorySetpoint | None
    idle: bool = False


@dataclass(frozen=True, slots=True)
class NavState:
    """What the commander needs to know of the vehicle each step.

    Attributes:
        time_us: vehicle time [µs].
        position_ned, velocity_ned: the estimate [m], [m/s].
        yaw: the estimated heading [rad].
        estimator_healthy: the estimator reports a usable solution.
        position_valid: horizontal position is being corrected by GPS (not dead
            reckoning past its limit).
        gps_fix: the receiver has a 3D fix.
        battery_remaining: state of charge, 1 full to 0 empty.
        landed: the land detector says the vehicle is on the ground.
        thrust_ratio: the controllers' collective thrust relative to hover thrust
            (1 hovers, 0 motors idle), which the land detector watches.
    """

    time_us: int
    position_ned: Vector3
    velocity_ned: Vector3
    yaw: float
    estimator_healthy: bool
    position_valid: bool
    gps_fix: bool
    battery_remaining: float
    landed: bool
    thrust_ratio: float = 1.0
