"""The multicopter firmware: CopterEkf and the PX4 cascade, motor commands out.

Beyond the shell (:mod:`autopilot.firmware.base`) the copter fuses its barometer as the
sensors hub publishes it, corrects the gyro for the estimated bias before the rate loop
(PX4's ``vehicle_angular_velocity``), idles its motors at :data:`IDLE_THROTTLE` while armed
on the ground, and tells the land detector its collective thrust over hover thrust (none
once its motors have stopped). A crashed copter on the ground is at rest: its estimator
fuses zero velocity (:mod:`autopilot.estimation.aid_sources.zero_velocity`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot.control.multirotor import MultirotorController
from autopilot.estimation import CopterEkf
from autopilot.firmware.base import Firmware, Vector3
from autopilot.geodesy import GeoReference
from autopilot.hardware import BaroSample, ImuSample, MotorCommands
from autopilot.modes import VehicleKind
from autopilot.setpoints import ActuatorIntent
from autopilot.timing import Clock

IDLE_THROTTLE = 0.15
"""Motor command while armed on the ground (thrust ∝ u²: 2 % of full thrust)."""


class CopterFirmware(Firmware[CopterEkf, MotorCommands]):
    """A quad-X's firmware (see the module); powered on when built.

    Attributes:
        controller: the position-to-motor cascade.
    """

    kind = VehicleKind.COPTER

    def __init__(self, clock: Clock, geo: GeoReference, params_path: Path | None = None) -> None:
        super().__init__(clock, geo, params_path)
        self.controller = MultirotorController()
        self.controller.register_params(self.registry)
        self.power_on()

    def _new_estimator(self) -> CopterEkf:
        return CopterEkf(origin=self.geo)

    def _reset_controllers(self) -> None:
        self.controller.reset()

    def initialise_estimator(
        self, time_us: int, position_ned: Vector3, velocity_ned: Vector3, quaternion: Vector3
    ) -> None:
        self.ekf.initialise(
            time_us, position_ned.tolist(), velocity_ned.tolist(), quaternion.tolist()
        )

    def on_baro(self, sample: BaroSample) -> None:
        """A barometer sample: fused when the sensors hub publishes a mean."""
        mean = self.sensor_hub.baro(sample)
        if mean is not None:
            self.ekf.fuse_baro(mean)

    def _commands(self, intent: ActuatorIntent, imu: ImuSample, dt: float) -> MotorCommands:
        # A crashed copter lying on the ground is at rest: the estimator fuses zero velocity.
        self.ekf.at_rest = self.killed and self.commander.landed
        controller = self.controller
        if not intent.armed or intent.setpoint is None:
            controller.reset()
            return MotorCommands(np.zeros(4))
        if intent.idle:
            controller.reset()
            return MotorCommands(np.full(4, IDLE_THROTTLE))
        now = self.ekf.kinematics()
        gyro, bias = imu.gyro_frd.tolist(), now.gyro_bias
        rates = (gyro[0] - bias[0], gyro[1] - bias[1], gyro[2] - bias[2])
        return controller.update(
            dt,
            now.position_ned,
            now.velocity_ned,
            now.quaternion,
            rates,
            intent.setpoint,
            landed=self.commander.landed,
        )

    def _collective(self, commands: MotorCommands) -> float:
        """The mean motor command."""
        return sum(commands.throttle.tolist()) / 4

    def _thrust_ratio(self, intent: ActuatorIntent) -> float:
        """0 while disarmed, idle or with the motors stopped (:meth:`kill`)."""
        if not intent.armed or intent.idle or self.killed:
            return 0.0
        position = self.controller.position
        thrust = math.sqrt(sum(t * t for t in position.thrust_setpoint_ned))
        return thrust / position.params.hover_thrust
