"""The simulated vehicle in closed loop: physics, sensors, EKF, control and commander.

Every failsafe is triggered for real and its timing asserted in sim time; a mission is
flown from takeoff to touchdown. Starts and paths keep clear of aerial-train's cylinders
at (±2, ±2), and the vehicles see only their sensors (the EKF closes the loop).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.commander import CommanderParams
from autopilot.mission import MissionCommand, MissionItem
from autopilot.modes import FlightMode, VehicleKind
from autopilot.setpoints import TrajectorySetpoint
from sitl.battery import BatteryParams
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

AERIAL = load_world("aerial-train")
STEP_S = 0.02  # the commander's period


def copter(seed: int = 1, **config: object) -> SimulatedVehicle:
    vehicle = SimulatedVehicle(
        VehicleConfig(
            VehicleKind.COPTER, AERIAL, seed=seed, start_ned=(-3.0, 0.0),
            lidar_engine="numpy", **config,  # type: ignore[arg-type]
        )
    )  # fmt: skip
    vehicle.run(3.0)  # the estimator aligns at rest
    return vehicle


def hovering(seed: int = 1, **config: object) -> SimulatedVehicle:
    """A copter that has taken off to 2 m and holds there."""
    vehicle = copter(seed, **config)
    assert vehicle.commander.arm().accepted
    assert vehicle.commander.takeoff(2.0).accepted
    vehicle.run(6.0)
    assert vehicle.commander.mode is FlightMode.HOLD
    return vehicle


def mode_changes(vehicle: SimulatedVehicle, seconds: float) -> list[tuple[float, FlightMode]]:
    """Run and note (sim time, mode) at each change, to the commander's resolution."""
    changes, mode = [], vehicle.commander.mode
    for _ in range(round(seconds / STEP_S)):
        vehicle.run(STEP_S)
        if vehicle.commander.mode is not mode:
            mode = vehicle.commander.mode
            changes.append((vehicle.clock.now_s, mode))
    return changes


def stream(vehicle: SimulatedVehicle, setpoint: TrajectorySetpoint, seconds: float) -> None:
    """Send offboard setpoints at 50 Hz for ``seconds``."""
    for _ in range(round(seconds / STEP_S)):
        vehicle.commander.offboard_setpoint(setpoint, vehicle.clock.now_us)
        vehicle.run(STEP_S)


def test_takeoff_and_hover_on_the_estimate() -> None:
    """Hover with the EKF in the loop: the vehicle holds what it believes, so the estimate's
    error (white GPS noise, σ 0.5 m horizontal, 0.75 m vertical) is the hover error.
    Measured over 30 s (seeds 1-5): horizontal RMS 0.28-0.33 m, vertical RMS 0.19-0.44 m,
    3D max 0.63-1.02 m. With ground-truth feedback the same cascade holds within 4 mm
    (tests/autopilot/test_multirotor_control.py)."""
    vehicle = hovering()
    hold = vehicle.commander.update(vehicle.nav_state()).setpoint  # type: ignore[arg-type]
    assert hold is not None and hold.position_ned is not None
    target = np.array(hold.position_ned)
    errors = []
    for _ in range(300):
        vehicle.run(0.1)
        errors.append(vehicle.truth.position_ned - target)
    error = np.array(errors)
    horizontal_rms = math.sqrt(np.mean(np.sum(error[:, :2] ** 2, axis=1)))
    vertical_rms = math.sqrt(np.mean(error[:, 2] ** 2))
    assert horizontal_rms < 0.45
    assert vertical_rms < 0.6
    assert np.max(np.linalg.norm(error, axis=1)) < 1.5
    assert not vehicle.collided


