"""SET_POSITION_TARGET_LOCAL_NED on real frames: MAVSDK's masks, frames, refusals."""

from __future__ import annotations

import math

import pytest

from autopilot.commander import Commander
from autopilot.mavlink import Address, Message, mavlink
from autopilot.mavlink.offboard import (
    MAVSDK_POSITION_NED,
    MAVSDK_POSITION_VELOCITY_NED,
    MAVSDK_VELOCITY_BODY,
    MAVSDK_VELOCITY_NED,
    MAX_SPEED_MPS,
    MAX_YAW_RATE_RAD_S,
    OFFBOARD_CAPABILITIES,
    OffboardReceiver,
    SetpointError,
    decode_setpoint,
)
from autopilot.modes import FlightMode, VehicleKind
from autopilot.setpoints import TrajectorySetpoint
from tests.autopilot.mavlink import Link, airborne, commander_on_ground, f32, nav

NAN = math.nan
LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
BODY_NED = mavlink.MAV_FRAME_BODY_NED
LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED
MAVSDK_ACCELERATION_NED = 0x0C3F
"""MAVSDK ``set_acceleration_ned``: position, velocity, yaw and yaw rate ignored."""
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED


def target(
    mask: int,
    frame: int = LOCAL_NED,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    yaw_rate: float = 0.0,
    system: int = 1,
    component: int = 1,
) -> Message:
    """A SET_POSITION_TARGET_LOCAL_NED as the vehicle decodes it from a MAVSDK frame."""
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        1234, system, component, frame, mask, *position, *velocity, *acceleration, yaw, yaw_rate
    )
    return Link().up(msg)


def decoded(msg: Message, kind: VehicleKind = VehicleKind.COPTER) -> TrajectorySetpoint:
    return decode_setpoint(msg, kind)


def refusal(msg: Message, kind: VehicleKind = VehicleKind.COPTER) -> str:
    with pytest.raises(SetpointError) as caught:
        decode_setpoint(msg, kind)
    return str(caught.value)


# ---------------------------------------------------------------------------- MAVSDK's masks


def test_mavsdk_masks_are_the_documented_values() -> None:
    assert MAVSDK_VELOCITY_NED == 0x09C7
    assert MAVSDK_VELOCITY_BODY == 0x05C7
    assert MAVSDK_POSITION_NED == 0x09F8
    assert MAVSDK_POSITION_VELOCITY_NED == 0x09C0
    assert OFFBOARD_CAPABILITIES == mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED


def test_set_velocity_ned_is_an_ned_velocity_with_a_heading() -> None:
    sp = decoded(target(MAVSDK_VELOCITY_NED, velocity=(1.0, -2.0, -0.5), yaw=0.7))
    assert sp.position_ned is None
    assert sp.velocity == (1.0, -2.0, -0.5)
    assert sp.frame == "ned"
    assert sp.yaw_rad == f32(0.7)
    assert sp.yaw_rate_rad_s == 0.0


def test_set_velocity_body_is_a_body_velocity_with_a_yaw_rate() -> None:
    msg = target(MAVSDK_VELOCITY_BODY, BODY_NED, velocity=(2.0, 0.5, 0.25), yaw_rate=0.3)
    sp = decoded(msg)
    assert sp.position_ned is None
    assert sp.velocity == (2.0, 0.5, 0.25)
    assert sp.frame == "body"
    assert sp.yaw_rad is None
    assert sp.yaw_rate_rad_s == f32(0.3)


def test_set_position_ned_is_a_position_with_a_heading() -> None:
    sp = decoded(target(MAVSDK_POSITION_NED, position=(3.0, -4.0, -2.5), yaw=-1.5))
    assert sp.position_ned == (3.0, -4.0, -2.5)
    assert sp.velocity is None
    assert sp.frame == "ned"
    assert sp.yaw_rad == -1.5


def test_position_with_velocity_feed_forward() -> None:
    msg = target(
        MAVSDK_POSITION_VELOCITY_NED, position=(1.0, 2.0, -3.0), velocity=(0.5, 0.25, 0.0), yaw=1.0
    )
    sp = decoded(msg)
    assert sp.position_ned == (1.0, 2.0, -3.0)
    assert sp.velocity == (0.5, 0.25, 0.0)
    assert sp.yaw_rad == 1.0


