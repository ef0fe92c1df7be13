"""The offboard controller: a trained policy flying a vehicle through MAVLink, as from a
companion computer on a real PX4 drone or rover. This is ``navstack fly``.

Sequence (PX4 offboard rules):

1. wait for the vehicle's HEARTBEAT, then for health (SYS_STATUS pre-arm check bit,
   a LOCAL_POSITION_NED and ATTITUDE), then for obstacle information (OBSTACLE_DISTANCE or
   DISTANCE_SENSOR, any layout: :mod:`mission.obstacles`) over all but ``max_unknown_fov``
   of the policy's field of view, else the flight is refused; ask for the streams the
   policy needs at the rates it needs (SET_MESSAGE_INTERVAL);
2. arm (a refusal prints the vehicle's reason and ends with :data:`EXIT_REFUSED`); the
   copter takes off to ``takeoff_alt`` and waits until it holds there;
3. stream zero-velocity setpoints for :data:`PRESTREAM_S` *before* asking for OFFBOARD
   (PX4 refuses OFFBOARD without a live stream);
4. per goal, every control period of *vehicle* time (``time_boot_ms``, so a SITL faster
   than real time is flown at its own pace): build the observation with the one shared
   function (:func:`policy.observation.build_observation`) from LOCAL_POSITION_NED,
   ATTITUDE and the obstacle map's beams — the EKF's estimate, as on a real vehicle — run
   the actor, and send its setpoint (:func:`policy.actions.action_to_setpoint`) as
   SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED, re-sent at least every
   :data:`RESEND_S` of vehicle time and stamped with the vehicle time it was computed at; a
   setpoint from an observation older than ``setpoint_max_age_s`` is never re-sent (a
   stop goes instead). The goal is reached when the estimate is inside the task's arrival
   radius; a known beam below the task's collision threshold, a crash the vehicle reports
   (a CRITICAL STATUSTEXT naming a crash or a detected failure), or the task's step limit
   fails it; obstacle information lost over more than ``max_unknown_fov`` of the field of
   view stops the flight;
5. at the end the copter lands and the rover holds; both disarm.

Failures: a link silent for ``link_timeout_s`` is lost — the vehicle's own failsafe acts
(PX4: HOLD after COM_OF_LOSS_T) — and the controller waits up to ``reconnect_s`` for it to
come back, then takes OFFBOARD again and resumes the goal, or aborts with a message
(:data:`EXIT_LINK_LOST`). A vehicle that leaves OFFBOARD or disarms by itself (a failsafe)
aborts the flight (:data:`EXIT_FAILSAFE`). Ctrl-C, or SIGINT or SIGTERM from elsewhere (a
supervisor stopping the service, ``kill``), lands the copter or holds the rover before
exiting (:data:`EXIT_INTERRUPTED`). A NACKed command is reported with its result.

The module is somewhat over 700 lines because the sequence above is one class read top to
bottom (:class:`OffboardController`, about 330 lines); the link, the obstacle map and the
mission files live in their own modules.
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.geodesy import GeoReference
from autopilot.modes import FlightMode
from mission.files import GLOBAL_FRAMES
from mission.files import Mission as MissionFile
from mission.link import LinkError, Message, VehicleLink, mavlink
from mission.obstacles import STALE_S, BeamView, ObstacleLayoutError, ObstacleMap
from navstack import checks
from policy.actions import action_to_setpoint
from policy.observation import build_observation, distance_normaliser_m
from policy.tasks import TaskSpec

Array = NDArray[np.float64]

EXIT_OK = 0
EXIT_GOALS_MISSED = 1
EXIT_REFUSED = 3
EXIT_LINK_LOST = 4
EXIT_FAILSAFE = 5
EXIT_INTERRUPTED = 130

PRESTREAM_S = 1.0
"""Setpoints streamed before OFFBOARD is requested [s of vehicle time]."""
RESEND_S = 0.05
"""Longest gap between two setpoints [s of vehicle time]: 20 Hz, above PX4's 2 Hz minimum
and the issue's 10 Hz."""
SETPOINT_MAX_AGE_S = 0.5
"""The oldest observation a re-sent setpoint may come from [s of vehicle time]: two and a
half control periods of the aerial task."""
MAX_UNKNOWN_FOV = 0.25
"""Default largest share of the policy's field of view without obstacle information."""
STOP = (0.0, 0.0, 0.0, 0.0)
"""Zero velocity and yaw rate: hold where it is."""
STREAM_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
}
"""What the controller asks for on top of the defaults (the LIDAR's OBSTACLE_DISTANCE
comes at its sweep rate)."""


