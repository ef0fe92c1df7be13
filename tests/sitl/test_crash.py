"""A crash as the firmware reports it: the copter flown into a cylinder loses its motors,
falls, comes to rest; its estimate and land detector find the ground, it disarms after
COM_DISARM_LAND and says why; the rover's bumper is reported the same way. (Over MAVLink:
tests/mission/test_crash_over_mavlink.py.)"""

from __future__ import annotations

import numpy as np

from autopilot.commander import CommanderParams, LandedState, Severity
from autopilot.modes import FlightMode, VehicleKind
from autopilot.setpoints import TrajectorySetpoint
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

STEP_S = 0.02


def _fly(vehicle: SimulatedVehicle, setpoint: TrajectorySetpoint, seconds: float) -> None:
    for _ in range(round(seconds / STEP_S)):
        vehicle.firmware.commander.offboard_setpoint(setpoint, vehicle.clock.now_us)
        vehicle.run(STEP_S)


def test_a_copter_that_hits_a_cylinder_comes_to_rest_and_disarms() -> None:
    vehicle = SimulatedVehicle(
        VehicleConfig(VehicleKind.COPTER, load_world("aerial-train"), seed=2,
                      start_ned=(-3.6, -2.0), lidar_engine="numpy")
    )  # fmt: skip
    commander = vehicle.firmware.commander
    vehicle.run(3.0)
    assert commander.arm().accepted and commander.takeoff(1.5).accepted
    vehicle.run(7.0)
    north = TrajectorySetpoint(velocity=(0.8, 0.0, 0.0), yaw_rad=0.0)
    _fly(vehicle, north, 1.0)
    assert commander.set_mode(FlightMode.OFFBOARD).accepted
    commander.take_events()
    seconds = 0.0
    while not vehicle.airframe.collided:  # the cylinder at (-2, -2), r 0.6
        _fly(vehicle, north, STEP_S)
        seconds += STEP_S
        assert seconds < 5.0, "never reached the cylinder"
    crashed_at = vehicle.clock.now_s
    texts: list[tuple[float, Severity, str]] = []
    disarmed_at = None
    while disarmed_at is None:
        _fly(vehicle, north, STEP_S)  # the controller keeps asking; nothing answers
        texts += [(e.time_us / 1e6, e.severity, e.text) for e in commander.take_events()]
        if not commander.armed:
            disarmed_at = vehicle.clock.now_s
        assert vehicle.clock.now_s - crashed_at < 20.0, texts
    assert texts[0][1] is Severity.CRITICAL
    assert texts[0][2] == "Crash detected: the motors stopped in flight"
    assert texts[0][0] - crashed_at < 0.05
    assert texts[-1][2] == "Disarmed after the crash: on the ground"
    assert not any("Failsafe" in text for _, _, text in texts), texts
    assert commander.landed_state is LandedState.ON_GROUND
    # Landed, then COM_DISARM_LAND (2 s) later disarmed, within PX4's 8 s low-thrust rule.
    assert disarmed_at - crashed_at < 8.0 + CommanderParams().disarm_after_land_s + 1.0
    # At rest on the ground, and the estimate says so.
    truth = vehicle.truth
    assert truth.position_ned[2] > -0.1 and np.linalg.norm(truth.velocity_ned) < 0.05
    estimate = vehicle.firmware.ekf.kinematics()
    assert abs(estimate.position_ned[2] - truth.position_ned[2]) < 0.3
    assert abs(estimate.velocity_ned[2]) < 0.15
    vehicle.run(5.0)
    later = vehicle.firmware.ekf.kinematics()
    assert abs(later.position_ned[2] - truth.position_ned[2]) < 0.3
    assert abs(later.velocity_ned[2]) < 0.1
    assert commander.landed_state is LandedState.ON_GROUND and not commander.armed


def test_the_rover_bumper_is_reported_as_a_crash() -> None:
    """Driven into the cylinder at (0, 0.6) (r 0.25), the rover stops at its bumper, and
    the firmware says it crashed (once); it keeps its failsafes."""
    vehicle = SimulatedVehicle(
        VehicleConfig(VehicleKind.ROVER, load_world("terrestrial-train"), seed=1,
                      start_ned=(-1.2, 0.6), lidar_engine="numpy")
    )  # fmt: skip
    commander = vehicle.firmware.commander
    vehicle.run(2.0)
    assert commander.arm().accepted
    ahead = TrajectorySetpoint(velocity=(0.2, 0.0, 0.0), frame="body", yaw_rate_rad_s=0.0)
    _fly(vehicle, ahead, 1.0)
    assert commander.set_mode(FlightMode.OFFBOARD).accepted
    commander.take_events()
    _fly(vehicle, ahead, 8.0)
    texts = [e.text for e in commander.take_events()]
    assert vehicle.airframe.collided
    assert texts.count("Crash detected: bumper contact") == 1, texts
    assert float(np.linalg.norm(vehicle.truth.velocity_ned[:2])) < 0.02
    assert commander.crash == "bumper contact" and commander.armed
    # Its offboard-loss failsafe still acts.
    vehicle.run(2.0)
    assert commander.mode is FlightMode.HOLD
