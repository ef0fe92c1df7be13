"""Received bytes into MAVLink messages: frames amid junk, datagrams and streams."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from autopilot.mavlink import mavlink
from autopilot.mavlink.framing import StreamDecoder, decode_datagram, is_trusted
from autopilot.mavlink.signing import LinkSigning
from tests.fuzzing import FUZZ


def frames(count: int) -> list[bytes]:
    """Distinct valid frames: PARAM_REQUEST_READs of indices 0 … count − 1."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return [
        bytes(mavlink.MAVLink_param_request_read_message(1, 1, b"", i).pack(mav))
        for i in range(count)
    ]


def indices(messages: list[object]) -> list[int]:
    return [m.param_index for m in messages]  # type: ignore[attr-defined]


junk = st.binary(max_size=40)


@FUZZ
@given(st.binary(max_size=600))
def test_any_bytes_decode_without_raising(data: bytes) -> None:
    mav = mavlink.MAVLink(None)
    decode_datagram(mav, data)
    StreamDecoder(mav).feed(data)


@FUZZ
@given(st.lists(junk, min_size=6, max_size=6))
def test_every_frame_amid_junk_in_a_datagram_is_found(junks: list[bytes]) -> None:
    datagram = b"".join(j + f for j, f in zip(junks, frames(5), strict=False)) + junks[-1]
    assert indices(decode_datagram(mavlink.MAVLink(None), datagram)) == list(range(5))


@FUZZ
@given(st.lists(junk, min_size=5, max_size=5), st.lists(st.integers(1, 50), max_size=30))
def test_a_stream_in_any_pieces_decodes_as_it_would_whole(
    junks: list[bytes], cuts: list[int]
) -> None:
    # Enough valid frames after the junk that any false start in it has ended by then.
    stream = b"".join(j + f for j, f in zip(junks, frames(5), strict=True)) + b"".join(
        frames(30)[5:]
    )
    whole = StreamDecoder(mavlink.MAVLink(None)).feed(stream)
    pieces, position, decoder = [], 0, StreamDecoder(mavlink.MAVLink(None))
    for cut in [*cuts, len(stream)]:
        pieces += decoder.feed(stream[position : position + cut])
        position += cut
    pieces += decoder.feed(stream[position:])
    assert indices(pieces) == indices(whole) == list(range(30))


def test_a_datagram_drops_its_partial_frame_and_the_next_one_is_whole() -> None:
    mav = mavlink.MAVLink(None)
    first, second = frames(2)
    assert indices(decode_datagram(mav, first + second[:7])) == [0]
    assert indices(decode_datagram(mav, second)) == [1]


def test_a_stream_keeps_its_partial_frame_for_the_next_bytes() -> None:
    decoder = StreamDecoder(mavlink.MAVLink(None))
    first, second = frames(2)
    assert indices(decoder.feed(first + second[:7])) == [0]
    assert indices(decoder.feed(second[7:])) == [1]


def test_only_a_signed_message_is_trusted_on_a_signing_link() -> None:
    key = bytes(range(32))
    vehicle = mavlink.MAVLink(None)
    LinkSigning(key).configure(vehicle)
    signed = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    LinkSigning(key, link_id=2).configure(signed)
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    unsigned_frame = bytes(heartbeat.pack(mavlink.MAVLink(None, 255, 190)))
    (plain,) = decode_datagram(vehicle, unsigned_frame)  # let through: a HEARTBEAT
    (genuine,) = decode_datagram(vehicle, bytes(heartbeat.pack(signed)))
    assert not is_trusted(vehicle, plain) and is_trusted(vehicle, genuine)
    (anything,) = decode_datagram(mavlink.MAVLink(None), unsigned_frame)
    assert is_trusted(mavlink.MAVLink(None), anything)  # an unsigned link trusts the CRC
