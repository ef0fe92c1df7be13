"""The differential-drive rover: kinematics after the motor lag, limits, contact."""

import math

import numpy as np
import pytest

from autopilot.hardware import WheelCommands
from sitl.clock import SimClock
from sitl.rover import Rover, RoverParams
from sitl.world import load_world

PARAMS = RoverParams()


def wheel_commands(speed: float, yaw_rate: float) -> WheelCommands:
    """Inverse kinematics: the wheel speeds for a forward speed and a yaw rate."""
    r, b = PARAMS.wheel_radius_m, PARAMS.track_m
    return WheelCommands(
        left_rad_s=(speed + yaw_rate * b / 2) / r, right_rad_s=(speed - yaw_rate * b / 2) / r
    )


def make_rover(world: str = "terrestrial-unknown") -> Rover:
    rover = Rover(PARAMS, clock=SimClock(), world=load_world(world))
    rover.reset(np.array([-1.8, 0.0, 0.0]), 0.0)
    return rover


def run(rover: Rover, seconds: float) -> None:
    for _ in range(round(seconds * 500)):
        rover.step()


def test_straight_line_speed_matches_the_command_after_the_lag() -> None:
    rover = make_rover()
    rover.set_wheel_commands(wheel_commands(0.25, 0.0))
    run(rover, 0.5)  # ten motor time constants
    start = rover.state()
    run(rover, 2.0)
    end = rover.state()
    speed = np.linalg.norm(end.position_ned - start.position_ned) / 2.0
    assert speed == pytest.approx(0.25, rel=0.01)
    assert end.velocity_ned[0] == pytest.approx(0.25, rel=0.01)
    assert abs(end.position_ned[1]) < 1e-9  # straight north


def test_in_place_rotation_rate_matches_the_command() -> None:
    rover = make_rover()
    rover.set_wheel_commands(wheel_commands(0.0, 0.5))
    run(rover, 0.5)
    yaw_before = math.atan2(*rover.state().quaternion[[3, 0]]) * 2
    run(rover, 2.0)
    state = rover.state()
    yaw_after = math.atan2(state.quaternion[3], state.quaternion[0]) * 2
    assert (yaw_after - yaw_before) / 2.0 == pytest.approx(0.5, rel=0.01)
    assert state.angular_velocity_frd[2] == pytest.approx(0.5, rel=0.01)
    np.testing.assert_allclose(state.position_ned, [-1.8, 0.0, 0.0], atol=1e-12)


def test_positive_yaw_rate_turns_right() -> None:
    rover = make_rover()
    rover.set_wheel_commands(wheel_commands(0.2, 0.5))
    run(rover, 1.0)
    assert rover.state().position_ned[1] > 0.0  # east of its northward start line


def test_the_motor_lag_is_first_order() -> None:
    rover = make_rover()
    rover.set_wheel_commands(wheel_commands(0.1, 0.0))  # small: stays under the accel limit
    run(rover, PARAMS.motor_time_constant_s)
    assert rover.speed_mps == pytest.approx(0.1 * (1 - math.exp(-1)), rel=0.01)


def test_wheel_speed_and_acceleration_limits() -> None:
    rover = make_rover()
    rover.set_wheel_commands(WheelCommands(1e3, 1e3))
    rover.step()
    limit = PARAMS.max_wheel_accel_rad_s2 * 0.002 * PARAMS.wheel_radius_m
    assert rover.speed_mps == pytest.approx(limit)
    run(rover, 1.0)
    assert rover.speed_mps == pytest.approx(PARAMS.max_wheel_speed_rad_s * PARAMS.wheel_radius_m)


def test_wheel_angles_integrate_wheel_speed() -> None:
    rover = make_rover()
    rover.set_wheel_commands(wheel_commands(0.2, 0.0))
    run(rover, 2.0)
    travelled = rover.state().position_ned[0] + 1.8
    left, right = rover.wheel_angles_rad
    assert left * PARAMS.wheel_radius_m == pytest.approx(travelled, rel=1e-9)
    assert right == pytest.approx(left)


def test_driving_into_an_obstacle_stops_in_contact() -> None:
    rover = make_rover()
    rover.reset(np.array([0.0, 1.0, 0.0]), 0.0)  # the box at (1, 1) is 0.75 m ahead
    rover.set_wheel_commands(wheel_commands(0.25, 0.0))
    run(rover, 6.0)
    state = rover.state()
    assert rover.in_contact
    assert rover.speed_mps == 0.0
    assert 0.75 - PARAMS.body_radius_m - 0.01 < state.position_ned[0] < 0.75 - PARAMS.body_radius_m
    rover.set_wheel_commands(wheel_commands(-0.1, 0.0))
    run(rover, 1.0)
    assert not rover.in_contact and rover.state().position_ned[0] < 0.6


def test_at_rest_the_accelerometer_truth_is_gravity() -> None:
    state = make_rover().state()
    np.testing.assert_allclose(state.specific_force_frd, [0.0, 0.0, -9.80665])


def test_non_finite_commands_are_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        make_rover().set_wheel_commands(WheelCommands(math.nan, 0.0))
