"""COMMAND_LONG / COMMAND_INT on real frames: each command's ACK, refusals, retries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.commander import Commander, CommandResult
from autopilot.geodesy import GeoReference
from autopilot.mavlink import SERVICE_CAPABILITIES, Message, mavlink
from autopilot.mavlink.commands import (
    FORCE_MAGIC,
    NAVSTACK_CMD_EPISODE_RESET,
    CommandProtocol,
    EpisodeReset,
)
from autopilot.mavlink.missions import MissionProtocol, WireItem
from autopilot.mavlink.streams import StreamScheduler
from autopilot.mission import MissionCommand
from autopilot.modes import FlightMode, MainMode, VehicleKind
from tests.autopilot.mavlink import (
    FakeClock,
    Link,
    airborne,
    commander_on_ground,
    nav,
    of_type,
    texts,
)

GEO = GeoReference()
NAN = math.nan
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def autopilot_version() -> Message:
    return mavlink.MAVLink_autopilot_version_message(
        SERVICE_CAPABILITIES, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
    )


class Vehicle:
    """A commander with every MAVLink service wired to it, and a ground station."""

    def __init__(self, commander: Commander) -> None:
        self.commander = commander
        self.resets: list[EpisodeReset] = []
        self.reset_answer = CommandResult.ok()
        self.streams = StreamScheduler()
        self.streams.register("AUTOPILOT_VERSION", autopilot_version)
        self.streams.register(
            "ATTITUDE", lambda: mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)
        )
        self.missions = MissionProtocol(commander, GEO, FakeClock())
        self.commands = CommandProtocol(
            commander, self.streams, self.missions, GEO, reset=self._reset
        )
        self.link = Link()

    def _reset(self, request: EpisodeReset) -> CommandResult:
        self.resets.append(request)
        return self.reset_answer

    def long(
        self, command: int, *params: float, confirmation: int = 0, target: tuple[int, int] = (1, 1)
    ) -> list[Message]:
        """Send COMMAND_LONG; unset params are NaN, as MAVSDK sends them."""
        full = [*params, *[NAN] * (7 - len(params))]
        msg = self.link.gcs.command_long_encode(*target, command, confirmation, *full)
        return self.link.down(self.commands.handle(self.link.up(msg)))

    def int_(
        self, command: int, frame: int, p1_4: tuple[float, ...], x: int, y: int, z: float
    ) -> list[Message]:
        params = [*p1_4, *[NAN] * (4 - len(p1_4))]
        msg = self.link.gcs.command_int_encode(1, 1, frame, command, 0, 0, *params, x, y, z)
        return self.link.down(self.commands.handle(self.link.up(msg)))

    def upload(self, *positions: tuple[float, float]) -> None:
        for seq_msg in self.missions.handle(
            self.link.up(self.link.gcs.mission_count_encode(1, 1, len(positions), 0))
        ):
            assert seq_msg.get_type() == "MISSION_REQUEST_INT"
        for seq, (north, east) in enumerate(positions):
            lat, lon, _ = GEO.to_geodetic(np.array([north, east, 0.0]))
            item = WireItem(
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MissionCommand.NAV_WAYPOINT, 0, 1,
                0, 0, 0, NAN, round(lat * 1e7), round(lon * 1e7), 3.0,
            )  # fmt: skip
            self.missions.handle(self.link.up(item.message(1, 1, seq)))
        assert len(self.commander.mission) == len(positions)


def ack(replies: list[Message]) -> Message:
    [answer] = of_type(replies, "COMMAND_ACK")
    assert (answer.target_system, answer.target_component) == (255, 190)
    return answer


def result(replies: list[Message]) -> int:
    return int(ack(replies).result)


@pytest.fixture
def vehicle() -> Vehicle:
    return Vehicle(commander_on_ground())


@pytest.fixture
def flying() -> Vehicle:
    vehicle = Vehicle(commander_on_ground())
    airborne(vehicle.commander)
    return vehicle


def test_arm_with_mavsdk_nan_params_and_disarm(vehicle: Vehicle) -> None:
    replies = vehicle.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert ack(replies).command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert result(replies) == ACCEPTED and texts(replies) == []
    assert vehicle.commander.armed
    assert result(vehicle.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)) == ACCEPTED
    assert not vehicle.commander.armed


def test_arming_refused_by_the_prearm_checks_and_forced() -> None:
    vehicle = Vehicle(commander_on_ground(gps_fix=False))
    replies = vehicle.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert result(replies) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(replies) == ["COMPONENT_ARM_DISARM refused: no 3D GPS fix"]
    assert not vehicle.commander.armed
    forced = vehicle.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE_MAGIC)
    assert result(forced) == ACCEPTED and vehicle.commander.armed


def test_disarming_in_the_air_needs_force(flying: Vehicle) -> None:
    replies = flying.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    assert result(replies) == DENIED
    assert "in the air" in texts(replies)[0]
    assert result(flying.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_MAGIC)) == ACCEPTED
    assert not flying.commander.armed


def test_invalid_arm_value_is_denied_naming_the_parameter(vehicle: Vehicle) -> None:
    answer = ack(vehicle.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 2.0))
    assert (answer.result, answer.result_param2) == (DENIED, 1)


def test_takeoff_with_nan_altitude_uses_mis_takeoff_alt(vehicle: Vehicle) -> None:
    assert result(vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF)) == DENIED  # not armed
    vehicle.commander.arm()
    assert result(vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF)) == ACCEPTED
    assert vehicle.commander.mode is FlightMode.TAKEOFF


def takeoff_altitude(commander: Commander) -> float:
    """Where the takeoff begun on the wire ends [m, down]: climb until the commander holds
    (a takeoff's setpoint is a climb rate; the hold that follows it is at the altitude)."""
    for step in range(1, 400):
        setpoint = commander.update(nav(100 + 20 * step, (0.0, 0.0, -0.05 * step))).setpoint
        if commander.mode is FlightMode.HOLD:
            assert setpoint is not None and setpoint.position_ned is not None
            return setpoint.position_ned[2]
    raise AssertionError("the takeoff never ended")


def test_takeoff_altitude_is_amsl_as_px4_reads_it(vehicle: Vehicle) -> None:
    commander = vehicle.commander
    commander.arm()
    too_high = vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 600.0)
    assert result(too_high) == DENIED
    assert "takeoff altitude 112.0 m out of range" in texts(too_high)[0]
    replies = vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 498.0)
    assert result(replies) == ACCEPTED
    assert takeoff_altitude(commander) == pytest.approx(-10.0)


