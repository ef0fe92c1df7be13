"""The telemetry scheduler: default rates, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE."""

from __future__ import annotations

import pytest

from autopilot.mavlink import Message, mavlink
from autopilot.mavlink.streams import DEFAULT_RATES_HZ, StreamScheduler

S = 1_000_000


def heartbeat() -> Message:
    return mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)


def attitude() -> Message:
    return mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def names(messages: list[Message]) -> list[str]:
    return [m.get_type() for m in messages]


def count(scheduler: StreamScheduler, name: str, seconds: float, step_us: int = 10_000) -> int:
    """How many ``name`` messages the scheduler emits over ``seconds`` of vehicle time."""
    return sum(names(scheduler.poll(t)).count(name) for t in range(0, round(seconds * S), step_us))


@pytest.fixture
def scheduler() -> StreamScheduler:
    scheduler = StreamScheduler()
    scheduler.register("HEARTBEAT", heartbeat)
    scheduler.register("ATTITUDE", attitude)
    return scheduler


def test_default_rates_on_the_vehicle_clock(scheduler: StreamScheduler) -> None:
    assert DEFAULT_RATES_HZ["HEARTBEAT"] == 1.0
    assert count(scheduler, "HEARTBEAT", 10.0) == 10
    fresh = StreamScheduler()
    fresh.register("ATTITUDE", attitude)
    assert count(fresh, "ATTITUDE", 10.0) == 10 * DEFAULT_RATES_HZ["ATTITUDE"]


def test_a_stall_does_not_burst(scheduler: StreamScheduler) -> None:
    assert names(scheduler.poll(0)) == ["HEARTBEAT", "ATTITUDE"]
    assert names(scheduler.poll(30 * S)) == ["HEARTBEAT", "ATTITUDE"]
    assert scheduler.poll(30 * S + 1000) == []


def test_set_message_interval(scheduler: StreamScheduler) -> None:
    attitude_id = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert scheduler.set_interval(attitude_id, 100_000).accepted
    assert scheduler.interval_us("ATTITUDE") == 100_000
    assert count(scheduler, "ATTITUDE", 2.0) == 20
    assert scheduler.set_interval(attitude_id, -1).accepted
    assert scheduler.interval_us("ATTITUDE") is None
    assert count(scheduler, "ATTITUDE", 2.0) == 0
    assert scheduler.set_interval(attitude_id, 0).accepted
    assert scheduler.interval_us("ATTITUDE") == round(1e6 / DEFAULT_RATES_HZ["ATTITUDE"])


def test_a_message_without_default_rate_is_off_until_asked_for() -> None:
    scheduler = StreamScheduler()
    scheduler.register(
        "SCALED_PRESSURE", lambda: mavlink.MAVLink_scaled_pressure_message(0, 1013.0, 0.0, 2000)
    )
    assert scheduler.interval_us("SCALED_PRESSURE") is None
    assert count(scheduler, "SCALED_PRESSURE", 1.0) == 0
    assert scheduler.set_interval(mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, 500_000).accepted
    assert count(scheduler, "SCALED_PRESSURE", 1.0) == 2


@pytest.mark.parametrize(
    ("msg_id", "interval", "reason"),
    [
        (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100_000, "HEARTBEAT rate is fixed"),
        (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 100_000, "GPS_RAW_INT is not available"),
        (9999, 100_000, "message 9999 is not available"),
        (30.5, 100_000, "invalid message id"),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, -2, "invalid interval"),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, float("nan"), "invalid interval"),
    ],
)
def test_refused_intervals_are_denied(
    scheduler: StreamScheduler, msg_id: float, interval: float, reason: str
) -> None:
    verdict = scheduler.set_interval(msg_id, interval)
    assert verdict.result == mavlink.MAV_RESULT_DENIED
    assert reason in verdict.reason


def test_request_message_is_one_shot(scheduler: StreamScheduler) -> None:
    scheduler.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    scheduler.poll(0)
    assert scheduler.request(mavlink.MAVLINK_MSG_ID_ATTITUDE).accepted
    assert names(scheduler.poll(1000)) == ["ATTITUDE"]
    assert scheduler.poll(2000) == []
    assert scheduler.request(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT).result == mavlink.MAV_RESULT_DENIED


def test_a_factory_that_cannot_build_now_is_skipped() -> None:
    scheduler = StreamScheduler()
    scheduler.register("HOME_POSITION", lambda: None)
    assert scheduler.request(mavlink.MAVLINK_MSG_ID_HOME_POSITION).accepted
    assert scheduler.poll(0) == []


def test_only_dialect_messages_can_be_registered() -> None:
    with pytest.raises(ValueError, match="not a message"):
        StreamScheduler().register("NOT_A_MESSAGE", attitude)
