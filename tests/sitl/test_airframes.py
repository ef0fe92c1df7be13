"""The airframes with a recording firmware on board: what each physics step delivers, in
which order, and each airframe's collision rule and battery."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.hardware import (
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    LidarScan,
    MagSample,
    MotorCommands,
    WheelCommands,
    WheelEncoderSample,
)
from autopilot.modes import VehicleKind
from sitl.airframes import CopterAirframe, RoverAirframe
from sitl.clock import SimClock
from sitl.geometry import NumpyGeometry
from sitl.multirotor import MultirotorParams
from sitl.vehicle import VehicleConfig
from sitl.world import load_world


@dataclass
class Recorder:
    """A firmware that notes what it is handed, step by step."""

    calls: list[tuple[str, int]] = field(default_factory=list)
    killed: bool = False

    def on_imu(self, sample: ImuSample) -> None:
        self.calls.append(("imu", sample.time_us))

    def on_gps(self, sample: GpsSample) -> None:
        self.calls.append(("gps", sample.time_us))

    def on_mag(self, sample: MagSample) -> None:
        self.calls.append(("mag", sample.time_us))

    def on_baro(self, sample: BaroSample) -> None:
        self.calls.append(("baro", sample.time_us))

    def on_wheels(self, sample: WheelEncoderSample) -> None:
        self.calls.append(("wheels", sample.time_us))

    def on_bumper(self, pressed: bool) -> None:
        self.calls.append(("bumper", int(pressed)))

    def on_scan(self, scan: LidarScan) -> None:
        self.calls.append(("scan", scan.time_us))

    def on_battery(self, sample: BatterySample) -> None:
        self.calls.append(("battery", sample.time_us))

    def kill(self) -> None:
        self.killed = True

    def names(self) -> list[str]:
        return [name for name, _ in self.calls]


@dataclass
class CopterRecorder(Recorder):
    """... answering every control tick with all motors at ``motors``."""

    motors: float = 0.0

    def control(self, imu: ImuSample) -> MotorCommands:
        self.calls.append(("control", imu.time_us))
        return MotorCommands(np.full(4, self.motors))


@dataclass
class RoverRecorder(Recorder):
    """... answering every control tick with both wheels at ``wheels`` [rad/s]."""

    wheels: float = 0.0

    def control(self, imu: ImuSample) -> WheelCommands:
        self.calls.append(("control", imu.time_us))
        return WheelCommands(self.wheels, self.wheels)


def copter(recorder: CopterRecorder, start: tuple[float, float]) -> CopterAirframe:
    world = load_world("aerial-train")
    airframe = CopterAirframe(
        recorder, VehicleConfig(VehicleKind.COPTER, world), SimClock(), NumpyGeometry(world)
    )
    airframe.power_on(np.array([start[0], start[1], 0.0]), 0.0, seed=1)
    return airframe


def rover(recorder: RoverRecorder, start: tuple[float, float]) -> RoverAirframe:
    world = load_world("terrestrial-train")
    airframe = RoverAirframe(
        recorder, VehicleConfig(VehicleKind.ROVER, world), SimClock(), NumpyGeometry(world)
    )
    airframe.power_on(np.array([start[0], start[1], 0.0]), 0.0, seed=1)
    return airframe


def test_a_copter_step_delivers_each_sample_at_its_rate_and_controls_last() -> None:
    recorder = CopterRecorder()
    airframe = copter(recorder, (-3.0, 0.0))
    for _ in range(499):  # the first second: samples due at 0 come at the first step
        airframe.step()
    names = recorder.names()
    counts = {name: names.count(name) for name in set(names)}
    assert counts == {
        "imu": 250, "control": 250, "gps": 5, "mag": 50, "baro": 50, "scan": 5, "battery": 10,
    }  # fmt: skip
    # Within a step: the IMU sample first, the control tick on it last, all at one time.
    for time_us in {t for name, t in recorder.calls if name == "imu"}:
        step = [name for name, t in recorder.calls if t == time_us]
        assert step[0] == "imu" and step[-1] == "control"
    assert not airframe.collided and not recorder.killed


def test_a_rover_step_delivers_its_wheel_encoders_instead_of_a_barometer() -> None:
    recorder = RoverRecorder()
    airframe = rover(recorder, (-2.0, -2.0))
    for _ in range(499):
        airframe.step()
    names = recorder.names()
    assert names.count("wheels") == 50 and "baro" not in names
    assert names.count("control") == 250


def test_a_copter_that_touches_an_obstacle_has_crashed_and_its_motors_are_killed() -> None:
    recorder = CopterRecorder()
    # 0.8 m from the centre of the cylinder at (2, 2), r 0.6 m: the 0.3 m body touches it.
    airframe = copter(recorder, (2.0, 1.2))
    airframe.step()
    assert airframe.collided and airframe.collided_at_us == 2_000
    assert recorder.killed
    airframe.power_on(np.array([-3.0, 0.0, 0.0]), 0.0, seed=2)
    assert not airframe.collided  # a power-on clears it


def test_a_rover_that_drives_into_a_wall_stops_at_its_bumper_without_a_kill() -> None:
    recorder = RoverRecorder(wheels=5.0)  # 0.165 m/s forward, north
    airframe = rover(recorder, (2.2, 0.0))
    for _ in range(1500):
        airframe.step()
    assert airframe.collided and not recorder.killed
    # It stopped with its 0.105 m footprint at the wall at 2.5 m.
    assert 2.5 - airframe.body_radius_m - 0.01 < airframe.truth.position_ned[0] < 2.5


def test_the_copters_pack_drains_with_its_rotors_power_and_the_rovers_at_idle() -> None:
    hovering = CopterRecorder(motors=MultirotorParams().hover_throttle)
    flying, idle = copter(hovering, (-3.0, 0.0)), copter(CopterRecorder(), (-3.0, 0.0))
    driving = rover(RoverRecorder(wheels=5.0), (-2.0, -2.0))
    for _ in range(5000):  # 10 s
        for airframe in (flying, idle, driving):
            airframe.step()
    idle_drain = 1.0 - idle.battery.remaining
    assert 1.0 - flying.battery.remaining > 10 * idle_drain
    # The rover's pack drains at its idle current, as the motionless copter's does.
    assert 1.0 - driving.battery.remaining == idle_drain