def test_a_takeoff_altitude_below_the_minimum_is_raised(vehicle: Vehicle) -> None:
    """MAVProxy's `takeoff 2` sends 2 m where PX4 reads AMSL: PX4 climbs to
    MIS_TAKEOFF_ALT instead of refusing."""
    vehicle.commander.arm()
    replies = vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 2.0)
    assert result(replies) == ACCEPTED
    minimum = vehicle.commander.navigator.takeoff_altitude_m
    assert takeoff_altitude(vehicle.commander) == pytest.approx(-minimum)


def test_takeoff_to_a_position_is_denied(vehicle: Vehicle) -> None:
    vehicle.commander.arm()
    answer = ack(vehicle.long(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, 47.4, 8.5, NAN))
    assert (answer.result, answer.result_param2) == (DENIED, 5)


def test_takeoff_as_command_int_relative_to_home(vehicle: Vehicle) -> None:
    vehicle.commander.arm()
    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert result(vehicle.int_(mavlink.MAV_CMD_NAV_TAKEOFF, frame, (), 0, 0, 4.0)) == ACCEPTED
    assert takeoff_altitude(vehicle.commander) == pytest.approx(-4.0)


def test_land_and_return_to_launch(flying: Vehicle) -> None:
    assert result(flying.long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN)) == ACCEPTED
    assert flying.commander.mode is FlightMode.LAND
    assert result(flying.long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == ACCEPTED
    assert flying.commander.mode is FlightMode.RTL
    somewhere = flying.long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 47.4, 8.5, NAN)
    assert result(somewhere) == DENIED


