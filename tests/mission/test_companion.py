"""What docs/companion.md tells a drone developer, each on SITL: `navstack fly` over a
serial line (a pseudo-terminal bridged to the SITL's offboard link) flying an exported ONNX
actor with torch never imported; a mission file with a global waypoint placed with the
vehicle's home; a flight refused when the vehicle sends no obstacle information, and
stopped safely when it stops sending it in flight."""

from __future__ import annotations

import os
import pty
import re
import select
import socket
import subprocess
import sys
import threading
import tty
from pathlib import Path

import numpy as np
import pytest

from autopilot.geodesy import GeoReference
from autopilot.modes import FlightMode
from mission.bundled import bundled_policy
from mission.files import write_mission
from mission.files.goals import parse_goals
from mission.link import VehicleLink, mavlink
from mission.offboard import (
    EXIT_FAILSAFE,
    EXIT_OK,
    EXIT_REFUSED,
    ControllerSettings,
    OffboardController,
)
from mission.sitl_process import running_sitl
from policy.onnx_export import export_onnx
from policy.policy_file import load_policy

pytestmark = [pytest.mark.sitl, pytest.mark.slow]

NO_TORCH = """
import sys
class NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            raise ImportError("torch imported on the ONNX path")
sys.meta_path.insert(0, NoTorch())
from navstack.cli import main
code = main()
print("torch imported:", "torch" in sys.modules)
sys.exit(code)
"""
"""Runs navstack with torch unimportable: any import of it on the way fails."""


