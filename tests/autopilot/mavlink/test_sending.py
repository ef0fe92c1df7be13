"""One message on several links: each link's frame is the one pymavlink packs for it."""

from __future__ import annotations

import random
from typing import Any

from autopilot.mavlink import mavlink
from autopilot.mavlink.sending import resequenced, send_on_all
from autopilot.mavlink.signing import LinkSigning


class Wire:
    """A codec's file: what it was given to write."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, frame: bytes) -> None:
        self.frames.append(bytes(frame))


def codec(sysid: int = 1, compid: int = 1, seq: int = 0) -> Any:
    mav = mavlink.MAVLink(Wire(), srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


def messages(rng: random.Random) -> list[Any]:
    """A few kinds, with payloads that end in zeros (trimmed on the wire) and not."""
    return [
        mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3),
        mavlink.MAVLink_attitude_message(1000, rng.random(), -rng.random(), 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(7, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_statustext_message(6, b"Takeoff detected", 0, 0),
        mavlink.MAVLink_obstacle_distance_message(
            5, 0, [rng.randrange(20, 400) for _ in range(72)], 5, 20, 400, 5.0, 0.0, 12
        ),
    ]


def test_a_resequenced_frame_is_the_one_pymavlink_packs_at_that_sequence() -> None:
    rng = random.Random(3)
    for message in messages(rng):
        first = bytes(message.pack(codec(seq=17)))
        for sequence in (0, 17, 18, 255):
            expected = bytes(message.pack(codec(seq=sequence)))
            assert resequenced(first, sequence, message.crc_extra) == expected


def test_every_link_gets_what_its_own_send_would_have_written() -> None:
    """Links at different sequence numbers, one sending a reply in between, a signing one and
    one with another component id: each link's bytes and counters equal pymavlink's."""
    rng = random.Random(5)
    signing = LinkSigning(bytes(range(32)), wall_clock=lambda: 1.8e9)

    def links() -> list[Any]:
        signed = codec(seq=9)
        signing.configure(signed)
        return [codec(seq=0), codec(seq=200), signed, codec(compid=191, seq=3), codec(seq=255)]

    ours, theirs = links(), links()
    for message in messages(rng):
        send_on_all(message, ours)
        for mav in theirs:
            mav.send(message)
        reply = mavlink.MAVLink_command_ack_message(400, 0)
        ours[1].send(reply)
        theirs[1].send(reply)
    for mine, reference in zip(ours, theirs, strict=True):
        assert mine.file.frames == reference.file.frames
        assert (mine.seq, mine.total_packets_sent, mine.total_bytes_sent) == (
            reference.seq,
            reference.total_packets_sent,
            reference.total_bytes_sent,
        )


def test_the_send_callback_is_called_for_every_copy() -> None:
    seen: list[tuple[str, str]] = []
    mavs = [codec(), codec()]
    for name, mav in zip("ab", mavs, strict=True):
        mav.set_send_callback(lambda message, link: seen.append((link, message.get_type())), name)
    send_on_all(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3), mavs)
    assert seen == [("a", "HEARTBEAT"), ("b", "HEARTBEAT")]
