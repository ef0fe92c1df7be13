"""A differential-drive ground rover, TurtleBot3-like, on flat ground.

Each wheel's speed follows its command through a first-order motor lag whose change per
step is bounded by the wheel's angular-acceleration limit, and saturates at the wheel
speed limit. The body moves as a unicycle: forward speed ``v = r(ω_R + ω_L)/2`` and yaw
rate ``ψ̇ = r(ω_L − ω_R)/b`` (FRD: positive yaw turns right, so the left wheel leads),
integrated exactly along the arc over each step.

The rover collides with the world through its circular footprint: a step that would
bring the footprint closer than its radius to an obstacle or wall is not taken, the
wheels stall and :attr:`Rover.in_contact` becomes true, as a bumper would report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.hardware import WheelCommands
from autopilot.params import check_params, param
from autopilot.rotation import quat_from_euler_floats
from autopilot.timing import period_us
from sitl.clearance import ClearanceTracker
from sitl.clock import SimClock
from sitl.state import TruthSample, VehicleState
from sitl.world import World


@dataclass(frozen=True)
class RoverParams:
    """Differential-drive rover; defaults after the TurtleBot3 Burger.

    The Burger's wheel radius and track come from its datasheet. Its Dynamixel XL430
    wheels top out near 6.4 rad/s (0.21 m/s); the paper's actions ask up to 0.25 m/s
    while turning, so the limit here is 10 rad/s.
    """

    wheel_radius_m: float = param(0.033, unit="m", min=0.005, max=0.5, doc="Wheel radius.")
    track_m: float = param(0.16, unit="m", min=0.05, max=2.0, doc="Distance between wheels.")
    max_wheel_speed_rad_s: float = param(
        10.0, unit="rad/s", min=0.1, max=200.0, doc="Wheel speed limit."
    )
    max_wheel_accel_rad_s2: float = param(
        60.0, unit="rad/s^2", min=0.1, max=10_000.0, doc="Wheel angular-acceleration limit."
    )
    motor_time_constant_s: float = param(
        0.05, unit="s", min=0.001, max=2.0, doc="First-order lag of wheel speed to command."
    )
    body_radius_m: float = param(
        0.105, unit="m", min=0.01, max=2.0, doc="Radius of the circular collision footprint."
    )

    def __post_init__(self) -> None:
        check_params(self)


class Rover:
    """The rover's rigid-body and wheel state, stepped at a fixed physics rate."""

    def __init__(
        self,
        params: RoverParams | None = None,
        *,
        clock: SimClock,
        world: World,
        physics_rate_hz: float = 500.0,
    ) -> None:
        self.params = params or RoverParams()
        self.clock = clock
        self.world = world
        self._footprint = ClearanceTracker(world, self.params.body_radius_m)
        self._dt_us = period_us(physics_rate_hz)
        self._dt = self._dt_us * 1e-6
        self._lag = 1.0 - math.exp(-self._dt / self.params.motor_time_constant_s)
        self._accel_bound = self.params.max_wheel_accel_rad_s2 * self._dt
        # Plain floats throughout: two-element numpy arrays would cost more per 500 Hz step
        # than the arithmetic on them.
        self._command = (0.0, 0.0)  # left, right [rad/s]
        self.reset(np.zeros(3), 0.0)

    def reset(self, position_ned: NDArray[np.float64], yaw_rad: float) -> None:
        """Place the rover at rest at a pose; wheel angles restart at zero."""
        self._x, self._y = float(position_ned[0]), float(position_ned[1])
        self._yaw = float(yaw_rad)
        self._left_speed = self._right_speed = 0.0  # [rad/s]
        self._left_angle = self._right_angle = 0.0  # [rad]
        self._command = (0.0, 0.0)
        self._accel_forward = 0.0
        self.in_contact = False

    def set_wheel_commands(self, command: WheelCommands) -> None:
        """Set wheel speed commands [rad/s]; NaN or infinite commands are refused."""
        left, right = command.left_rad_s, command.right_rad_s
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"wheel commands must be finite, got {(left, right)}")
        limit = self.params.max_wheel_speed_rad_s
        self._command = (
            min(max(float(left), -limit), limit),
            min(max(float(right), -limit), limit),
        )

    @property
    def wheel_angles_rad(self) -> tuple[float, float]:
        """Accumulated (left, right) wheel angles since reset [rad]."""
        return self._left_angle, self._right_angle

    @property
    def speed_mps(self) -> float:
        """Forward speed [m/s]."""
        return self.params.wheel_radius_m * (self._left_speed + self._right_speed) / 2

    @property
    def yaw_rate_rad_s(self) -> float:
        """Yaw rate, positive turning right [rad/s]."""
        p = self.params
        return p.wheel_radius_m * (self._left_speed - self._right_speed) / p.track_m

    def step(self) -> None:
        """Advance the physics by one step and the clock with it."""
        dt = self._dt
        p = self.params
        # speed_mps and yaw_rate_rad_s written out (the same arithmetic): three property
        # calls per 500 Hz step cost more than it.
        radius = p.wheel_radius_m
        left, right = self._left_speed, self._right_speed
        speed_before = radius * (left + right) / 2
        lag, bound = self._lag, self._accel_bound
        change_left = lag * (self._command[0] - left)
        change_right = lag * (self._command[1] - right)
        left = self._left_speed = left + min(max(change_left, -bound), bound)
        right = self._right_speed = right + min(max(change_right, -bound), bound)
        v, w = radius * (left + right) / 2, radius * (left - right) / p.track_m
        # Exact unicycle motion along the arc for constant v and w over the step.
        if abs(w) > 1e-9:
            yaw_next = self._yaw + w * dt
            x = self._x + v / w * (math.sin(yaw_next) - math.sin(self._yaw))
            y = self._y - v / w * (math.cos(yaw_next) - math.cos(self._yaw))
        else:
            yaw_next = self._yaw
            x = self._x + v * dt * math.cos(self._yaw)
            y = self._y + v * dt * math.sin(self._yaw)
        if not self._footprint.is_clear(x, y):
            self.in_contact = True
            self._left_speed = self._right_speed = 0.0
            self._accel_forward = -speed_before / dt
        else:
            self.in_contact = False
            self._accel_forward = (v - speed_before) / dt
            self._x, self._y = x, y
            self._yaw = math.atan2(math.sin(yaw_next), math.cos(yaw_next))
            self._left_angle += self._left_speed * dt
            self._right_angle += self._right_speed * dt
        self.clock.advance(self._dt_us)

    def state(self) -> VehicleState:
        """Ground truth now (:meth:`sample` with numpy vectors)."""
        return self.sample().to_state()

    def sample(self) -> TruthSample:
        """Ground truth now in plain floats: what the vehicle's 500 Hz loop reads."""
        p, left, right, yaw = self.params, self._left_speed, self._right_speed, self._yaw
        v = p.wheel_radius_m * (left + right) / 2  # speed_mps and yaw_rate_rad_s, as step
        w = p.wheel_radius_m * (left - right) / p.track_m
        return TruthSample(
            self.clock.now_us,
            (self._x, self._y, 0.0),
            (v * math.cos(yaw), v * math.sin(yaw), 0.0),
            quat_from_euler_floats(0.0, 0.0, yaw),
            (0.0, 0.0, w),
            # Centripetal acceleration of a right turn points right (+y in FRD).
            (self._accel_forward, v * w, -STANDARD_GRAVITY_MPS2),
            True,
        )
