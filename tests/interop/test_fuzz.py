"""Fuzz: 100,000 malformed, mutated and valid-but-absurd frames at a hovering copter.

The frames go to both UDP links, several per datagram, paced by the vehicle's receive
queue (read from /proc/net/udp) so that none is dropped unread. Kinds:

- garbage: random bytes; bit flips (distinct bits) of valid frames; truncated frames;
  valid frames with a wrong CRC; oversized frames (255-byte payloads) with a wrong CRC,
  an unknown message id, or in MAVLink 1;
- valid but absurd: SET_POSITION_TARGET_LOCAL_NED with NaN where not ignored, inf,
  speeds and yaw rates beyond the limits, undefined mask bits, unsupported frames,
  accelerations, body-frame or offset positions; COMMAND_LONG / COMMAND_INT with values
  each command must refuse (also MAVLink 1 and oversized copies); unknown commands;
  PARAM_SET with NaN/inf, the wrong type, out-of-range values or unknown names;
  MISSION_* the vehicle must refuse;
- wrong targets: dangerous commands that would be accepted (force-disarm, land, RTL,
  POSCTL, takeoff, episode reset, reposition), setpoints and PARAM_SETs, addressed to
  another system or component.

The stream is decoded locally first exactly as the vehicle will (each datagram on its own,
:mod:`autopilot.mavlink.framing`) to prove that no garbage frame decodes into a message by
chance; any datagram where one does is left out. On the vehicle's side: the process
keeps running, streaming HEARTBEAT and hovering where it was, in HOLD and armed
throughout; no absurd command is ACCEPTED and no wrong-target command answered; no
absurd setpoint was taken (a DO_SET_MODE OFFBOARD probe every ~0.6 s of sim time stays
DENIED: "no offboard setpoint stream"); the parameters and the (empty) mission are
unchanged; and afterwards it still obeys: it lands and disarms.
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from autopilot.mavlink.framing import decode_datagram
from tests.interop.harness import (
    ParamInfo,
    copter_registry,
    fetch_params,
    mavlink,
    peer,
    running_sitl,
)

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(180)]

from pymavlink.dialects.v20 import common as dialect  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

TOTAL = 100_000
SIM_SPAN_S = 8.0
"""The frames are spread over at least this much sim time (2 s of wall time at 4x)."""
SEED = 20240611
ABSURD_SRC = 200  # absurd commands come from here: every ACK to it must be a refusal
WRONG_TARGET_SRC = 201  # wrong-target commands from here: nothing may answer it
GARBAGE_SRC = 202
INF, NAN = math.inf, math.nan

HANDLED_COMMANDS = {400, 22, 21, 20, 176, 300, 224, 192, 512, 511, 520, 31010}
NOT_FLOWN_MAIN_MODES = (0, 1, 2, 5, 7, 8, 9, 99, 255)  # MANUAL, ALTCTL, ACRO, STABILIZED …
NOT_FLOWN_AUTO_SUBS = (0, 1, 7, 8, 9, 10, 99)


class Frames:
    """Encoders of frames from one source address."""

    def __init__(self, src: int, comp: int = 190) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=src, srcComponent=comp)

    def pack(self, msg: object, v1: bool = False) -> bytes:
        frame = bytes(msg.pack(self.mav, force_mavlink1=v1))  # type: ignore[attr-defined]
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame


def crc(frame_without_crc: bytes, crc_extra: int) -> int:
    check = x25crc(frame_without_crc[1:])
    check.accumulate(bytes([crc_extra]))
    return int(check.crc)


def oversized(frame: bytes, rng: random.Random, valid_crc: bool) -> bytes:
    """A v2 frame's payload zero-padded to its full length, then random bytes up to 255
    (extension bytes a receiver must ignore); CRC right or wrong."""
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    cls = dialect.mavlink_map[msg_id]
    payload = frame[10 : 10 + frame[1]]
    payload += bytes(cls.unpacker.size - len(payload))
    payload += rng.randbytes(255 - len(payload))
    head = bytes([0xFD, 255, 0, 0, frame[4], frame[5], frame[6], *frame[7:10]])
    body = head + payload
    value = crc(body, cls.crc_extra)
    if not valid_crc:
        value ^= rng.randrange(1, 0x10000)
    return body + struct.pack("<H", value)


class Plan:
    """The frames to send, by kind, and which of them are meant to decode."""

    def __init__(self, sysid: int, rng: random.Random, params: dict[str, ParamInfo]) -> None:
        self.sysid = sysid
        self.rng = rng
        self.frames: list[tuple[str, bytes]] = []
        self.intended: set[bytes] = set()  # valid frames (absurd or mis-addressed)
        self.templates: list[bytes] = []  # valid frames to mutate (never sent as they are)
        self.absurd = Frames(ABSURD_SRC)
        self.wrong = Frames(WRONG_TARGET_SRC)
        self.garbage = Frames(GARBAGE_SRC)
        self.float_params = [n for n, p in params.items() if p.kind is float]
        self.int_params = [n for n, p in params.items() if p.kind is not float]
        self.bounded = [(n, p) for n, p in params.items() if p.maximum is not None]

    def add(self, kind: str, frame: bytes, valid: bool) -> None:
        self.frames.append((kind, frame))
        if valid:
            self.intended.add(frame)

    # ------------------------------------------------------------------ absurd setpoints

    def absurd_setpoint(self) -> dialect.MAVLink_set_position_target_local_ned_message:
        r, t = self.rng, self.sysid
        mask, frame = 0x09C7, dialect.MAV_FRAME_LOCAL_NED  # velocity + yaw (MAVSDK)
        f = [0.0] * 11  # x y z vx vy vz afx afy afz yaw yaw_rate
        how = r.randrange(9)
        if how == 0:  # NaN in a field the mask does not ignore
            f[r.choice((3, 4, 5, 9))] = NAN
        elif how == 1:  # inf anywhere, ignored or not
            f[r.randrange(11)] = r.choice((INF, -INF))
        elif how == 2:  # faster than 20 m/s
            f[r.choice((3, 4, 5))] = r.choice((1, -1)) * r.uniform(20.5, 3e38)
        elif how == 3:  # yaw rate beyond 1800 deg/s
            mask, f[10] = 0x05C7, r.choice((1, -1)) * r.uniform(31.5, 3e38)
        elif how == 4:  # type_mask bits POSITION_TARGET_TYPEMASK does not define
            mask |= r.randrange(1, 16) << 12
        elif how == 5:  # coordinate frames navstack does not fly
            frame = r.choice((0, 2, 3, 4, 5, 6, 10, 11, 12, 13, 20, 21, 99, 255))
        elif how == 6:  # acceleration or force setpoints
            mask &= ~r.choice((64, 128, 256, 448))
            if r.random() < 0.5:
                mask |= 512
        elif how == 7:  # a horizontal position in the body frame
            mask, frame = 0x0DF8, dialect.MAV_FRAME_BODY_NED
            f[0], f[1] = r.uniform(-3, 3), r.uniform(-3, 3)
        else:  # a position relative to the moving vehicle
            mask, frame = 0x09F8, r.choice((7, 9))
            f[0], f[1], f[2] = r.uniform(-3, 3), r.uniform(-3, 3), -2.0
        target_component = r.choice((0, 1))
        return dialect.MAVLink_set_position_target_local_ned_message(
            r.randrange(1 << 32), t, target_component, frame, mask, *f
        )

    # ------------------------------------------------------------------ absurd commands

    def absurd_command_long(self) -> dialect.MAVLink_command_long_message:
        r = self.rng
        p = [0.0] * 7
        how = r.randrange(13)
        if how == 0:
            command = 400
            p[0] = r.choice((NAN, INF, -INF, 2.0, -1.0, 0.5, 1e30, 3.4e38))
            p[1] = r.choice((0.0, 21196.0, NAN))
        elif how == 1:
            command = 176
            if r.random() < 0.4:  # no MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, or not a bitmask
                p[0], p[1] = r.choice((0.0, 2.0, 4.0, 128.0, NAN, INF, 0.5)), 3.0
            elif r.random() < 0.5:  # a main mode navstack does not fly, or not an integer
                p[0], p[1] = 1.0, r.choice((*NOT_FLOWN_MAIN_MODES, NAN, INF, 2.5, -4.0, 1e30))
            else:  # AUTO with a sub mode navstack does not fly
                p[0], p[1] = 1.0, 4.0
                p[2] = r.choice((*NOT_FLOWN_AUTO_SUBS, INF, 2.5, -1.0))
        elif how == 2:  # takeoff to an altitude out of 0.3–100 m, or to a position
            command = 22
            if r.random() < 0.5:
                p[6] = r.choice((1e9, -1e6, INF, -INF, 3e38, 487.0, 600.0, 0.0))
            else:
                p[4], p[5], p[6] = r.uniform(-90, 90), r.uniform(1, 180), NAN
        elif how == 3:  # land with a yaw, a precision mode or a position
            command = 21
            p[r.choice((1, 3, 4))] = r.choice((1.0, 2.0, 90.0, 45.3))
        elif how == 4:  # reposition: a speed, unknown flags, inf yaw, no position
            command = 192
            p[4], p[5], p[6] = 47.397742, 8.545594, 490.0
            fault = r.randrange(4)
            if fault == 0:
                p[0] = r.uniform(0.1, 1e6)
            elif fault == 1:
                p[1] = r.choice((2.0, 3.0, 255.0, 0.5))
            elif fault == 2:
                p[1], p[3] = 1.0, r.choice((INF, -INF))
            else:
                p[1], p[4] = 1.0, NAN
        elif how == 5:  # episode reset: inf, a bad seed, extra params, or into a cylinder
            command = 31010
            p[:5] = [NAN, NAN, NAN, NAN, NAN]
            fault = r.randrange(4)
            if fault == 0:
                p[r.randrange(4)] = r.choice((INF, -INF))
            elif fault == 1:
                p[4] = r.choice((-1.0, 0.5, 2.0**25, INF, 1e30))
            elif fault == 2:
                p[r.choice((5, 6))] = r.uniform(0.1, 100)
            else:
                p[0], p[1] = r.choice(((2.0, 2.0), (-2.0, 2.0), (2.0, -2.0), (-2.0, -2.0)))
        elif how == 6:  # mission start with no mission, or a bad first/last item
            command = 300
            p[0], p[1] = r.choice(((NAN, 0.0), (-5.0, 0.0), (0.5, 0.0), (0.0, 7.0)))
        elif how == 7:  # set mission current: no such item, or not an index
            command = 224
            p[0], p[1] = r.choice(((1e9, 0.0), (0.5, 0.0), (3.0, 0.0), (0.0, 5.0), (NAN, 0.0)))
        elif how == 8:  # message interval: HEARTBEAT, unknown ids, bad intervals, targets
            command = 511
            p[0], p[1] = r.choice(((0.0, 1e5), (99999.0, 1e5), (NAN, 1e5), (33.0, NAN),
                                   (33.0, -5.0), (33.0, INF)))  # fmt: skip
            if r.random() < 0.3:
                p[0], p[1], p[r.choice((2, 3, 6))] = 33.0, 1e5, 1.0
        elif how == 9:  # request message: unknown ids, extra params
            command = 512
            p[0] = r.choice((NAN, 1e9, -3.0, 99999.0, 0.5, INF))
            if r.random() < 0.3:
                p[0], p[r.randrange(1, 7)] = 0.0, 2.0
        elif how == 10:  # autopilot capabilities, version 2
            command = 520
            p[0] = r.choice((2.0, NAN, -1.0, INF))
        else:  # commands navstack does not know
            command = r.randrange(65536)
            while command in HANDLED_COMMANDS:
                command = r.randrange(65536)
            p = [r.choice((0.0, NAN, INF, r.uniform(-1e9, 1e9))) for _ in range(7)]
        return dialect.MAVLink_command_long_message(
            self.sysid, r.choice((0, 1)), command, r.randrange(4), *p
        )

    def absurd_command_int(self) -> dialect.MAVLink_command_int_message:
        r = self.rng
        frame, command, p, x, y, z = 6, 192, [NAN, 1.0, 0.0, NAN], 473977420, 85455940, 3.0
        how = r.randrange(5)
        if how == 0:  # reposition in a frame navstack does not take
            frame = r.choice((1, 2, 7, 8, 9, 12, 99, 255))
        elif how == 1:  # x/y: a NaN sent as an integer
            x = y = 0x7FF80000
        elif how == 2:  # the vendor reset is COMMAND_LONG only
            command, p, x, y, z = 31010, [NAN, NAN, NAN, NAN], 0, 0, NAN
        elif how == 3:  # takeoff to a horizontal position
            command, p, z = 22, [0.0, 0.0, 0.0, NAN], 2.0
        else:  # unknown commands
            command = r.randrange(65536)
            while command in HANDLED_COMMANDS:
                command = r.randrange(65536)
        return dialect.MAVLink_command_int_message(
            self.sysid, r.choice((0, 1)), frame, command, 0, 0, *p, x, y, z
        )

    def absurd_param(self) -> dialect.MAVLink_param_set_message:
        r = self.rng
        real32, int32 = dialect.MAV_PARAM_TYPE_REAL32, dialect.MAV_PARAM_TYPE_INT32
        how = r.randrange(5)
        if how == 0:  # a float parameter set to NaN or inf
            name, value, kind = r.choice(self.float_params), r.choice((NAN, INF, -INF)), real32
        elif how == 1:  # an integer parameter sent as a float
            name, value, kind = r.choice(self.int_params), r.uniform(0, 4), real32
        elif how == 2:  # a parameter sent with a type it does not have
            name = r.choice(self.float_params)
            value, kind = 1.0, r.choice((1, 2, 3, 4, 5, 7, 8, 10, 0, 255))
        elif how == 3:  # above its maximum
            name, info = r.choice(self.bounded)
            assert info.maximum is not None  # self.bounded holds only these
            top = float(info.maximum)
            if info.kind is float:
                value, kind = top + 1 + abs(top) * r.uniform(0.1, 1e6), real32
            else:
                value, kind = struct.unpack("<f", struct.pack("<i", int(top) + 1))[0], int32
        else:  # no such parameter
            name = "".join(r.choice("ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789") for _ in range(16))
            value, kind = 1.0, real32
        return dialect.MAVLink_param_set_message(
            self.sysid, r.choice((0, 1)), name.encode(), value, kind
        )

    def absurd_mission(self) -> object:
        r, t = self.rng, self.sysid
        how = r.randrange(4)
        if how == 0:  # more items than navstack stores
            return dialect.MAVLink_mission_count_message(t, 190, r.randrange(501, 65536), 0)
        if how == 1:  # fence and rally plans navstack does not store, or no such type
            mission_type = r.choice((1, 2, 7, 200, 255))
            if r.random() < 0.5:
                return dialect.MAVLink_mission_count_message(t, 190, 3, mission_type)
            return dialect.MAVLink_mission_clear_all_message(t, 190, mission_type)
        if how == 2:  # an item with no upload in progress
            return dialect.MAVLink_mission_item_int_message(
                t, 190, r.randrange(5), 6, 16, 0, 1, 0, 0, 0, NAN, 473977420, 85455940, 2.5, 0
            )
        return dialect.MAVLink_mission_request_int_message(t, 190, r.randrange(100), 0)

    def harmless(self) -> object:
        """Well-formed messages that must change nothing: reads with odd arguments,
        messages the vehicle does not handle, junk heartbeats."""
        r, t, d = self.rng, self.sysid, dialect
        u8 = [r.randrange(256) for _ in range(6)]
        choices: list[Callable[[], object]] = [
            lambda: d.MAVLink_heartbeat_message(*u8[:3], r.randrange(1 << 32), *u8[3:5]),
            lambda: d.MAVLink_timesync_message(
                r.randrange(-(1 << 63), 1 << 63), r.randrange(1 << 63)
            ),
            lambda: d.MAVLink_param_request_read_message(
                t, 1, r.randbytes(16), r.randrange(-32768, 32768)
            ),
            lambda: d.MAVLink_mission_request_list_message(t, 190, r.randrange(256)),
            lambda: d.MAVLink_mission_request_message(t, 190, r.randrange(65536), 0),
            lambda: d.MAVLink_mission_item_message(
                t, 190, r.randrange(10), 3, 16, 0, 1, 0, 0, 0, 0, 47.4, 8.5, 2.0, 0
            ),
            lambda: d.MAVLink_set_mode_message(t, r.randrange(256), r.randrange(1 << 32)),
            lambda: d.MAVLink_request_data_stream_message(t, 1, r.randrange(256), 1000, 1),
            lambda: d.MAVLink_command_ack_message(400, 0, 0, 0, t, 1),
            lambda: d.MAVLink_statustext_message(6, r.randbytes(50), 0, 0),
        ]
        return r.choice(choices)()

    # ------------------------------------------------------------------ wrong targets

    def wrong_target(self) -> tuple[int, int]:
        r = self.rng
        if r.random() < 0.5:
            system = r.randrange(1, 256)
            while system == self.sysid:
                system = r.randrange(1, 256)
            return system, r.choice((0, 1))
        return self.sysid, r.choice((2, 3, 100, 154, 191, 250, 255))

    def dangerous(self, system: int, component: int) -> object:
        """A message that *would* change the vehicle, were it addressed to it."""
        r = self.rng
        long = dialect.MAVLink_command_long_message
        choices: list[Callable[[], object]] = [
            lambda: long(system, component, 400, 0, 0, 21196, 0, 0, 0, 0, 0),  # force disarm
            lambda: long(system, component, 21, 0, 0, 0, 0, NAN, NAN, NAN, NAN),  # land
            lambda: long(system, component, 20, 0, 0, 0, 0, 0, 0, 0, 0),  # RTL
            lambda: long(system, component, 176, 0, 1, 3, 0, 0, 0, 0, 0),  # POSCTL
            lambda: long(system, component, 22, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN),
            lambda: long(system, component, 31010, 0, 1.0, 1.0, NAN, 0, NAN, 0, 0),  # reset
            lambda: dialect.MAVLink_command_int_message(
                system, component, 6, 192, 0, 0, NAN, 1, 0, NAN, 473977600, 85455940, 3.0
            ),
            lambda: dialect.MAVLink_set_position_target_local_ned_message(
                0, system, component, 1, 0x09F8, 1.0, 1.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0
            ),
            lambda: dialect.MAVLink_param_set_message(
                system, component, b"MPC_XY_P", r.uniform(0.5, 2.0), 9
            ),
            lambda: dialect.MAVLink_mission_clear_all_message(system, component, 0),
            lambda: dialect.MAVLink_mission_count_message(system, component, 2, 0),
        ]
        return r.choice(choices)()

    # ------------------------------------------------------------------ the plan

    def build(self) -> None:
        r = self.rng
        shares = {
            "absurd SET_POSITION_TARGET_LOCAL_NED": 0.15,
            "absurd COMMAND_LONG": 0.09,
            "absurd COMMAND_INT": 0.02,
            "absurd COMMAND_LONG, MAVLink 1": 0.01,
            "absurd COMMAND_LONG, oversized payload": 0.01,
            "absurd PARAM_SET": 0.04,
            "absurd MISSION_*": 0.02,
            "wrong target": 0.07,
            "random bytes": 0.14,
            "bit flips": 0.15,
            "truncated": 0.10,
            "wrong CRC": 0.10,
            "oversized, wrong CRC": 0.05,
            "oversized, unknown message id": 0.02,
            "oversized MAVLink 1, wrong CRC": 0.01,
            "harmless (reads, odd messages)": 0.02,
        }
        counts = {kind: round(share * TOTAL) for kind, share in shares.items()}
        counts["random bytes"] += TOTAL - sum(counts.values())
        # Valid frames to mutate: the dangerous ones, addressed to *this* vehicle.
        mutate = Frames(GARBAGE_SRC)
        self.templates = [mutate.pack(self.dangerous(self.sysid, 1)) for _ in range(200)] + [
            mutate.pack(self.absurd_setpoint()) for _ in range(50)
        ]
        for kind, n in counts.items():
            for _ in range(n):
                self.frames.append((kind, self.make(kind)))
                if kind.startswith(("absurd", "wrong target", "harmless")):
                    self.intended.add(self.frames[-1][1])
        r.shuffle(self.frames)

    def make(self, kind: str) -> bytes:
        r = self.rng
        if kind == "absurd SET_POSITION_TARGET_LOCAL_NED":
            return self.absurd.pack(self.absurd_setpoint())
        if kind == "absurd COMMAND_LONG":
            return self.absurd.pack(self.absurd_command_long())
        if kind == "absurd COMMAND_INT":
            return self.absurd.pack(self.absurd_command_int())
        if kind == "absurd COMMAND_LONG, MAVLink 1":
            return self.absurd.pack(self.absurd_command_long(), v1=True)
        if kind == "absurd COMMAND_LONG, oversized payload":
            return oversized(self.absurd.pack(self.absurd_command_long()), r, valid_crc=True)
        if kind == "absurd PARAM_SET":
            return self.absurd.pack(self.absurd_param())
        if kind == "absurd MISSION_*":
            return self.absurd.pack(self.absurd_mission())
        if kind == "wrong target":
            return self.wrong.pack(self.dangerous(*self.wrong_target()))
        if kind == "harmless (reads, odd messages)":
            return self.garbage.pack(self.harmless())
        if kind == "random bytes":
            data = bytearray(r.randbytes(r.randint(1, 300)))
            if r.random() < 0.6:  # look like the start of a frame
                data[0] = r.choice((0xFD, 0xFE))
            return bytes(data)
        template = r.choice(self.templates)
        if kind == "bit flips":
            data = bytearray(template)
            for bit in r.sample(range(len(data) * 8), r.randint(1, 8)):
                data[bit // 8] ^= 1 << (bit % 8)
            return bytes(data)
        if kind == "truncated":
            return template[: r.randrange(1, len(template))]
        if kind == "wrong CRC":
            data = bytearray(template)
            value = struct.unpack("<H", data[-2:])[0] ^ r.randrange(1, 0x10000)
            return bytes(data[:-2]) + struct.pack("<H", value)
        if kind == "oversized, wrong CRC":
            return oversized(template, r, valid_crc=False)
        if kind == "oversized, unknown message id":
            msg_id = r.randrange(0x10000, 0x1000000)
            while msg_id in dialect.mavlink_map:
                msg_id = r.randrange(0x10000, 0x1000000)
            head = bytes([0xFD, 255, 0, 0, 0, GARBAGE_SRC, 190, *msg_id.to_bytes(3, "little")])
            return head + r.randbytes(257)
        if kind == "oversized MAVLink 1, wrong CRC":
            head = bytes([0xFE, 255, 0, GARBAGE_SRC, 190, r.choice((0, 23, 75, 76, 84))])
            return head + r.randbytes(257)
        raise ValueError(kind)


def datagrams(plan: Plan, rng: random.Random) -> list[tuple[int, bytes]]:
    """The frames in datagrams of 1–40, each to link 0 (GCS) or 1 (offboard API)."""
    out: list[tuple[int, bytes]] = []
    frames = [frame for _, frame in plan.frames]
    i = 0
    while i < len(frames):
        n = rng.randint(1, 40)
        out.append((rng.randrange(2), b"".join(frames[i : i + n])))
        i += n
    return out


def parse_locally(
    grams: list[tuple[int, bytes]], intended: set[bytes]
) -> tuple[Counter[str], list[int]]:
    """Decode as the vehicle will (:func:`decode_datagram`, each datagram on its own):
    the intended frames that reach the services, by message type and source, and the
    datagrams where garbage decoded into a known message by chance."""
    parser = dialect.MAVLink(None)
    decoded: Counter[str] = Counter()
    accidents = []
    for index, (_, data) in enumerate(grams):
        for msg in decode_datagram(parser, data):
            if bytes(msg.get_msgbuf()) in intended:
                decoded[f"{msg.get_type()} from {msg.get_srcSystem()}"] += 1
            else:
                accidents.append(index)
    return decoded, accidents


def udp_queue(port: int) -> tuple[int, int] | None:
    """(rx_queue bytes, drops) of the loopback UDP socket bound to ``port``."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            return int(fields[4].split(":")[1], 16), int(fields[-1])
    return None