def test_yaw_with_yaw_rate_feed_forward_and_neither() -> None:
    both = decoded(target(MAVSDK_VELOCITY_NED & ~0x0800, yaw=0.5, yaw_rate=0.25))
    assert (both.yaw_rad, both.yaw_rate_rad_s) == (0.5, 0.25)
    neither = decoded(target(MAVSDK_VELOCITY_NED | 0x0400, yaw=0.5, yaw_rate=0.25))
    assert (neither.yaw_rad, neither.yaw_rate_rad_s) == (None, 0.0)


def test_ignored_fields_may_hold_nan() -> None:
    msg = target(MAVSDK_VELOCITY_NED, position=(NAN, NAN, NAN), yaw_rate=NAN)
    assert decoded(msg).velocity == (0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------- frames


def test_body_ned_height_is_an_ned_height() -> None:
    mask = MAVSDK_VELOCITY_BODY & ~0x0004 | 0x0020  # z given, vz ignored
    sp = decoded(target(mask, BODY_NED, position=(0.0, 0.0, -2.0), velocity=(1.0, 0.0, 0.0)))
    assert sp.frame == "body"
    assert sp.position_ned is not None
    assert sp.position_ned[2] == -2.0
    assert sp.velocity is not None and sp.velocity[:2] == (1.0, 0.0)


def test_body_frame_horizontal_position_is_refused() -> None:
    msg = target(MAVSDK_POSITION_NED, BODY_NED, position=(1.0, 1.0, -2.0))
    assert "horizontal position" in refusal(msg)


def test_offset_frames_take_velocities() -> None:
    local = decoded(target(MAVSDK_VELOCITY_NED, LOCAL_OFFSET_NED, velocity=(1.0, 0.0, 0.0)))
    assert (local.frame, local.velocity) == ("ned", (1.0, 0.0, 0.0))
    body = decoded(target(MAVSDK_VELOCITY_BODY, BODY_OFFSET_NED, velocity=(1.0, 0.0, 0.0)))
    assert (body.frame, body.velocity) == ("body", (1.0, 0.0, 0.0))


@pytest.mark.parametrize("frame", [LOCAL_OFFSET_NED, BODY_OFFSET_NED])
def test_offset_frame_positions_are_refused(frame: int) -> None:
    msg = target(MAVSDK_POSITION_VELOCITY_NED, frame, velocity=(0.0, 0.0, 0.0))
    assert "relative to the vehicle" in refusal(msg)


@pytest.mark.parametrize(
    "frame", [mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_FRD]
)
def test_other_frames_are_refused(frame: int) -> None:
    assert "coordinate_frame" in refusal(target(MAVSDK_VELOCITY_NED, frame))


# ---------------------------------------------------------------------------- refusals


def test_acceleration_setpoints_are_refused() -> None:
    assert "acceleration" in refusal(target(MAVSDK_ACCELERATION_NED, acceleration=(1.0, 0, 0)))
    assert "acceleration" in refusal(target(0x0800))  # MAVSDK position+velocity+acceleration
    force = MAVSDK_ACCELERATION_NED | 0x0200
    assert "force" in refusal(target(force))


def test_force_flag_with_acceleration_ignored_is_ignored() -> None:
    assert decoded(target(MAVSDK_VELOCITY_NED | 0x0200)).velocity == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("field", "changes"),
    [
        ("vx", {"velocity": (NAN, 0.0, 0.0)}),
        ("yaw", {"yaw": NAN}),
    ],
)
def test_nan_in_a_field_not_ignored_is_refused(field: str, changes: dict[str, object]) -> None:
    msg = target(MAVSDK_VELOCITY_NED, **changes)  # type: ignore[arg-type]
    assert refusal(msg) == f"{field} is NaN but not ignored by type_mask"


@pytest.mark.parametrize(
    "changes",
    [
        {"velocity": (math.inf, 0.0, 0.0)},
        {"position": (0.0, -math.inf, 0.0)},  # ignored, still refused
        {"acceleration": (0.0, 0.0, math.inf)},
        {"yaw_rate": math.inf},
    ],
)
def test_infinity_anywhere_is_refused(changes: dict[str, object]) -> None:
    assert refusal(target(MAVSDK_VELOCITY_NED, **changes)) == "infinite value"  # type: ignore[arg-type]


def test_speeds_above_the_cap_are_refused() -> None:
    at_cap = (MAX_SPEED_MPS * 0.6, MAX_SPEED_MPS * 0.8, 0.0)
    assert decoded(target(MAVSDK_VELOCITY_NED, velocity=at_cap)).velocity is not None
    fast = (MAX_SPEED_MPS * 0.6, MAX_SPEED_MPS * 0.8, 0.5)
    assert "speed" in refusal(target(MAVSDK_VELOCITY_NED, velocity=fast))
    spin = MAX_YAW_RATE_RAD_S * 1.01
    assert "yaw rate" in refusal(target(MAVSDK_VELOCITY_BODY, BODY_NED, yaw_rate=spin))