def test_a_rover_cannot_land() -> None:
    rover = Vehicle(commander_on_ground(VehicleKind.ROVER))
    replies = rover.long(mavlink.MAV_CMD_NAV_LAND)
    assert result(replies) == DENIED
    assert texts(replies) == ["NAV_LAND refused: LAND is not available on a rover"]


def test_do_set_mode_with_px4_main_and_sub_modes(flying: Vehicle) -> None:
    auto, loiter = MainMode.AUTO, FlightMode.HOLD.sub
    assert result(flying.long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, MainMode.POSCTL, 0)) == ACCEPTED
    assert flying.commander.mode is FlightMode.POSCTL
    assert result(flying.long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM | 128, auto, loiter)) == ACCEPTED
    assert flying.commander.mode is FlightMode.HOLD
    assert result(flying.long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, auto, loiter)) == ACCEPTED
    offboard = flying.long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, MainMode.OFFBOARD, 0)
    assert result(offboard) == DENIED
    assert texts(offboard) == ["DO_SET_MODE refused: no offboard setpoint stream"]


@pytest.mark.parametrize(
    ("params", "param"),
    [
        ((0, MainMode.POSCTL, 0), 1),
        ((CUSTOM, MainMode.MANUAL, 0), 2),
        ((CUSTOM, NAN, 0), 2),
        ((CUSTOM, MainMode.AUTO, 99), 2),
        ((CUSTOM, MainMode.AUTO, math.inf), 3),
    ],
)
def test_modes_navstack_does_not_fly_are_denied(
    flying: Vehicle, params: tuple[float, ...], param: int
) -> None:
    answer = ack(flying.long(mavlink.MAV_CMD_DO_SET_MODE, *params))
    assert (answer.result, answer.result_param2) == (DENIED, param)


def test_mission_start_and_set_mission_current(flying: Vehicle) -> None:
    no_mission = flying.long(mavlink.MAV_CMD_MISSION_START, 0, 0)
    assert result(no_mission) == DENIED
    flying.upload((5.0, 0.0), (10.0, 0.0), (15.0, 0.0))
    out_of_range = flying.long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 7)
    assert result(out_of_range) == mavlink.MAV_RESULT_FAILED
    moved = flying.long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 2)
    assert result(moved) == ACCEPTED
    [current] = of_type(moved, "MISSION_CURRENT")
    assert current.seq == 2 and flying.commander.mission_current == 2
    assert result(flying.long(mavlink.MAV_CMD_MISSION_START, 1)) == ACCEPTED
    assert flying.commander.mode is FlightMode.MISSION
    assert flying.commander.mission_current == 1
    assert result(flying.long(mavlink.MAV_CMD_MISSION_START, NAN, 1)) == DENIED


def test_reposition_as_command_int_and_long(flying: Vehicle) -> None:
    lat, lon, _ = GEO.to_geodetic(np.array([8.0, -3.0, 0.0]))
    x, y = round(lat * 1e7), round(lon * 1e7)
    change_mode = mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    flying.commander.set_mode(FlightMode.POSCTL)
    command = mavlink.MAV_CMD_DO_REPOSITION
    stay = flying.int_(command, mavlink.MAV_FRAME_GLOBAL_INT, (-1, 0, 0, NAN), x, y, NAN)
    assert result(stay) == DENIED  # leaving POSCTL needs the change-mode flag
    replies = flying.int_(
        command, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (-1, change_mode, 0, NAN), x, y, 6.0
    )
    assert result(replies) == ACCEPTED and flying.commander.mode is FlightMode.HOLD
    # The go-to flies a line at cruise speed; a minute on, its setpoint is the target.
    flying.commander.update(nav(1100, (0.0, 0.0, -2.0)))
    setpoint = flying.commander.update(nav(61_100, (0.0, 0.0, -2.0))).setpoint
    assert setpoint is not None and setpoint.position_ned is not None
    np.testing.assert_allclose(setpoint.position_ned, [8.0, -3.0, -6.0], atol=0.01)
    amsl = flying.long(command, NAN, NAN, NAN, 0.5, lat, lon, GEO.alt_m + 3.0)
    assert result(amsl) == ACCEPTED
    flying.commander.update(nav(61_200, (0.0, 0.0, -2.0)))
    setpoint = flying.commander.update(nav(121_200, (0.0, 0.0, -2.0))).setpoint
    assert setpoint is not None and setpoint.position_ned is not None
    assert setpoint.yaw_rad == pytest.approx(0.5)
    # COMMAND_LONG carries latitude and longitude as float32: about 0.5 m of resolution.
    np.testing.assert_allclose(setpoint.position_ned, [8.0, -3.0, -3.0], atol=0.5)


