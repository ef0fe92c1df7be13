"""Evaluation at SITL fidelity: the fixed episodes of ``navstack eval`` flown by the
offboard controller over MAVLink against one ``navstack sitl`` process.

Episode i has the start, goal and initial heading an env would begin after
``reset(seed=seeds[i])`` (:func:`policy.evaluate.episode_layout`); between episodes the
vehicle is put back with navstack's episode-reset command (MAV_CMD_USER_1, see
:mod:`autopilot.mavlink.commands`) rather than restarting the process. Each episode: the
copter arms, takes off to the start altitude and enters OFFBOARD (the rover arms and
enters OFFBOARD), then the policy flies to the goal within the task's step limit. The
referee is what the controller sees — the EKF's estimate for arrival, the LIDAR for
collision, the vehicle's own crash report (a collision too) — as on a real vehicle; the
episode's time is vehicle time. The report has the same fields as the other levels'
(:class:`policy.evaluate.EvalReport`); rewards follow the task's rule (arrival reward, or
the failure penalty). The SITL reports obstacles in the layout asked for
(``--obstacle-layout``), which the controller reads as a real vehicle's
(:mod:`mission.obstacles`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mission.impairment import ImpairedLink, Impairment
from mission.link import VehicleLink, mavlink
from mission.offboard import ControllerSettings, FlightReport, OffboardController
from mission.sitl_process import free_udp_port, running_sitl
from policy.evaluate import EpisodeRecord, EvalReport, episode_layout, episode_seeds, summarise
from policy.policy_file import Policy
from policy.tasks import Outcome
from sitl.world import load_world

NAVSTACK_CMD_EPISODE_RESET = mavlink.MAV_CMD_USER_1
OUTCOMES = {
    "reached": Outcome.SUCCESS,
    "collision": Outcome.COLLISION,
    "crash": Outcome.COLLISION,
    "timeout": Outcome.TIMEOUT,
    "failsafe": Outcome.FAILSAFE,
}
RESET_RETRIES = 20
MAX_SEED = 2**24
"""The reset command's seed travels in a float32 (exact up to 2^24)."""


def evaluate_in_sitl(
    policy: Policy,
    world: str,
    episodes: int,
    seed: int,
    work_dir: Path,
    speedup: float = 10.0,
    say: Any = print,
    obstacle_layout: str = "task",
    impairment: Impairment | None = None,
) -> tuple[EvalReport, list[EpisodeRecord]]:
    """Fly the fixed episodes in one SITL (module docstring); the SITL reports obstacles
    in ``obstacle_layout`` (``navstack sitl --obstacle-layout``), and with ``impairment``
    its offboard link runs through :class:`mission.impairment.ImpairedLink` (in vehicle
    time: scaled by ``speedup``)."""
    spec = policy.spec
    arena = load_world(world)
    vehicle = spec.vehicle.value
    seeds = episode_seeds(seed, episodes)
    records: list[EpisodeRecord] = []
    # The protocol's LIDAR on the vehicle, reported in the layout asked for.
    extra = ("--protocol", spec.protocol, "--obstacle-layout", obstacle_layout)
    proxy = None
    if impairment is not None:
        controller_port = free_udp_port()
        proxy = ImpairedLink(controller_port, impairment.at_speedup(speedup))
    offboard_port = None if proxy is None else proxy.port
    with running_sitl(
        work_dir, vehicle, world, speedup=f"{speedup:g}", offboard_port=offboard_port,
        extra=extra,
    ) as sitl:  # fmt: skip
        url = sitl.offboard_url if proxy is None else f"udpin:127.0.0.1:{controller_port}"
        link = VehicleLink(url)
        try:
            link.wait_heartbeat(30.0)
            for i, episode_seed in enumerate(seeds, start=1):
                start, goal, yaw = episode_layout(arena, episode_seed)
                _reset(link, start, yaw, episode_seed % MAX_SEED)
                settings = ControllerSettings(takeoff_alt_m=max(-float(start[2]), 0.3))
                controller = OffboardController(link, policy, settings, say=lambda _: None)
                report = FlightReport()
                try:
                    result = controller.fly_episode(goal, report)
                finally:
                    controller.close()
                outcome = OUTCOMES[result.outcome]
                reward = spec.success_reward if outcome is Outcome.SUCCESS else spec.failure_reward
                path = report.trajectory_ned or [tuple(start.tolist())]
                records.append(
                    EpisodeRecord(
                        seed=episode_seed,
                        outcome=outcome,
                        reward=reward,
                        steps=round(result.time_s / spec.control_period_s),
                        time_s=result.time_s,
                        goal_ned=np.asarray(goal, dtype=np.float64),
                        path_ned=np.array(path, dtype=np.float64),
                    )
                )
                why = f" ({result.reason})" if result.reason else ""
                say(f"episode {i}/{episodes}: {result.outcome} in {result.time_s:.1f} s{why}")
        finally:
            link.close()
            if proxy is not None:
                proxy.close()
    return summarise(policy, world, "sitl", seed, records), records


def _reset(link: VehicleLink, start: np.ndarray, yaw: float, seed: int) -> None:
    """Put the vehicle at the episode's start, disarmed, and wait until it is ready."""
    # Many tries: the harness's own command must get through a lossy link.
    ack = link.command(
        NAVSTACK_CMD_EPISODE_RESET,
        (float(start[0]), float(start[1]), 0.0, yaw, float(seed)),
        retries=RESET_RETRIES,
    )
    if not ack.accepted:
        raise RuntimeError(f"episode reset refused ({ack.result_name}): {link.texts[-1:]}")
    # What was heard before the reset describes the old episode.
    for stale in ("SYS_STATUS", "HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE"):
        link.last.pop(stale, None)
    link.wait(lambda: "HEARTBEAT" in link.last and not link.armed, 10.0, "the reset vehicle")
