"""A simulated vehicle: an airframe with its firmware on board, stepped by one sim clock.

The airframe (:mod:`sitl.airframes`) is the hardware: physics, the vehicle's own sensors,
battery and collision rule; the firmware (:mod:`autopilot.firmware`) takes its samples
and gives its actuator commands. :data:`VEHICLES` pairs them for each vehicle kind, the one
place a kind is decided. The MAVLink SITL runs one of these behind its sockets; the
full-fidelity training environment runs one in process. Neither copies the wiring.

Geofence: a box the airframe's geofence margin inside where its body would touch the
arena's walls, with GF_ACTION HOLD.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from autopilot.commander import GeofenceBox
from autopilot.firmware import CopterFirmware, RoverFirmware
from autopilot.geodesy import GeoReference
from autopilot.modes import VehicleKind
from navstack.seeding import rng_stream
from sitl.airframes import COPTER_BODY_RADIUS_M, PHYSICS_RATE_HZ, CopterAirframe, RoverAirframe
from sitl.battery import BatteryParams
from sitl.clock import SimClock
from sitl.geometry import BulletGeometry, GeometryEngine, NumpyGeometry
from sitl.lidar import LidarParams
from sitl.rover import RoverParams
from sitl.sensors import SensorSuiteParams
from sitl.state import VehicleState
from sitl.wind import WindParams
from sitl.world import World

Vector3 = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleConfig:
    """Everything that makes one simulated vehicle.

    Attributes:
        kind: copter or rover.
        world: the arena.
        seed: the run's seed; every random source draws a named stream from it.
        start_ned: where it stands at power-on [m]; ``None``: the world's spawn point
            (:meth:`sitl.world.World.spawn_point`, seeded).
        start_yaw: heading at power-on [rad].
        geo: the geodetic origin of the world's NED frame.
        wind: the wind (copter only); ``None`` for still air.
        battery: the pack.
        sensors: the sensors' error models.
        params_path: where vehicle parameters persist; ``None`` keeps them in memory.
        lidar_engine: ``"bullet"`` (pybullet, the full-fidelity default) or ``"numpy"``.
        lidar: the LIDAR's layout; ``None``: the airframe's own (the paper's for the kind).
    """

    kind: VehicleKind
    world: World
    seed: int = 0
    start_ned: tuple[float, float] | None = None
    start_yaw: float = 0.0
    geo: GeoReference = field(default_factory=GeoReference)
    wind: WindParams | None = None
    battery: BatteryParams = field(default_factory=BatteryParams)
    sensors: SensorSuiteParams = field(default_factory=SensorSuiteParams)
    params_path: Path | None = None
    lidar_engine: str = "bullet"
    lidar: LidarParams | None = None


def _copter(
    config: VehicleConfig, clock: SimClock, geometry: GeometryEngine
) -> tuple[CopterAirframe, CopterFirmware]:
    firmware = CopterFirmware(clock, config.geo, config.params_path)
    return CopterAirframe(firmware, config, clock, geometry), firmware


def _rover(
    config: VehicleConfig, clock: SimClock, geometry: GeometryEngine
) -> tuple[RoverAirframe, RoverFirmware]:
    firmware = RoverFirmware(clock, config.geo, config.params_path)
    return RoverAirframe(firmware, config, clock, geometry), firmware


VEHICLES: dict[
    VehicleKind,
    Callable[
        [VehicleConfig, SimClock, GeometryEngine],
        tuple[CopterAirframe, CopterFirmware] | tuple[RoverAirframe, RoverFirmware],
    ],
] = {VehicleKind.COPTER: _copter, VehicleKind.ROVER: _rover}
"""Each kind's airframe with its firmware on board."""


def default_body_radius_m(kind: VehicleKind) -> float:
    """The footprint radius of a ``kind`` vehicle with its default parameters [m]: a start
    must leave that much clear (:meth:`SimulatedVehicle.reset_episode`)."""
    return COPTER_BODY_RADIUS_M if kind is VehicleKind.COPTER else RoverParams().body_radius_m


class SimulatedVehicle:
    """An airframe and its firmware, stepped in lockstep (see the module).

    Attributes:
        config: what the vehicle was made of.
        clock: the sim clock, the vehicle's only clock.
        airframe: physics, sensors, battery, collision rule.
        firmware: estimator, controllers, commander and parameters.
        seed: the seed of the sensors' streams since the last power-on or reset.
    """

    def __init__(self, config: VehicleConfig) -> None:
        if config.world.motion is not None:
            raise ValueError(
                f"world {config.world.name!r}: obstacles that turn are simulated at the fast "
                "fidelity level only, not on a simulated vehicle"
            )
        self.config = config
        self.clock = SimClock()
        world = config.world
        geometry: GeometryEngine = (
            BulletGeometry(world) if config.lidar_engine == "bullet" else NumpyGeometry(world)
        )
        self.airframe: CopterAirframe | RoverAirframe
        self.firmware: CopterFirmware | RoverFirmware
        self.airframe, self.firmware = VEHICLES[config.kind](config, self.clock, geometry)
        # The fence: where the vehicle's body would come within a braking margin of the
        # walls (GF_PREDICT acts on the predicted stopping point, the margin takes what the
        # hold overshoots that point by).
        airframe = self.airframe
        h = world.half_size - airframe.body_radius_m - airframe.geofence_margin_m
        self.firmware.commander.geofence = GeofenceBox(-h, h, -h, h)
        start = config.start_ned
        if start is None:
            spawn = world.spawn_point(rng_stream(config.seed, "start"))
            start = (float(spawn[0]), float(spawn[1]))
        else:
            self._check_start(*start)
        self._power_on(np.array([start[0], start[1], 0.0]), config.start_yaw, config.seed)

    def _check_start(self, north: float, east: float) -> None:
        """Refuse (ValueError) a start where the vehicle's body would touch an obstacle or
        wall, or that is no position at all."""
        radius, world = self.airframe.body_radius_m, self.config.world
        finite = math.isfinite(north) and math.isfinite(east)
        if not (finite and world.is_clear(north, east, radius)):
            raise ValueError(
                f"start ({north:.2f}, {east:.2f}) m is not in free space (the "
                f"{self.config.kind.value}'s body, radius {radius:g} m, would touch an "
                "obstacle or wall)"
            )

    def _power_on(self, position_ned: Vector3, yaw: float, seed: int) -> None:
        """Place the vehicle, with fresh sensors and battery drawing on ``seed``."""
        self.seed = seed
        self.airframe.power_on(position_ned, yaw, seed)

    def step(self) -> None:
        """One physics step (2 ms of sim time)."""
        self.airframe.step()

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of sim time."""
        for _ in range(round(seconds * PHYSICS_RATE_HZ)):
            self.step()

    def reset_episode(
        self, start_ned: Vector3 | None = None, yaw: float = math.nan, seed: int | None = None
    ) -> None:
        """Start a new episode without a new process: new pose, new seed, same world.

        The vehicle is disarmed, its commander restarted, and it stands at ``start_ned``
        (north, east; ``None``: the world's spawn point, :meth:`sitl.world.World.spawn_point`,
        from the new seed) with heading ``yaw``
        (NaN: 0); sensors, battery and estimator start afresh as after a power-on, the
        estimator initialised at the true pose (as if it had aligned there). Parameters
        and the stored mission are kept; the clock keeps running, so ``time_boot_ms``
        never goes back. A start where the vehicle's body would touch an obstacle or wall
        raises ValueError, changing nothing.
        """
        seed = self.seed + 1 if seed is None else seed
        if start_ned is None:
            start_ned = self.config.world.spawn_point(rng_stream(seed, "start"))
        self._check_start(float(start_ned[0]), float(start_ned[1]))
        self.firmware.restart()
        self._power_on(
            np.array([start_ned[0], start_ned[1], 0.0]), 0.0 if math.isnan(yaw) else yaw, seed
        )
        truth = self.airframe.truth
        self.firmware.initialise_estimator(
            truth.time_us, truth.position_ned, truth.velocity_ned, truth.quaternion
        )

    @property
    def truth(self) -> VehicleState:
        """Ground truth now: what the simulator knows and no sensor reports (SIM_STATE,
        the training environments' referee)."""
        return self.airframe.truth
