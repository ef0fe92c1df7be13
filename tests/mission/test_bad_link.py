"""`navstack fly` over a bad radio link (delay, jitter, loss, duplication, reordering, each
seeded): it flies on or ends the flight safely, and never sends a setpoint as fresh that
comes from an old observation. (What the link costs in success: bench/link_impairment.py.)"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from autopilot.modes import FlightMode
from mission.bundled import bundled_policy
from mission.impairment import ImpairedLink, Impairment
from mission.link import Message, VehicleLink, mavlink
from mission.offboard import (
    EXIT_FAILSAFE,
    EXIT_GOALS_MISSED,
    EXIT_LINK_LOST,
    EXIT_OK,
    SETPOINT_MAX_AGE_S,
    ControllerSettings,
    OffboardController,
)
from mission.sitl_process import free_udp_port, running_sitl
from policy.policy_file import load_policy

pytestmark = [pytest.mark.sitl, pytest.mark.slow]

SPEEDUP = 2.0
BAD = Impairment(delay_s=0.15, jitter_s=0.03, loss=0.2, duplicate=0.05, reorder=0.05, seed=7)
"""150 ms each way (vehicle time), ±30 ms, a fifth lost, some twice, some overtaken."""
SAFE_ENDS = {EXIT_OK, EXIT_GOALS_MISSED, EXIT_FAILSAFE, EXIT_LINK_LOST}


class SetpointAges:
    """At the proxy: how old each setpoint delivered to the vehicle is, against the newest
    vehicle time the proxy has passed to the controller [s of vehicle time]."""

    def __init__(self, proxy: ImpairedLink) -> None:
        self._codecs = {True: mavlink.MAVLink(None), False: mavlink.MAVLink(None)}
        for codec in self._codecs.values():
            codec.robust_parsing = True
        self.vehicle_ms = 0
        self.ages_s: list[float] = []
        proxy.listeners.append(self._note)

    def _note(self, data: bytes, to_vehicle: bool) -> None:
        for msg in self._codecs[to_vehicle].parse_buffer(data) or []:
            kind = msg.get_type()
            if not to_vehicle and kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
                self.vehicle_ms = max(self.vehicle_ms, int(msg.time_boot_ms))
            elif to_vehicle and kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.ages_s.append((self.vehicle_ms - int(msg.time_boot_ms)) / 1e3)


def _fly(tmp_path: Path, vehicle: str, world: str, start: str, goal: np.ndarray) -> tuple[
    int, list[float], list[Message], ImpairedLink
]:  # fmt: skip
    robot = "aerial" if vehicle == "copter" else "terrestrial"
    policy = load_policy(bundled_policy(robot))
    controller_port = free_udp_port()
    proxy = ImpairedLink(controller_port, BAD.at_speedup(SPEEDUP))
    ages = SetpointAges(proxy)
    heard: list[Message] = []
    try:
        with running_sitl(
            tmp_path, vehicle, world, speedup=f"{SPEEDUP:g}", offboard_port=proxy.port,
            extra=[f"--start={start}"],
        ) as sitl:  # fmt: skip
            ground = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")  # a clean link
            link = VehicleLink(f"udpin:127.0.0.1:{controller_port}")
            listening = threading.Event()
            listening.set()

            def listen() -> None:
                while listening.is_set():
                    ground.pump(0.05)

            ground.listeners.append(heard.append)
            listener = threading.Thread(target=listen, daemon=True)
            listener.start()
            try:
                settings = ControllerSettings(takeoff_alt_m=-float(goal[2]) or 1.5)
                report = OffboardController(link, policy, settings, say=lambda _: None).fly([goal])
                # Whatever the end, the vehicle is left stopped: disarmed, holding or landing.
                listening.clear()
                listener.join(2.0)
                ground.wait(
                    lambda: not ground.armed or ground.mode in (FlightMode.HOLD, FlightMode.LAND),
                    30.0, "the vehicle to stop",
                )  # fmt: skip
            finally:
                listening.clear()
                link.close()
                ground.close()
    finally:
        proxy.close()
    return report.exit_code, ages.ages_s, heard, proxy


def _check(exit_code: int, ages: list[float], proxy: ImpairedLink) -> None:
    assert exit_code in SAFE_ENDS
    both = (proxy.to_controller, proxy.to_vehicle)
    assert all(d.lost > 0 for d in both)
    assert sum(d.duplicated for d in both) > 0 and sum(d.reordered for d in both) > 0
    # The stamp is the vehicle time of the observation behind the setpoint: it is never
    # re-sent past SETPOINT_MAX_AGE_S; the proxy sees the vehicle's time up to one trip of
    # delay and jitter (in vehicle time) ahead of the controller.
    # (A flight the link ended before OFFBOARD, safely, streamed none.)
    trip_s = (BAD.delay_s + BAD.jitter_s + BAD.reorder_s) + 0.1
    assert ages or exit_code != EXIT_OK
    assert max(ages, default=0.0) <= SETPOINT_MAX_AGE_S + trip_s, max(ages)


def test_rover_over_a_bad_link(tmp_path: Path) -> None:
    exit_code, ages, _, proxy = _fly(
        tmp_path, "rover", "terrestrial-train", "-1.8,-1.8", np.array([1.0, -1.8, 0.0])
    )
    _check(exit_code, ages, proxy)


def test_copter_over_a_bad_link(tmp_path: Path) -> None:
    exit_code, ages, heard, proxy = _fly(
        tmp_path, "copter", "aerial-unknown", "-3.0,-3.0", np.array([3.0, -3.0, -1.5])
    )
    _check(exit_code, ages, proxy)
    texts = [str(m.text) for m in heard if m.get_type() == "STATUSTEXT"]
    assert "Crash detected: the motors stopped in flight" not in texts
