"""The rover airframe: the differential-drive model, its IMU, GPS, magnetometer, wheel
encoders and LIDAR, a pack at its idle draw, and a bumper.

Collision: the rover's bumper (the model's contact) stops it where its footprint would
touch an obstacle or wall; :attr:`~sitl.airframes.base.Airframe.collided_at_us` records
when it first did, and the firmware hears the bumper switch (``on_bumper``), which it
reports as a crash. The wheels stay commanded: it drives on when sent away.
"""

from __future__ import annotations

from typing import Protocol

from autopilot.hardware import ImuSample, WheelCommands, WheelEncoderSample
from navstack.seeding import rng_stream
from sitl.airframes.base import PHYSICS_RATE_HZ, Airframe, AirframeConfig, OnboardFirmware
from sitl.clock import SimClock
from sitl.geometry import GeometryEngine
from sitl.lidar import TERRESTRIAL_LIDAR
from sitl.rover import Rover
from sitl.sensors import WheelEncoders
from sitl.state import TruthSample


class RoverOnboardFirmware(OnboardFirmware, Protocol):
    """What a rover's firmware takes besides every airframe's samples, and gives."""

    def on_wheels(self, sample: WheelEncoderSample) -> None: ...

    def on_bumper(self, pressed: bool) -> None: ...

    def control(self, imu: ImuSample) -> WheelCommands: ...


class RoverAirframe(Airframe[RoverOnboardFirmware]):
    """A TurtleBot3-like rover (see the module).

    Args:
        firmware, config, geometry: as :class:`~sitl.airframes.base.Airframe` (a rover
            drives in still air: ``config.wind`` does not move it).
        clock: the sim clock, which the physics advances.
    """

    geofence_margin_m = 0.05
    """The rover stops from its 0.22 m/s top speed in 5 cm at RD_MAX_ACCEL: the fence is
    0.155 m from the walls, inside the terrestrial policies' own collision rule (LIDAR
    range below 0.19 m)."""
    lidar_params = TERRESTRIAL_LIDAR
    crash_stops_motors = False
    physics: Rover

    def __init__(
        self,
        firmware: RoverOnboardFirmware,
        config: AirframeConfig,
        clock: SimClock,
        geometry: GeometryEngine,
    ) -> None:
        physics = Rover(clock=clock, world=config.world, physics_rate_hz=PHYSICS_RATE_HZ)
        super().__init__(physics, firmware, config, geometry)

    @property
    def body_radius_m(self) -> float:
        return self.physics.params.body_radius_m

    def _power_on_odometry(self, seed: int) -> None:
        self.wheels = WheelEncoders(self.config.sensors.wheels, rng_stream(seed, "wheels"))
        self._bumper_pressed = False

    def _poll_odometry(self, truth: TruthSample) -> int:
        left, right = self.physics.wheel_angles_rad
        wheels = self.wheels.poll(truth.time_us, left, right)
        if wheels is not None:
            self.firmware.on_wheels(wheels)
        return self.wheels.next_sample_us

    def _collides(self, truth: TruthSample) -> bool:
        return self.physics.in_contact

    def _power_w(self) -> float:
        """0: the wheel motors' draw is not modelled, the pack drains at its idle current."""
        return 0.0

    def _actuate(self, imu: ImuSample) -> None:
        # The bumper switch, read at the control rate: the firmware hears each change.
        pressed = self.physics.in_contact
        if pressed is not self._bumper_pressed:
            self._bumper_pressed = pressed
            self.firmware.on_bumper(pressed)
        self.physics.set_wheel_commands(self.firmware.control(imu))
