"""Rover speed, yaw-rate and heading control, closed-loop against the simulated rover.

Feedback is the simulator's true forward speed, yaw rate and heading; the paths stay
clear of the obstacles of ``terrestrial-train``. Figures in docstrings were measured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from autopilot.control.rover import (
    STOP,
    RoverController,
    RoverControlParams,
    RoverGuidanceParams,
    RoverSetpoint,
    rover_guidance,
)
from autopilot.params import ParamError, ParameterRegistry
from autopilot.rotation import euler_from_quat
from autopilot.setpoints import TrajectorySetpoint
from sitl.clock import SimClock
from sitl.rover import Rover, RoverParams
from sitl.world import load_world

WORLD = load_world("terrestrial-train")
PHYSICS_HZ = 500
ROVER = RoverParams()


class Drive:
    """The simulated rover under a controller called at ``rate_hz``."""

    def __init__(
        self,
        controller: RoverController | None = None,
        start: tuple[float, float] = (-2.2, -1.8),
        yaw_rad: float = 0.0,
        rate_hz: int = 50,
    ) -> None:
        self.rover = Rover(ROVER, clock=SimClock(), world=WORLD, physics_rate_hz=PHYSICS_HZ)
        self.rover.reset(np.array([start[0], start[1], 0.0]), yaw_rad)
        self.controller = controller or RoverController()
        self.rate_hz = rate_hz

    def drive(self, setpoint: RoverSetpoint, seconds: float) -> NDArray[np.float64]:
        """Rows of (time, speed, yaw rate, heading, left command, right command)."""
        dt = 1.0 / self.rate_hz
        rows = []
        for k in range(round(seconds * self.rate_hz)):
            rover = self.rover
            yaw = euler_from_quat(rover.state().quaternion)[2]
            command = self.controller.update(
                dt, rover.speed_mps, rover.yaw_rate_rad_s, yaw, setpoint
            )
            rover.set_wheel_commands(command)
            for _ in range(PHYSICS_HZ // self.rate_hz):
                rover.step()
            assert not rover.in_contact
            rows.append(
                (
                    (k + 1) * dt,
                    rover.speed_mps,
                    rover.yaw_rate_rad_s,
                    yaw,
                    command.left_rad_s,
                    command.right_rad_s,
                )
            )
        return np.array(rows)


@pytest.mark.parametrize("rate_hz", [50, 250])
@pytest.mark.parametrize(
    ("speed", "yaw_rate", "start"),
    [
        (0.25, 0.0, (-2.2, -1.8)),  # north along the west wall
        (0.0, 0.5, (-1.8, -1.8)),  # on the spot
        (0.25, 0.5, (-1.5, -1.8)),  # a 0.5 m radius circle to the right
    ],
)
def test_tracks_speed_and_yaw_rate_in_steady_state(
    speed: float, yaw_rate: float, start: tuple[float, float], rate_hz: int
) -> None:
    """0.25 m/s, 0.5 rad/s and both together, within 5 %.

    Measured: errors below 1e-14 at 50 and 250 Hz, the feed-forward being the exact
    inverse of the simulated kinematics; 90 % of the speed after 0.48 s, the setpoint
    slewed at RD_MAX_ACCEL 0.5 m/s² behind the 0.05 s motor lag.
    """
    track = Drive(start=start, rate_hz=rate_hz).drive(RoverSetpoint(speed, yaw_rate), 8.0)
    steady = track[track[:, 0] > 2.0]
    for column, target in ((1, speed), (2, yaw_rate)):
        assert steady[:, column].mean() == pytest.approx(target, rel=0.05, abs=1e-9)
        assert np.abs(steady[:, column] - target).max() <= 0.05 * target + 1e-9
    if speed:
        reached = track[np.argmax(track[:, 1] >= 0.9 * speed), 0]
        assert 0.3 < reached < 0.6


def test_heading_setpoint_turns_and_holds() -> None:
    """Heading 0 → 1.5 rad at no more than RD_MAX_YAW_RATE: within 0.01 rad after 5 s,
    no overshoot (measured 0.0007 rad)."""
    track = Drive(start=(-1.8, -1.8)).drive(RoverSetpoint(yaw_rad=1.5), 6.0)
    assert track[:, 3].max() <= 1.5
    assert np.abs(track[track[:, 0] > 5.0, 3] - 1.5).max() < 0.01
    assert np.abs(track[:, 2]).max() <= RoverControlParams().max_yaw_rate_rad_s + 1e-6


def test_stop_halts_within_a_third_of_a_second() -> None:
    """Measured: below 0.1 mm/s 0.2 s after the stop, which is not slewed."""
    drive = Drive()
    drive.drive(RoverSetpoint(0.25, 0.0), 3.0)
    track = drive.drive(STOP, 1.0)
    assert np.abs(track[track[:, 0] > 0.3, 1:3]).max() < 0.005


def test_wheel_limit_keeps_the_turn_and_gives_up_speed() -> None:
    """0.3 m/s with 1.5 rad/s needs 12.7 rad/s on the outer wheel: the speed drops to
    what the 10 rad/s limit leaves (0.21 m/s), the turn is kept."""
    track = Drive(start=(-1.5, -1.8)).drive(RoverSetpoint(0.3, 1.5), 4.0)
    steady = track[track[:, 0] > 2.0]
    limit = RoverControlParams().max_wheel_speed_rad_s
    assert np.abs(track[:, 4:6]).max() <= limit + 1e-9
    assert steady[:, 2].mean() == pytest.approx(1.5, rel=0.01)
    room = limit * ROVER.wheel_radius_m - 1.5 * ROVER.track_m / 2
    assert steady[:, 1].mean() == pytest.approx(room, rel=0.02)


def test_integrators_take_up_a_wrong_wheel_radius() -> None:
    """RD_WHEEL_RADIUS 10 % small: the feed-forward alone would drive 10 % fast, P alone
    5.3 %; RD_SPEED_I and RD_YAW_RATE_I of 2 take the rest (measured 0.03 %)."""
    params = RoverControlParams(
        wheel_radius_m=0.9 * ROVER.wheel_radius_m, speed_i=2.0, yaw_rate_i=2.0
    )
    controller = RoverController(params)
    track = Drive(controller, start=(-1.5, -1.8)).drive(RoverSetpoint(0.25, 0.5), 8.0)
    steady = track[track[:, 0] > 4.0]
    assert steady[:, 1].mean() == pytest.approx(0.25, rel=0.01)
    assert steady[:, 2].mean() == pytest.approx(0.5, rel=0.01)


def test_parameters_set_through_the_registry_take_effect() -> None:
    controller = RoverController()
    registry = ParameterRegistry()
    controller.register_params(registry)
    assert registry.set("RD_MAX_SPEED", 0.1) == 0.1
    track = Drive(controller).drive(RoverSetpoint(0.25, 0.0), 4.0)
    assert track[track[:, 0] > 2.0, 1].mean() == pytest.approx(0.1, rel=0.01)
    with pytest.raises(ParamError, match="below its minimum"):
        registry.set("RD_WHEEL_RADIUS", 0.0)
    assert controller.params.wheel_radius_m == ROVER.wheel_radius_m


@pytest.mark.parametrize(
    "kwargs", [{"speed_mps": math.nan}, {"yaw_rate_rad_s": math.inf}, {"yaw_rad": math.nan}]
)
def test_non_finite_setpoints_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        RoverSetpoint(**kwargs)


def _guided_drive(target_ne: tuple[float, float], seconds: float) -> Rover:
    """Drive the simulated rover to a point through guidance and the controller."""
    drive = Drive(start=(-2.0, -2.0), yaw_rad=math.pi / 2)
    setpoint = TrajectorySetpoint(position_ned=(*target_ne, math.nan), velocity=(0, 0, 0.0))
    params = RoverGuidanceParams()
    for _ in range(round(seconds * drive.rate_hz)):
        state = drive.rover.state()
        yaw = euler_from_quat(state.quaternion)[2]
        command = rover_guidance(setpoint, state.position_ned.tolist(), yaw, params)
        drive.rover.set_wheel_commands(
            drive.controller.update(
                1 / drive.rate_hz, drive.rover.speed_mps, drive.rover.yaw_rate_rad_s, yaw, command
            )
        )
        for _ in range(PHYSICS_HZ // drive.rate_hz):
            drive.rover.step()
    return drive.rover


def test_guidance_drives_to_a_position_and_stops() -> None:
    """From (−2, −2) facing east, to (−1, −1.5): turn towards it, drive, stop within 5 cm."""
    rover = _guided_drive((-1.0, -1.5), seconds=12.0)
    final = rover.state().position_ned
    assert math.hypot(final[0] + 1.0, final[1] + 1.5) < 0.05
    assert rover.speed_mps == pytest.approx(0.0, abs=1e-3)


def test_guidance_approaches_a_position_at_the_cruise_speed_asked_for() -> None:
    ahead = TrajectorySetpoint(position_ned=(3.0, 0.0, math.nan), velocity=(0, 0, 0.0))
    params = RoverGuidanceParams()
    default = rover_guidance(ahead, (0.0, 0.0, 0.0), 0.0, params)
    assert default.speed_mps == pytest.approx(params.cruise_speed_mps)  # RD_MISS_SPD_DEF
    slow = rover_guidance(ahead, (0.0, 0.0, 0.0), 0.0, params, cruise_speed_mps=0.1)
    assert slow.speed_mps == pytest.approx(0.1)
    near = rover_guidance(ahead, (2.92, 0.0, 0.0), 0.0, params, cruise_speed_mps=0.1)
    assert near.speed_mps == pytest.approx(params.position_p * 0.08)  # slowing to stop


def test_guidance_turns_on_the_spot_before_driving_away_from_its_heading() -> None:
    behind = TrajectorySetpoint(position_ned=(-3.0, 0.0, math.nan), velocity=(0, 0, 0.0))
    command = rover_guidance(behind, (0.0, 0.0, 0.0), 0.0, RoverGuidanceParams())
    assert command.speed_mps == 0.0 and command.yaw_rad == pytest.approx(math.pi)
    body = TrajectorySetpoint(velocity=(0.2, 0.0, 0.0), frame="body", yaw_rate_rad_s=0.3)
    command = rover_guidance(body, (0.0, 0.0, 0.0), 1.0, RoverGuidanceParams())
    assert (command.speed_mps, command.yaw_rate_rad_s, command.yaw_rad) == (0.2, 0.3, None)
