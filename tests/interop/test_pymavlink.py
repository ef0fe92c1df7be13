"""pymavlink against a real `navstack sitl`: parameters, missions and the telemetry log.

What a pymavlink script (or a ground station built on it) relies on: the parameter list
is complete and consistent with the vehicle's registry, a PARAM_SET round-trips with
PX4's bytewise integer encoding, a mission downloads exactly as it was uploaded, and the
``.tlog`` written with ``--tlog`` decodes with pymavlink and holds both directions.
"""

from __future__ import annotations

import contextlib
import json
import struct
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.interop.harness import (
    NAN,
    ParamInfo,
    Peer,
    Sitl,
    bytewise_int,
    copter_registry,
    fetch_params,
    mavlink,
    mavutil,
    peer,
    running_sitl,
)

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def as_float_bytes(value: int) -> float:
    """An int32 in the float field, bytewise (PX4's encoding)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sitl]:
    with running_sitl(tmp_path_factory.mktemp("pymavlink"), speedup="4") as running:
        yield running


@pytest.fixture(scope="module")
def registry() -> dict[str, ParamInfo]:
    """The copter's parameters at their defaults, built before a test's peer connects:
    the first build in a process takes seconds, in which the vehicle's telemetry would
    fill the peer's unread socket and the answers that follow would be dropped."""
    return copter_registry()


@pytest.fixture
def gcs(sitl: Sitl, registry: dict[str, ParamInfo]) -> Iterator[Peer]:
    with peer(sitl.gcs_port, sitl.sysid) as p:
        yield p


def param_set(gcs: Peer, name: str, value: float, param_type: int) -> object:
    """PARAM_SET; the PARAM_VALUE that answers it."""
    gcs.mav.param_set_send(gcs.sysid, 1, name.encode(), value, param_type)
    return gcs.wait_message(
        "PARAM_VALUE", 3.0, lambda m: m.param_id == name and m.param_index != 65535
    )


def param_read(gcs: Peer, name: str = "", index: int = -1) -> object:
    gcs.mav.param_request_read_send(gcs.sysid, 1, name.encode(), index)
    return gcs.wait_message(
        "PARAM_VALUE", 3.0, lambda m: (m.param_id == name) if name else m.param_index == index
    )


def test_parameter_list_is_complete_and_matches_the_registry(
    gcs: Peer, registry: dict[str, ParamInfo]
) -> None:
    expected = registry
    values = fetch_params(gcs)
    counts = {m.param_count for m in values.values()}  # type: ignore[attr-defined]
    names = [values[i].param_id for i in sorted(values)]  # type: ignore[attr-defined]
    print(f"\nparameters: {len(values)} PARAM_VALUEs, param_count {counts}")
    assert counts == {len(expected)}
    assert sorted(values) == list(range(len(expected)))
    assert len(set(names)) == len(names)
    assert names == list(expected)
    ints = 0
    for index, name in enumerate(names):
        msg = values[index]
        kind, value = expected[name].kind, expected[name].value
        if kind is float:
            assert msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32, name  # type: ignore[attr-defined]
            assert msg.param_value == f32(value), name  # type: ignore[attr-defined]
        else:
            ints += 1
            assert msg.param_type == mavlink.MAV_PARAM_TYPE_INT32, name  # type: ignore[attr-defined]
            assert bytewise_int(msg.param_value) == int(value), name  # type: ignore[attr-defined]
    print(f"parameters: {ints} integer (bytewise INT32), {len(names) - ints} REAL32")


@contextlib.contextmanager
def restored(gcs: Peer, names: list[str]) -> Iterator[None]:
    """Set the parameters ``names`` back to their values before the block: the vehicle is
    the module's, and the other tests read its parameter list."""
    before = {name: param_read(gcs, name) for name in names}
    yield
    for name, value in before.items():
        answer = param_set(gcs, name, value.param_value, value.param_type)  # type: ignore[attr-defined]
        assert answer.param_value == value.param_value, name  # type: ignore[attr-defined]


def test_param_set_round_trips_float_and_bytewise_int(
    sitl: Sitl, gcs: Peer, registry: dict[str, ParamInfo]
) -> None:
    booleans = [n for n, p in registry.items() if p.kind is bool]
    with restored(gcs, ["MPC_XY_P", "COM_OBL_RC_ACT", *booleans[:1]]):
        param_set_round_trips(sitl, gcs, booleans[:1])