def test_offboard_loss_holds_then_lands_on_time() -> None:
    vehicle = hovering()
    north = TrajectorySetpoint(velocity=(0.5, 0.0, 0.0), yaw_rad=0.0)
    stream(vehicle, north, 1.0)
    assert vehicle.commander.set_mode(FlightMode.OFFBOARD).accepted
    stream(vehicle, north, 2.0)
    last = vehicle.clock.now_s
    changes = mode_changes(vehicle, 20.0)
    params = CommanderParams()
    (hold_at, hold), (land_at, land) = changes[:2]
    assert hold is FlightMode.HOLD and land is FlightMode.LAND
    assert params.offboard_loss_timeout_s <= hold_at - last <= params.offboard_loss_timeout_s + 0.2
    assert land_at - hold_at == pytest.approx(params.failsafe_hold_s, abs=STEP_S)
    assert vehicle.commander.landed and not vehicle.commander.armed
    assert vehicle.truth.position_ned[0] > -3.0 + 0.5  # it flew north before the loss
    assert not vehicle.collided


def test_gps_loss_lands_after_dead_reckoning_runs_out() -> None:
    """The EKF dead-reckons for EKF2_NOAID_TOUT (5 s), then the commander waits
    COM_POS_FS_DELAY (1 s) before landing without position."""
    vehicle = hovering(seed=2)
    lost = vehicle.clock.now_s
    vehicle.gps.inject_fix_loss(vehicle.clock.now_us, 60_000_000)
    changes = mode_changes(vehicle, 20.0)
    assert changes[0][1] is FlightMode.LAND
    assert changes[0][0] - lost == pytest.approx(5.0 + 1.0, abs=0.1)
    assert vehicle.commander.landed
    assert vehicle.commander.failsafe is None or "position" in vehicle.commander.failsafe.reason


def test_estimator_failure_lands() -> None:
    """A 3 m/s² accelerometer offset trips EKF2's accel-error check; the copter lands."""
    vehicle = hovering(seed=3)
    start = vehicle.clock.now_s
    vehicle.imu.inject_accel_offset(vehicle.clock.now_us, None, (0.0, 0.0, 3.0))
    changes = mode_changes(vehicle, 4.0)
    assert changes[0][1] is FlightMode.LAND
    assert changes[0][0] - start < 3.0
    assert vehicle.commander.failsafe is not None
    assert vehicle.commander.failsafe.reason == "estimator unhealthy"


def test_geofence_breach_holds_inside_the_arena() -> None:
    vehicle = hovering(seed=4)
    north = TrajectorySetpoint(velocity=(1.0, 0.0, 0.0), yaw_rad=0.0)  # between the cylinders
    stream(vehicle, north, 1.0)
    vehicle.commander.set_mode(FlightMode.OFFBOARD)
    for _ in range(round(10.0 / STEP_S)):
        vehicle.commander.offboard_setpoint(north, vehicle.clock.now_us)
        vehicle.run(STEP_S)
        if vehicle.commander.mode is FlightMode.HOLD:
            break
    assert vehicle.commander.failsafe is not None
    assert vehicle.commander.failsafe.reason == "geofence breached"
    fence = vehicle.commander.geofence
    assert fence is not None
    # GF_PREDICT: the hold starts before the fence, where braking would end beyond it.
    breach_north = vehicle.ekf.kinematics().position_ned[0]
    assert fence.north_max - 0.7 < breach_north < fence.north_max
    vehicle.run(3.0)
    assert vehicle.truth.position_ned[0] < fence.north_max + 0.2  # held near the fence
    assert not vehicle.collided


def test_low_battery_returns_then_lands() -> None:
    """A 50 mAh pack at half charge: RTL at BAT_CRIT_THR, LAND at BAT_EMERGEN_THR, each
    within one battery report (10 Hz) and one commander step of the reading."""
    vehicle = hovering(seed=5, battery=BatteryParams(capacity_ah=0.05, start_charge=0.5))
    params = CommanderParams()
    critical_at = emergency_at = None
    changes = []
    mode = vehicle.commander.mode
    for _ in range(round(15.0 / STEP_S)):
        vehicle.run(STEP_S)
        reported = vehicle.last_battery
        assert reported is not None
        now = vehicle.clock.now_s
        if critical_at is None and reported.remaining <= params.battery_critical:
            critical_at = reported.time_us * 1e-6
        if emergency_at is None and reported.remaining <= params.battery_emergency:
            emergency_at = reported.time_us * 1e-6
        if vehicle.commander.mode is not mode:
            mode = vehicle.commander.mode
            changes.append((now, mode))
    assert critical_at is not None and emergency_at is not None
    assert changes[0][1] is FlightMode.RTL and 0 <= changes[0][0] - critical_at <= 0.04
    land = next(t for t, m in changes if m is FlightMode.LAND)
    assert 0 <= land - emergency_at <= 0.04