@pytest.mark.parametrize(
    ("frame", "p1_4", "xy", "param"),
    [
        (mavlink.MAV_FRAME_LOCAL_NED, (-1, 1, 0, NAN), (1, 1), 0),
        (mavlink.MAV_FRAME_GLOBAL_INT, (-1, 1, 0, NAN), (2**31 - 1, 2**31 - 1), 5),
        (mavlink.MAV_FRAME_GLOBAL_INT, (-1, 1, 0, NAN), (0x7FF80000, 0x7FF80000), 5),
        (mavlink.MAV_FRAME_GLOBAL_INT, (25.0, 1, 0, NAN), (474_000_000, 85_000_000), 1),
        (mavlink.MAV_FRAME_GLOBAL_INT, (0.0, 1, 0, NAN), (474_000_000, 85_000_000), 1),
        (mavlink.MAV_FRAME_GLOBAL_INT, (-1, 3, 0, NAN), (474_000_000, 85_000_000), 2),
    ],
)
def test_repositions_navstack_cannot_do_are_denied(
    flying: Vehicle, frame: int, p1_4: tuple[float, ...], xy: tuple[int, int], param: int
) -> None:
    answer = ack(flying.int_(mavlink.MAV_CMD_DO_REPOSITION, frame, p1_4, *xy, 5.0))
    assert (answer.result, answer.result_param2) == (DENIED, param)


def carrot_north(vehicle: Vehicle, time_ms: int) -> float:
    setpoint = vehicle.commander.update(nav(time_ms, (0.0, 0.0, -2.0))).setpoint
    assert setpoint is not None and setpoint.position_ned is not None
    return setpoint.position_ned[0]


def test_change_speed_applies_to_the_leg_being_flown(flying: Vehicle) -> None:
    commander, change = flying.commander, mavlink.MAV_CMD_DO_CHANGE_SPEED
    assert commander.reposition(np.array([20.0, 0.0, -2.0])).accepted
    carrot_north(flying, 2000)
    # MPC_XY_CRUISE (1 m/s) for a second, then 0.5 m/s for two, then the default again.
    assert carrot_north(flying, 3000) == pytest.approx(1.0)
    assert result(flying.long(change, 1, 0.5, -1, 0)) == ACCEPTED
    assert commander.cruise.override_mps == pytest.approx(0.5)
    assert carrot_north(flying, 5000) == pytest.approx(2.0)
    assert result(flying.long(change, 0, -1, NAN)) == ACCEPTED  # -1: no change
    assert commander.cruise.override_mps == pytest.approx(0.5)
    assert result(flying.long(change, 1, -2, -2)) == ACCEPTED  # -2: the default
    assert commander.cruise.override_mps is None
    assert carrot_north(flying, 6000) == pytest.approx(3.0)