def param_set_round_trips(sitl: Sitl, gcs: Peer, booleans: list[str]) -> None:
    """The checks of the test above, on the parameters it restores afterwards."""
    real32, int32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
    # A float parameter.
    answer = param_set(gcs, "MPC_XY_P", 1.2, real32)
    assert (answer.param_type, answer.param_value) == (real32, f32(1.2))  # type: ignore[attr-defined]
    assert param_read(gcs, "MPC_XY_P").param_value == f32(1.2)  # type: ignore[attr-defined]
    # An integer parameter, its int32 bytes in the float field (PX4's bytewise encoding).
    answer = param_set(gcs, "COM_OBL_RC_ACT", as_float_bytes(2), int32)
    assert answer.param_type == int32  # type: ignore[attr-defined]
    assert bytewise_int(answer.param_value) == 2  # type: ignore[attr-defined]
    by_index = param_read(gcs, index=answer.param_index)  # type: ignore[attr-defined]
    assert by_index.param_id == "COM_OBL_RC_ACT"  # type: ignore[attr-defined]
    assert bytewise_int(by_index.param_value) == 2  # type: ignore[attr-defined]
    # Refused: an int sent as a float (PX4 would misread the bytes), and out of range;
    # each is answered with the unchanged value and says why.
    answer = param_set(gcs, "COM_OBL_RC_ACT", 3.0, real32)
    assert bytewise_int(answer.param_value) == 2  # type: ignore[attr-defined]
    answer = param_set(gcs, "COM_OBL_RC_ACT", as_float_bytes(99), int32)
    assert bytewise_int(answer.param_value) == 2  # type: ignore[attr-defined]
    answer = param_set(gcs, "MPC_XY_P", NAN, real32)
    assert answer.param_value == f32(1.2)  # type: ignore[attr-defined]
    gcs.wait(lambda: sum("Param:" in t for t in gcs.texts) >= 3, 3.0, "3 refusal texts")
    # A boolean parameter, if the vehicle has one: INT32 too, 0 or 1 only.
    for name in booleans:
        flipped = 0 if param_read(gcs, name).param_value != 0 else 1  # type: ignore[attr-defined]
        answer = param_set(gcs, name, as_float_bytes(flipped), int32)
        assert bytewise_int(answer.param_value) == flipped  # type: ignore[attr-defined]
        answer = param_set(gcs, name, as_float_bytes(2), int32)
        assert bytewise_int(answer.param_value) == flipped, name  # type: ignore[attr-defined]
    # Accepted values persist in the instance's parameter file.
    stored = json.loads((sitl.log.parent / f"params-{sitl.instance}.json").read_text())
    assert stored["MPC_XY_P"] == pytest.approx(1.2)
    assert stored["COM_OBL_RC_ACT"] == 2
    print(f"\nparam set: MPC_XY_P 1.2 (REAL32), COM_OBL_RC_ACT 2 (INT32 bytewise), {booleans}")


# Mission items in every frame navstack takes, with the parameters it keeps.
HOME_LAT, HOME_LON = 47.397742, 8.545594  # navstack's default GeoReference (PX4's Zurich)


def mission_items(target: int) -> list[object]:
    f = mavlink

    def item(
        seq: int, frame: int, command: int, p: tuple[float, ...], x: int, y: int, z: float
    ) -> object:
        return f.MAVLink_mission_item_int_message(
            target, 1, seq, frame, command, 0, 1, *p, x, y, z, f.MAV_MISSION_TYPE_MISSION
        )

    lat, lon = round(HOME_LAT * 1e7), round(HOME_LON * 1e7)
    rel, amsl = f.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, f.MAV_FRAME_GLOBAL_INT
    return [
        item(0, rel, f.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN), 0, 0, 2.5),
        item(1, rel, f.MAV_CMD_NAV_WAYPOINT, (1.5, 0.4, 0, 90), lat + 180, lon, 2.5),
        item(2, f.MAV_FRAME_LOCAL_NED, f.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), 15000, -5000, -3.0),
        item(3, amsl, f.MAV_CMD_NAV_LOITER_TIME, (2.0, 0, 0, -45), lat, lon - 300, 491.25),
        item(4, f.MAV_FRAME_MISSION, f.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0), 0, 0, 0),
        item(5, rel, f.MAV_CMD_NAV_LAND, (0, 0, 0, NAN), 0, 0, 0),
    ]


