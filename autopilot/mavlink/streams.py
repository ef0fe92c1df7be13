"""When each periodic telemetry message is due, on the vehicle clock.

The runner registers a factory per message name (it builds the content; this module only
decides *when*) and calls :meth:`StreamScheduler.poll` with the vehicle time every tick.
Rates follow the MAVLink message-interval service
(https://mavlink.io/en/services/message_interval.html):

- MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval [µs], −1
  disables, 0 restores the default below. As in PX4, HEARTBEAT's rate cannot be changed,
  and a non-zero param3, param4 or param7 (response target) is refused.
- MAV_CMD_REQUEST_MESSAGE (512): one instance of a message, sent at the next poll.

A message id that this dialect does not define, or for which the runner registered no
factory, is answered MAV_RESULT_DENIED: the command is supported, its parameter value is
not (MAV_RESULT's own definition; PX4 answers MAV_RESULT_FAILED).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from autopilot.mavlink import Message, Verdict, mavlink

DEFAULT_RATES_HZ: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "MISSION_CURRENT": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "GPS_RAW_INT": 1.0,
    "VFR_HUD": 4.0,
    "GLOBAL_POSITION_INT": 10.0,
    "ATTITUDE": 20.0,
    "ATTITUDE_QUATERNION": 20.0,
    "LOCAL_POSITION_NED": 30.0,
    "OBSTACLE_DISTANCE": 5.0,
    "DISTANCE_SENSOR": 5.0,
    "ESTIMATOR_STATUS": 1.0,
    "ALTITUDE": 1.0,
    "SYSTEM_TIME": 1.0,
}
"""Default rates [Hz], PX4-like.

HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, MISSION_CURRENT (MAVLink: nominally 1 Hz),
HOME_POSITION, BATTERY_STATUS, GPS_RAW_INT and VFR_HUD at PX4's "normal" (GCS link)
rates; ATTITUDE, GLOBAL_POSITION_INT and LOCAL_POSITION_NED faster, between PX4's normal
and "onboard" rates, because an offboard controller listens on this link;
OBSTACLE_DISTANCE and DISTANCE_SENSOR (where the vehicle has rangefinders) at the LIDAR's
sweep rate; ESTIMATOR_STATUS, ALTITUDE and SYSTEM_TIME
at 1 Hz.
A registered message not listed here is off until SET_MESSAGE_INTERVAL turns it on.
"""

Factory = Callable[[], Message | list[Message] | None]
"""Builds the current instance of a message; ``None`` when it cannot now (e.g. no home); a
list where one stream is several messages (one DISTANCE_SENSOR per rangefinder)."""


@dataclass(slots=True)
class _Stream:
    factory: Factory
    default_us: int | None
    interval_us: int | None
    next_us: int | None = None


def message_name(msg_id: int) -> str | None:
    """The name of a message id in the common dialect, ``None`` if it has none."""
    cls = mavlink.mavlink_map.get(msg_id)
    return None if cls is None else str(cls.msgname)


def _interval_us(rate_hz: float | None) -> int | None:
    return None if rate_hz is None or rate_hz <= 0 else round(1e6 / rate_hz)


class StreamScheduler:
    """Periodic and one-shot telemetry on the vehicle clock."""

    def __init__(self, rates_hz: Mapping[str, float] = DEFAULT_RATES_HZ) -> None:
        self._rates_hz = dict(rates_hz)
        self._streams: dict[str, _Stream] = {}
        self._requested: list[str] = []
        # The earliest time a stream is due; ``None`` when a change makes it unknown. The
        # runner polls at every service tick, and most ticks have nothing due.
        self._wake_us: int | None = None

    def register(self, name: str, factory: Factory) -> None:
        """Make a message available, streamed at its default rate (if it has one)."""
        if not hasattr(mavlink, f"MAVLINK_MSG_ID_{name}"):
            raise ValueError(f"{name} is not a message of the common dialect")
        default_us = _interval_us(self._rates_hz.get(name))
        self._streams[name] = _Stream(factory, default_us, default_us)
        self._wake_us = None

    def interval_us(self, name: str) -> int | None:
        """The current interval of a registered message [µs]; ``None`` when off."""
        return self._streams[name].interval_us

    def set_interval(self, msg_id: float, interval_us: float) -> Verdict:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 off, 0 default, > 0 this interval [µs]."""
        name, refusal = self._available(msg_id)
        if name is None:
            return refusal
        if name == "HEARTBEAT":
            return Verdict(mavlink.MAV_RESULT_DENIED, "the HEARTBEAT rate is fixed", 1)
        if math.isnan(interval_us) or interval_us < -1 or math.isinf(interval_us):
            return Verdict(mavlink.MAV_RESULT_DENIED, f"invalid interval {interval_us} us", 2)
        stream = self._streams[name]
        if interval_us == -1:
            stream.interval_us = None
        elif interval_us == 0:
            stream.interval_us = stream.default_us
        else:
            stream.interval_us = max(1, round(interval_us))
        stream.next_us = None
        self._wake_us = None
        return Verdict(mavlink.MAV_RESULT_ACCEPTED)

    def request(self, msg_id: float) -> Verdict:
        """MAV_CMD_REQUEST_MESSAGE: send one instance of the message at the next poll."""
        name, refusal = self._available(msg_id)
        if name is None:
            return refusal
        if name not in self._requested:
            self._requested.append(name)
        return Verdict(mavlink.MAV_RESULT_ACCEPTED)

    def poll(self, now_us: int) -> list[Message]:
        """The messages due at vehicle time ``now_us``: one-shot requests, then streams.

        A stream is due once per interval; after a stall it resumes one interval from
        now instead of bursting the messages it missed.
        """
        wake = self._wake_us
        if wake is not None and now_us < wake and not self._requested:
            return []
        due = list(self._requested)
        self._requested.clear()
        for name, stream in self._streams.items():
            if stream.interval_us is None:
                continue
            next_us = stream.next_us
            if next_us is not None and now_us < next_us:
                continue
            if name not in due:
                due.append(name)
            interval = stream.interval_us
            on_time = next_us if next_us is not None and now_us < next_us + interval else None
            stream.next_us = (now_us if on_time is None else on_time) + interval
        self._wake_us = min(
            (s.next_us for s in self._streams.values() if s.next_us is not None), default=None
        )
        messages: list[Message] = []
        for name in due:
            built = self._streams[name].factory()
            if isinstance(built, list):
                messages += built
            elif built is not None:
                messages.append(built)
        return messages

    def _available(self, msg_id: float) -> tuple[str | None, Verdict]:
        if not math.isfinite(msg_id) or msg_id != int(msg_id):
            return None, Verdict(mavlink.MAV_RESULT_DENIED, f"invalid message id {msg_id}", 1)
        name = message_name(int(msg_id))
        if name is None or name not in self._streams:
            label = name or f"message {int(msg_id)}"
            return None, Verdict(mavlink.MAV_RESULT_DENIED, f"{label} is not available", 1)
        return name, Verdict(mavlink.MAV_RESULT_ACCEPTED)
