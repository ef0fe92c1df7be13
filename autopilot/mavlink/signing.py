"""MAVLink 2 message signing on the vehicle side (https://mavlink.io/en/guide/message_signing.html).

:class:`LinkSigning` configures the pymavlink ``MAVLink`` object of one link: every
outgoing frame is signed (telemetry goes on, signed), and incoming frames are checked by
pymavlink against the shared 32-byte key and the 48-bit timestamp rules. A frame that is
unsigned or wrongly signed is accepted only if its message is in :data:`ALLOWED_UNSIGNED`
(harmless: heartbeats, time sync, and requests that only read parameters or download the
mission); any other — commands, PARAM_SET, mission upload and clear, SET_MODE,
SET_POSITION_TARGET_* and everything not listed — is rejected and counted by message
name in :attr:`LinkSigning.rejected`. :meth:`LinkSigning.configure` turns on pymavlink's
robust parsing (as mavutil's connections have it), so a rejected frame comes out of the
parser as a ``BAD_DATA`` message ("Invalid signature") instead of raising, and
``MAVLink.decode`` raises for it (:mod:`autopilot.mavlink.framing` drops the frame): it
never reaches the services.

Key file (:func:`load_key`): either exactly 32 raw bytes, or 64 hexadecimal characters
(surrounding whitespace, such as a final newline, ignored).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.mavlink.streams import message_name

KEY_BYTES = 32
SIGNING_EPOCH_S = 1420070400
"""2015-01-01 00:00:00 UTC, the origin of signing timestamps (units of 10 µs)."""

ALLOWED_UNSIGNED = frozenset(
    {
        "HEARTBEAT",
        "TIMESYNC",
        "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
    }
)
"""Messages accepted without a valid signature: none of them changes the vehicle.

A MISSION_ACK may cancel an upload in progress, which leaves the stored mission as it is.
"""


def parse_key(data: bytes) -> bytes:
    """A signing key from 32 raw bytes or 64 hex characters; raises ValueError."""
    if len(data) == KEY_BYTES:
        return data
    try:
        text = data.decode("ascii").strip()
        if len(text) == 2 * KEY_BYTES:
            return bytes.fromhex(text)
    except ValueError:
        pass
    raise ValueError(f"a signing key is {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex characters")


def load_key(path: Path) -> bytes:
    """Read a key file (see :func:`parse_key`)."""
    try:
        return parse_key(path.read_bytes())
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


class LinkSigning:
    """Signing of one MAVLink link with one key.

    Args:
        key: the 32-byte secret key shared with the ground.
        link_id: this link's id in outgoing signatures.
        wall_clock: UNIX time [s] for the initial signing timestamp.
        allowed_unsigned: message names accepted without a valid signature.
    """

    def __init__(
        self,
        key: bytes,
        link_id: int = 0,
        wall_clock: Callable[[], float] = time.time,
        allowed_unsigned: frozenset[str] = ALLOWED_UNSIGNED,
    ) -> None:
        self.key = parse_key(key)
        if not 0 <= link_id <= 255:
            raise ValueError(f"link id {link_id} is not a byte")
        self.link_id = link_id
        self.wall_clock = wall_clock
        self.allowed_unsigned = allowed_unsigned
        self.rejected: Counter[str] = Counter()

    def timestamp(self) -> int:
        """The signing timestamp now: 10 µs units since 2015-01-01 UTC."""
        return int(max(self.wall_clock() - SIGNING_EPOCH_S, 0.0) * 100_000)

    def configure(self, mav: Any) -> None:
        """Sign everything ``mav`` sends and check everything it parses."""
        mav.robust_parsing = True
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = max(mav.signing.timestamp, self.timestamp())
        mav.signing.allow_unsigned_callback = self._allow

    @property
    def rejected_total(self) -> int:
        """Frames rejected so far."""
        return sum(self.rejected.values())

    def _allow(self, mav: Any, msg_id: int) -> bool:
        name = message_name(msg_id) or f"message {msg_id}"
        if name in self.allowed_unsigned:
            return True
        self.rejected[name] += 1
        return False
