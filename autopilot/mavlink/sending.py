"""One message on several links, packed once.

A vehicle sends each telemetry message on every link (ground station, offboard API, TCP).
Each link is its own pymavlink codec with its own sequence number, so pymavlink packs the
message again for each: fields to payload, the trailing zeros trimmed, header, checksum.
Only two things differ between those frames: the header's sequence byte and the checksum,
which covers it. :func:`send_on_all` packs a message once with pymavlink, on the first
link, and gives every further link that copy with its own sequence number and checksum
(:func:`resequenced`), which is the frame pymavlink would have packed for it, byte for
byte (``tests/autopilot/mavlink/test_sending.py``).

A link that signs (:mod:`autopilot.mavlink.signing`) gets its frame from pymavlink: the
signature covers the frame with the link's own id and timestamp. So does a link whose
system or component id differs from the first's.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from autopilot.mavlink import Message, mavlink

_SEQUENCE = 4
"""Offset of the sequence number in a MAVLink 2 frame (after marker, length, two flags)."""
_CHECKSUM = struct.Struct("<H")


def resequenced(frame: bytes, sequence: int, crc_extra: int) -> bytes:
    """The unsigned MAVLink 2 ``frame`` with sequence number ``sequence`` (0–255): its
    sequence byte replaced and its checksum (over the header after the marker, the
    payload and the message's ``crc_extra``) computed again."""
    body = frame[:_SEQUENCE] + bytes((sequence,)) + frame[_SEQUENCE + 1 : -2]
    crc = mavlink.x25crc(body[1:])
    crc.accumulate(bytes((crc_extra,)))
    return body + _CHECKSUM.pack(crc.crc)


def _reusable(mav: Any, packer: Any) -> bool:
    """Whether ``mav`` may send a copy of a frame ``packer`` packed unsigned."""
    return (
        not mav.signing.sign_outgoing
        and mav.srcSystem == packer.srcSystem
        and mav.srcComponent == packer.srcComponent
    )


def send_on_all(message: Message, mavs: Sequence[Any]) -> None:
    """Send ``message`` on each pymavlink codec of ``mavs``, in order, as
    ``MAVLink.send`` does (the frame written to the codec's file, its sequence number,
    packet and byte counts advanced, its send callback called), packing it once (see
    the module)."""
    packer: Any = None
    frame = b""
    for mav in mavs:
        if packer is None or not _reusable(mav, packer):
            mav.send(message)
            if packer is None and not mav.signing.sign_outgoing:
                packer, frame = mav, bytes(message.get_msgbuf())
            continue
        copy = resequenced(frame, mav.seq, message.crc_extra)
        mav.file.write(copy)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(copy)
        if mav.send_callback is not None:
            mav.send_callback(message, *mav.send_callback_args, **mav.send_callback_kwargs)
