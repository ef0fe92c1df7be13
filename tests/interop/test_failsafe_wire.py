"""Failsafe, signing and episode reset, seen from the wire.

- Offboard loss: once the setpoint stream stops, the vehicle leaves OFFBOARD for HOLD
  (PX4: AUTO.LOITER) within COM_OF_LOSS_T + 0.2 s of *sim* time, then lands after
  COM_FAIL_ACT_T. Times are the vehicle's: the last setpoint's is the TIMESYNC answer
  that travelled in its datagram, the mode change's the SYSTEM_TIME (at 100 Hz) that
  follows its STATUSTEXT, and the first HEARTBEAT showing HOLD is bracketed the same way.
- Signing (``--signing-key``): unsigned or wrongly signed commands have no effect; signed
  ones are accepted.
- Episode reset (vendor command 31010): the vehicle is disarmed at the requested pose,
  in the same process, and its clock runs on.
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.interop.harness import NAN, Peer, mavlink, peer, running_sitl

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(120)]

OFFBOARD_MAIN = 6
AUTO_MAIN, LOITER_SUB = 4, 3
COM_OF_LOSS_T = 1.0
COM_FAIL_ACT_T = 5.0
EPISODE_RESET = 31010
POSITION_NED_MASK = 0x09F8  # MAVSDK set_position_ned: position + yaw


class Timeline:
    """Every message of one peer in arrival order, to bracket events by vehicle time."""

    def __init__(self, gcs: Peer) -> None:
        self.events: list[tuple[str, object]] = []
        gcs.on_message.append(lambda msg: self.events.append((msg.get_type(), msg)))

    def after(self, index: int, kind: str) -> tuple[int, object] | None:
        for i in range(index + 1, len(self.events)):
            if self.events[i][0] == kind:
                return i, self.events[i][1]
        return None

    def find(self, condition: object) -> int | None:
        for i, (kind, msg) in enumerate(self.events):
            if condition(kind, msg):  # type: ignore[operator]
                return i
        return None

    def sim_ms_after(self, index: int) -> int | None:
        """time_boot_ms of the first SYSTEM_TIME after event ``index``."""
        found = self.after(index, "SYSTEM_TIME")
        return None if found is None else found[1].time_boot_ms  # type: ignore[attr-defined]


def setpoint_frame(api: Peer, north: float, east: float, down: float) -> bytes:
    msg = api.mav.set_position_target_local_ned_encode(
        0, api.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_NED_MASK,
        north, east, down, 0, 0, 0, 0, 0, 0, 0.0, 0,
    )  # fmt: skip
    frame = bytes(msg.pack(api.mav))
    api.mav.seq = (api.mav.seq + 1) % 256
    return frame


def test_offboard_loss_leaves_offboard_within_com_of_loss_t_sim(tmp_path: Path) -> None:
    with (
        running_sitl(tmp_path, speedup="2", extra=("--start=-2,0",)) as sitl,
        peer(sitl.gcs_port, sitl.sysid) as gcs,
        peer(sitl.offboard_port, sitl.sysid, source_component=191) as api,
    ):
        hover = gcs.take_off()
        gcs.set_interval(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 100.0)

        def stream_until(condition: object, timeout: float) -> None:
            deadline = time.monotonic() + timeout
            while not condition():  # type: ignore[operator]
                assert time.monotonic() < deadline, f"timed out; mode {gcs.mode}"
                api.send_raw(setpoint_frame(api, *hover))
                api.pump(0.01)
                gcs.pump(0.02)

        stream_until(lambda: gcs.time_boot_ms > 0, 5.0)
        start_ms = gcs.time_boot_ms
        stream_until(lambda: gcs.time_boot_ms > start_ms + 300, 5.0)  # a live stream
        ack = gcs.set_mode(OFFBOARD_MAIN)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (ack, gcs.texts[-3:])  # type: ignore[attr-defined]
        stream_until(lambda: gcs.mode == "OFFBOARD", 10.0)  # a HEARTBEAT in OFFBOARD
        stream_until(lambda: gcs.time_boot_ms > start_ms + 1500, 5.0)  # flying it a while
        assert gcs.mode == "OFFBOARD"

        # The last setpoint, with a TIMESYNC request in the same datagram: its answer
        # carries the sim time at which both were handled.
        timeline = Timeline(gcs)
        ts1 = time.time_ns()
        sync = mavlink.MAVLink_timesync_message(0, ts1)
        api.send_raw(setpoint_frame(api, *hover) + bytes(sync.pack(api.mav)))
        answer = api.wait_message("TIMESYNC", 2.0, lambda m: m.ts1 == ts1 and m.tc1 != 0)
        last_setpoint_ms = answer.tc1 / 1e6  # type: ignore[attr-defined]

        # Ask for a HEARTBEAT every few ms of wall time, so the first one showing HOLD
        # is seen within ~50 ms of sim time, not the 1 s of the periodic stream.
        def hold_heartbeat() -> bool:
            gcs.mav.command_long_send(
                gcs.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0
            )
            return gcs.mode == "LOITER"

        gcs.wait(hold_heartbeat, 10.0, "a HEARTBEAT in HOLD")
        gcs.wait(lambda: timeline.events[-1][0] == "SYSTEM_TIME", 2.0, "a SYSTEM_TIME")
        lost = timeline.find(lambda k, m: k == "STATUSTEXT" and "offboard setpoints lost" in m.text)
        first_hold = timeline.find(
            lambda k, m: k == "HEARTBEAT" and (m.custom_mode >> 16) & 0xFF != OFFBOARD_MAIN
        )
        assert lost is not None and first_hold is not None, gcs.texts[-5:]
        hold_hb = timeline.events[first_hold][1]
        assert hold_hb.custom_mode == AUTO_MAIN << 16 | LOITER_SUB << 24  # type: ignore[attr-defined]
        assert hold_hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # type: ignore[attr-defined]
        assert hold_hb.system_status == mavlink.MAV_STATE_CRITICAL  # type: ignore[attr-defined]
        failsafe_ms = timeline.sim_ms_after(lost)
        heartbeat_ms = timeline.sim_ms_after(first_hold)
        assert failsafe_ms is not None and heartbeat_ms is not None
        latency = (failsafe_ms - last_setpoint_ms) / 1e3
        heartbeat_latency = (heartbeat_ms - last_setpoint_ms) / 1e3
        print(
            f"\noffboard loss: failsafe {latency:.3f} s (sim) after the last setpoint, "
            f"first HOLD heartbeat by {heartbeat_latency:.3f} s (COM_OF_LOSS_T {COM_OF_LOSS_T})"
        )
        assert COM_OF_LOSS_T <= latency <= COM_OF_LOSS_T + 0.2
        assert heartbeat_latency <= COM_OF_LOSS_T + 0.2

        # Then, COM_FAIL_ACT_T later, the delayed action: LAND.
        gcs.wait(lambda: "Failsafe: LAND" in gcs.texts, 10.0, "the delayed LAND")
        gcs.wait(lambda: timeline.events[-1][0] == "SYSTEM_TIME", 2.0, "a SYSTEM_TIME")
        land = timeline.find(lambda k, m: k == "STATUSTEXT" and m.text == "Failsafe: LAND")
        land_ms = timeline.sim_ms_after(land)  # type: ignore[arg-type]
        assert land_ms is not None
        delay = (land_ms - failsafe_ms) / 1e3
        print(f"offboard loss: LAND {delay:.3f} s (sim) after HOLD (COM_FAIL_ACT_T 5)")
        # (Both ends are read to the 10 ms SYSTEM_TIME grid.)
        assert COM_FAIL_ACT_T - 0.02 <= delay <= COM_FAIL_ACT_T + 0.1
        gcs.wait(lambda: gcs.fresh_heartbeat() and gcs.mode == "LAND", 5.0, "LAND heartbeat")
        lp = gcs.last["LOCAL_POSITION_NED"]  # it held its place throughout (estimate noise)
        assert math.dist((lp.x, lp.y), hover[:2]) < 1.0  # type: ignore[attr-defined]


@pytest.fixture
def key_file(tmp_path: Path) -> tuple[bytes, Path]:
    key = secrets.token_bytes(32)
    path = tmp_path / "signing.key"
    path.write_text(key.hex() + "\n")  # the 64-hex form, with a newline
    return key, path


@pytest.fixture
def signed_sitl(tmp_path: Path, key_file: tuple[bytes, Path]) -> Iterator[tuple[object, bytes]]:
    key, path = key_file
    with running_sitl(tmp_path, speedup="4", extra=("--signing-key", str(path))) as sitl:
        yield sitl, key


def refused(gcs: Peer, *params: float) -> bool:
    """True when the arm/disarm command gets no ACCEPTED answer at all."""
    try:
        ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, *params, timeout=0.5)
    except AssertionError:
        return True  # no ACK: the frame was dropped
    return ack.result != mavlink.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]


def test_signing_refuses_unsigned_and_accepts_signed(signed_sitl: tuple[object, bytes]) -> None:
    sitl, key = signed_sitl
    with peer(sitl.gcs_port, sitl.sysid) as gcs:  # type: ignore[attr-defined]
        # The vehicle signs what it sends (MAVLINK_IFLAG_SIGNED; unverified without a key).
        assert gcs.last["HEARTBEAT"].get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED  # type: ignore[attr-defined]
        gcs.wait_armable()
        # Unsigned: no ACK, no effect.
        assert refused(gcs, 1)
        assert gcs.fresh_heartbeat() and gcs.armed is False
        # Unsigned parameter reads are allowed; an unsigned PARAM_SET is dropped.
        gcs.mav.param_set_send(gcs.sysid, 1, b"MPC_XY_P", 1.7, mavlink.MAV_PARAM_TYPE_REAL32)
        gcs.mav.param_request_read_send(gcs.sysid, 1, b"MPC_XY_P", -1)
        value = gcs.wait_message("PARAM_VALUE", 3.0, lambda m: m.param_id == "MPC_XY_P")
        assert value.param_value != pytest.approx(1.7)  # type: ignore[attr-defined]
        # Signed with the wrong key: the same. (This peer still reads the vehicle's frames,
        # whose signatures it cannot check, so a missing ACK means a dropped command.)
        gcs.conn.setup_signing(
            secrets.token_bytes(32), sign_outgoing=True, allow_unsigned_callback=lambda *_: True
        )
        assert refused(gcs, 1)
        assert gcs.fresh_heartbeat() and gcs.armed is False
        # Signed with the vehicle's key: accepted, and the vehicle arms (then disarms).
        gcs.conn.setup_signing(key, sign_outgoing=True)
        ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack  # type: ignore[attr-defined]
        gcs.wait(lambda: gcs.fresh_heartbeat() and gcs.armed, 3.0, "armed")
        assert gcs.fresh_heartbeat().get_signed()  # verified with our key  # type: ignore[attr-defined]
        ack = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack  # type: ignore[attr-defined]
        gcs.wait(lambda: gcs.fresh_heartbeat() and gcs.armed is False, 3.0, "disarmed")
        print("\nsigning: unsigned and wrong-key arm dropped, signed arm/disarm accepted")


def reset(gcs: Peer, north: float, east: float, yaw: float, seed: float) -> object:
    return gcs.command(EPISODE_RESET, north, east, NAN, yaw, seed, 0, 0)


def settled_pose(gcs: Peer) -> tuple[float, float, float, float]:
    gcs.wait_settled(0.05, 5.0)
    lp, att = gcs.last["LOCAL_POSITION_NED"], gcs.last["ATTITUDE"]
    return lp.x, lp.y, lp.z, att.yaw  # type: ignore[attr-defined]


def test_episode_reset_puts_the_vehicle_at_the_pose_in_the_same_process(tmp_path: Path) -> None:
    with (
        running_sitl(tmp_path, speedup="4", extra=("--start=-3,0",)) as sitl,
        peer(sitl.gcs_port, sitl.sysid) as gcs,
    ):
        pid = sitl.process.pid
        gcs.take_off()
        before_ms = gcs.time_boot_ms
        ack = reset(gcs, 1.5, -3.0, math.pi / 2, 7)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (ack, gcs.texts[-3:])  # type: ignore[attr-defined]
        gcs.wait(lambda: gcs.fresh_heartbeat() and gcs.armed is False, 3.0, "disarmed")
        first_ms = gcs.wait_message("LOCAL_POSITION_NED", 2.0).time_boot_ms  # type: ignore[attr-defined]
        north, east, down, yaw = settled_pose(gcs)
        print(
            f"\nepisode reset: at ({north:.2f}, {east:.2f}, {down:.2f}) yaw {yaw:.2f}, "
            f"clock {before_ms} -> {first_ms} ms"
        )
        assert first_ms > before_ms  # the clock ran on: no restart
        assert math.dist((north, east), (1.5, -3.0)) < 0.3
        assert abs(down) < 0.3
        assert abs(math.remainder(yaw - math.pi / 2, math.tau)) < 0.1

        # Into an obstacle: refused, and nothing moves.
        ack = reset(gcs, 2.0, 2.0, 0.0, NAN)
        assert ack.result == mavlink.MAV_RESULT_DENIED  # type: ignore[attr-defined]
        assert math.dist(settled_pose(gcs)[:2], (north, east)) < 0.2
        # NaN samples a spawn from the seed: the same seed, the same place.
        spawns = []
        for _ in range(2):
            ack = reset(gcs, NAN, NAN, NAN, 11)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]
            gcs.wait_message("LOCAL_POSITION_NED", 2.0)
            spawns.append(settled_pose(gcs))
        assert math.dist(spawns[0][:2], spawns[1][:2]) < 0.1
        assert max(abs(spawns[0][0]), abs(spawns[0][1])) < 5.0
        # Still the same process, still streaming, the clock still increasing.
        assert sitl.process.poll() is None and sitl.process.pid == pid
        assert sitl.output().count("navstack sitl:") == 1
        assert gcs.wait_message("LOCAL_POSITION_NED", 2.0).time_boot_ms > first_ms  # type: ignore[attr-defined]
