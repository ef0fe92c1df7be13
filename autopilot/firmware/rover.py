"""The differential-drive rover firmware: RoverEkf, guidance and speed control, wheel
commands out.

Beyond the shell (:mod:`autopilot.firmware.base`) the rover fuses its wheel encoders,
reports its bumper's contact as a crash (:meth:`RoverFirmware.on_bumper`), and
turns each trajectory setpoint into a speed and heading (:func:`rover_guidance`, at the
automatic modes' travel speed; an offboard position at RD_MISS_SPD_DEF) for its speed and
yaw-rate controller, which reads the signed speed along the heading and the bias-corrected
gyro.
"""

from __future__ import annotations

import math
from pathlib import Path

from autopilot.control.rover import (
    RoverController,
    RoverGuidanceParams,
    RoverSetpoint,
    rover_guidance,
)
from autopilot.estimation import RoverEkf
from autopilot.firmware.base import Firmware, Vector3
from autopilot.geodesy import GeoReference
from autopilot.hardware import ImuSample, WheelCommands, WheelEncoderSample
from autopilot.modes import FlightMode, VehicleKind
from autopilot.rotation import euler_from_quat
from autopilot.setpoints import ActuatorIntent
from autopilot.timing import Clock


class RoverFirmware(Firmware[RoverEkf, WheelCommands]):
    """A differential-drive rover's firmware (see the module); powered on when built.

    Attributes:
        controller: speed and yaw-rate (or heading) control to wheel speeds.
        guidance: how setpoints become speed and heading (RD_* parameters).
    """

    kind = VehicleKind.ROVER

    def __init__(self, clock: Clock, geo: GeoReference, params_path: Path | None = None) -> None:
        super().__init__(clock, geo, params_path)
        self.controller = RoverController()
        self.controller.register_params(self.registry)
        self.guidance = self.registry.add(RoverGuidanceParams(), self._set_guidance)
        self.power_on()

    def _set_guidance(self, params: RoverGuidanceParams) -> None:
        self.guidance = params

    def _new_estimator(self) -> RoverEkf:
        return RoverEkf(origin=self.geo)

    def _reset_controllers(self) -> None:
        self.controller.reset()

    def initialise_estimator(
        self, time_us: int, position_ned: Vector3, velocity_ned: Vector3, quaternion: Vector3
    ) -> None:
        """The rover's filter starts at rest from the position's north and east and the
        attitude's heading."""
        north, east, _ = position_ned
        self.ekf.initialise(time_us, north, east, euler_from_quat(quaternion)[2])

    def on_wheels(self, sample: WheelEncoderSample) -> None:
        """A wheel encoder reading: fused as it arrives."""
        self.ekf.fuse_wheels(sample)

    def on_bumper(self, pressed: bool) -> None:
        """The bumper switch changed: a press is a crash the commander reports."""
        if pressed:
            self.commander.crashed("bumper contact")

    def _commands(self, intent: ActuatorIntent, imu: ImuSample, dt: float) -> WheelCommands:
        controller = self.controller
        if not intent.armed or intent.setpoint is None or not self.ekf.initialised:
            controller.reset()
            return WheelCommands(0.0, 0.0)
        now = self.ekf.kinematics()
        commander = self.commander
        travel = None if commander.mode is FlightMode.OFFBOARD else commander.travel_speed_mps
        target: RoverSetpoint = rover_guidance(
            intent.setpoint, now.position_ned, now.yaw, self.guidance, travel
        )
        # A rover's velocity lies along its heading: the projection is its signed speed.
        speed = now.velocity_ned[0] * math.cos(now.yaw) + now.velocity_ned[1] * math.sin(now.yaw)
        yaw_rate = float(imu.gyro_frd[2]) - now.gyro_bias[2]
        return controller.update(dt, speed, yaw_rate, now.yaw, target)

    def _collective(self, commands: WheelCommands) -> float:
        """The mean wheel speed command over RD_MAX_WHL_SPD."""
        limit = self.controller.params.max_wheel_speed_rad_s
        return (abs(commands.left_rad_s) + abs(commands.right_rad_s)) / (2 * limit)

    def _thrust_ratio(self, intent: ActuatorIntent) -> float:
        """0: a rover's land detector watches no thrust."""
        return 0.0
