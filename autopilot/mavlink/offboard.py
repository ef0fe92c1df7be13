"""SET_POSITION_TARGET_LOCAL_NED, vehicle side: the offboard setpoint stream.

Each message addressed to this vehicle (target_system 0 or ours, target_component 0 or
ours; any other is ignored and not answered) is decoded into a :class:`TrajectorySetpoint`
and handed to :meth:`Commander.offboard_setpoint`, or refused with a reason. MAVLink has
no acknowledgement for this stream, so :meth:`OffboardReceiver.handle` returns a
:class:`Verdict` for the runner to count and log, and sends nothing.

Decoding follows PX4's ``MavlinkReceiver::handle_message_set_position_target_local_ned``:

- ``type_mask`` (POSITION_TARGET_TYPEMASK): a set bit ignores that field — x/y/z 1/2/4,
  vx/vy/vz 8/16/32, afx/afy/afz 64/128/256, FORCE_SET 512, yaw 1024, yaw_rate 2048. An axis
  with both position [m] and velocity [m/s] is position-controlled with the velocity as a
  feed-forward; yaw [rad] and yaw_rate [rad/s] together are a heading with a rate
  feed-forward; neither holds the heading (yaw rate 0).
- ``coordinate_frame``: MAV_FRAME_LOCAL_NED (1) is the local NED frame. MAV_FRAME_BODY_NED
  (8) carries velocities forward/right/down in the heading frame — PX4 rotates them by the
  current yaw only (not roll or pitch) and passes vz through; navstack's controllers do that
  rotation themselves, so they become a ``frame="body"`` setpoint, re-rotated at every
  control step. Its positions are NED positions, as MAVLink defines BODY_NED (PX4 drops
  them); a body-frame setpoint can hold a height but not a horizontal position, so x/y there
  are refused. Yaw is a NED heading in every frame, as in PX4.
  MAV_FRAME_LOCAL_OFFSET_NED (7) and MAV_FRAME_BODY_OFFSET_NED (9), whose origin travels
  with the vehicle, take velocities as LOCAL_NED and BODY_NED do (the origin does not move a
  velocity; BODY_OFFSET_NED, MAVLink's BODY_FRD, in the heading frame as above). A position
  in them would be relative to wherever the vehicle is when each message of the stream
  arrives, a target that runs away; PX4 refuses both frames outright, navstack refuses such
  positions. Any other frame is refused.
- Acceleration or force setpoints (any of afx/afy/afz not ignored) are refused: navstack's
  controllers track position and velocity only. With all three ignored, FORCE_SET is
  ignored too, as PX4 ignores it.
- Refused as well: a ``type_mask`` bit POSITION_TARGET_TYPEMASK does not define; an infinite
  value in any field, masked or not; NaN in a field that is not ignored; a velocity faster
  than :data:`MAX_SPEED_MPS` or a yaw rate above :data:`MAX_YAW_RATE_RAD_S`; and what
  :class:`TrajectorySetpoint` refuses (an axis with neither position nor velocity, north
  without east).

MAVSDK's offboard plugin sends: set_velocity_ned 0x09C7 (LOCAL_NED velocity + yaw),
set_velocity_body 0x05C7 (BODY_NED velocity + yaw rate), set_position_ned 0x09F8 (position
+ yaw), set_position_velocity_ned 0x09C0 (position, velocity feed-forward, yaw) — all
accepted — and set_acceleration_ned 0x0C3F, refused.

A rover drives along its heading: a body-frame velocity is a forward speed (vx) with a yaw
rate or heading, and an NED velocity or a position becomes a heading to follow (see
:func:`autopilot.control.rover.rover_guidance`). A sideways body velocity (vy ≠ 0) is
refused, since a differential drive cannot follow it; the vertical axis, which a rover does
not control, is a velocity of 0 when the message gives it neither position nor velocity.
"""

from __future__ import annotations

import math
from typing import Final