@dataclass
class GoalResult:
    """How one goal went.

    Attributes:
        goal_ned: the goal [m].
        outcome: "reached", "collision" (LIDAR below the task's threshold), "crash" (the
            vehicle reported one), "timeout", or "failsafe" (an evaluation episode the
            vehicle or a refusal ended).
        time_s: vehicle time spent on it [s].
        path_m: distance flown, from the estimate [m].
        min_lidar_m: smallest LIDAR range seen [m].
        reason: why an episode ended in "failsafe" (the abort's message) or "crash" (the
            vehicle's report), else "".
    """

    goal_ned: Array
    outcome: str
    time_s: float
    path_m: float
    min_lidar_m: float
    reason: str = ""

    def line(self, index: int, total: int, aerial: bool = True) -> str:
        north, east, down = (float(v) for v in self.goal_ned)
        where = f"N {north:.2f}, E {east:.2f}" + (f", alt {-down:.2f}" if aerial else "")
        return (
            f"goal {index}/{total} ({where}): {self.outcome} in {self.time_s:.1f} s, "
            f"path {self.path_m:.2f} m, min LIDAR {self.min_lidar_m:.2f} m"
        )


@dataclass
class FlightReport:
    """A flight: each goal's result, the exit code and why."""

    goals: list[GoalResult] = field(default_factory=list)
    exit_code: int = EXIT_OK
    reason: str = ""
    trajectory_ned: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def reached(self) -> int:
        return sum(g.outcome == "reached" for g in self.goals)

    def summary(self, total_goals: int) -> str:
        time_s = sum(g.time_s for g in self.goals)
        path = sum(g.path_m for g in self.goals)
        clearance = min((g.min_lidar_m for g in self.goals), default=math.nan)
        text = (
            f"{self.reached}/{total_goals} goals reached in {time_s:.1f} s of vehicle time, "
            f"path {path:.2f} m, min LIDAR {clearance:.2f} m"
        )
        return f"{text}; {self.reason}" if self.reason else text


class FlightAbortError(Exception):
    """Ends the flight early with an exit code and a reason."""

    def __init__(self, exit_code: int, reason: str) -> None:
        super().__init__(reason)
        self.exit_code = exit_code
        self.reason = reason


def telemetry_observation(
    spec: TaskSpec,
    local_position: Message,
    attitude: Message,
    ranges_m: Array,
    goal_ned: Array,
    previous_action: Array,
) -> tuple[NDArray[np.float32], dict[str, Array]]:
    """The policy observation from telemetry and the task's beams (``ranges_m`` [m], from
    :meth:`mission.obstacles.ObstacleMap.view`), through the one shared function."""
    yaw = float(attitude.yaw)
    vn, ve = float(local_position.vx), float(local_position.vy)
    speed = vn * math.cos(yaw) + ve * math.sin(yaw)
    position = np.array([[local_position.x, local_position.y, local_position.z]], np.float64)
    return build_observation(
        spec,
        np.asarray(ranges_m, dtype=np.float64)[None, :],
        position,
        np.array([yaw]),
        np.asarray(goal_ned, dtype=np.float64)[None, :],
        np.asarray(previous_action, dtype=np.float64)[None, :],
        np.array([speed]),
        np.array([float(attitude.yawspeed)]),
        distance_normaliser_m(spec),
    )