FIELDS = ("frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y")


def same(got: float, sent: float) -> bool:
    """Equal as the wire carries ``sent`` (float fields are float32), NaN equal to NaN."""
    if isinstance(sent, float):
        sent = f32(sent)
    return got == sent or (got != got and sent != sent)


def test_mission_download_equals_upload(gcs: Peer) -> None:
    items = mission_items(gcs.sysid)
    gcs.mav.mission_count_send(gcs.sysid, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + 10
    ack = None
    while ack is None and time.monotonic() < deadline:
        gcs.pump(0.1)
        for msg in [gcs.last.pop("MISSION_REQUEST_INT", None), gcs.last.pop("MISSION_ACK", None)]:
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":  # type: ignore[attr-defined]
                ack = msg
            else:
                gcs.mav.send(items[msg.seq])  # type: ignore[attr-defined]
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED, (ack, gcs.texts[-3:])  # type: ignore[attr-defined]

    gcs.mav.mission_request_list_send(gcs.sysid, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    count = gcs.wait_message("MISSION_COUNT", 3.0).count  # type: ignore[attr-defined]
    assert count == len(items)
    downloaded = []
    for seq in range(count):
        gcs.mav.mission_request_int_send(gcs.sysid, 1, seq, mavlink.MAV_MISSION_TYPE_MISSION)
        downloaded.append(
            gcs.wait_message("MISSION_ITEM_INT", 3.0, lambda m, seq=seq: m.seq == seq)
        )
    gcs.mav.mission_ack_send(gcs.sysid, 1, mavlink.MAV_MISSION_ACCEPTED)
    for sent, got in zip(items, downloaded, strict=True):
        for name in FIELDS:
            assert same(getattr(got, name), getattr(sent, name)), (sent.seq, name, sent, got)  # type: ignore[attr-defined]
        # Altitudes go through the local frame and back: float32-close.
        assert got.z == pytest.approx(sent.z, abs=1e-4), (sent.seq, sent, got)  # type: ignore[attr-defined]
    print(f"\nmission: {count} items uploaded and downloaded identically")


def test_tlog_decodes_and_holds_both_directions(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    received: Counter[str] = Counter()
    started = time.time()
    with (
        running_sitl(tmp_path, speedup="4", extra=("--tlog", str(tlog))) as sitl,
        peer(sitl.gcs_port, sitl.sysid) as gcs,
    ):
        gcs.on_message.append(lambda m: received.update([m.get_type()]))
        gcs.wait(lambda: gcs.time_boot_ms > 3000, 10.0, "3 s of sim time with an estimate")
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]
        # The message leaves in the same service tick as the ACK, so it may have been read
        # in the ACK's pump already: counted by the hook above, not waited for from now.
        gcs.wait(lambda: received["AUTOPILOT_VERSION"], 3.0, "AUTOPILOT_VERSION")
        param_read(gcs, "MPC_XY_P")
        gcs.pump(0.2)
    ended = time.time()

    log = mavutil.mavlink_connection(str(tlog))
    by_source: Counter[tuple[int, str]] = Counter()
    stamps = []
    while (msg := log.recv_match()) is not None:
        if msg.get_type() == "BAD_DATA":
            continue
        by_source[(msg.get_srcSystem(), msg.get_type())] += 1
        stamps.append(msg._timestamp)
    down = {kind: n for (src, kind), n in by_source.items() if src == sitl.sysid}
    up = {kind: n for (src, kind), n in by_source.items() if src == 255}
    print(
        f"\ntlog: {len(stamps)} frames, {sum(down.values())} from the vehicle (both links), "
        f"{sum(up.values())} to it: {up}; this peer received {received.total()}"
    )
    assert {"HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ"} <= set(up)
    assert {"HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION", "PARAM_VALUE"} <= set(down)
    assert {"LOCAL_POSITION_NED", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT"} <= set(down)
    # Everything this peer received is in the log (which has the other link's copy too).
    for kind, n in received.items():
        assert down.get(kind, 0) >= n, kind
    assert stamps == sorted(stamps)
    assert started - 1 <= stamps[0] and stamps[-1] <= ended + 1

    # The stock log dumper reads it too.
    dump = subprocess.run(
        [str(Path(sys.executable).parent / "mavlogdump.py"), "--types", "COMMAND_*", str(tlog)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "COMMAND_LONG" in dump.stdout and "COMMAND_ACK" in dump.stdout