def test_a_mission_is_flown_from_takeoff_to_touchdown() -> None:
    """Takeoff, a waypoint, a loiter, a landing: the path runs between the cylinders."""
    vehicle = copter(seed=6)
    items = [
        MissionItem(MissionCommand.NAV_TAKEOFF, np.array([math.nan, math.nan, -2.0])),
        MissionItem(MissionCommand.NAV_WAYPOINT, np.array([3.0, 0.0, -2.5])),
        MissionItem(MissionCommand.NAV_LOITER_TIME, np.array([0.0, 0.0, -2.0]), hold_time_s=2.0),
        MissionItem(MissionCommand.NAV_LAND, np.array([0.0, 3.0, 0.0])),
    ]
    assert vehicle.commander.set_mission(items).accepted
    assert vehicle.commander.arm().accepted
    assert vehicle.commander.set_mode(FlightMode.MISSION).accepted
    reached: list[int] = []
    for _ in range(60):
        vehicle.run(1.0)
        reached += vehicle.commander.take_reached()
        if not vehicle.commander.armed:
            break
    assert reached == [0, 1, 2, 3]
    assert not vehicle.commander.armed  # landed and disarmed itself
    final = vehicle.truth.position_ned
    assert math.hypot(final[0] - 0.0, final[1] - 3.0) < 0.8
    assert final[2] == pytest.approx(-vehicle.physics.rest_height_m, abs=0.02)  # type: ignore[union-attr]
    assert not vehicle.collided


def test_rover_offboard_drive_and_loss_stops_it() -> None:
    world = load_world("terrestrial-train")
    rover = SimulatedVehicle(
        VehicleConfig(
            VehicleKind.ROVER, world, seed=7, start_ned=(-2.0, -2.0), lidar_engine="numpy"
        )
    )
    rover.run(3.0)
    assert rover.commander.arm().accepted
    forward = TrajectorySetpoint(velocity=(0.2, 0.0, 0.0), frame="body", yaw_rate_rad_s=0.0)
    stream(rover, forward, 0.5)
    assert rover.commander.set_mode(FlightMode.OFFBOARD).accepted
    stream(rover, forward, 4.0)
    moved = rover.truth.position_ned[0] + 2.0
    assert moved == pytest.approx(0.2 * 4.0, abs=0.2)
    last = rover.clock.now_s
    changes = mode_changes(rover, 3.0)
    assert changes[0][1] is FlightMode.HOLD
    assert 1.0 <= changes[0][0] - last <= 1.2
    rover.run(1.0)
    assert rover.physics.speed_mps == pytest.approx(0.0, abs=0.01)  # type: ignore[union-attr]


def test_episode_reset_restarts_in_place_without_a_new_process() -> None:
    vehicle = hovering(seed=8)
    before = vehicle.clock.now_us
    with pytest.raises(ValueError, match="not in free space"):
        vehicle.reset_episode(np.array([2.0, 2.0, 0.0]))  # inside a cylinder
    assert vehicle.commander.armed  # the refused reset changed nothing
    vehicle.reset_episode(np.array([3.5, -3.5, 0.0]), yaw=1.0, seed=99)
    assert vehicle.clock.now_us == before  # the clock runs on
    assert not vehicle.commander.armed
    vehicle.run(1.0)
    truth, estimate = vehicle.truth, vehicle.ekf.kinematics()
    assert truth.position_ned[:2] == pytest.approx([3.5, -3.5], abs=1e-6)
    assert estimate.position_ned[0] == pytest.approx(3.5, abs=0.5)
    assert estimate.yaw == pytest.approx(1.0, abs=0.05)
    assert vehicle.commander.arm().accepted