@dataclass(frozen=True)
class ControllerSettings:
    """How the offboard controller flies.

    Attributes:
        takeoff_alt_m: copter takeoff height above home [m].
        heartbeat_timeout_s, health_timeout_s: how long to wait for the vehicle [s wall].
        link_timeout_s: silence after which the link counts as lost [s wall].
        reconnect_s: how long to wait for a lost link to come back [s wall].
        max_unknown_fov: the largest share of the policy's field of view allowed to have
            no obstacle information (0 to 1): more refuses the flight before arming, or
            stops it in flight (:mod:`mission.obstacles`).
        obstacle_stale_s: how long an obstacle reading stands [s of vehicle time].
        obstacle_timeout_s: how long to wait for obstacle information to cover the field
            of view before refusing [s wall].
        setpoint_max_age_s: the oldest observation a setpoint may come from and still be
            re-sent [s of vehicle time]; past it the controller sends a stop instead.
    """

    takeoff_alt_m: float = 1.5
    heartbeat_timeout_s: float = 30.0
    health_timeout_s: float = 60.0
    link_timeout_s: float = 3.0
    reconnect_s: float = 30.0
    max_unknown_fov: float = MAX_UNKNOWN_FOV
    obstacle_stale_s: float = STALE_S
    obstacle_timeout_s: float = 10.0
    setpoint_max_age_s: float = SETPOINT_MAX_AGE_S

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_unknown_fov <= 1.0:
            raise ValueError(
                f"the unknown share of the field of view must be 0 to 1, got {self.max_unknown_fov}"
            )


class FlyablePolicy(Protocol):
    """What the controller flies: a task and an actor (:class:`policy.policy_file.Policy`,
    :class:`policy.onnx_policy.OnnxPolicy`)."""

    @property
    def spec(self) -> TaskSpec: ...

    def act(self, obs: ArrayLike) -> NDArray[np.float32]: ...


def crash_report(msg: Message) -> str | None:
    """The text of a STATUSTEXT that reports a crash (severity CRITICAL or worse, naming a
    crash or a detected failure), else ``None``."""
    if msg.get_type() != "STATUSTEXT" or int(msg.severity) > mavlink.MAV_SEVERITY_CRITICAL:
        return None
    text = str(msg.text).rstrip("\x00")
    lowered = text.lower()
    return text if "crash" in lowered or "failure detected" in lowered else None


