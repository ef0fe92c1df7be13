"""The frames' checksum: pymavlink computes it with fastcrc (a dependency), which gives the
CRC-16/MCRF4XX of its Python fallback at a fifteenth of the cost."""

from __future__ import annotations

import random

from pymavlink.generator import mavcrc

from autopilot.mavlink import mavlink


def test_pymavlink_uses_the_compiled_checksum() -> None:
    assert mavcrc.mcrf4xx is not None
    assert mavlink.x25crc is mavlink._x25crc_fast


def test_the_compiled_checksum_is_the_python_one() -> None:
    rng = random.Random(19)
    for length in (0, 1, 9, 40, 280):
        frame = bytes(rng.randrange(256) for _ in range(length))
        assert mavcrc.x25crc_fast(frame).crc == mavcrc.x25crc_slow(frame).crc


def test_a_corrupted_frame_is_refused() -> None:
    sender, receiver = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 255, 0)
    frame = bytearray(sender.heartbeat_encode(2, 12, 0, 0, 4).pack(sender))
    assert receiver.decode(bytearray(frame)).get_type() == "HEARTBEAT"
    frame[12] ^= 0x01
    receiver = mavlink.MAVLink(None, 255, 0)
    receiver.robust_parsing = True
    assert receiver.parse_char(bytes(frame)).get_type() == "BAD_DATA"
