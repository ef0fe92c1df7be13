"""Tests of the vehicle-side MAVLink services, driven by real MAVLink 2 frames.

:class:`Link` packs what a ground station sends with its own pymavlink encoder and
decodes it with the vehicle's, and the other way round, so every message the services see
or produce has been through a real frame.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace

import numpy as np

from autopilot.commander import Commander
from autopilot.mavlink import Message, mavlink
from autopilot.modes import VehicleKind
from autopilot.setpoints import NavState

GCS_SYSTEM, GCS_COMPONENT = 255, 190


class Link:
    """A ground station (255/190) and a vehicle (1/1) joined by MAVLink 2 frames."""

    def __init__(self, gcs: tuple[int, int] = (GCS_SYSTEM, GCS_COMPONENT)) -> None:
        self.gcs = mavlink.MAVLink(None, srcSystem=gcs[0], srcComponent=gcs[1])
        self.vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def up(self, msg: Message) -> Message:
        """``msg`` as the vehicle decodes it from the ground station's frame."""
        decoded = self.vehicle.parse_buffer(msg.pack(self.gcs)) or []
        assert len(decoded) == 1, decoded
        return decoded[0]

    def down(self, messages: list[Message]) -> list[Message]:
        """The vehicle's messages as the ground station decodes them."""
        out: list[Message] = []
        for msg in messages:
            out += self.gcs.parse_buffer(msg.pack(self.vehicle)) or []
        return out


class FakeClock:
    """A monotonic clock the test moves by hand [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def nav(
    time_ms: int, position: tuple[float, float, float] = (0.0, 0.0, 0.0), **changes: object
) -> NavState:
    """A healthy navigation state at ``position`` (NED) and rest."""
    state = NavState(
        time_us=time_ms * 1000,
        position_ned=np.array(position, dtype=np.float64),
        velocity_ned=np.zeros(3),
        yaw=0.0,
        estimator_healthy=True,
        position_valid=True,
        gps_fix=True,
        battery_remaining=0.9,
        landed=False,
    )
    return replace(state, **changes)  # type: ignore[arg-type]


def commander_on_ground(kind: VehicleKind = VehicleKind.COPTER, **changes: object) -> Commander:
    """A disarmed commander that has seen one healthy state at the origin."""
    commander = Commander(kind)
    commander.update(nav(0, (0.0, 0.0, 0.0), **changes))
    return commander


def airborne(commander: Commander) -> None:
    """Arm a copter on the ground and bring it to a 2 m hover (t = 1 s)."""
    assert commander.arm().accepted
    commander.update(nav(500, (0.0, 0.0, -1.0)))
    commander.update(nav(1000, (0.0, 0.0, -2.0)))
    assert not commander.landed


def texts(messages: list[Message]) -> list[str]:
    """The texts of the STATUSTEXT messages among ``messages``, chunks reassembled."""
    out: list[str] = []
    chunk_id = 0
    for m in of_type(messages, "STATUSTEXT"):
        if m.id != 0 and m.id == chunk_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        chunk_id = m.id
    return out


def f32(value: float) -> float:
    """``value`` rounded to a float32, as a MAVLink float field carries it."""
    rounded: float = struct.unpack("<f", struct.pack("<f", value))[0]
    return rounded


def of_type(messages: list[Message], kind: str) -> list[Message]:
    return [m for m in messages if m.get_type() == kind]


def same_float(a: float, b: float) -> bool:
    """Equal, NaN equal to NaN."""
    return a == b or (math.isnan(a) and math.isnan(b))