class OffboardController:
    """Flies ``policy`` through ``goals`` (local NED [m]) over ``link`` (module docstring)."""

    def __init__(
        self,
        link: VehicleLink,
        policy: FlyablePolicy,
        settings: ControllerSettings | None = None,
        say: Callable[[str], None] = print,
    ) -> None:
        self.link = link
        self.policy = policy
        self.spec = policy.spec
        self.settings = settings or ControllerSettings()
        self.say = say
        self.aerial = self.spec.aerial
        self._setpoint = (0.0, 0.0, 0.0, 0.0)
        self._setpoint_ms = 0
        self._sent_ms = -1_000_000
        self.obstacles = ObstacleMap(self.spec.lidar, self.settings.obstacle_stale_s)
        self._obstacle_problem: str | None = None
        self.crash: str | None = None
        link.listeners.append(self._hear)

    def close(self) -> None:
        """Stop listening and streaming on the link (a link that outlives the controller)."""
        if self._hear in self.link.listeners:
            self.link.listeners.remove(self._hear)
        if self.link.keep_alive == self._keep_streaming:
            self.link.keep_alive = None

    def _hear(self, msg: Message) -> None:
        """File obstacle readings and crash reports as they arrive."""
        try:
            self.obstacles.take(msg, self.link.time_boot_ms)
        except ObstacleLayoutError as exc:
            self._obstacle_problem = str(exc)
        text = crash_report(msg)
        if text is not None and self.crash is None:
            self.crash = text

    # ------------------------------------------------------------------ the flight

    def fly(self, goals: Sequence[Array]) -> FlightReport:
        """The whole flight; never raises for a vehicle problem (the report says)."""
        report = FlightReport()
        try:
            self._prepare()
            for index, goal in enumerate(goals, start=1):
                result = self._fly_to(np.asarray(goal, dtype=np.float64), report)
                report.goals.append(result)
                self.say(result.line(index, len(goals), self.aerial))
                if result.outcome == "collision":
                    raise FlightAbortError(EXIT_GOALS_MISSED, "stopped: too close to an obstacle")
                if result.outcome == "crash":
                    raise FlightAbortError(
                        EXIT_GOALS_MISSED, f"stopped: the vehicle crashed ({result.reason})"
                    )
            if report.reached < len(goals):
                report.exit_code = EXIT_GOALS_MISSED
            self._finish()
        except FlightAbortError as abort:
            report.exit_code, report.reason = abort.exit_code, abort.reason
            self.say(f"aborted: {abort.reason}")
            self._safe_stop()
        except LinkError as exc:
            report.exit_code, report.reason = EXIT_LINK_LOST, str(exc)
            self.say(f"aborted: {exc}")
        except KeyboardInterrupt:
            report.exit_code, report.reason = EXIT_INTERRUPTED, "interrupted"
            self.say("interrupted: " + ("landing" if self.aerial else "holding"))
            self._safe_stop()
        self.say(report.summary(len(goals)))
        return report

    def fly_episode(self, goal: Array, report: FlightReport) -> GoalResult:
        """One evaluation episode (SITL fidelity): arm, take off, OFFBOARD, and the policy
        to ``goal`` within the task's step limit, without landing (the next episode reset
        puts the vehicle back). A refusal, a failsafe or a command the vehicle never
        answered is the outcome ``"failsafe"``; the path flown goes into ``report``."""
        start_ms = self.link.time_boot_ms
        self.obstacles.clear()
        self.crash = None
        try:
            self._prepare()
            return self._fly_to(np.asarray(goal, dtype=np.float64), report)
        except (FlightAbortError, LinkError) as abort:
            reason = abort.reason if isinstance(abort, FlightAbortError) else str(abort)
            self.say(f"episode aborted: {reason}")
            elapsed = (self.link.time_boot_ms - start_ms) / 1e3
            return GoalResult(np.asarray(goal), "failsafe", elapsed, 0.0, math.nan, reason)

    def _prepare(self) -> None:
        link, s = self.link, self.settings
        heartbeat = link.wait_heartbeat(s.heartbeat_timeout_s)
        expected = mavlink.MAV_TYPE_QUADROTOR if self.aerial else mavlink.MAV_TYPE_GROUND_ROVER
        if heartbeat.type != expected:
            raise FlightAbortError(
                EXIT_REFUSED, f"a {self.spec.robot} policy cannot fly MAV_TYPE {heartbeat.type}"
            )
        self.say(f"connected to system {link.sysid} on {link.url}")
        for message_id, rate in STREAM_RATES_HZ.items():
            link.set_message_rate(message_id, rate)
        link.wait(self._healthy, s.health_timeout_s, "the vehicle's pre-arm checks to pass")
        self._wait_for_obstacle_information()
        # Everything the takeoff needs is asked before arming: a copter left armed on the
        # ground disarms itself (COM_DISARM_PRFLT), and over a lossy link the retries of
        # these requests outlasted it.
        takeoff_amsl_m = self._takeoff_altitude_amsl() if self.aerial else math.nan
        ack = link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        if not ack.accepted:
            reason = link.texts[-1] if link.texts else "no reason given"
            raise FlightAbortError(EXIT_REFUSED, f"arming refused ({ack.result_name}): {reason}")
        link.wait(lambda: link.armed, 5.0, "the vehicle to report armed")
        self.say("armed")
        if self.aerial:
            self._take_off(takeoff_amsl_m)
        self._enter_offboard()

    def _healthy(self) -> bool:
        status = self.link.last.get("SYS_STATUS")
        ready = status is not None and bool(
            status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        )
        return ready and "LOCAL_POSITION_NED" in self.link.last and "ATTITUDE" in self.link.last

    def _obstacle_view(self) -> BeamView:
        return self.obstacles.view(float(self.link.last["ATTITUDE"].yaw), self.link.time_boot_ms)

    def _wait_for_obstacle_information(self) -> None:
        """Refuse a flight whose obstacle sensors leave too much of the policy's field of
        view without information."""
        limit = self.settings.max_unknown_fov
        try:
            self.link.wait(
                lambda: self._obstacle_view().unknown_fraction <= limit,
                self.settings.obstacle_timeout_s,
                "obstacle information",
            )
        except LinkError:
            view = self._obstacle_view()
            problem = f" ({self._obstacle_problem})" if self._obstacle_problem else ""
            raise FlightAbortError(
                EXIT_REFUSED,
                f"no obstacle information over {view.describe_unknown()}, more than the "
                f"{limit:.0%} allowed{problem}: the vehicle sends no OBSTACLE_DISTANCE or "
                "DISTANCE_SENSOR there",
            ) from None

    def _takeoff_altitude_amsl(self) -> float:
        """The takeoff's target altitude AMSL [m]: the height wanted above the home the
        vehicle publishes before arming (where it stands, the home arming sets)."""
        link, height = self.link, self.settings.takeoff_alt_m
        # PX4 raises a takeoff below MIS_TAKEOFF_ALT to it: set it to the height wanted.
        held = link.set_param("MIS_TAKEOFF_ALT", height)
        if not math.isclose(held, height, abs_tol=1e-3):
            raise FlightAbortError(EXIT_REFUSED, f"MIS_TAKEOFF_ALT {height} m refused ({held})")
        link.last.pop("HOME_POSITION", None)  # an earlier episode's home is not this one's
        link.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        link.wait(lambda: "HOME_POSITION" in link.last, 5.0, "HOME_POSITION")
        return float(link.last["HOME_POSITION"].altitude) / 1000.0 + height

    def _take_off(self, altitude_amsl_m: float) -> None:
        link, height = self.link, self.settings.takeoff_alt_m
        ack = link.command(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, altitude_amsl_m))
        if not ack.accepted:
            reason = link.texts[-1] if link.texts else "no reason given"
            raise FlightAbortError(EXIT_REFUSED, f"takeoff refused ({ack.result_name}): {reason}")

        def holding() -> bool:
            position = link.last.get("LOCAL_POSITION_NED")
            return (
                position is not None
                and -position.z > height - 0.25
                and link.mode is FlightMode.HOLD
            )

        link.wait(holding, 60.0, f"the takeoff to {height:.1f} m")
        self.say(f"took off to {-link.last['LOCAL_POSITION_NED'].z:.2f} m")

    def _enter_offboard(self) -> None:
        link = self.link
        self._setpoint, self._setpoint_ms = STOP, link.time_boot_ms
        # From now on the stream goes on whatever the controller waits for: a command
        # whose acknowledgement a lossy link delays must not starve it (COM_OF_LOSS_T).
        link.keep_alive = self._keep_streaming
        start_ms = link.time_boot_ms
        link.wait(
            lambda: link.time_boot_ms - start_ms >= PRESTREAM_S * 1e3,
            10.0,
            "the setpoint pre-stream",
        )
        ack = link.set_mode(FlightMode.OFFBOARD)
        if not ack.accepted:
            raise FlightAbortError(EXIT_REFUSED, f"OFFBOARD refused ({ack.result_name})")
        link.wait(lambda: link.mode is FlightMode.OFFBOARD, 5.0,
                  "OFFBOARD mode")  # fmt: skip
        self.say("in OFFBOARD")

    def _command(self, setpoint: tuple[float, float, float, float]) -> None:
        """Make ``setpoint`` the one streamed, computed now, and send it at once."""
        self._setpoint = setpoint
        self._setpoint_ms = self.link.time_boot_ms
        self._sent_ms = -1_000_000
        self._keep_streaming()

    def _keep_streaming(self) -> None:
        """Re-send the current setpoint when due, stamped with the vehicle time it was
        computed at; one older than ``setpoint_max_age_s`` is not re-sent but replaced by
        a stop (zero velocity) computed now. The link calls it at every pump once OFFBOARD
        is asked for (:attr:`mission.link.VehicleLink.keep_alive`)."""
        now = self.link.time_boot_ms
        if now - self._sent_ms < RESEND_S * 1e3:
            return
        if now - self._setpoint_ms > self.settings.setpoint_max_age_s * 1e3:
            self._setpoint, self._setpoint_ms = STOP, now
        self.link.send_body_velocity(*self._setpoint, time_boot_ms=self._setpoint_ms)
        self._sent_ms = now

    def _fly_to(self, goal: Array, report: FlightReport) -> GoalResult:
        # Everything allocated so far (torch, the policy, earlier goals' records) leaves
        # the collector's view: a full collection over it takes 0.1-0.3 s here, 1-3 s of
        # vehicle time at 10x, and would stall the setpoints past COM_OF_LOSS_T.
        gc.freeze()
        link, spec = self.link, self.spec
        period_ms = spec.control_period_s * 1e3
        previous = np.zeros(spec.action_dim)
        start_ms = link.time_boot_ms
        next_action_ms = float(start_ms)
        steps, path, min_lidar = 0, 0.0, math.inf
        last_position: Array | None = None
        while True:
            self._pump_or_reconnect()
            if link.time_boot_ms < next_action_ms:
                continue
            next_action_ms += period_ms
            position = link.last["LOCAL_POSITION_NED"]
            here = np.array([position.x, position.y, position.z], dtype=np.float64)
            report.trajectory_ned.append((float(here[0]), float(here[1]), float(here[2])))
            if last_position is not None:
                path += float(np.linalg.norm(here - last_position))
            last_position = here
            view = self._obstacle_view()
            elapsed = (link.time_boot_ms - start_ms) / 1e3
            if self.crash is not None and (self.aerial or spec.contact_ends_episode):
                self._command(STOP)
                return GoalResult(goal, "crash", elapsed, path, min_lidar, self.crash)
            if view.unknown_fraction > self.settings.max_unknown_fov:
                self._command(STOP)
                raise FlightAbortError(
                    EXIT_FAILSAFE,
                    f"stopped: obstacle information lost over {view.describe_unknown()}",
                )
            obs, raw = telemetry_observation(
                spec, position, link.last["ATTITUDE"], view.ranges_m, goal, previous
            )
            min_lidar = min(min_lidar, view.nearest_known_m)
            outcome = None
            if float(raw["distance_m"][0]) < spec.goal_radius_m:
                outcome = "reached"
            elif min_lidar < spec.lidar_collision_m:
                outcome = "collision"
            elif steps >= spec.max_steps:
                outcome = "timeout"
            if outcome is not None:
                self._command(STOP)
                return GoalResult(goal, outcome, elapsed, path, min_lidar)
            action = self.policy.act(obs[0])
            setpoint = action_to_setpoint(spec, action)
            assert setpoint.velocity is not None
            self._command((*setpoint.velocity, setpoint.yaw_rate_rad_s))
            previous = np.asarray(action, dtype=np.float64)
            steps += 1

    def _pump_or_reconnect(self) -> None:
        link, s = self.link, self.settings
        link.pump(0.02)
        if self.crash is None and not link.armed and "HEARTBEAT" in link.last:
            raise FlightAbortError(EXIT_FAILSAFE, "the vehicle disarmed by itself")
        if self.crash is None and link.mode is not FlightMode.OFFBOARD and link.mode is not None:
            silent = time.monotonic() - link.last_heard_s
            if silent < s.link_timeout_s:
                said = f" (it said: {link.texts[-1]!r})" if link.texts else ""
                raise FlightAbortError(
                    EXIT_FAILSAFE,
                    f"the vehicle left OFFBOARD for {link.mode.name} by itself{said}",
                )
        if time.monotonic() - link.last_heard_s < s.link_timeout_s:
            return
        self.say(f"link lost (nothing heard for {s.link_timeout_s:.0f} s); waiting for it")
        heard_before = link.last_heard_s
        try:
            link.wait(lambda: link.last_heard_s > heard_before, s.reconnect_s, "the link")
        except LinkError:
            raise FlightAbortError(
                EXIT_LINK_LOST, f"link lost and not back within {s.reconnect_s:.0f} s"
            ) from None
        # The heartbeat from before the outage says nothing about the mode now: the
        # vehicle's failsafe may have left OFFBOARD meanwhile.
        link.last.pop("HEARTBEAT", None)
        link.wait(lambda: "HEARTBEAT" in link.last, s.reconnect_s,
                  "a heartbeat after the outage")  # fmt: skip
        if link.mode is FlightMode.OFFBOARD:
            self.say("link back; still in OFFBOARD")
            return
        mode = "unknown" if link.mode is None else link.mode.name
        self.say(f"link back; the vehicle is in {mode}; taking OFFBOARD again")
        self._enter_offboard()

    def _finish(self) -> None:
        link = self.link
        if self.aerial:
            ack = link.command(mavlink.MAV_CMD_NAV_LAND)
            if not ack.accepted:
                raise FlightAbortError(EXIT_REFUSED, f"landing refused ({ack.result_name})")
            link.wait(lambda: not link.armed, 120.0, "the landing and auto-disarm")
            self.say("landed and disarmed")
        else:
            link.set_mode(FlightMode.HOLD)
            ack = link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))
            if not ack.accepted:
                raise FlightAbortError(EXIT_REFUSED, f"disarm refused ({ack.result_name})")
            link.wait(lambda: not link.armed, 5.0, "the vehicle to disarm")
            self.say("holding, disarmed")

    def _safe_stop(self) -> None:
        """Best effort after an abort: land the copter, hold the rover."""
        try:
            if self.aerial:
                self.link.command(mavlink.MAV_CMD_NAV_LAND, retries=1)
            else:
                self.link.set_mode(FlightMode.HOLD)
        except LinkError as exc:
            self.say(f"could not command the safe stop: {exc}")