from autopilot.commander import Commander
from autopilot.mavlink import Address, Message, Verdict, mavlink
from autopilot.modes import VehicleKind
from autopilot.setpoints import TrajectorySetpoint, Vec3

OFFBOARD_CAPABILITIES: Final = mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
"""The AUTOPILOT_VERSION ``capabilities`` bit this module earns (not _GLOBAL_INT)."""

MAX_SPEED_MPS: Final = 20.0
"""Fastest velocity setpoint accepted [m/s], the norm of the given components: the largest
value MPC_XY_VEL_MAX may take. The controllers saturate at their own (lower) limits; a
setpoint above this is a sender's error, not a request."""
MAX_YAW_RATE_RAD_S: Final = math.radians(1800.0)
"""Fastest yaw rate setpoint accepted [rad/s]: the largest value MC_YAWRATE_MAX may take."""

X_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
Y_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
Z_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
VX_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
VY_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
VZ_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
AX_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
AY_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
AZ_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
FORCE_SET: Final = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
YAW_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
YAW_RATE_IGNORE: Final = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

POSITION_IGNORE: Final = X_IGNORE | Y_IGNORE | Z_IGNORE
VELOCITY_IGNORE: Final = VX_IGNORE | VY_IGNORE | VZ_IGNORE
ACCELERATION_IGNORE: Final = AX_IGNORE | AY_IGNORE | AZ_IGNORE
YAW_ALL_IGNORE: Final = YAW_IGNORE | YAW_RATE_IGNORE
_DEFINED_BITS = POSITION_IGNORE | VELOCITY_IGNORE | ACCELERATION_IGNORE | FORCE_SET | YAW_ALL_IGNORE

MAVSDK_VELOCITY_NED: Final = POSITION_IGNORE | ACCELERATION_IGNORE | YAW_RATE_IGNORE
"""0x09C7: MAVSDK ``set_velocity_ned`` (MAV_FRAME_LOCAL_NED)."""
MAVSDK_VELOCITY_BODY: Final = POSITION_IGNORE | ACCELERATION_IGNORE | YAW_IGNORE
"""0x05C7: MAVSDK ``set_velocity_body`` (MAV_FRAME_BODY_NED)."""
MAVSDK_POSITION_NED: Final = VELOCITY_IGNORE | ACCELERATION_IGNORE | YAW_RATE_IGNORE
"""0x09F8: MAVSDK ``set_position_ned`` (MAV_FRAME_LOCAL_NED)."""
MAVSDK_POSITION_VELOCITY_NED: Final = ACCELERATION_IGNORE | YAW_RATE_IGNORE
"""0x09C0: MAVSDK ``set_position_velocity_ned`` (MAV_FRAME_LOCAL_NED)."""

_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
_OFFSET_FRAMES = (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, *_BODY_FRAMES, mavlink.MAV_FRAME_LOCAL_OFFSET_NED)


