"""The offboard controller when things go wrong mid-goal: a link that goes silent (the
vehicle's own failsafe acts, the controller waits, takes OFFBOARD again and finishes the
goal, or gives up when it does not come back) and Ctrl-C (the rover is left holding)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from autopilot.modes import FlightMode
from mission.bundled import bundled_policy
from mission.impairment import ImpairedLink, Impairment
from mission.link import Message, VehicleLink, flight_mode, mavlink
from mission.offboard import (
    EXIT_INTERRUPTED,
    EXIT_LINK_LOST,
    EXIT_OK,
    ControllerSettings,
    OffboardController,
)
from mission.sitl_process import free_udp_port, running_sitl
from policy.policy_file import load_policy

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


def setpoints_to_vehicle(proxy: ImpairedLink) -> list[Message]:
    """Every SET_POSITION_TARGET_LOCAL_NED the proxy delivers to the vehicle, as it goes."""
    codec = mavlink.MAVLink(None)
    codec.robust_parsing = True
    seen: list[Message] = []

    def note(data: bytes, to_vehicle: bool) -> None:
        if to_vehicle:
            for msg in codec.parse_buffer(data) or []:
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    seen.append(msg)

    proxy.listeners.append(note)
    return seen


def test_rover_rides_out_a_lost_link(tmp_path: Path) -> None:
    """The radio goes quiet for 2.5 s mid-goal: the vehicle holds on its own, the controller
    takes OFFBOARD back and reaches the goal; the setpoint it was streaming before the
    outage is never sent again (it comes from an observation 5 s old): what goes first
    after the outage is a stop."""
    policy = load_policy(bundled_policy("terrestrial"))
    controller_port = free_udp_port()
    proxy = ImpairedLink(controller_port, Impairment())
    setpoints = setpoints_to_vehicle(proxy)
    modes: list[FlightMode | None] = []
    outage_s = 2.5
    cut_at: list[int] = []
    cut_started_s: list[float] = []
    try:
        with running_sitl(
            tmp_path,
            "rover",
            "terrestrial-train",
            speedup="2",
            offboard_port=proxy.port,
            extra=["--start=-1.8,-1.8"],
        ) as sitl:
            link = VehicleLink(f"udpin:127.0.0.1:{controller_port}")

            def cut() -> None:
                cut_at.append(len(setpoints))
                cut_started_s.append(time.monotonic())
                proxy.cut(outage_s)

            def watch(msg: Message) -> None:
                if msg.get_type() == "HEARTBEAT":
                    mode = flight_mode(msg)
                    if mode is FlightMode.OFFBOARD and FlightMode.OFFBOARD not in modes:
                        # One second of driving, then the radio goes quiet.
                        threading.Timer(1.0, cut).start()
                    if not modes or modes[-1] is not mode:
                        modes.append(mode)

            link.listeners.append(watch)
            said: list[str] = []
            settings = ControllerSettings(link_timeout_s=1.0, reconnect_s=20.0)
            try:
                report = OffboardController(link, policy, settings, say=said.append).fly(
                    [np.array([1.0, -1.8, 0.0])]
                )
            finally:
                link.close()
            assert sitl.process.poll() is None
    finally:
        proxy.close()
    # Hearing nothing, the controller (paced on the vehicle's clock) sent nothing to lose,
    # but for the answer to what it heard just before the cut (a loaded machine can hold
    # that back a few tens of milliseconds).
    assert proxy.to_controller.lost > 0
    late = [t - cut_started_s[0] for t in proxy.to_vehicle.lost_at if t > cut_started_s[0] + 0.2]
    assert not late, late
    assert report.exit_code == EXIT_OK, (report.reason, said)
    assert report.goals[0].outcome == "reached"
    assert any(line.startswith("link lost") for line in said), said
    assert "link back; the vehicle is in HOLD; taking OFFBOARD again" in said, said
    # The vehicle acted on its own while the controller was gone: it left OFFBOARD (PX4's
    # offboard-loss failsafe) and was taken back to it once the link returned.
    first = modes.index(FlightMode.OFFBOARD)
    after = modes[first + 1 :]
    assert after and after[0] is not FlightMode.OFFBOARD, modes
    assert FlightMode.OFFBOARD in after, modes
    # Driving before the cut; the first setpoint through after it is a stop.
    before, resumed = setpoints[: cut_at[0]], setpoints[cut_at[0] :]
    assert before and max(abs(m.vx) for m in before) > 0.05
    assert resumed[0].vx == 0.0 and resumed[0].yaw_rate == 0.0, resumed[0]


def test_a_link_lost_for_good_ends_the_flight(tmp_path: Path) -> None:
    """The radio goes quiet mid-goal and stays quiet: the vehicle holds on its own (its
    offboard-loss failsafe, seen on a ground station's clean link), and the controller
    gives up after ``reconnect_s``: exit 4."""
    policy = load_policy(bundled_policy("terrestrial"))
    controller_port = free_udp_port()
    proxy = ImpairedLink(controller_port, Impairment())
    try:
        with running_sitl(
            tmp_path, "rover", "terrestrial-train", speedup="2", offboard_port=proxy.port,
            extra=["--start=-1.8,-1.8"],
        ) as sitl:  # fmt: skip
            ground = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")
            link = VehicleLink(f"udpin:127.0.0.1:{controller_port}")

            def cut_after_offboard(text: str) -> None:
                if text == "in OFFBOARD":
                    threading.Timer(1.0, proxy.cut, (60.0,)).start()

            settings = ControllerSettings(link_timeout_s=1.0, reconnect_s=2.0)
            try:
                ground.wait_heartbeat(30.0)
                report = OffboardController(link, policy, settings, say=cut_after_offboard).fly(
                    [np.array([1.0, -1.8, 0.0])]
                )
                ground.wait(lambda: ground.mode is FlightMode.HOLD, 10.0, "HOLD")
            finally:
                link.close()
                ground.close()
    finally:
        proxy.close()
    assert report.exit_code == EXIT_LINK_LOST, report.reason
    assert report.reason == "link lost and not back within 2 s"
    assert report.goals == []


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_holds_the_rover_and_exits_130(tmp_path: Path, signum: int) -> None:
    """`navstack fly` interrupted mid-goal (Ctrl-C, or a supervisor's SIGTERM): the rover
    is left in HOLD, exit status 130. The child starts with SIGINT ignored, as a process
    started in the background by a script does: fly takes it all the same."""
    start = np.array([-1.8, -1.8])
    with running_sitl(
        tmp_path, "rover", "terrestrial-train", speedup="2", extra=["--start=-1.8,-1.8"]
    ) as sitl:
        ground_station = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")

        def travelled_m() -> float:
            position = ground_station.last.get("LOCAL_POSITION_NED")
            if position is None:
                return math.inf
            return float(np.hypot(position.x - start[0], position.y - start[1]))

        try:
            # At rest at its start: the local frame is the world's.
            ground_station.wait(lambda: travelled_m() < 0.3, 30.0, "the rover at its start")
            fly = subprocess.Popen(
                [sys.executable, "-m", "navstack", "fly", "--connect", sitl.offboard_url,
                 "--policy", "terrestrial", "--goal=1.0,-1.8"],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
            )  # fmt: skip
            try:
                assert fly.stdout is not None
                lines = []
                for line in fly.stdout:
                    lines.append(line.rstrip())
                    if "in OFFBOARD" in line:
                        break
                # Interrupted 0.3 m into the 2.8 m goal: on the vehicle's progress, not
                # after a wall-clock sleep.
                ground_station.wait(lambda: travelled_m() > 0.3, 30.0, "the rover under way")
                fly.send_signal(signum)
                rest, _ = fly.communicate(timeout=30)
            finally:
                if fly.poll() is None:
                    fly.kill()
            lines += rest.splitlines()
            assert fly.returncode == EXIT_INTERRUPTED, lines
            assert "interrupted: holding" in lines, lines
            ground_station.wait(lambda: ground_station.mode is FlightMode.HOLD, 10.0, "HOLD")
        finally:
            ground_station.close()