def parse_goal(text: str, aerial: bool) -> Array:
    """``X,Y[,Z]``: north, east [m] and, for the copter, altitude above home [m]."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"goal {text!r}: expected numbers X,Y[,Z]") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise ValueError(f"goal {text!r}: expected X,Y or X,Y,Z")
    if aerial and len(values) != 3:
        raise ValueError(f"goal {text!r}: a copter goal needs its altitude, X,Y,Z")
    up = values[2] if len(values) == 3 else 0.0
    return np.array([values[0], values[1], -up if aerial else 0.0])


def mission_goals(mission: MissionFile, link: VehicleLink, aerial: bool) -> list[Array]:
    """A mission file's waypoints as local-NED goals. Global waypoints are placed with the
    vehicle's HOME_POSITION (its geodetic position and its local position)."""
    global_frames = {w.frame in GLOBAL_FRAMES for w in mission.waypoints}
    if global_frames == {True, False}:
        raise ValueError(f"{mission.source}: mixes global and local waypoints")
    if global_frames == {True}:
        link.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        link.wait(lambda: "HOME_POSITION" in link.last, 10.0, "HOME_POSITION")
        home = link.last["HOME_POSITION"]
        geo = GeoReference(home.latitude / 1e7, home.longitude / 1e7, home.altitude / 1e3)
        offset = np.array([home.x, home.y, home.z], dtype=np.float64)
    else:
        geo, offset = GeoReference(), np.zeros(3)
    goals = []
    for number, goal in enumerate(mission.to_goals(geo), start=1):
        local = goal + offset
        if aerial and math.isnan(local[2]):
            raise ValueError(f"{mission.source}: goal {number}: a copter's goal needs an altitude")
        if not aerial:
            local[2] = 0.0
        goals.append(local)
    if not goals:
        raise ValueError(f"{mission.source}: no waypoints to fly")
    return goals


