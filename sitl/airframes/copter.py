"""The copter airframe: the JSBSim quad-X in wind, its IMU, GPS, barometer, magnetometer
and LIDAR, a pack drained by the rotors' power, and crashes.

Collision: a copter whose body (:data:`COPTER_BODY_RADIUS_M` around its centre, in plan
view, as the aerial obstacles are full height) touches an obstacle or wall has crashed: its
motors stop for good (the firmware's outputs are killed, and the firmware reports the
crash), it drops, and :attr:`~sitl.airframes.base.Airframe.collided_at_us` records when.
"""

from __future__ import annotations

from typing import Protocol

from autopilot.hardware import BaroSample, ImuSample, MotorCommands
from navstack.seeding import rng_stream
from sitl.airframes.base import PHYSICS_RATE_HZ, Airframe, AirframeConfig, OnboardFirmware
from sitl.clearance import ClearanceTracker
from sitl.clock import SimClock
from sitl.geometry import GeometryEngine
from sitl.lidar import AERIAL_LIDAR
from sitl.multirotor import Multirotor
from sitl.sensors import Barometer
from sitl.state import TruthSample
from sitl.wind import Wind

COPTER_BODY_RADIUS_M = 0.3
"""Plan-view radius of the copter's body for collisions [m]."""


class CopterOnboardFirmware(OnboardFirmware, Protocol):
    """What a copter's firmware takes besides every airframe's samples, and gives."""

    def on_baro(self, sample: BaroSample) -> None: ...

    def control(self, imu: ImuSample) -> MotorCommands: ...


class CopterAirframe(Airframe[CopterOnboardFirmware]):
    """A quad-X on JSBSim (see the module).

    Args:
        firmware, config, geometry: as :class:`~sitl.airframes.base.Airframe`; the gusts
            of ``config.wind`` draw from the ``"wind"`` stream of ``config.seed``.
        clock: the sim clock, which the physics advances.
    """

    geofence_margin_m = 0.15
    """The hold from the 1 m/s of automatic flight overshoots its predicted stopping point
    by less (measured in tests/sitl/test_vehicle.py): the fence is 0.45 m from the walls,
    inside the aerial policies' own collision rule (LIDAR range below 0.5 m)."""
    lidar_params = AERIAL_LIDAR
    crash_stops_motors = True
    physics: Multirotor

    def __init__(
        self,
        firmware: CopterOnboardFirmware,
        config: AirframeConfig,
        clock: SimClock,
        geometry: GeometryEngine,
    ) -> None:
        wind = None
        if config.wind is not None:
            wind = Wind(config.wind, rng=rng_stream(config.seed, "wind"))
        physics = Multirotor(clock=clock, geo=config.geo, wind=wind, fdm_rate_hz=PHYSICS_RATE_HZ)
        super().__init__(physics, firmware, config, geometry)
        self._footprint = ClearanceTracker(config.world, self.body_radius_m)

    @property
    def body_radius_m(self) -> float:
        return COPTER_BODY_RADIUS_M

    def _power_on_odometry(self, seed: int) -> None:
        self.baro = Barometer(self.config.sensors.baro, rng_stream(seed, "baro"), self.config.geo)

    def _poll_odometry(self, truth: TruthSample) -> int:
        baro = self.baro.poll(truth)
        if baro is not None:
            self.firmware.on_baro(baro)
        return self.baro.next_sample_us

    def _collides(self, truth: TruthSample) -> bool:
        north, east, _ = truth.position_ned
        return not self._footprint.is_clear(north, east)

    def _power_w(self) -> float:
        """The rotors' power for their thrusts (momentum theory, :class:`Battery`)."""
        physics = self.physics
        k_thrust = physics.params.thrust_coefficient
        thrusts = [k_thrust * w * w for w in physics.rotor_speeds_rad_s.tolist()]
        return self.battery.rotor_power_w(thrusts, physics.air_density_kg_m3)

    def _actuate(self, imu: ImuSample) -> None:
        self.physics.set_motor_commands(self.firmware.control(imu))
