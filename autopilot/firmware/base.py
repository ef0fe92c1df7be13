"""What every firmware does, whatever the vehicle: the shell around estimator, commander and
controllers.

A firmware takes its sensors' samples as they arrive and answers each IMU sample with the
actuator commands, as PX4's modules do around their algorithm classes:

- ``on_imu``: the estimator predicts (EKF2 runs on every IMU sample);
- ``on_gps``, ``on_mag`` and the vehicle's own odometry sensor: the estimator fuses them,
  the magnetometer (and the barometer) as the sensors hub publishes them
  (:mod:`autopilot.firmware.sensor_hub`);
- ``on_scan``, ``on_battery``: kept for the commander and for telemetry;
- ``control``: once the step's samples are in, the control tick on the IMU sample: every
  :data:`COMMANDER_RATE_HZ` the commander decides what the controllers should do, from
  :meth:`Firmware.nav_state` (PX4's commander reads the estimator's health the same way);
  then the vehicle's controllers turn that into actuator commands.

One parameter registry holds the commander's and navigator's parameters first, then the
vehicle's controllers' (their order is the PARAM protocol's index): a vehicle's firmware
builds its controllers after the shell, registers their parameters and then powers on.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar, Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from autopilot.commander import Commander, CommanderParams
from autopilot.estimation import EstimatorFlags, EstimatorStatus, Kinematics
from autopilot.firmware.sensor_hub import SensorHub
from autopilot.flight_tasks import NavigatorParams
from autopilot.geodesy import GeoReference
from autopilot.hardware import (
    BatterySample,
    GpsFixType,
    GpsSample,
    ImuSample,
    LidarScan,
    MagSample,
)
from autopilot.modes import VehicleKind
from autopilot.params import ParameterRegistry
from autopilot.setpoints import ActuatorIntent, NavState
from autopilot.timing import Clock, SampleSchedule

COMMANDER_RATE_HZ = 50.0
"""How often the commander decides what the controllers do [Hz]."""
NOMINAL_IMU_PERIOD_S = 4e-3
"""The IMU's period at 250 Hz [s]: the control interval of the first sample after power-on,
which has no sample before it."""
MOTORS_OFF = ActuatorIntent(armed=False, setpoint=None)

Vector3 = NDArray[np.float64]


class Estimator(Protocol):
    """What the shell asks of a navigation filter (``CopterEkf``, ``RoverEkf``)."""

    @property
    def initialised(self) -> bool: ...

    def predict(self, imu: ImuSample) -> None: ...

    def fuse_gps(self, gps: GpsSample) -> None: ...

    def fuse_mag(self, mag: MagSample) -> None: ...

    def kinematics(self) -> Kinematics: ...

    def flags(self) -> EstimatorFlags: ...

    def status(self) -> EstimatorStatus: ...


EstimatorT = TypeVar("EstimatorT", bound=Estimator)
CommandsT = TypeVar("CommandsT")


class Firmware(ABC, Generic[EstimatorT, CommandsT]):
    """One vehicle's firmware: samples in, actuator commands out (see the module).

    Args:
        clock: the vehicle clock; the commander's time is its time.
        geo: the geodetic origin of the local NED frame.
        params_path: where the vehicle parameters persist; ``None`` keeps them in memory.

    Attributes:
        registry: the vehicle parameters (PARAM protocol).
        commander: arming, modes, failsafes, the automatic modes.
        ekf: the estimator, fresh at every power-on.
        last_imu, last_gps, last_scan, last_battery: the newest sample of each (the LIDAR's
            sweep for ``last_scan``), ``None`` before the first since power-on.
        throttle: the collective actuator command of the last control tick, 0 (stopped)
            to 1 (full).
        killed: the motors are killed (:meth:`kill`).
    """

    kind: ClassVar[VehicleKind]

    def __init__(self, clock: Clock, geo: GeoReference, params_path: Path | None) -> None:
        self.clock = clock
        self.geo = geo
        self.registry = ParameterRegistry(params_path)
        self.commander = Commander(self.kind)
        self.commander.params = self.registry.add(self.commander.params, self._set_commander)
        self.commander.navigator = self.registry.add(self.commander.navigator, self._set_navigator)

    # The registry installs changed parameter groups through these.
    def _set_commander(self, params: CommanderParams) -> None:
        self.commander.params = params

    def _set_navigator(self, params: NavigatorParams) -> None:
        self.commander.navigator = params

    def power_on(self) -> None:
        """A fresh estimator and sensors hub, the controllers reset, nothing sampled yet."""
        self.sensor_hub = SensorHub()
        self.ekf = self._new_estimator()
        self._commander_schedule = SampleSchedule(COMMANDER_RATE_HZ)
        self._intent = MOTORS_OFF
        self._last_control_us: int | None = None
        self.last_imu: ImuSample | None = None
        self.last_gps: GpsSample | None = None
        self.last_scan: LidarScan | None = None
        self.last_battery: BatterySample | None = None
        self.throttle = 0.0
        self.killed = False
        self._reset_controllers()

    def restart(self) -> None:
        """Back to the state after power-on: the commander restarted (its parameters,
        geofence and stored mission kept), the rest as :meth:`power_on`."""
        self.commander.restart()
        self.power_on()

    def kill(self) -> None:
        """Stop the motors until the next power-on (a crash broke them): the controllers
        rest and the commands are zero. Stopped in flight, the commander is told of a crash
        (:meth:`autopilot.commander.Commander.crashed`); the land detector sees the thrust
        that is really there, none."""
        self.killed = True
        if not self.commander.landed:
            self.commander.crashed("the motors stopped in flight")

    @abstractmethod
    def _new_estimator(self) -> EstimatorT:
        """The vehicle's estimator, at power-on."""

    @abstractmethod
    def _reset_controllers(self) -> None:
        """Forget the controllers' state (at power-on)."""

    @abstractmethod
    def initialise_estimator(
        self,
        time_us: int,
        position_ned: Vector3,
        velocity_ned: Vector3,
        quaternion: NDArray[np.float64],
    ) -> None:
        """Start the estimator at a known state (as if it had aligned there): position
        [m] and velocity [m/s] NED, attitude ``[w, x, y, z]`` at ``time_us`` [µs]."""

    # ------------------------------------------------------------------ samples in

    def on_imu(self, sample: ImuSample) -> None:
        """An IMU sample: the estimator predicts; :meth:`control` follows once the step's
        other samples are in."""
        self.ekf.predict(sample)
        self.last_imu = sample

    def on_gps(self, sample: GpsSample) -> None:
        """A GNSS solution: fused as it arrives."""
        self.ekf.fuse_gps(sample)
        self.last_gps = sample

    def on_mag(self, sample: MagSample) -> None:
        """A magnetometer sample: fused when the sensors hub publishes a mean."""
        mean = self.sensor_hub.mag(sample)
        if mean is not None:
            self.ekf.fuse_mag(mean)

    def on_scan(self, scan: LidarScan) -> None:
        """A LIDAR sweep (for OBSTACLE_DISTANCE and the policy's observation)."""
        self.last_scan = scan

    def on_battery(self, sample: BatterySample) -> None:
        """A battery reading (the commander's battery failsafes read it)."""
        self.last_battery = sample

    # ------------------------------------------------------------------ commands out

    def control(self, imu: ImuSample) -> CommandsT:
        """The control tick on ``imu``: the commander at its rate, then the controllers on
        the estimate; the actuator commands."""
        last = self._last_control_us
        dt = NOMINAL_IMU_PERIOD_S if last is None else (imu.time_us - last) * 1e-6
        self._last_control_us = imu.time_us
        if self._commander_schedule.due(imu.time_us):
            nav = self.nav_state()
            if nav is not None:
                self._intent = self.commander.update(nav)
        commands = self._commands(MOTORS_OFF if self.killed else self._intent, imu, dt)
        self.throttle = self._collective(commands)
        return commands

    @abstractmethod
    def _commands(self, intent: ActuatorIntent, imu: ImuSample, dt: float) -> CommandsT:
        """The controllers' commands for the commander's ``intent`` [dt: s since the last
        tick]."""

    @abstractmethod
    def _collective(self, commands: CommandsT) -> float:
        """The collective command of ``commands``, 0 to 1 (:attr:`throttle`)."""

    def nav_state(self) -> NavState | None:
        """What the commander sees now; ``None`` before the estimator has a solution."""
        ekf = self.ekf
        if not ekf.initialised:
            return None
        now, flags = ekf.kinematics(), ekf.flags()
        attitude_ok = bool(flags & EstimatorFlags.ATTITUDE) and not (
            flags & EstimatorFlags.ACCEL_ERROR
        )
        gps = self.last_gps
        battery = self.last_battery
        return NavState(
            time_us=self.clock.now_us,
            position_ned=np.array(now.position_ned),
            velocity_ned=np.array(now.velocity_ned),
            yaw=now.yaw,
            estimator_healthy=attitude_ok,
            position_valid=bool(flags & EstimatorFlags.POS_HORIZ_ABS),
            gps_fix=gps is not None and gps.fix_type >= GpsFixType.FIX_3D,
            battery_remaining=battery.remaining if battery is not None else 1.0,
            landed=self.commander.landed,
            thrust_ratio=self._thrust_ratio(self._intent),
        )

    @abstractmethod
    def _thrust_ratio(self, intent: ActuatorIntent) -> float:
        """Collective thrust over hover thrust under ``intent``, for the land detector."""