@dataclass(frozen=True)
class FlySettings:
    """One ``navstack fly``: the vehicle's link, the policy, and where to fly it.

    Attributes:
        connect: pymavlink URL of the vehicle's offboard link.
        policy: the policy file (.pt), or an exported actor (.onnx, flown with
            onnxruntime alone: :mod:`policy.onnx_policy`).
        goals: ``X,Y[,Z]`` each: north and east of home [m] and, for the copter, the
            altitude above home [m]; or none, with
        mission: a mission file (.plan, QGC WPL 110 or TOML goal list) to fly instead.
        takeoff_alt_m: copter takeoff height above home [m]; ``None``: the first goal's.
        heartbeat_timeout_s: how long to wait for the vehicle's heartbeat [s wall].
        max_unknown_fov: the largest share of the policy's field of view allowed without
            obstacle information (0 to 1; :class:`ControllerSettings`).
    """

    connect: str
    policy: Path
    goals: tuple[str, ...] = ()
    mission: Path | None = None
    takeoff_alt_m: float | None = None
    heartbeat_timeout_s: float = 30.0
    max_unknown_fov: float = MAX_UNKNOWN_FOV

    def __post_init__(self) -> None:
        if bool(self.goals) == (self.mission is not None):
            raise ValueError("give --goal or --mission, one of them")
        checks.mavlink_url("--connect", self.connect)
        checks.readable_file("--policy", self.policy)
        if self.mission is not None:
            checks.readable_file("--mission", self.mission)
        for goal in self.goals:
            try:
                parse_goal(goal, aerial=False)  # the numbers now; a copter's altitude in flight
            except ValueError as exc:
                raise checks.OptionError(f"--{exc}") from None
        if self.takeoff_alt_m is not None:
            checks.positive("--takeoff-alt", self.takeoff_alt_m)
        checks.positive("--heartbeat-timeout", self.heartbeat_timeout_s)
        checks.within("--max-unknown-fov", self.max_unknown_fov, 0.0, 1.0)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _load_flyable(path: Path) -> FlyablePolicy:
    """A policy file, or an exported ONNX actor (run by onnxruntime; torch is not imported
    for it). Raises ``ValueError`` (a ``PolicyFileError``) with the reason."""
    if path.suffix == ".onnx":
        from policy.onnx_policy import load_onnx_policy

        return load_onnx_policy(path)
    from policy.policy_file import load_policy

    return load_policy(path)


