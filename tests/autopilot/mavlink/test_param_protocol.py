"""The PARAM protocol on real frames: list, read, set, PX4's bytewise integers."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import pytest

from autopilot.commander import CommanderParams
from autopilot.flight_tasks import NavigatorParams
from autopilot.mavlink import mavlink
from autopilot.mavlink.params import ParamProtocol, decode_value, encode_value
from autopilot.params import ParameterRegistry, check_params, param
from tests.autopilot.mavlink import Link, f32, of_type, texts


@dataclass(frozen=True)
class Switches:
    enabled: bool = param(True, unit="", doc="A switch.", name="TST_EN")
    wide: int = param(7, unit="", min=-(2**31), max=2**31 - 1, doc="Any int32.", name="TST_WIDE")

    def __post_init__(self) -> None:
        check_params(self)


@pytest.fixture
def registry() -> ParameterRegistry:
    registry = ParameterRegistry()
    registry.add(CommanderParams())
    registry.add(NavigatorParams())
    registry.add(Switches())
    return registry


@pytest.fixture
def link() -> Link:
    return Link()


def value_of(registry: ParameterRegistry, msg: object) -> float:
    name = msg.param_id  # type: ignore[attr-defined]
    return decode_value(registry.kind(name), msg.param_value)  # type: ignore[attr-defined]


def test_list_is_complete_with_index_and_count_and_paced(
    registry: ParameterRegistry, link: Link
) -> None:
    protocol = ParamProtocol(registry, per_poll=5)
    assert protocol.handle(link.up(link.gcs.param_request_list_encode(1, 1))) == []
    assert protocol.pending == len(registry)
    received = []
    while protocol.pending:
        batch = link.down(protocol.poll())
        assert 1 <= len(batch) <= 5
        received += batch
    assert protocol.poll() == []
    assert [m.param_index for m in received] == list(range(len(registry)))
    assert {m.param_count for m in received} == {len(registry)}
    assert [m.param_id for m in received] == registry.names()
    for m in received:
        assert value_of(registry, m) == f32(registry.value(m.param_id))


def test_a_new_list_request_restarts_the_stream(registry: ParameterRegistry, link: Link) -> None:
    protocol = ParamProtocol(registry, per_poll=3)
    protocol.handle(link.up(link.gcs.param_request_list_encode(1, 0)))
    protocol.poll()
    protocol.handle(link.up(link.gcs.param_request_list_encode(1, 0)))
    assert protocol.pending == len(registry)
    assert link.down(protocol.poll())[0].param_index == 0


def test_read_by_name_and_by_index(registry: ParameterRegistry, link: Link) -> None:
    protocol = ParamProtocol(registry)
    by_name = link.down(
        protocol.handle(link.up(link.gcs.param_request_read_encode(1, 1, b"NAV_ACC_RAD", -1)))
    )
    index = registry.names().index("NAV_ACC_RAD")
    assert [(m.param_id, m.param_index) for m in by_name] == [("NAV_ACC_RAD", index)]
    assert by_name[0].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert by_name[0].param_value == pytest.approx(0.3)
    by_index = link.down(
        protocol.handle(link.up(link.gcs.param_request_read_encode(1, 1, b"", index)))
    )
    assert [m.param_id for m in by_index] == ["NAV_ACC_RAD"]


def test_unknown_names_are_ignored_as_px4_does(registry: ParameterRegistry, link: Link) -> None:
    protocol = ParamProtocol(registry)
    assert protocol.handle(link.up(link.gcs.param_request_read_encode(1, 1, b"NOPE", -1))) == []
    unknown_index = link.down(
        protocol.handle(link.up(link.gcs.param_request_read_encode(1, 1, b"", 999)))
    )
    assert texts(unknown_index) == ["[pm] unknown param ID: 999"]
    set_unknown = link.down(
        protocol.handle(link.up(link.gcs.param_set_encode(1, 1, b"NOPE", 1.0, 9)))
    )
    assert of_type(set_unknown, "PARAM_VALUE") == []
    assert texts(set_unknown) == ["[pm] unknown param: NOPE"]


def test_accepted_set_answers_the_new_value(registry: ParameterRegistry, link: Link) -> None:
    protocol = ParamProtocol(registry)
    reply = link.down(
        protocol.handle(
            link.up(
                link.gcs.param_set_encode(
                    1, 1, b"MPC_LAND_SPEED", 1.25, mavlink.MAV_PARAM_TYPE_REAL32
                )
            )
        )
    )
    assert [(m.get_type(), m.param_id, m.param_value) for m in reply] == [
        ("PARAM_VALUE", "MPC_LAND_SPEED", 1.25)
    ]
    assert registry.value("MPC_LAND_SPEED") == 1.25


@pytest.mark.parametrize(
    ("name", "value", "param_type", "reason"),
    [
        ("MPC_LAND_SPEED", 9.0, mavlink.MAV_PARAM_TYPE_REAL32, "above its maximum"),
        ("MPC_LAND_SPEED", float("nan"), mavlink.MAV_PARAM_TYPE_REAL32, "not a finite number"),
        ("GF_ACTION", encode_value(int, 9)[0], mavlink.MAV_PARAM_TYPE_INT32, "above its maximum"),
        ("GF_ACTION", 3.0, mavlink.MAV_PARAM_TYPE_REAL32, "sent as MAV_PARAM_TYPE 9"),
        ("TST_EN", encode_value(int, 2)[0], mavlink.MAV_PARAM_TYPE_INT32, "must be 0 or 1"),
    ],
)
def test_refused_set_answers_the_unchanged_value_and_why(
    registry: ParameterRegistry,
    link: Link,
    name: str,
    value: float,
    param_type: int,
    reason: str,
) -> None:
    protocol = ParamProtocol(registry)
    before = registry.value(name)
    reply = link.down(
        protocol.handle(link.up(link.gcs.param_set_encode(1, 1, name.encode(), value, param_type)))
    )
    [answer] = of_type(reply, "PARAM_VALUE")
    assert answer.param_id == name and value_of(registry, answer) == f32(before)
    assert registry.value(name) == before
    [text] = texts(reply)
    assert reason in text


@pytest.mark.parametrize("value", [0, 1, -1, 4, 123_456_789, 2**31 - 1, -(2**31), 0x7F800000])
def test_int32_bytewise_encoding_round_trips_through_frames(
    registry: ParameterRegistry, link: Link, value: int
) -> None:
    protocol = ParamProtocol(registry)
    as_float, param_type = encode_value(int, value)
    assert param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", as_float) == struct.pack("<i", value)
    set_msg = link.gcs.param_set_encode(1, 1, b"TST_WIDE", as_float, param_type)
    [answer] = link.down(protocol.handle(link.up(set_msg)))
    assert registry.value("TST_WIDE") == value
    assert answer.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", answer.param_value))[0] == value


def test_integers_and_booleans_are_int32_on_the_wire(
    registry: ParameterRegistry, link: Link
) -> None:
    protocol = ParamProtocol(registry)
    for name, value in (("GF_ACTION", 3), ("TST_EN", 0)):
        wire, param_type = encode_value(registry.kind(name), value)
        [answer] = link.down(
            protocol.handle(
                link.up(link.gcs.param_set_encode(1, 1, name.encode(), wire, param_type))
            )
        )
        assert answer.param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert value_of(registry, answer) == value
    assert registry.value("GF_ACTION") == 3 and registry.value("TST_EN") is False


def test_sixteen_character_names_travel_without_terminator(link: Link) -> None:
    @dataclass(frozen=True)
    class Long:
        gain: float = param(1.0, unit="", doc="A gain.", name="ABCDEFGHIJKLMNOP")

    registry = ParameterRegistry()
    registry.add(Long())
    protocol = ParamProtocol(registry)
    [answer] = link.down(
        protocol.handle(link.up(link.gcs.param_request_read_encode(1, 1, b"ABCDEFGHIJKLMNOP", -1)))
    )
    assert answer.param_id == "ABCDEFGHIJKLMNOP"


@pytest.mark.parametrize(
    ("system", "component", "answered"), [(1, 1, True), (1, 0, True), (2, 1, False), (1, 50, False)]
)
def test_only_messages_for_this_vehicle_are_answered(
    registry: ParameterRegistry, link: Link, system: int, component: int, answered: bool
) -> None:
    protocol = ParamProtocol(registry)
    read = link.gcs.param_request_read_encode(system, component, b"NAV_ACC_RAD", -1)
    assert bool(protocol.handle(link.up(read))) is answered
    protocol.handle(link.up(link.gcs.param_request_list_encode(system, component)))
    assert bool(protocol.pending) is answered
