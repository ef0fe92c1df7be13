"""The mission protocol on real frames: upload, download, timeouts, refusals, progress."""

from __future__ import annotations

import math
from dataclasses import astuple, replace

import numpy as np
import pytest

from autopilot.commander import Commander
from autopilot.geodesy import GeoReference
from autopilot.mavlink import Message, mavlink
from autopilot.mavlink.missions import MissionProtocol, WireItem
from autopilot.mission import MissionCommand
from autopilot.modes import FlightMode, VehicleKind
from tests.autopilot.mavlink import (
    FakeClock,
    Link,
    airborne,
    commander_on_ground,
    nav,
    of_type,
    same_float,
    texts,
)

GEO = GeoReference()
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan


def latlon(north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = GEO.to_geodetic(np.array([north, east, 0.0]))
    return round(lat * 1e7), round(lon * 1e7)


def waypoint(north: float, east: float, up: float, **changes: object) -> WireItem:
    x, y = latlon(north, east)
    item = WireItem(REL, MissionCommand.NAV_WAYPOINT, 0, 1, 0.5, 1.0, 0.0, NAN, x, y, up)
    return replace(item, **changes)  # type: ignore[arg-type]


def speed_item(speed: float, frame: int = mavlink.MAV_FRAME_MISSION, **changes: object) -> WireItem:
    """DO_CHANGE_SPEED as QGroundControl's mission settings write it (ground speed)."""
    item = WireItem(frame, MissionCommand.DO_CHANGE_SPEED, 0, 1, 1.0, speed, -1.0, 0, 0, 0, 0)
    return replace(item, **changes)  # type: ignore[arg-type]


MIXED_MISSION = [
    WireItem(REL, MissionCommand.NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, NAN, 0, 0, 5.0),
    waypoint(10.0, 5.0, 5.0),
    waypoint(20.0, -5.0, 7.5, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, param4=90.0),
    WireItem(
        mavlink.MAV_FRAME_GLOBAL_INT,
        MissionCommand.NAV_LOITER_TIME,
        0,
        1,
        3.0,
        0.0,
        0.0,
        -45.0,
        *latlon(15.0, 15.0),
        GEO.alt_m + 6.0,
    ),
    WireItem(
        mavlink.MAV_FRAME_LOCAL_NED,
        MissionCommand.NAV_WAYPOINT,
        0,
        1,
        0.0,
        2.0,
        0.0,
        NAN,
        250_000,
        -100_000,
        -4.0,
    ),
    WireItem(REL, MissionCommand.NAV_LAND, 0, 1, 0.0, 0.0, 0.0, NAN, *latlon(1.0, 1.0), 0.0),
    WireItem(
        mavlink.MAV_FRAME_MISSION, MissionCommand.NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0
    ),
]


def same_wire(a: WireItem, b: WireItem) -> bool:
    return all(same_float(x, y) for x, y in zip(astuple(a), astuple(b), strict=True))


class Ground:
    """A ground station talking to one MissionProtocol over a Link."""

    def __init__(self, protocol: MissionProtocol) -> None:
        self.protocol = protocol
        self.link = Link()

    def send(self, msg: Message) -> list[Message]:
        return self.link.down(self.protocol.handle(self.link.up(msg)))

    def count(self, n: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[Message]:
        return self.send(self.link.gcs.mission_count_encode(1, 1, n, mission_type))

    def item(self, item: WireItem, seq: int) -> list[Message]:
        return self.send(item.message(1, 1, seq))

    def upload(self, items: list[WireItem]) -> list[Message]:
        """The whole upload, answering each request; the vehicle's last reply."""
        replies = self.count(len(items))
        while requests := of_type(replies, "MISSION_REQUEST_INT"):
            [request] = requests
            replies = self.item(items[request.seq], request.seq)
        return replies

    def download(self) -> list[WireItem]:
        [count] = self.send(self.link.gcs.mission_request_list_encode(1, 1, 0))
        assert count.get_type() == "MISSION_COUNT"
        items = []
        for seq in range(count.count):
            [item] = self.send(self.link.gcs.mission_request_int_encode(1, 1, seq, 0))
            assert (item.get_type(), item.seq, item.mission_type) == ("MISSION_ITEM_INT", seq, 0)
            items.append(WireItem.from_message(item))
        assert self.send(self.link.gcs.mission_ack_encode(1, 1, 0, 0)) == []
        return items


def ack_type(replies: list[Message]) -> int:
    [ack] = of_type(replies, "MISSION_ACK")
    return int(ack.type)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def commander() -> Commander:
    return commander_on_ground()


@pytest.fixture
def ground(commander: Commander, clock: FakeClock) -> Ground:
    return Ground(MissionProtocol(commander, GEO, clock, max_retries=3))


def test_upload_then_download_is_the_same_mission(ground: Ground, commander: Commander) -> None:
    assert ack_type(ground.upload(MIXED_MISSION)) == mavlink.MAV_MISSION_ACCEPTED
    mission = commander.mission
    assert [item.command for item in mission] == [w.command for w in MIXED_MISSION]
    np.testing.assert_allclose(mission[1].position_ned, [10.0, 5.0, -5.0], atol=0.01)
    assert mission[1].hold_time_s == 0.5 and mission[1].acceptance_radius_m == 1.0
    assert mission[2].yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(mission[3].position_ned, [15.0, 15.0, -6.0], atol=0.01)
    np.testing.assert_allclose(mission[4].position_ned, [25.0, -10.0, -4.0])
    assert np.isnan(mission[0].position_ned[:2]).all() and mission[0].position_ned[2] == -5.0
    downloaded = ground.download()
    for sent, got in zip(MIXED_MISSION, downloaded, strict=True):
        assert same_wire(sent, got), (sent, got)


def fly_as_uploaded(ground: Ground, commander: Commander, items: list[WireItem]) -> None:
    """Upload ``items``, check they download as sent, and start the mission in the air."""
    assert ack_type(ground.upload(items)) == mavlink.MAV_MISSION_ACCEPTED
    for sent, got in zip(items, ground.download(), strict=True):
        assert same_wire(sent, got), (sent, got)
    airborne(commander)
    assert commander.set_mode(FlightMode.MISSION).accepted


def test_speed_items_download_as_uploaded_and_apply_when_reached(
    ground: Ground, commander: Commander
) -> None:
    items = [
        speed_item(0.5, current=1),  # the download flags the current item
        waypoint(2.0, 0.0, 2.0, param1=0.0),
        speed_item(-2.0, REL, param1=0.0, param3=NAN),
        waypoint(4.0, 0.0, 2.0, param1=0.0),
        speed_item(1.5, mavlink.MAV_FRAME_LOCAL_NED, param3=0.0),
    ]
    fly_as_uploaded(ground, commander, items)
    commander.update(nav(1100, (0.0, 0.0, -2.0)))
    # Item 0 was passed at once: the first leg is flown at 0.5 m/s.
    assert commander.mission_current == 1 and commander.cruise.override_mps == 0.5
    assert commander.take_reached() == [0]
    commander.update(nav(1200, (2.0, 0.0, -2.0)))  # item 1 reached: 2 passed, 3 current
    assert commander.take_reached() == [1, 2] and commander.mission_current == 3
    assert commander.cruise.override_mps is None
    commander.update(nav(1300, (4.0, 0.0, -2.0)))
    assert commander.take_reached() == [3] and commander.mission_current == 4
    commander.update(nav(1400, (4.0, 0.0, -2.0)))  # the last item, then the mission ends
    assert commander.take_reached() == [4] and commander.mission_finished
    assert commander.cruise.override_mps == 1.5
    # A restart at item 3 replays the last speed item before it.
    assert commander.set_mode(FlightMode.HOLD).accepted
    assert commander.set_mission_current(3).accepted
    assert commander.set_mode(FlightMode.MISSION).accepted
    assert commander.cruise.override_mps is None
    assert commander.set_mission_current(1).accepted  # restarts from 1: item 0 replayed
    assert commander.cruise.override_mps == 0.5


def test_an_unlimited_loiter_holds_there_and_is_never_reached(
    ground: Ground, commander: Commander
) -> None:
    loiter = waypoint(3.0, 0.0, 2.0, command=MissionCommand.NAV_LOITER_UNLIM, param1=0.0,
                      param2=0.0, param4=45.0)  # fmt: skip
    items = [waypoint(1.0, 0.0, 2.0, param1=0.0, current=1), loiter, waypoint(5.0, 0.0, 2.0)]
    fly_as_uploaded(ground, commander, items)
    commander.update(nav(1100, (1.0, 0.0, -2.0)))
    assert commander.take_reached() == [0] and commander.mission_current == 1
    for t_ms in range(1200, 61_200, 1000):  # at the loiter point for a minute
        setpoint = commander.update(nav(t_ms, (3.0, 0.0, -2.0))).setpoint
    assert commander.take_reached() == [] and commander.mission_current == 1
    assert setpoint is not None and setpoint.position_ned is not None
    np.testing.assert_allclose(setpoint.position_ned, [3.0, 0.0, -2.0], atol=1e-6)
    assert setpoint.yaw_rad == pytest.approx(0.0)  # the heading it arrived with
    assert not commander.mission_finished


def test_no_item_needs_to_be_current_and_a_flagged_one_is_where_to_start(
    ground: Ground, commander: Commander
) -> None:
    items = [waypoint(5.0 * i, 0.0, 3.0) for i in range(4)]
    assert ack_type(ground.upload(items)) == mavlink.MAV_MISSION_ACCEPTED
    assert commander.mission_current == 0
    items[2] = replace(items[2], current=1)
    assert ack_type(ground.upload(items)) == mavlink.MAV_MISSION_ACCEPTED
    assert commander.mission_current == 2
    assert [w.current for w in ground.download()] == [0, 0, 1, 0]


def test_an_invalid_item_keeps_the_stored_mission(ground: Ground, commander: Commander) -> None:
    ground.upload(MIXED_MISSION[:3])
    stored = commander.mission
    bad = [waypoint(1.0, 1.0, 2.0), waypoint(2.0, 2.0, 2.0, param1=-1.0)]
    replies = ground.upload(bad)
    assert ack_type(replies) == mavlink.MAV_MISSION_INVALID_PARAM1
    assert texts(replies) == ["Mission item 1 rejected: hold time must be >= 0"]
    assert commander.mission is stored
    assert not ground.protocol.uploading


@pytest.mark.parametrize(
    ("item", "code"),
    [
        (
            waypoint(1, 1, 2, command=mavlink.MAV_CMD_NAV_LOITER_TURNS),
            mavlink.MAV_MISSION_UNSUPPORTED,
        ),
        (speed_item(1.0, mavlink.MAV_FRAME_BODY_FRD), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (speed_item(1.0, param1=2.0), mavlink.MAV_MISSION_INVALID_PARAM1),  # a climb speed
        (speed_item(0.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (speed_item(21.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (speed_item(1.0, param3=60.0), mavlink.MAV_MISSION_INVALID_PARAM3),
        (speed_item(1.0, param4=1.0), mavlink.MAV_MISSION_INVALID_PARAM4),
        (
            waypoint(1, 1, 2, frame=mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT),
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (waypoint(1, 1, 2, frame=mavlink.MAV_FRAME_MISSION), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (replace(MIXED_MISSION[-1], frame=REL), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (waypoint(1, 1, 2, param2=-3.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (waypoint(1, 1, 2, param4=math.inf), mavlink.MAV_MISSION_INVALID_PARAM4),
        (waypoint(1, 1, 2, x=950_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (waypoint(1, 1, 2, y=1_850_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (waypoint(1, 1, 2, x=0, y=0), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (waypoint(1, 1, math.inf), mavlink.MAV_MISSION_INVALID_PARAM7),
        (replace(MIXED_MISSION[3], param1=NAN), mavlink.MAV_MISSION_INVALID_PARAM1),
        (replace(MIXED_MISSION[5], param2=1.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (waypoint(1, 1, 2, autocontinue=0), mavlink.MAV_MISSION_INVALID),
    ],
)
def test_items_navstack_cannot_fly_are_refused_with_their_reason(
    ground: Ground, commander: Commander, item: WireItem, code: int
) -> None:
    ground.upload(MIXED_MISSION)
    stored = commander.mission
    replies = ground.upload([item])
    assert ack_type(replies) == code
    assert texts(replies)[0].startswith("Mission item 0 rejected:")
    assert commander.mission is stored


def test_unanswered_requests_are_repeated_then_the_upload_is_cancelled(
    ground: Ground, commander: Commander, clock: FakeClock
) -> None:
    ground.upload(MIXED_MISSION[:2])
    stored = commander.mission
    items = [waypoint(1.0, 0.0, 2.0), waypoint(2.0, 0.0, 2.0), waypoint(3.0, 0.0, 2.0)]
    ground.count(3)
    [request] = ground.item(items[0], 0)
    assert request.seq == 1
    clock.advance(0.2)
    assert ground.protocol.poll() == []
    for _ in range(3):
        clock.advance(0.05)
        [again] = ground.link.down(ground.protocol.poll())
        assert (again.get_type(), again.seq) == ("MISSION_REQUEST_INT", 1)
        clock.advance(0.2)
        assert ground.protocol.poll() == []
    clock.advance(0.05)
    replies = ground.link.down(ground.protocol.poll())
    assert ack_type(replies) == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert texts(replies) == ["Mission upload timed out at item 1"]
    assert commander.mission is stored and not ground.protocol.uploading
    late = ground.item(items[1], 1)
    assert ack_type(late) == mavlink.MAV_MISSION_ERROR
    assert commander.mission is stored


def test_a_repeated_mission_count_restarts_the_upload(ground: Ground, clock: FakeClock) -> None:
    items = [waypoint(1.0, 0.0, 2.0), waypoint(2.0, 0.0, 2.0)]
    ground.count(2)
    for _ in range(10):
        clock.advance(0.25)
        ground.protocol.poll()
        clock.advance(0.1)
        replies = ground.count(2)  # restarts: the retries never run out
        assert [m.get_type() for m in replies] == ["MISSION_REQUEST_INT"]
    assert of_type(ground.item(items[0], 0), "MISSION_REQUEST_INT")[0].seq == 1
    assert ack_type(ground.item(items[1], 1)) == mavlink.MAV_MISSION_ACCEPTED


def test_out_of_sequence_items_are_ignored_or_re_requested(
    ground: Ground, commander: Commander
) -> None:
    items = [waypoint(float(i), 0.0, 2.0) for i in range(3)]
    ground.count(3)
    ground.item(items[0], 0)
    assert ground.item(items[0], 0) == []  # a duplicate: ignored
    [request] = ground.item(items[2], 2)  # ahead of the expected item
    assert (request.get_type(), request.seq) == ("MISSION_REQUEST_INT", 1)
    ground.item(items[1], 1)
    assert ack_type(ground.item(items[2], 2)) == mavlink.MAV_MISSION_ACCEPTED
    assert len(commander.mission) == 3


def test_a_lost_final_ack_is_sent_again(ground: Ground) -> None:
    items = [waypoint(1.0, 0.0, 2.0), waypoint(2.0, 0.0, 2.0)]
    ground.upload(items)
    assert ack_type(ground.item(items[1], 1)) == mavlink.MAV_MISSION_ACCEPTED


def test_another_partner_cannot_interleave_an_upload(ground: Ground, commander: Commander) -> None:
    ground.count(2)
    other = Link(gcs=(254, 191))
    msg = other.gcs.mission_count_encode(1, 1, 1, 0)
    replies = other.down(ground.protocol.handle(other.vehicle.parse_buffer(msg.pack(other.gcs))[0]))
    assert ack_type(replies) == mavlink.MAV_MISSION_ERROR
    assert ground.protocol.uploading


def test_commander_refusal_becomes_an_error_ack(ground: Ground, commander: Commander) -> None:
    ground.upload([waypoint(1.0, 0.0, 2.0)])
    airborne(commander)
    assert commander.set_mode(FlightMode.MISSION).accepted
    stored = commander.mission
    replies = ground.upload([waypoint(2.0, 0.0, 2.0)])
    assert ack_type(replies) == mavlink.MAV_MISSION_ERROR
    assert texts(replies) == ["Mission rejected: mission in progress"]
    assert commander.mission is stored


def test_plain_mission_request_and_item_are_refused(ground: Ground, commander: Commander) -> None:
    ground.upload(MIXED_MISSION[:2])
    gcs = ground.link.gcs
    [count] = ground.send(gcs.mission_request_list_encode(1, 1, 0))
    assert count.count == 2
    assert ack_type(ground.send(gcs.mission_request_encode(1, 1, 0, 0))) == (
        mavlink.MAV_MISSION_UNSUPPORTED
    )
    [item] = ground.send(gcs.mission_request_int_encode(1, 1, 0, 0))  # the download goes on
    assert item.get_type() == "MISSION_ITEM_INT"
    ground.count(1)
    float_item = gcs.mission_item_encode(1, 1, 0, REL, 16, 0, 1, 0, 1, 0, NAN, 47.4, 8.5, 3, 0)
    assert ack_type(ground.send(float_item)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert ground.protocol.uploading


def test_clear_all_and_count_zero_clear_the_mission(ground: Ground, commander: Commander) -> None:
    ground.upload(MIXED_MISSION)
    replies = ground.send(ground.link.gcs.mission_clear_all_encode(1, 1, 0))
    assert ack_type(replies) == mavlink.MAV_MISSION_ACCEPTED
    assert commander.mission == [] and ground.download() == []
    ground.upload(MIXED_MISSION)
    assert ack_type(ground.count(0)) == mavlink.MAV_MISSION_ACCEPTED
    assert commander.mission == []


@pytest.mark.parametrize(
    "mission_type", [mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY]
)
def test_fence_and_rally_plans_are_unsupported(ground: Ground, mission_type: int) -> None:
    gcs = ground.link.gcs
    for msg in (
        gcs.mission_count_encode(1, 1, 3, mission_type),
        gcs.mission_request_list_encode(1, 1, mission_type),
        gcs.mission_clear_all_encode(1, 1, mission_type),
    ):
        [ack] = ground.send(msg)
        assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, mission_type)


def test_download_requests_out_of_range_or_outside_a_download(ground: Ground) -> None:
    gcs = ground.link.gcs
    ground.upload(MIXED_MISSION[:2])
    assert ground.send(gcs.mission_request_int_encode(1, 1, 0, 0)) == []
    ground.send(gcs.mission_request_list_encode(1, 1, 0))
    assert ack_type(ground.send(gcs.mission_request_int_encode(1, 1, 5, 0))) == (
        mavlink.MAV_MISSION_ERROR
    )


def test_a_silent_download_is_dropped(ground: Ground, clock: FakeClock) -> None:
    gcs = ground.link.gcs
    ground.upload(MIXED_MISSION[:2])
    ground.send(gcs.mission_request_list_encode(1, 1, 0))
    clock.advance(5.0)
    assert ground.protocol.poll() == []
    assert ground.send(gcs.mission_request_int_encode(1, 1, 0, 0)) == []


def test_messages_for_other_systems_are_ignored(ground: Ground) -> None:
    gcs = ground.link.gcs
    assert ground.send(gcs.mission_count_encode(2, 1, 3, 0)) == []
    assert ground.send(gcs.mission_request_list_encode(1, 42, 0)) == []
    assert ground.send(gcs.mission_request_list_encode(1, mavlink.MAV_COMP_ID_MISSIONPLANNER, 0))


def test_mission_current_and_items_reached_follow_the_commander(clock: FakeClock) -> None:
    rover = commander_on_ground(VehicleKind.ROVER)
    ground = Ground(MissionProtocol(rover, GEO, clock))
    ground.upload([waypoint(5.0, 0.0, 0.0, param1=0.0), waypoint(10.0, 0.0, 0.0, param1=0.0)])
    first = ground.link.down(ground.protocol.progress())
    [current] = of_type(first, "MISSION_CURRENT")
    assert (current.seq, current.total) == (0, 2)
    assert current.mission_state == mavlink.MISSION_STATE_NOT_STARTED
    assert ground.protocol.progress() == []
    assert rover.arm().accepted and rover.set_mode(FlightMode.MISSION).accepted
    rover.update(nav(100, (5.0, 0.0, 0.0)))
    progress = ground.link.down(ground.protocol.progress())
    assert [m.seq for m in of_type(progress, "MISSION_ITEM_REACHED")] == [0]
    [current] = of_type(progress, "MISSION_CURRENT")
    active = (1, mavlink.MISSION_STATE_ACTIVE, 1)
    assert (current.seq, current.mission_state, current.mission_mode) == active
    rover.update(nav(200, (10.0, 0.0, 0.0)))
    progress = ground.link.down(ground.protocol.progress())
    assert [m.get_type() for m in progress] == ["MISSION_ITEM_REACHED"]
    done = ground.protocol.mission_current_message()
    assert done.mission_state == mavlink.MISSION_STATE_COMPLETE


def test_no_mission_reports_uint16_max_items(ground: Ground) -> None:
    current = ground.protocol.mission_current_message()
    assert (current.total, current.mission_state) == (0xFFFF, mavlink.MISSION_STATE_NO_MISSION)
