"""The commander's logic on scripted navigation states (closed-loop tests live with the
simulated vehicle)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.commander import Commander, CommanderParams, GeofenceBox, LandedState
from autopilot.mission import MissionCommand, MissionItem
from autopilot.modes import FlightMode, VehicleKind
from autopilot.setpoints import NavState, TrajectorySetpoint

MS = 1000


def nav(time_ms: int, altitude: float = 0.0, **changes: object) -> NavState:
    state = NavState(
        time_us=time_ms * MS,
        position_ned=np.array([0.0, 0.0, -altitude]),
        velocity_ned=np.zeros(3),
        yaw=0.0,
        estimator_healthy=True,
        position_valid=True,
        gps_fix=True,
        battery_remaining=0.9,
        landed=False,
    )
    return replace(state, **changes)  # type: ignore[arg-type]


def airborne_copter(mode: FlightMode = FlightMode.HOLD) -> tuple[Commander, int]:
    """A copter armed on the ground at t = 0 that is now hovering 2 m up at t = 1 s."""
    commander = Commander(VehicleKind.COPTER)
    commander.update(nav(0))
    assert commander.arm().accepted
    commander.update(nav(500, 1.0))
    commander.update(nav(1000, 2.0))
    assert not commander.landed
    if mode is not FlightMode.HOLD:
        assert commander.set_mode(mode).accepted
    return commander, 1000


def run(
    commander: Commander, start_ms: int, stop_ms: int, step_ms: int = 20, **nav_changes: object
) -> list[tuple[int, FlightMode]]:
    """Update every ``step_ms`` and return the time of each mode change."""
    changes = []
    mode = commander.mode
    for t in range(start_ms, stop_ms + 1, step_ms):
        commander.update(nav(t, 2.0, **nav_changes))
        if commander.mode is not mode:
            changes.append((t, commander.mode))
            mode = commander.mode
    return changes


def test_px4_custom_mode_encoding() -> None:
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    assert FlightMode.MISSION.custom_mode == (4 << 16) | (4 << 24)
    assert FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert FlightMode.POSCTL.custom_mode == 3 << 16
    for mode in FlightMode:
        assert FlightMode.from_custom_mode(mode.custom_mode) is mode
    assert FlightMode.from_main_sub(1, 0) is None  # MANUAL needs sticks we do not have


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"gps_fix": False}, "no 3D GPS fix"),
        ({"estimator_healthy": False}, "estimator not healthy"),
        ({"position_valid": False}, "position estimate not valid"),
        ({"battery_remaining": 0.05}, "battery critically low"),
    ],
)
def test_arming_is_refused_with_a_reason(changes: dict[str, object], reason: str) -> None:
    commander = Commander(VehicleKind.COPTER)
    commander.update(nav(0, 0.0, **changes))
    result = commander.arm()
    assert not result.accepted and result.reason == reason
    assert not commander.armed
    assert any(reason in event.text for event in commander.take_events())
    assert commander.arm(force=True).accepted


def test_arming_outside_the_geofence_is_refused() -> None:
    commander = Commander(VehicleKind.ROVER)
    commander.geofence = GeofenceBox(1.0, 2.0, 1.0, 2.0)
    commander.update(nav(0))
    assert commander.arm().reason == "outside the geofence"


def test_offboard_needs_a_live_setpoint_stream() -> None:
    commander, t = airborne_copter()
    assert commander.set_mode(FlightMode.OFFBOARD).reason == "no offboard setpoint stream"
    commander.offboard_setpoint(TrajectorySetpoint(velocity=(0.0, 0.0, 0.0)), t * MS)
    commander.update(nav(t + 1500, 2.0))  # the one setpoint is now 1.5 s old
    assert not commander.set_mode(FlightMode.OFFBOARD).accepted
    commander.offboard_setpoint(TrajectorySetpoint(velocity=(0.0, 0.0, 0.0)), (t + 1500) * MS)
    assert commander.set_mode(FlightMode.OFFBOARD).accepted
    with pytest.raises(ValueError, match="infinite"):
        TrajectorySetpoint(velocity=(math.inf, 0.0, 0.0))


def test_offboard_loss_holds_then_lands_on_time() -> None:
    commander, t = airborne_copter()
    commander.offboard_setpoint(TrajectorySetpoint(velocity=(0.0, 0.0, 0.0)), t * MS)
    assert commander.set_mode(FlightMode.OFFBOARD).accepted
    changes = run(commander, t, t + 8000)
    params = CommanderParams()
    hold_at = t + params.offboard_loss_timeout_s * 1000
    land_at = hold_at + params.failsafe_hold_s * 1000
    assert changes[0][1] is FlightMode.HOLD and hold_at < changes[0][0] <= hold_at + 20
    assert changes[1][1] is FlightMode.LAND and land_at < changes[1][0] <= land_at + 20
    assert commander.failsafe is not None and "offboard" in commander.failsafe.reason


def test_rover_offboard_loss_stops_and_stays_stopped() -> None:
    commander = Commander(VehicleKind.ROVER)
    commander.update(nav(0))
    commander.arm()
    commander.offboard_setpoint(TrajectorySetpoint(velocity=(1.0, 0.0, 0.0)), 0)
    commander.set_mode(FlightMode.OFFBOARD)
    changes = run(commander, 0, 8000)
    assert [mode for _, mode in changes] == [FlightMode.HOLD]
    intent = commander.update(nav(8020))
    assert intent.setpoint is not None and intent.setpoint.velocity == (0.0, 0.0, 0.0)


def test_gps_loss_lands_after_the_position_loss_delay() -> None:
    commander, t = airborne_copter()
    changes = run(commander, t, t + 3000, position_valid=False)
    assert changes == [(t + 1000, FlightMode.LAND)]
    descent = commander.update(nav(t + 3020, 2.0, position_valid=False)).setpoint
    assert descent is not None and descent.position_ned is None  # blind: no position
    assert descent.velocity == (0.0, 0.0, pytest.approx(0.7))


def test_estimator_failure_lands_at_once() -> None:
    commander, t = airborne_copter()
    assert run(commander, t, t + 100, estimator_healthy=False) == [(t, FlightMode.LAND)]


def test_battery_critical_returns_then_emergency_lands() -> None:
    commander, t = airborne_copter()
    assert run(commander, t, t + 100, battery_remaining=0.06) == [(t, FlightMode.RTL)]
    assert run(commander, t + 120, t + 200, battery_remaining=0.04) == [(t + 120, FlightMode.LAND)]


def test_geofence_breach_holds() -> None:
    commander, t = airborne_copter()
    commander.geofence = GeofenceBox(-5, 5, -5, 5)
    commander.mission = [MissionItem(MissionCommand.NAV_WAYPOINT, np.array([9.0, 0.0, -2.0]))]
    commander.set_mode(FlightMode.MISSION)
    commander.update(nav(t + 20, 2.0, position_ned=np.array([6.0, 0.0, -2.0])))
    assert commander.mode is FlightMode.HOLD
    assert commander.failsafe is not None and commander.failsafe.reason == "geofence breached"


def test_disarm_in_the_air_needs_force_and_landing_disarms() -> None:
    commander, t = airborne_copter()
    assert commander.disarm().reason == "in the air: land first or force"
    commander.set_mode(FlightMode.LAND)
    assert commander.landed_state is LandedState.LANDING
    for ms in range(t, t + 6000, 20):
        commander.update(nav(ms, 0.05, thrust_ratio=0.1))  # on the ground, thrust wound down
    assert commander.landed and not commander.armed
    texts = [e.text for e in commander.take_events()]
    assert "Disarmed after landing" in texts


def test_takeoff_goes_to_the_takeoff_altitude_then_holds() -> None:
    commander = Commander(VehicleKind.COPTER)
    commander.update(nav(0))
    assert commander.takeoff().reason == "not armed"
    commander.arm()
    assert commander.takeoff(altitude_m=3.0).accepted
    navigator = commander.navigator
    climb = []
    for t in range(20, 2000, 20):  # on the ground, then low: the climb rate ramps up
        setpoint = commander.update(nav(t, 0.0 if t < 1000 else 0.5)).setpoint
        assert setpoint is not None and setpoint.velocity is not None
        assert setpoint.position_ned is not None and math.isnan(setpoint.position_ned[2])
        climb.append(-setpoint.velocity[2])
    assert climb[:2] == pytest.approx([0.0, navigator.climb_acceleration_mps2 * 0.02])
    assert max(np.diff(climb)) <= navigator.climb_acceleration_mps2 * 0.02 + 1e-9
    assert climb[-1] == pytest.approx(navigator.takeoff_speed_mps)  # MPC_TKO_SPEED, no more
    near = commander.update(nav(2020, 2.7)).setpoint  # 0.3 m to go: slowing down
    assert near is not None and near.velocity is not None
    assert 0.0 < -near.velocity[2] < navigator.takeoff_speed_mps
    assert commander.mode is FlightMode.TAKEOFF
    hold = commander.update(nav(2040, 3.0)).setpoint
    assert commander.mode is FlightMode.HOLD  # PX4 loiters once the takeoff altitude is reached
    assert hold is not None and hold.position_ned is not None
    assert hold.position_ned[2] == pytest.approx(-3.0)


def test_takeoff_in_the_air_is_refused() -> None:
    commander, _ = airborne_copter()
    assert commander.takeoff().reason == "already in the air"
    assert commander.mode is FlightMode.HOLD