def test_a_reposition_flies_at_its_own_speed_or_as_px4_picks_one(flying: Vehicle) -> None:
    commander, change = flying.commander, mavlink.MAV_CMD_DO_REPOSITION
    lat, lon, _ = GEO.to_geodetic(np.array([20.0, 0.0, 0.0]))
    there = (round(lat * 1e7), round(lon * 1e7))
    relative, change_mode = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 1
    assert result(flying.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5)) == ACCEPTED
    commander.set_mode(FlightMode.POSCTL)
    # From another mode without a speed: the default, MPC_XY_CRUISE (1 m/s).
    assert result(flying.int_(change, relative, (-1, change_mode, 0, NAN), *there, 2.0)) == 0
    carrot_north(flying, 2000)
    assert carrot_north(flying, 3000) == pytest.approx(1.0)
    # Already holding: the cruise speed DO_CHANGE_SPEED set.
    assert result(flying.int_(change, relative, (NAN, 0, 0, NAN), *there, 2.0)) == 0
    carrot_north(flying, 4000)
    assert carrot_north(flying, 6000) == pytest.approx(1.0, abs=0.01)
    # Its own speed, which the next DO_CHANGE_SPEED does not change.
    assert result(flying.int_(change, relative, (0.25, 0, 0, NAN), *there, 2.0)) == 0
    assert commander.travel_speed_mps == 0.25
    carrot_north(flying, 7000)
    assert result(flying.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0)) == ACCEPTED
    assert carrot_north(flying, 11_000) == pytest.approx(1.0, abs=0.01)


def test_land_and_return_reset_the_speed(flying: Vehicle) -> None:
    commander, change = flying.commander, mavlink.MAV_CMD_DO_CHANGE_SPEED
    assert result(flying.long(change, 1, 0.4)) == ACCEPTED
    commander.set_mode(FlightMode.POSCTL)
    assert commander.cruise.override_mps == pytest.approx(0.4)  # held across other modes
    assert result(flying.long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == ACCEPTED
    assert commander.cruise.override_mps is None
    assert result(flying.long(change, 1, 0.4)) == ACCEPTED
    assert result(flying.long(mavlink.MAV_CMD_NAV_LAND)) == ACCEPTED
    assert commander.cruise.override_mps is None


@pytest.mark.parametrize(
    ("params", "param"),
    [
        ((2, 1.0, -1, 0), 1),  # a climb speed
        ((1, 0.0, -1, 0), 2),
        ((1, -3.0, -1, 0), 2),
        ((1, NAN, -1, 0), 2),
        ((1, 25.0, -1, 0), 2),  # above MPC_XY_CRUISE's limit
        ((1, 1.0, 50, 0), 3),  # a throttle
        ((1, 1.0, -1, 1), 4),  # a relative change
    ],
)
def test_speed_changes_navstack_cannot_make_are_denied(
    flying: Vehicle, params: tuple[float, ...], param: int
) -> None:
    answer = ack(flying.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, *params))
    assert (answer.result, answer.result_param2) == (DENIED, param)
    assert flying.commander.cruise.override_mps is None


def test_request_message_and_autopilot_capabilities(vehicle: Vehicle) -> None:
    version_id = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert result(vehicle.long(mavlink.MAV_CMD_REQUEST_MESSAGE, version_id, 0)) == ACCEPTED
    [version] = of_type(vehicle.link.down(vehicle.streams.poll(0)), "AUTOPILOT_VERSION")
    assert version.get_type() == "AUTOPILOT_VERSION"
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert result(vehicle.long(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)) == ACCEPTED
    assert of_type(vehicle.streams.poll(1000), "AUTOPILOT_VERSION")
    unknown = vehicle.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999)
    assert result(unknown) == DENIED
    assert texts(unknown) == ["REQUEST_MESSAGE refused: message 9999 is not available"]
    indexed = ack(vehicle.long(mavlink.MAV_CMD_REQUEST_MESSAGE, version_id, 3))
    assert (indexed.result, indexed.result_param2) == (DENIED, 2)


def test_set_message_interval(vehicle: Vehicle) -> None:
    attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert result(vehicle.long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 50_000)) == ACCEPTED
    assert vehicle.streams.interval_us("ATTITUDE") == 50_000
    assert result(vehicle.long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, -1)) == ACCEPTED
    assert vehicle.streams.interval_us("ATTITUDE") is None
    gps = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
    assert result(vehicle.long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gps, 50_000)) == DENIED
    to_requester = vehicle.long(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 50_000, NAN, NAN, NAN, NAN, 1
    )
    assert ack(to_requester).result_param2 == 7