def test_undefined_mask_bits_are_refused() -> None:
    assert "undefined bits" in refusal(target(MAVSDK_VELOCITY_NED | 0x1000))


def test_an_uncontrolled_axis_is_refused_for_a_copter() -> None:
    no_z = MAVSDK_VELOCITY_NED | 0x0020
    assert "axis D" in refusal(target(no_z))
    half = MAVSDK_POSITION_NED & ~0x0008  # vx given, vy not: north without east
    assert "north and east" in refusal(target(half | 0x0001))


# ---------------------------------------------------------------------------- the rover


def test_rover_forward_speed_and_yaw_rate() -> None:
    msg = target(MAVSDK_VELOCITY_BODY, BODY_NED, velocity=(0.2, 0.0, 0.0), yaw_rate=0.5)
    sp = decoded(msg, VehicleKind.ROVER)
    assert sp.frame == "body"
    assert sp.velocity is not None and sp.velocity[0] == f32(0.2)
    assert sp.yaw_rate_rad_s == 0.5


def test_rover_cannot_drive_sideways() -> None:
    msg = target(MAVSDK_VELOCITY_BODY, BODY_NED, velocity=(0.2, 0.1, 0.0))
    assert "sideways" in refusal(msg, VehicleKind.ROVER)


def test_rover_ned_velocity_is_passed_on_for_guidance() -> None:
    sp = decoded(target(MAVSDK_VELOCITY_NED, velocity=(0.0, 0.2, 0.0), yaw=1.0), VehicleKind.ROVER)
    assert (sp.frame, sp.velocity, sp.yaw_rad) == ("ned", (0.0, f32(0.2), 0.0), 1.0)


def test_rover_vertical_axis_needs_no_setpoint() -> None:
    mask = MAVSDK_VELOCITY_BODY | 0x0020  # vx, vy and the yaw rate only
    sp = decoded(target(mask, BODY_NED, velocity=(0.2, 0.0, 0.0)), VehicleKind.ROVER)
    assert sp.velocity == (f32(0.2), 0.0, 0.0)
    assert "axis D" in refusal(target(mask, BODY_NED))  # a copter must control it


# ---------------------------------------------------------------------------- the receiver


@pytest.fixture
def commander() -> Commander:
    return commander_on_ground()


def test_accepted_setpoints_reach_the_commander(commander: Commander) -> None:
    receiver = OffboardReceiver(commander)
    airborne(commander)
    msg = target(MAVSDK_VELOCITY_NED, velocity=(1.0, 0.0, 0.0), yaw=0.0)
    verdict = receiver.handle(msg, 1_000_000)
    assert verdict is not None and verdict.result == ACCEPTED
    assert commander.set_mode(FlightMode.OFFBOARD).accepted
    intent = commander.update(nav(1020, (0.0, 0.0, -2.0)))
    assert intent.setpoint == decode_setpoint(msg, VehicleKind.COPTER)


def test_refusals_are_denied_with_a_reason_and_change_nothing(commander: Commander) -> None:
    receiver = OffboardReceiver(commander)
    verdict = receiver.handle(target(MAVSDK_ACCELERATION_NED), 0)
    assert verdict is not None
    assert verdict.result == DENIED
    assert verdict.reason == "acceleration setpoints are not supported"
    assert not commander.set_mode(FlightMode.OFFBOARD).accepted  # no stream


@pytest.mark.parametrize(("system", "component"), [(2, 1), (1, 2), (0, 190)])
def test_setpoints_for_others_are_ignored(
    commander: Commander, system: int, component: int
) -> None:
    msg = target(MAVSDK_VELOCITY_NED, system=system, component=component)
    assert OffboardReceiver(commander).handle(msg, 0) is None
    assert not commander.set_mode(FlightMode.OFFBOARD).accepted


def test_broadcast_setpoints_are_taken(commander: Commander) -> None:
    receiver = OffboardReceiver(commander, Address(system=1))
    verdict = receiver.handle(target(MAVSDK_VELOCITY_NED, system=0, component=0), 0)
    assert verdict is not None and verdict.accepted


def test_other_messages_are_not_for_the_receiver(commander: Commander) -> None:
    heartbeat = Link().up(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert OffboardReceiver(commander).handle(heartbeat, 0) is None