class SetpointError(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED navstack does not fly, and why."""


_FIELDS = (
    ("x", X_IGNORE),
    ("y", Y_IGNORE),
    ("z", Z_IGNORE),
    ("vx", VX_IGNORE),
    ("vy", VY_IGNORE),
    ("vz", VZ_IGNORE),
    ("yaw", YAW_IGNORE),
    ("yaw_rate", YAW_RATE_IGNORE),
)
"""The position, velocity and yaw fields, each with its ignore bit."""


def _given(msg: Message, mask: int) -> dict[str, float]:
    """The fields of :data:`_FIELDS`, NaN where ignored; a NaN not ignored is refused."""
    values: dict[str, float] = {}
    for name, bit in _FIELDS:
        value = float(getattr(msg, name))
        if mask & bit:
            value = math.nan
        elif math.isnan(value):
            raise SetpointError(f"{name} is NaN but not ignored by type_mask")
        values[name] = value
    return values


def _vector(values: Vec3) -> Vec3 | None:
    return None if all(math.isnan(v) for v in values) else values


def decode_setpoint(msg: Message, kind: VehicleKind) -> TrajectorySetpoint:
    """The setpoint of one SET_POSITION_TARGET_LOCAL_NED; raises :class:`SetpointError`.

    See the module docstring for the frames, the mask and what is refused.
    """
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if mask & ~_DEFINED_BITS:
        raise SetpointError(f"type_mask 0x{mask:04X} sets undefined bits")
    if frame not in _FRAMES:
        raise SetpointError(f"coordinate_frame {frame} is not supported")
    fields = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz)
    if any(math.isinf(v) for v in (*fields, msg.yaw, msg.yaw_rate)):
        raise SetpointError("infinite value")
    if mask & ACCELERATION_IGNORE != ACCELERATION_IGNORE:
        what = "force" if mask & FORCE_SET else "acceleration"
        raise SetpointError(f"{what} setpoints are not supported")
    given = _given(msg, mask)
    position: Vec3 = (given["x"], given["y"], given["z"])
    velocity: Vec3 = (given["vx"], given["vy"], given["vz"])
    yaw, yaw_rate = given["yaw"], given["yaw_rate"]
    body = frame in _BODY_FRAMES
    if frame in _OFFSET_FRAMES and not all(math.isnan(p) for p in position):
        raise SetpointError(
            f"positions relative to the vehicle (frame {frame}) are not supported; "
            "send them in MAV_FRAME_LOCAL_NED"
        )
    if body and not (math.isnan(position[0]) and math.isnan(position[1])):
        raise SetpointError("a body-frame setpoint cannot hold a horizontal position")
    speed = math.hypot(*(v for v in velocity if not math.isnan(v)))
    if speed > MAX_SPEED_MPS:
        raise SetpointError(f"speed {speed:.1f} m/s is above {MAX_SPEED_MPS} m/s")
    if abs(yaw_rate) > MAX_YAW_RATE_RAD_S:
        limit = MAX_YAW_RATE_RAD_S
        raise SetpointError(f"yaw rate {yaw_rate:.1f} rad/s is above {limit:.1f} rad/s")
    if kind is VehicleKind.ROVER:
        if body and not math.isnan(velocity[1]) and velocity[1] != 0.0:
            raise SetpointError("a rover cannot drive sideways (body vy must be 0)")
        if math.isnan(position[2]) and math.isnan(velocity[2]):
            velocity = (velocity[0], velocity[1], 0.0)
    try:
        return TrajectorySetpoint(
            position_ned=_vector(position),
            velocity=_vector(velocity),
            frame="body" if body else "ned",
            yaw_rad=None if math.isnan(yaw) else yaw,
            yaw_rate_rad_s=0.0 if math.isnan(yaw_rate) else yaw_rate,
        )
    except ValueError as exc:
        raise SetpointError(str(exc)) from None


class OffboardReceiver:
    """Feeds the commander the offboard setpoints of one vehicle.

    The runner passes every received message to :meth:`handle` with the vehicle time.

    Args:
        commander: takes the setpoints; its ``kind`` selects the rover's reading.
        address: this vehicle's MAVLink address.
    """

    def __init__(self, commander: Commander, address: Address | None = None) -> None:
        self.commander = commander
        self.address = address or Address()

    def handle(self, msg: Message, time_us: int) -> Verdict | None:
        """Take one SET_POSITION_TARGET_LOCAL_NED.

        Returns ``None`` for any other message and for one addressed to another system or
        component; otherwise MAV_RESULT_ACCEPTED, or MAV_RESULT_DENIED with the reason.
        """
        if msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return None
        if not self.address.accepts(msg.target_system, msg.target_component):
            return None
        try:
            setpoint = decode_setpoint(msg, self.commander.kind)
        except SetpointError as exc:
            return Verdict(mavlink.MAV_RESULT_DENIED, str(exc))
        result = self.commander.offboard_setpoint(setpoint, time_us)
        if not result.accepted:
            return Verdict(mavlink.MAV_RESULT_DENIED, result.reason)
        return Verdict(mavlink.MAV_RESULT_ACCEPTED)