def test_unknown_commands_are_unsupported_and_other_targets_ignored(vehicle: Vehicle) -> None:
    replies = vehicle.long(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500)
    assert result(replies) == mavlink.MAV_RESULT_UNSUPPORTED and texts(replies) == []
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert vehicle.long(arm, 1.0, target=(2, 1)) == []
    assert vehicle.long(arm, 1.0, target=(1, 99)) == []
    assert not vehicle.commander.armed
    assert result(vehicle.long(arm, 1.0, target=(1, 0))) == ACCEPTED


def test_episode_reset_reaches_the_runner(vehicle: Vehicle) -> None:
    replies = vehicle.long(NAVSTACK_CMD_EPISODE_RESET, 1.0, NAN, -0.5, NAN, 42)
    assert result(replies) == ACCEPTED
    [request] = vehicle.resets
    assert request.start_ned[0] == 1.0 and math.isnan(request.start_ned[1])
    assert request.start_ned[2] == -0.5 and math.isnan(request.yaw) and request.seed == 42
    vehicle.long(NAVSTACK_CMD_EPISODE_RESET)
    assert vehicle.resets[-1].seed is None
    vehicle.reset_answer = CommandResult.refuse("armed")
    refused = vehicle.long(NAVSTACK_CMD_EPISODE_RESET)
    assert result(refused) == DENIED and texts(refused) == ["USER_1 refused: armed"]


@pytest.mark.parametrize(
    ("params", "param"), [((NAN, NAN, NAN, NAN, 1.5), 5), ((NAN, NAN, NAN, NAN, -1), 5),
                         ((math.inf,), 1), ((NAN, NAN, NAN, NAN, NAN, 1.0), 6)],
)  # fmt: skip
def test_invalid_episode_resets_are_denied(
    vehicle: Vehicle, params: tuple[float, ...], param: int
) -> None:
    answer = ack(vehicle.long(NAVSTACK_CMD_EPISODE_RESET, *params))
    assert (answer.result, answer.result_param2) == (DENIED, param)
    assert vehicle.resets == []


def test_episode_reset_is_command_long_only_and_needs_a_runner(vehicle: Vehicle) -> None:
    frame = mavlink.MAV_FRAME_GLOBAL_INT
    as_int = vehicle.int_(NAVSTACK_CMD_EPISODE_RESET, frame, (), 0, 0, NAN)
    assert result(as_int) == mavlink.MAV_RESULT_COMMAND_LONG_ONLY
    bare = Vehicle(commander_on_ground())
    bare.commands.reset = None
    assert result(bare.long(NAVSTACK_CMD_EPISODE_RESET)) == mavlink.MAV_RESULT_UNSUPPORTED


def test_a_retried_command_is_acknowledged_again_not_executed_again(vehicle: Vehicle) -> None:
    first = ack(vehicle.long(NAVSTACK_CMD_EPISODE_RESET, 1.0, 2.0))
    again = ack(vehicle.long(NAVSTACK_CMD_EPISODE_RESET, 1.0, 2.0, confirmation=1))
    assert len(vehicle.resets) == 1
    assert (again.command, again.result) == (first.command, first.result)
    vehicle.long(NAVSTACK_CMD_EPISODE_RESET, 1.0, 2.0)  # confirmation 0: a new command
    vehicle.long(NAVSTACK_CMD_EPISODE_RESET, 3.0, 2.0, confirmation=1)  # different params
    assert len(vehicle.resets) == 3


def test_a_retried_telemetry_request_is_served_again(vehicle: Vehicle) -> None:
    version_id = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    vehicle.long(mavlink.MAV_CMD_REQUEST_MESSAGE, version_id)
    vehicle.streams.poll(0)
    assert result(vehicle.long(mavlink.MAV_CMD_REQUEST_MESSAGE, version_id, confirmation=1)) == (
        ACCEPTED
    )
    assert of_type(vehicle.streams.poll(1000), "AUTOPILOT_VERSION")