def true_position(state: object) -> tuple[float, float, float]:
    """The true position of a SIM_STATE (``--ground-truth``) in the local frame [m]."""
    from autopilot.geodesy import GeoReference

    lat, lon = state.lat_int * 1e-7, state.lon_int * 1e-7  # type: ignore[attr-defined]
    north, east, down = GeoReference().to_ned(lat, lon, state.alt)  # type: ignore[attr-defined]
    return float(north), float(east), float(down)


def test_fuzz_100k_frames_while_hovering(tmp_path: Path) -> None:
    rng = random.Random(SEED)
    with (
        running_sitl(tmp_path, speedup="4", extra=("--start=-3,0", "--ground-truth")) as sitl,
        peer(sitl.gcs_port, sitl.sysid) as gcs,
        peer(sitl.offboard_port, sitl.sysid, source_component=191) as api,
    ):
        params = copter_registry()
        plan = Plan(sitl.sysid, rng, params)
        plan.build()
        grams = datagrams(plan, rng)
        decoded, accidents = parse_locally(grams, plan.intended)
        left_out = 0
        while accidents:  # leave out any datagram where garbage decoded by chance
            for index in reversed(accidents):
                del grams[index]
            left_out += len(accidents)
            decoded, accidents = parse_locally(grams, plan.intended)
        sent_frames = Counter(kind for kind, _ in plan.frames)  # before any is left out

        hover = gcs.take_off()
        gcs.set_interval(mavlink.MAVLINK_MSG_ID_SIM_STATE, 20.0)
        hover_truth = true_position(gcs.wait_message("SIM_STATE", 3.0))
        params_before = {
            m.param_id: m.param_value  # type: ignore[attr-defined]
            for m in fetch_params(gcs).values()
        }
        vehicle_ports = (18570 + sitl.instance, 14580 + sitl.instance)
        drops_before = [udp_queue(port) for port in vehicle_ports]
        # This process sends the fuzz and reads the telemetry: on a busy machine its own
        # receive buffer may overflow, which says nothing about the vehicle.
        gcs.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        gcs_before = udp_queue(sitl.gcs_port)

        peers = (gcs, api)
        heartbeats: list[object] = []
        positions: list[tuple[float, float, float]] = []  # estimated
        truths: list[tuple[float, float, float]] = []  # true (SIM_STATE)
        acks: Counter[tuple[int, int]] = Counter()  # (target system, result)

        def record(msg: object) -> None:
            kind = msg.get_type()  # type: ignore[attr-defined]
            if kind == "HEARTBEAT":
                heartbeats.append(msg)
            elif kind == "LOCAL_POSITION_NED":
                positions.append((msg.x, msg.y, msg.z))  # type: ignore[attr-defined]
            elif kind == "SIM_STATE":
                truths.append(true_position(msg))
            elif kind == "COMMAND_ACK":
                acks[(msg.target_system, msg.result)] += 1  # type: ignore[attr-defined]

        gcs.on_message.append(record)
        api.on_message.append(lambda msg: record(msg) if msg.get_type() == "COMMAND_ACK" else None)
        probes_sent, last_probe, probe_every_s = 0, 0.0, 0.15  # 0.6 s of sim time at 4x

        started = time.monotonic()
        sim_started = gcs.time_boot_ms
        sent_bytes = 0
        for index, (link, data) in enumerate(grams):
            peers[link].send_raw(data)
            sent_bytes += len(data)
            if index % 16 == 15:
                # Let the vehicle keep up (no datagram dropped unread) and keep flying:
                # spread the frames over SIM_SPAN_S of sim time.
                due_ms = sim_started + SIM_SPAN_S * 1e3 * index / len(grams)
                deadline = time.monotonic() + 5
                while time.monotonic() < deadline:
                    queues = [udp_queue(port) for port in vehicle_ports]
                    if gcs.time_boot_ms >= due_ms and all(
                        q is None or q[0] < 48_000 for q in queues
                    ):
                        break
                    gcs.pump(0.001)
                    api.pump(0.0)
                gcs.pump(0.0)
                api.pump(0.0)
            if time.monotonic() - last_probe > probe_every_s:
                last_probe = time.monotonic()
                probes_sent += 1
                peers[probes_sent % 2].mav.command_long_send(
                    sitl.sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0
                )  # DO_SET_MODE OFFBOARD: accepted only while a setpoint stream is live
        sending_s = time.monotonic() - started
        # The last frames are handled: then the probe once more, on a clean frame.
        gcs.wait(
            lambda: all(q is None or q[0] == 0 for q in map(udp_queue, vehicle_ports)),
            10.0,
            "the vehicle to read all it was sent",
        )
        for p in peers:
            p.pump(0.2)
        final_probe = gcs.set_mode(6)
        sim_s = (gcs.time_boot_ms - sim_started) / 1e3
        drops_after = [udp_queue(port) for port in vehicle_ports]
        gcs_after = udp_queue(sitl.gcs_port)
        gcs_dropped = gcs_after[1] - gcs_before[1] if gcs_before and gcs_after else 0

        # The process lives, streams, and hovers where it was, in HOLD and armed.
        assert sitl.process.poll() is None, sitl.output()[-3000:]
        assert "Traceback" not in sitl.output(), sitl.output()[-3000:]
        hb = gcs.fresh_heartbeat()
        assert gcs.mode == "LOITER" and gcs.armed, hb
        modes = Counter(
            (h.custom_mode, bool(h.base_mode & 128))  # type: ignore[attr-defined]
            for h in heartbeats
        )
        assert set(modes) == {(4 << 16 | 3 << 24, True)}, modes  # always AUTO.LOITER, armed
        worst = max(math.dist(p, hover) for p in positions)
        now = gcs.wait_message("LOCAL_POSITION_NED", 2.0)
        drift = math.dist((now.x, now.y, now.z), hover)  # type: ignore[attr-defined]
        worst_truth = max(math.dist(p, hover_truth) for p in truths)
        truth_drift = math.dist(true_position(gcs.wait_message("SIM_STATE", 2.0)), hover_truth)
        # Nothing absurd accepted, nothing mis-addressed answered, no setpoint taken.
        absurd_acks = {res: n for (tgt, res), n in acks.items() if tgt == ABSURD_SRC}
        probe_acks = {res: n for (tgt, res), n in acks.items() if tgt == 255}
        wrong_acks = sum(n for (tgt, _), n in acks.items() if tgt == WRONG_TARGET_SRC)
        after = {m.param_id: m.param_value for m in fetch_params(gcs).values()}  # type: ignore[attr-defined]
        gcs.mav.mission_request_list_send(sitl.sysid, 1, 0)
        mission_count = gcs.wait_message("MISSION_COUNT", 3.0).count  # type: ignore[attr-defined]

        names = {v: k[11:] for k, v in vars(mavlink).items() if k.startswith("MAV_RESULT_")}
        absurd_commands = sum(
            n
            for k, n in decoded.items()
            if k.startswith("COMMAND") and k.endswith(f" {ABSURD_SRC}")
        )
        reached = sum(decoded.values())
        print(
            f"\nfuzz: {sum(sent_frames.values())} frames sent in {len(grams)} datagrams "
            f"({sent_bytes / 1e6:.1f} MB) in {sending_s:.1f} s wall, {sim_s:.1f} s sim"
        )
        for kind, n in sorted(sent_frames.items(), key=lambda kv: -kv[1]):
            print(f"  {n:6d}  {kind}")
        print(
            f"fuzz: parsed locally: {reached} valid frames reach the services, {dict(decoded)}; "
            f"{left_out} datagrams left out (garbage that decoded by chance)"
        )
        print(
            f"fuzz: vehicle sockets (rx_queue, drops) before {drops_before}, after "
            f"{drops_after}; datagrams the ground-station peer's full socket dropped: "
            f"{gcs_dropped}"
        )
        print(
            f"fuzz: {absurd_commands} absurd commands reached it; ACKs "
            f"{ {names[k]: v for k, v in absurd_acks.items()} }; "
            f"ACKs to wrong-target commands: {wrong_acks}"
        )
        print(
            f"fuzz: OFFBOARD probes: {probes_sent} sent, answered "
            f"{ {names[k]: v for k, v in probe_acks.items()} }, final "
            f"{names[final_probe.result]}"  # type: ignore[attr-defined]
        )
        print(
            f"fuzz: {len(heartbeats)} HEARTBEATs during the run, all AUTO.LOITER armed: "
            f"{modes}; hover drift (truth) max {worst_truth:.2f} m, after {truth_drift:.2f} m; "
            f"(estimate) max {worst:.2f} m, after {drift:.2f} m"
        )

        if all(d is not None for d in (*drops_before, *drops_after)):
            assert [d[1] for d in drops_after] == [d[1] for d in drops_before]  # type: ignore[index]
        assert absurd_acks and mavlink.MAV_RESULT_ACCEPTED not in absurd_acks
        assert wrong_acks == 0
        assert probe_acks.get(mavlink.MAV_RESULT_ACCEPTED, 0) == 0
        assert probe_acks.get(mavlink.MAV_RESULT_DENIED, 0) >= 3
        assert reached > 20_000
        assert sum(absurd_acks.values()) >= 0.9 * absurd_commands
        assert final_probe.result == mavlink.MAV_RESULT_DENIED  # type: ignore[attr-defined]
        assert after == params_before
        assert mission_count == 0
        assert sim_s >= SIM_SPAN_S
        assert len(heartbeats) >= sim_s - 1 - gcs_dropped
        # Still hovering where it was: HOLD alone wanders up to ~0.7 m (truth) in 10 s of
        # sim time here, with no fuzz at all, as the estimate it follows wanders.
        assert worst_truth < 1.0 and truth_drift < 1.0
        assert worst < 1.2 and drift < 1.2  # the estimate wanders more than the vehicle
        assert sending_s < 45

        # And it still obeys a well-formed command: it lands and disarms.
        ack = gcs.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]
        gcs.wait(lambda: gcs.fresh_heartbeat() and not gcs.armed, 30.0, "landed and disarmed")