class SerialBridge:
    """A pseudo-terminal whose other end is a UDP socket the SITL's offboard link sends
    to: ``device`` behaves as the serial port a telemetry radio or a flight controller's
    TELEM port would be."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        tty.setraw(self.master)
        self.device = os.ttyname(slave)
        self._slave = slave
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port: int = self.sock.getsockname()[1]
        self.vehicle: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.sock.fileno(), self.master], [], [], 0.05)
            if self.sock.fileno() in readable:
                data, self.vehicle = self.sock.recvfrom(65535)
                os.write(self.master, data)
            if self.master in readable:
                try:
                    data = os.read(self.master, 65535)
                except OSError:
                    return
                if self.vehicle is not None:
                    self.sock.sendto(data, self.vehicle)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
        os.close(self.master)
        os.close(self._slave)


def test_fly_an_onnx_actor_over_a_serial_line_without_torch(tmp_path: Path) -> None:
    actor = tmp_path / "terrestrial.onnx"
    export_onnx(load_policy(bundled_policy("terrestrial")), actor)
    bridge = SerialBridge()
    try:
        with running_sitl(
            tmp_path, "rover", "terrestrial-train", speedup="2", offboard_port=bridge.port,
            extra=["--start=-1.8,-1.8"],
        ) as sitl:  # fmt: skip
            fly = subprocess.run(
                [sys.executable, "-c", NO_TORCH, "fly", "--connect", f"{bridge.device},921600",
                 "--policy", str(actor), "--goal=-0.6,-1.8"],
                capture_output=True, text=True, timeout=300,
            )  # fmt: skip
    finally:
        bridge.close()
    out = fly.stdout + fly.stderr
    assert fly.returncode == EXIT_OK, out
    assert f"connected to system {sitl.sysid} on {bridge.device},921600" in out
    assert "goal 1/1 (N -0.60, E -1.80): reached" in out
    assert "holding, disarmed" in out
    assert "torch imported: False" in out


def test_fly_a_plan_with_a_global_waypoint(tmp_path: Path) -> None:
    """A QGroundControl .plan whose waypoint is 1.2 m north of where the rover stands, by
    latitude and longitude (from its GLOBAL_POSITION_INT, not its home): `navstack fly
    --mission` places it with the vehicle's HOME_POSITION and reaches it."""
    with running_sitl(
        tmp_path, "rover", "terrestrial-train", speedup="2", extra=["--start=-1.8,-1.8"]
    ) as sitl:
        ground = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")
        try:
            ground.wait(
                lambda: {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"} <= ground.last.keys(),
                30.0, "the rover's position",
            )  # fmt: skip
            here, local = ground.last["GLOBAL_POSITION_INT"], ground.last["LOCAL_POSITION_NED"]
        finally:
            ground.close()
        goal = parse_goals('vehicle = "rover"\n[[goal]]\nnorth = 1.2\neast = 0.0\n')
        plan = tmp_path / "goal.plan"
        write_mission(goal.to_global(GeoReference(here.lat / 1e7, here.lon / 1e7)), plan)
        fly = subprocess.run(
            [sys.executable, "-m", "navstack", "fly", "--connect", sitl.offboard_url,
             "--policy", "terrestrial", "--mission", str(plan)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    assert fly.returncode == EXIT_OK, fly.stdout + fly.stderr
    placed = re.search(r"goal 1/1 \(N (\S+), E (\S+)\): reached", fly.stdout)
    assert placed is not None, fly.stdout
    north, east = float(placed[1]), float(placed[2])
    assert north == pytest.approx(local.x + 1.2, abs=0.05)
    assert east == pytest.approx(local.y, abs=0.05)


def test_no_obstacle_information_refuses_the_flight(tmp_path: Path) -> None:
    """A vehicle that sends neither OBSTACLE_DISTANCE nor DISTANCE_SENSOR (here: turned
    off with SET_MESSAGE_INTERVAL −1 by a ground station) is not flown: exit 3, and the
    message says how much of the field of view has no information."""
    with running_sitl(tmp_path, "rover", "terrestrial-train", speedup="2") as sitl:
        ground = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")
        try:
            ground.wait_heartbeat(30.0)
            ack = ground.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                (float(mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE), -1.0),
            )
            assert ack.accepted
            fly = subprocess.run(
                [sys.executable, "-m", "navstack", "fly", "--connect", sitl.offboard_url,
                 "--policy", "terrestrial", "--goal=1,1", "--heartbeat-timeout", "20"],
                capture_output=True, text=True, timeout=120,
            )  # fmt: skip
            assert not ground.armed
        finally:
            ground.close()
    assert fly.returncode == EXIT_REFUSED, fly.stdout + fly.stderr
    assert (
        "aborted: no obstacle information over 100% of the field of view (beams [0, 1, 2, 3, "
        "4, 5, 6, 7, 8, 9]), more than the 25% allowed" in fly.stdout
    ), fly.stdout


def test_obstacle_information_lost_in_flight_stops_it(tmp_path: Path) -> None:
    """OBSTACLE_DISTANCE stops mid-goal: a second later (STALE_S) the field of view is
    unknown, the controller stops the flight (exit 5) and the rover is left holding."""
    policy = load_policy(bundled_policy("terrestrial"))
    with running_sitl(
        tmp_path, "rover", "terrestrial-train", speedup="2", extra=["--start=-1.8,-1.8"]
    ) as sitl:
        ground = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")
        link = VehicleLink(sitl.offboard_url)
        said: list[str] = []
        # The ground station's command runs in a timer thread; it must be done (or never
        # started) before the link it uses is closed.
        blinding: list[threading.Timer] = []

        def blind_after_offboard(text: str) -> None:
            said.append(text)
            if text == "in OFFBOARD":
                blinding.append(threading.Timer(1.0, lambda: ground.command(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    (float(mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE), -1.0),
                )))  # fmt: skip
                blinding[-1].start()

        try:
            ground.wait_heartbeat(30.0)
            report = OffboardController(
                link, policy, ControllerSettings(), say=blind_after_offboard
            ).fly([np.array([1.0, -1.8, 0.0])])
            ground.wait(lambda: ground.mode is FlightMode.HOLD, 10.0, "HOLD")
        finally:
            for timer in blinding:
                timer.cancel()
                timer.join()
            link.close()
            ground.close()
    assert report.exit_code == EXIT_FAILSAFE, said
    assert report.reason.startswith("stopped: obstacle information lost over 100%"), report.reason
    assert report.goals == []
