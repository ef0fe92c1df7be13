"""A crash over MAVLink, as a peer sees it: the copter flown into a cylinder reports the
crash, lands as wreckage (EXTENDED_SYS_STATE ON_GROUND, LOCAL_POSITION_NED at the ground),
disarms and says why; the offboard controller ends the goal as a crash, which `navstack
mission-test` fails and `navstack eval --fidelity sitl` counts as a collision, not a
time-out. The rover's bumper the same way."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from mission.link import Message, VehicleLink, mavlink
from mission.offboard import EXIT_GOALS_MISSED, ControllerSettings, OffboardController
from mission.scenarios import Scenario, judge
from mission.sitl_eval import OUTCOMES
from mission.sitl_process import running_sitl
from policy.tasks import AERIAL, TERRESTRIAL, Outcome, TaskSpec

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


@dataclasses.dataclass
class StraightAhead:
    """A policy that flies straight on at full speed, and a task that never calls a LIDAR
    range a collision: nothing but the vehicle's own report stops it."""

    spec: TaskSpec

    def act(self, obs: ArrayLike) -> NDArray[np.float32]:
        action = np.zeros(self.spec.action_dim, dtype=np.float32)
        action[0] = self.spec.action_high[0]
        return action


def _blind(spec: TaskSpec) -> TaskSpec:
    return dataclasses.replace(spec, lidar_collision_m=0.0)


def test_a_copter_crash_reported_over_mavlink(tmp_path: Path) -> None:
    heard: list[Message] = []
    with running_sitl(
        tmp_path, "copter", "aerial-train", speedup="4", extra=["--start=-3.6,-2.0"]
    ) as sitl:
        peer = VehicleLink(f"udpin:127.0.0.1:{sitl.gcs_port}")  # a ground station
        link = VehicleLink(sitl.offboard_url)
        peer.listeners.append(heard.append)
        flying = threading.Event()
        flying.set()

        def listen() -> None:  # the ground station reads all the while
            while flying.is_set():
                peer.pump(0.05)

        listener = threading.Thread(target=listen, daemon=True)
        try:
            peer.wait_heartbeat(30.0)
            listener.start()
            controller = OffboardController(
                link, StraightAhead(_blind(AERIAL)), ControllerSettings(takeoff_alt_m=1.5),
                say=lambda _: None,
            )  # fmt: skip
            report = controller.fly([np.array([3.0, -2.0, -1.5])])  # behind the cylinder
            flying.clear()
            listener.join(2.0)
            peer.wait(lambda: not peer.armed, 30.0, "the crashed copter to disarm")
            peer.request_message(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
            peer.wait(
                lambda: any(m.get_type() == "EXTENDED_SYS_STATE" and not peer.armed
                            for m in heard[-50:]), 5.0, "EXTENDED_SYS_STATE",
            )  # fmt: skip
            at_rest = peer.last["LOCAL_POSITION_NED"]
            landed = peer.last["EXTENDED_SYS_STATE"].landed_state
        finally:
            flying.clear()
            link.close()
            peer.close()
    assert report.goals[0].outcome == "crash"
    assert report.goals[0].reason == "Crash detected: the motors stopped in flight"
    assert report.exit_code == EXIT_GOALS_MISSED
    assert "stopped: the vehicle crashed (Crash detected" in report.reason
    texts = [(m.severity, m.text) for m in heard if m.get_type() == "STATUSTEXT"]
    crash = texts.index(
        (mavlink.MAV_SEVERITY_CRITICAL, "Crash detected: the motors stopped in flight")
    )
    assert (mavlink.MAV_SEVERITY_INFO, "Disarmed after the crash: on the ground") in texts[crash:]
    assert not any("Failsafe" in text for _, text in texts[crash:]), texts
    assert landed == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert abs(at_rest.z) < 0.35 and abs(at_rest.vz) < 0.25
    # mission-test fails it on its reason; the SITL evaluation counts it a collision.
    scenario = Scenario("crash", "copter", "aerial-train", Path("p.pt"), (np.zeros(3),))
    result = judge(scenario, report)
    assert not result.passed and "crashed" in result.line()
    assert OUTCOMES["crash"] is Outcome.COLLISION


def test_the_rover_bumper_over_mavlink(tmp_path: Path) -> None:
    with running_sitl(
        tmp_path, "rover", "terrestrial-train", speedup="4", extra=["--start=-1.2,0.6"]
    ) as sitl:
        link = VehicleLink(sitl.offboard_url)
        try:
            controller = OffboardController(
                link, StraightAhead(_blind(TERRESTRIAL)), ControllerSettings(),
                say=lambda _: None,
            )  # fmt: skip
            report = controller.fly([np.array([1.5, 0.6, 0.0])])  # behind the cylinder
        finally:
            link.close()
    assert report.goals[0].outcome == "crash"
    assert report.goals[0].reason == "Crash detected: bumper contact"
    assert "stopped: the vehicle crashed" in report.reason
