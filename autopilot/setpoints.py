"""What the commander hands the controllers, and what it needs to know of the vehicle.

PX4's ``trajectory_setpoint`` convention: a NaN component is not controlled. A velocity
with a NaN position is velocity control; a position with a velocity is position control
with feed-forward; a NaN yaw with a yaw rate is yaw-rate control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Vector3 = NDArray[np.float64]


def _nan3() -> Vector3:
    return np.full(3, np.nan)


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """A motion target in the local NED frame.

    Attributes:
        position_ned: target position [m]; NaN components are not controlled.
        velocity_ned: target or feed-forward velocity [m/s]; NaN: not controlled.
        yaw: target heading [rad]; NaN when the yaw rate is commanded instead.
        yaw_rate: target yaw rate [rad/s]; NaN when the heading is commanded.
    """

    position_ned: Vector3 = field(default_factory=_nan3)
    velocity_ned: Vector3 = field(default_factory=_nan3)
    yaw: float = math.nan
    yaw_rate: float = math.nan

    def is_finite_where_set(self) -> bool:
        """No infinities anywhere (NaN means "not set", inf is always invalid)."""
        values = [*self.position_ned, *self.velocity_ned, self.yaw, self.yaw_rate]
        return not any(math.isinf(v) for v in values)


@dataclass(frozen=True, slots=True)
class ActuatorIntent:
    """The commander's word to the controllers for one control step.

    Attributes:
        armed: motors may run; disarmed means motors stopped whatever the setpoint.
        setpoint: the motion target while armed.
        idle: armed but on the ground with motors at idle (before takeoff, after
            touchdown): the controllers output idle thrust, not a hold.
    """

    armed: bool
    setpoint: TrajectorySetpoint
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
