"""Received bytes into MAVLink messages: datagram by datagram (UDP), or as a stream (TCP).

pymavlink's own parser (``MAVLink.parse_char``) keeps one buffer across calls and, once
it has seen a start marker (0xFD for MAVLink 2, 0xFE for MAVLink 1), waits for the whole
length that marker's header announces and then drops all of it if the frame fails its
checks. A stray marker in junk therefore swallows the real frames that follow, and on
UDP a datagram ending in a partial frame swallows the next datagrams. Here the bytes are
framed first and each candidate frame is handed to ``MAVLink.decode``, which checks it
(the CRC with the message's CRC_EXTRA, the signature when the link signs, the payload):

- a datagram is decoded on its own (:func:`decode_datagram`): UDP carries whole frames,
  so a partial frame at its end is dropped with it and never reaches into the next one;
- a stream (:class:`StreamDecoder`) keeps a partial frame at the end of what has
  arrived for the bytes that follow;
- after a candidate that fails, the search for the next frame starts one byte past its
  start marker (resynchronisation): a false start costs its marker byte, never the
  frames inside the length it announced.

A frame whose message id the dialect does not know has no CRC_EXTRA, so its CRC cannot
be checked: it is treated as a false start too. Every message returned has passed the
CRC check; :func:`is_trusted` says whether it also passed the signature check a signing
link asks for (the signing rules: :mod:`autopilot.mavlink.signing`).
"""

from __future__ import annotations

from typing import Any

from autopilot.mavlink import Message, mavlink

_MARKERS = (mavlink.PROTOCOL_MARKER_V2, mavlink.PROTOCOL_MARKER_V1)
_V2_PREFIX = 3
"""Bytes of a MAVLink 2 header that say a frame's length: marker, payload length, flags."""
_V1_PREFIX = 2
"""The same for MAVLink 1: marker and payload length."""


def _next_marker(buffer: bytearray, start: int) -> int:
    """Index of the first start marker at or after ``start``; -1 if none."""
    found = [i for i in (buffer.find(m, start) for m in _MARKERS) if i >= 0]
    return min(found, default=-1)


def _frame_length(buffer: bytearray, start: int) -> int | None:
    """The length of the frame whose marker is at ``start`` [bytes]: 0 for a header no
    frame has (unknown MAVLink 2 incompatibility flags), ``None`` while too few bytes
    have arrived to tell."""
    available = len(buffer) - start
    if buffer[start] == mavlink.PROTOCOL_MARKER_V2:
        if available < _V2_PREFIX:
            return None
        payload, flags = buffer[start + 1], buffer[start + 2]
        if flags & ~mavlink.MAVLINK_IFLAG_SIGNED:
            return 0
        signature = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if flags else 0
        return mavlink.HEADER_LEN_V2 + payload + 2 + signature
    if available < _V1_PREFIX:
        return None
    return mavlink.HEADER_LEN_V1 + buffer[start + 1] + 2


def _decode(mav: Any, buffer: bytearray, final: bool) -> tuple[list[Message], int]:
    """The messages of the whole frames in ``buffer``, and where the partial frame at
    its end starts (``len(buffer)`` if there is none). ``final``: no more bytes will
    come (a datagram), so a frame that does not fit is a false start too."""
    messages: list[Message] = []
    position = 0
    while (start := _next_marker(buffer, position)) >= 0:
        length = _frame_length(buffer, start)
        position = start + 1  # unless a frame starts here: resynchronise one byte on
        if length is None or start + length > len(buffer):
            if not final:
                return messages, start  # the rest has not arrived yet
            continue  # it never will: a false start
        if not length:
            continue
        try:
            message = mav.decode(buffer[start : start + length])
        except mavlink.MAVError:
            continue
        if isinstance(message, mavlink.MAVLink_unknown):
            continue
        messages.append(message)
        position = start + length
    return messages, len(buffer)


def decode_datagram(mav: Any, datagram: bytes) -> list[Message]:
    """The messages of one UDP datagram, decoded by ``mav`` (a pymavlink ``MAVLink``);
    a partial frame at its end is dropped."""
    messages, _ = _decode(mav, bytearray(datagram), final=True)
    return messages


class StreamDecoder:
    """The messages of one byte stream (one TCP connection), decoded by ``mav``."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self._pending = bytearray()

    def feed(self, data: bytes) -> list[Message]:
        """The messages completed by ``data``; a partial frame waits for the next bytes."""
        self._pending += data
        messages, partial = _decode(self.mav, self._pending, final=False)
        del self._pending[:partial]
        return messages


def is_trusted(mav: Any, message: Message) -> bool:
    """Whether ``message`` (decoded by ``mav``) may redirect a link: always on an unsigned
    link (its CRC checked out), only when validly signed on a signing one (an unsigned
    message the signing rules let through is answered, but does not move the link)."""
    return mav.signing.secret_key is None or bool(message.get_signed())
