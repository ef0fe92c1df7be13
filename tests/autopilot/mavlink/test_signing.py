"""MAVLink 2 signing of the vehicle's link: what gets through unsigned, what is counted."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.geodesy import GeoReference
from autopilot.mavlink.commands import CommandProtocol
from autopilot.mavlink.missions import MissionProtocol
from autopilot.mavlink.signing import LinkSigning, load_key, parse_key
from autopilot.mavlink.streams import StreamScheduler
from tests.autopilot.mavlink import FakeClock, Link, commander_on_ground

KEY = bytes(range(32))
NOW = 1_750_000_000.0
GEO = GeoReference()


class SignedVehicle:
    """A vehicle whose link is signed, and a ground station with or without the key."""

    def __init__(self, ground_key: bytes | None) -> None:
        self.commander = commander_on_ground()
        missions = MissionProtocol(self.commander, GEO, FakeClock())
        self.commands = CommandProtocol(self.commander, StreamScheduler(), missions, GEO)
        self.link = Link()
        self.signing = LinkSigning(KEY, wall_clock=lambda: NOW)
        self.signing.configure(self.link.vehicle)
        if ground_key is not None:
            LinkSigning(ground_key, link_id=3, wall_clock=lambda: NOW).configure(self.link.gcs)

    def receive(self, msg: object) -> list[object]:
        """What the vehicle's parser makes of a frame from the ground station."""
        return self.link.vehicle.parse_buffer(msg.pack(self.link.gcs)) or []  # type: ignore[attr-defined]

    def arm(self) -> list[object]:
        msg = self.link.gcs.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        replies = []
        for decoded in self.receive(msg):
            if decoded.get_type() != "BAD_DATA":  # type: ignore[attr-defined]
                replies += self.commands.handle(decoded)
        return replies


def test_unsigned_arm_is_rejected_and_counted() -> None:
    vehicle = SignedVehicle(ground_key=None)
    assert vehicle.arm() == []
    assert not vehicle.commander.armed
    assert vehicle.signing.rejected == {"COMMAND_LONG": 1}
    assert vehicle.signing.rejected_total == 1


def test_signed_arm_is_accepted_and_the_answer_is_signed() -> None:
    vehicle = SignedVehicle(ground_key=KEY)
    [ack] = vehicle.arm()
    assert vehicle.commander.armed and vehicle.signing.rejected_total == 0
    [decoded] = vehicle.link.down([ack])
    assert decoded.get_type() == "COMMAND_ACK"
    assert decoded.get_signed() and vehicle.link.gcs.signing.goodsig_count == 1


def test_a_wrong_key_is_rejected_like_no_signature() -> None:
    vehicle = SignedVehicle(ground_key=bytes(32))
    assert vehicle.arm() == []
    assert not vehicle.commander.armed
    assert vehicle.signing.rejected == {"COMMAND_LONG": 1}
    assert vehicle.link.vehicle.signing.badsig_count == 1


@pytest.mark.parametrize(
    ("name", "allowed"),
    [
        ("HEARTBEAT", True),
        ("PARAM_REQUEST_LIST", True),
        ("MISSION_REQUEST_LIST", True),
        ("PARAM_SET", False),
        ("MISSION_COUNT", False),
        ("MISSION_CLEAR_ALL", False),
        ("SET_MODE", False),
        ("SET_POSITION_TARGET_LOCAL_NED", False),
    ],
)
def test_only_harmless_messages_pass_unsigned(name: str, allowed: bool) -> None:
    vehicle = SignedVehicle(ground_key=None)
    gcs = vehicle.link.gcs
    messages = {
        "HEARTBEAT": gcs.heartbeat_encode(6, 8, 0, 0, 0),
        "PARAM_REQUEST_LIST": gcs.param_request_list_encode(1, 1),
        "MISSION_REQUEST_LIST": gcs.mission_request_list_encode(1, 1, 0),
        "PARAM_SET": gcs.param_set_encode(1, 1, b"GF_ACTION", 0.0, 6),
        "MISSION_COUNT": gcs.mission_count_encode(1, 1, 1, 0),
        "MISSION_CLEAR_ALL": gcs.mission_clear_all_encode(1, 1, 0),
        "SET_MODE": gcs.set_mode_encode(1, 1, 0),
        "SET_POSITION_TARGET_LOCAL_NED": gcs.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        ),
    }
    [decoded] = vehicle.receive(messages[name])
    assert (decoded.get_type() == name) is allowed  # type: ignore[attr-defined]
    assert vehicle.signing.rejected == ({} if allowed else {name: 1})


def test_key_files_hold_raw_bytes_or_hex(tmp_path: Path) -> None:
    raw, hexed, bad = tmp_path / "raw.key", tmp_path / "hex.key", tmp_path / "bad.key"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex().upper() + "\n")
    bad.write_text("not a key\n")
    assert load_key(raw) == load_key(hexed) == KEY
    with pytest.raises(ValueError, match=r"bad.key: a signing key is 32 raw bytes or 64 hex"):
        load_key(bad)
    with pytest.raises(ValueError, match="signing key"):
        parse_key(b"z" * 64)
    with pytest.raises(ValueError, match="link id"):
        LinkSigning(KEY, link_id=256)


def test_timestamps_count_10_us_since_2015() -> None:
    assert LinkSigning(KEY, wall_clock=lambda: 1420070400.0 + 1.5).timestamp() == 150_000
    link = Link()
    LinkSigning(KEY, wall_clock=lambda: NOW).configure(link.vehicle)
    assert link.vehicle.signing.sign_outgoing and link.vehicle.signing.secret_key == KEY
    assert link.vehicle.signing.timestamp == round((NOW - 1420070400.0) * 100_000)
