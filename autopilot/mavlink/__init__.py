"""The vehicle side of the MAVLink microservices, sans-IO.

Each service is a class that takes decoded pymavlink messages and returns the messages to
send; none of them owns a socket, a thread or a clock of its own. A runner owns the links
and the simulation loop and wires the services (see each module):

- :mod:`autopilot.mavlink.params`: the parameter protocol (PARAM_*), PX4 flavour;
- :mod:`autopilot.mavlink.missions`: the mission protocol (MISSION_*), upload, download,
  clear, MISSION_CURRENT and MISSION_ITEM_REACHED;
- :mod:`autopilot.mavlink.commands`: COMMAND_LONG and COMMAND_INT, answered by COMMAND_ACK;
- :mod:`autopilot.mavlink.streams`: when each periodic message is due (SET_MESSAGE_INTERVAL,
  REQUEST_MESSAGE);
- :mod:`autopilot.mavlink.signing`: MAVLink 2 signing of one link.

Importing this package selects MAVLink 2 (``MAVLINK20=1``) before pymavlink is imported;
every module here uses the ``common`` dialect as :data:`mavlink`.
"""

from __future__ import annotations

import itertools
import os

os.environ["MAVLINK20"] = "1"

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.commander import Commander

Message = Any
"""A pymavlink message object (pymavlink has no type annotations to offer)."""

STATUSTEXT_CHUNK = 50
"""Bytes of text in one STATUSTEXT."""
_chunk_ids = itertools.count()

SERVICE_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""The AUTOPILOT_VERSION ``capabilities`` bits these services earn.

MISSION_INT (and not MISSION_FLOAT: MISSION_REQUEST and MISSION_ITEM are refused),
COMMAND_INT, PARAM_ENCODE_BYTEWISE (PX4's integer encoding, not PARAM_FLOAT) and MAVLINK2.
Not MISSION_FENCE nor MISSION_RALLY: navstack stores neither plan type. A runner that also
handles SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT ORs in those bits itself.
"""


class Severity(IntEnum):
    """MAV_SEVERITY of the STATUSTEXT messages these services send."""

    ERROR = mavlink.MAV_SEVERITY_ERROR
    WARNING = mavlink.MAV_SEVERITY_WARNING
    INFO = mavlink.MAV_SEVERITY_INFO


@dataclass(frozen=True, slots=True)
class Address:
    """This vehicle's MAVLink address, and which targets address it.

    A message is for us when its target_system is ours or 0 (broadcast) and its
    target_component is ours, 0 (MAV_COMP_ID_ALL), or one of ``also`` (the mission
    protocol also answers MAV_COMP_ID_MISSIONPLANNER, as PX4 does).
    """

    system: int = 1
    component: int = mavlink.MAV_COMP_ID_AUTOPILOT1

    def accepts(self, target_system: int, target_component: int, *also: int) -> bool:
        return target_system in (0, self.system) and (
            target_component in (mavlink.MAV_COMP_ID_ALL, self.component)
            or target_component in also
        )


@dataclass(frozen=True, slots=True)
class Verdict:
    """The answer to a command: a MAV_RESULT, and why when it is a refusal.

    ``param`` is the 1-based index of the parameter that caused a refusal, 0 when none in
    particular (COMMAND_ACK ``result_param2``).
    """

    result: int
    reason: str = ""
    param: int = 0

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


def statustext(severity: int, text: str) -> list[Message]:
    """STATUSTEXT for ``text``: one message, or MAVLink 2 chunks sharing a nonzero id.

    Texts of up to 50 bytes go out whole with id 0; longer ones are cut into 50-byte
    chunks numbered by chunk_seq, so a receiver can reassemble them.
    """
    data = text.encode()
    if len(data) <= STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunk_id = next(_chunk_ids) % 0xFFFF + 1
    chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
    return [
        mavlink.MAVLink_statustext_message(severity, chunk, chunk_id, seq)
        for seq, chunk in enumerate(chunks)
    ]


def home_z(commander: Commander) -> float:
    """NED z of the altitude that "relative altitude" is relative to [m].

    The commander's home once it has one (set when arming, as PX4 does); before that the
    local origin, whose altitude is the GeoReference's ``alt_m``.
    """
    return float(commander.home_ned[2]) if commander.home_ned is not None else 0.0


__all__ = [
    "SERVICE_CAPABILITIES",
    "Address",
    "Message",
    "Severity",
    "Verdict",
    "home_z",
    "mavlink",
    "statustext",
]