def run_fly(settings: FlySettings) -> int:
    """``navstack fly``: load the policy, connect, and fly (module docstring); the exit
    code is the flight's, or :data:`EXIT_REFUSED` for a policy, mission or goal the
    vehicle cannot fly."""
    from mission.files import MissionFileError, read_mission

    # SIGTERM too stops the flight safely; and SIGINT is taken even where it came in
    # ignored (a process started in the background by a script inherits SIGINT ignored,
    # and Python then raises no KeyboardInterrupt for it).
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)

    try:
        policy = _load_flyable(settings.policy)
    except ValueError as exc:
        print(f"navstack fly: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    aerial = policy.spec.aerial
    link = VehicleLink(settings.connect)
    try:
        if settings.mission is not None:
            try:
                mission = read_mission(settings.mission)
            except MissionFileError as exc:
                print(f"navstack fly: {exc}", file=sys.stderr)
                return EXIT_REFUSED
            link.wait_heartbeat(settings.heartbeat_timeout_s)
            goals = mission_goals(mission, link, aerial)
        else:
            goals = [parse_goal(g, aerial) for g in settings.goals]
        takeoff = settings.takeoff_alt_m
        if takeoff is None:
            takeoff = -float(goals[0][2]) if aerial else 0.0
        controller = ControllerSettings(
            takeoff_alt_m=takeoff,
            heartbeat_timeout_s=settings.heartbeat_timeout_s,
            max_unknown_fov=settings.max_unknown_fov,
        )
        report = OffboardController(link, policy, controller).fly(goals)
        return report.exit_code
    except (ValueError, LinkError) as exc:
        print(f"navstack fly: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    finally:
        link.close()
