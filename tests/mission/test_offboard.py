"""The offboard controller's pieces: observation parity with the env, goal parsing, and
the BODY_NED setpoint it sends decoding to the env's setpoint on the vehicle side."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autopilot.mavlink.offboard import decode_setpoint
from autopilot.mavlink.telemetry import Telemetry
from autopilot.modes import VehicleKind
from mission.bundled import bundled_policy
from mission.link import BODY_VELOCITY_MASK, mavlink
from mission.obstacles import ObstacleMap
from mission.offboard import FlySettings, parse_goal, telemetry_observation
from policy.actions import action_to_setpoint
from policy.envs import AerialNavEnv, TerrestrialNavEnv
from policy.tasks import AERIAL, TERRESTRIAL, Protocol


def _over_the_wire(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Pack and parse a message as a peer would receive it (float32 fields, cm ranges)."""
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return codec.parse_char(msg.pack(codec))


@pytest.mark.parametrize("protocol", ["navstack", "authors"])
@pytest.mark.parametrize("cls", [AerialNavEnv, TerrestrialNavEnv])
def test_telemetry_observation_equals_the_envs(
    cls: type[AerialNavEnv] | type[TerrestrialNavEnv], protocol: Protocol
) -> None:
    """The full-fidelity env and the offboard controller see the same vehicle: the
    observation rebuilt from LOCAL_POSITION_NED, ATTITUDE and OBSTACLE_DISTANCE equals
    the env's to within the wire's resolution (LIDAR in whole cm, float32 fields), in both
    protocols (the authors' terrestrial beams run counter-clockwise and reach the wire
    backwards)."""
    env = cls(fidelity="full", protocol=protocol)
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(15):
        obs, *_ = env.step(rng.uniform(*env.task.action_bounds()).astype(np.float32))
    assert env.full is not None
    vehicle, spec = env.full.vehicle, env.task
    telemetry = Telemetry(vehicle, None)
    position = _over_the_wire(telemetry.local_position_ned())
    attitude = _over_the_wire(telemetry.attitude())
    obstacles = ObstacleMap(spec.lidar)
    obstacles.take(_over_the_wire(telemetry.obstacle_distance()), now_ms=0)
    view = obstacles.view(float(attitude.yaw), now_ms=0)
    assert view.known.all()
    rebuilt, raw = telemetry_observation(
        spec, position, attitude, view.ranges_m, env.full.goal, env.full.previous_action
    )
    tolerance = np.full(spec.observation_size, 1e-5)
    # Ranges in whole cm (the authors' are raw metres, navstack's normalised).
    scale = 1.0 if spec.protocol == "authors" else spec.lidar.max_range_m
    tolerance[: spec.lidar.beams] = 0.0051 / scale
    if spec is TERRESTRIAL:
        # The env reads the yaw rate from the newest IMU sample, ATTITUDE its rate too,
        # both bias-corrected: equal but for float32.
        tolerance[-2:] = 1e-4
    np.testing.assert_array_less(np.abs(rebuilt[0] - obs), tolerance + 1e-7)
    assert raw["ranges_m"].shape == (1, spec.lidar.beams)


def test_goal_parsing() -> None:
    np.testing.assert_array_equal(parse_goal("1,-2,1.5", aerial=True), [1.0, -2.0, -1.5])
    np.testing.assert_array_equal(parse_goal("1,-2", aerial=False), [1.0, -2.0, 0.0])
    for bad in ("1,2", "a,b,c", "1,2,3,4", "1,nan,2"):
        with pytest.raises(ValueError, match="goal"):
            parse_goal(bad, aerial=True)


@pytest.mark.parametrize(
    ("spec", "kind", "action"),
    [
        (AERIAL, VehicleKind.COPTER, [0.2, -0.1, 0.05]),
        (TERRESTRIAL, VehicleKind.ROVER, [0.2, -0.2]),
    ],
)
def test_sent_setpoint_is_the_envs(spec: object, kind: VehicleKind, action: list[float]) -> None:
    """What the controller sends decodes, vehicle side, to the env's own setpoint."""
    setpoint = action_to_setpoint(spec, np.array(action))  # type: ignore[arg-type]
    assert setpoint.velocity is not None
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_BODY_NED, BODY_VELOCITY_MASK,
        0, 0, 0, *setpoint.velocity, 0, 0, 0, 0, setpoint.yaw_rate_rad_s,
    )  # fmt: skip
    decoded = decode_setpoint(_over_the_wire(msg), kind)
    assert decoded.frame == "body"
    np.testing.assert_allclose(decoded.velocity, setpoint.velocity, atol=1e-7)  # type: ignore[arg-type]
    assert decoded.yaw_rate_rad_s == pytest.approx(setpoint.yaw_rate_rad_s, abs=1e-7)


def test_fly_settings_take_goals_or_a_mission() -> None:
    url, policy = "udpin:127.0.0.1:14540", bundled_policy("aerial")
    for neither_or_both in ({}, {"goals": ("1,2",), "mission": Path("m.plan")}):
        with pytest.raises(ValueError, match="give --goal or --mission"):
            FlySettings(url, policy, **neither_or_both)  # type: ignore[arg-type]
    # The numbers are checked now; whether a copter's goal has its altitude, in flight.
    assert FlySettings(url, policy, goals=("1,2",)).goals == ("1,2",)
    with pytest.raises(ValueError, match="expected numbers"):
        FlySettings(url, policy, goals=("1,north",))
