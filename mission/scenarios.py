"""SITL test missions: a scenario file names a vehicle, a world, a start, goals, a policy
and pass criteria; :func:`run_scenario` starts the SITL, flies the policy through the goals
with the offboard controller over MAVLink, and judges the flight. ``navstack mission-test``
and ``navstack demo`` run them.

A scenario file (TOML)::

    name = "copter-unknown-three-goals"
    vehicle = "copter"                # or "rover"
    world = "aerial-unknown"
    policy = "aerial"                 # a bundled policy's name, or a path (relative to the file)
    start = [-3.0, -3.0]              # north, east [m]
    speedup = 10                      # sim seconds per wall second
    takeoff_alt = 1.5                 # copter [m]; default: the first goal's altitude
    seed = 0

    [[goal]]                          # north, east [m]; up [m] for the copter
    north = 3.0
    east = -3.0
    up = 1.5

    [criteria]
    all_goals = true                  # every goal reached
    max_time_s = 240.0                # vehicle time for the whole flight
    min_clearance_m = 0.5             # smallest LIDAR range allowed

Bundled scenarios live in ``mission/scenarios/``; bundled policies in ``mission/policies/``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.modes import VehicleKind
from mission.bundled import bundled_policies, bundled_policy, bundled_scenarios
from mission.files.fields import Fields
from mission.link import VehicleLink
from mission.offboard import ControllerSettings, FlightReport, OffboardController
from mission.sitl_process import running_sitl
from navstack import checks
from policy.policy_file import Policy, load_policy
from policy.tasks import TASKS, TaskSpec
from sitl.vehicle import default_body_radius_m
from sitl.world import VEHICLE_ROBOT, WorldError, load_world


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message names the file and the field."""


@dataclass(frozen=True)
class Criteria:
    """What a flight must show to pass."""

    all_goals: bool = True
    max_time_s: float = math.inf
    min_clearance_m: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One SITL test mission (module docstring)."""

    name: str
    vehicle: str
    world: str
    policy: Path
    goals: tuple[NDArray[np.float64], ...]
    start: tuple[float, float] | None = None
    speedup: float = 10.0
    takeoff_alt_m: float | None = None
    seed: int = 0
    criteria: Criteria = field(default_factory=Criteria)
    source: Path | None = None

    @property
    def task(self) -> TaskSpec:
        """The task of the scenario's vehicle."""
        return TASKS[VEHICLE_ROBOT[VehicleKind(self.vehicle)]]


@dataclass(frozen=True)
class ScenarioResult:
    """A scenario's verdict and the numbers it was judged on."""

    scenario: Scenario
    passed: bool
    failures: tuple[str, ...]
    report: FlightReport
    time_s: float
    path_m: float
    min_clearance_m: float

    def line(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        text = (
            f"{verdict} {self.scenario.name}: {self.report.reached}/{len(self.scenario.goals)} "
            f"goals, {self.time_s:.1f} s, path {self.path_m:.2f} m, "
            f"min clearance {self.min_clearance_m:.2f} m"
        )
        return text + (f" ({'; '.join(self.failures)})" if self.failures else "")


_TOP_FIELDS = {"name", "vehicle", "world", "policy", "start", "speedup", "takeoff_alt", "seed",
               "goal", "criteria"}  # fmt: skip


def _at_least(f: Fields, value: float, where: str, low: float, *, above: bool = False) -> float:
    """``value``, refused unless at least ``low`` (above it with ``above``)."""
    if value < low or (above and value == low):
        raise f.error(where, f"must be {'above' if above else 'at least'} {low:g}, got {value!r}")
    return value


def load_scenario(path: Path) -> Scenario:
    """Read a scenario file and check it against its world: every value of its type and
    range, the start and the goals in the world's free space (a copter's below the
    arena's height), the policy a file that exists. :class:`ScenarioError` names the file,
    the field and the reason."""
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    f = Fields(str(path), ScenarioError)
    f.reject_unknown(data, _TOP_FIELDS, "")
    vehicle = f.text(f.get(data, "vehicle", ""), "vehicle")
    try:
        kind = VehicleKind(vehicle)
    except ValueError:
        kinds = " or ".join(k.value for k in VehicleKind)
        raise f.error("vehicle", f"{vehicle!r} is not {kinds}") from None
    task = TASKS[VEHICLE_ROBOT[kind]]
    world_name = f.text(f.get(data, "world", ""), "world")
    try:
        world = load_world(world_name)
    except WorldError as exc:
        raise f.error("world", str(exc)) from None
    if world.robot != task.robot:
        raise f.error("world", f"{world.name} is a world of the {world.robot} robot")
    policy_text = f.text(f.get(data, "policy", ""), "policy")
    policy = (
        bundled_policy(policy_text)
        if policy_text in bundled_policies()
        else (path.parent / policy_text)
    )
    if not policy.is_file():
        raise f.error("policy", f"{policy}: no such file (nor a bundled policy's name)")

    def in_world(where: str, north: float, east: float, up: float | None = None) -> None:
        problem = world.point_problem(north, east, up)
        if problem is not None:
            raise f.error(where, f"({north:g}, {east:g}) is {problem} of {world.name}")

    goals_data = f.array(f.get(data, "goal", ""), "goal")
    if not goals_data:
        raise f.error("goal", "at least one [[goal]] is needed")
    goals = []
    for i, raw in enumerate(goals_data):
        where = f"goal[{i}]"
        goal, north, east = f.goal(raw, where)
        up = f.number(f.get(goal, "up", where), f"{where}.up") if task.aerial else None
        if not task.aerial and "up" in goal:  # a rover keeps to the ground: checked, unused
            f.number(goal["up"], f"{where}.up")
        in_world(where, north, east, up)
        goals.append(np.array([north, east, -(up or 0.0)]))
    start = None
    if "start" in data:
        north, east = (
            f.number(v, f"start[{i}]") for i, v in enumerate(f.array(data["start"], "start", 2))
        )
        in_world("start", north, east)
        radius = default_body_radius_m(kind)
        if not world.is_clear(north, east, radius):
            raise f.error(
                "start", f"the {vehicle}'s body (radius {radius:g} m) touches an obstacle or wall"
            )
        start = (north, east)
    raw_criteria = f.table(data.get("criteria", {}), "criteria")
    f.reject_unknown(raw_criteria, {"all_goals", "max_time_s", "min_clearance_m"}, "criteria")
    criteria = Criteria()
    if "all_goals" in raw_criteria:
        criteria = replace(
            criteria, all_goals=f.flag(raw_criteria["all_goals"], "criteria.all_goals")
        )
    if "max_time_s" in raw_criteria:
        seconds = f.number(raw_criteria["max_time_s"], "criteria.max_time_s")
        criteria = replace(
            criteria, max_time_s=_at_least(f, seconds, "criteria.max_time_s", 0, above=True)
        )
    if "min_clearance_m" in raw_criteria:
        metres = f.number(raw_criteria["min_clearance_m"], "criteria.min_clearance_m")
        criteria = replace(
            criteria, min_clearance_m=_at_least(f, metres, "criteria.min_clearance_m", 0)
        )
    takeoff = None
    if "takeoff_alt" in data:
        if not task.aerial:
            raise f.error("takeoff_alt", f"only a copter takes off, not a {vehicle}")
        takeoff = _at_least(
            f, f.number(data["takeoff_alt"], "takeoff_alt"), "takeoff_alt", 0, above=True
        )
        if not takeoff < world.height:
            raise f.error(
                "takeoff_alt", f"{takeoff:g} m is not below the arena's {world.height:g} m"
            )
    speedup = f.number(data.get("speedup", 10.0), "speedup")
    seed = f.integer(data.get("seed", 0), "seed")
    return Scenario(
        name=f.text(data.get("name", path.stem), "name"),
        vehicle=vehicle,
        world=world_name,
        policy=policy,
        goals=tuple(goals),
        start=start,
        speedup=_at_least(f, speedup, "speedup", 0, above=True),
        takeoff_alt_m=takeoff,
        seed=int(_at_least(f, seed, "seed", 0)),
        criteria=criteria,
        source=path,
    )


SCENARIO_OUTPUTS = ("sitl-*.log", "params-*.json")
"""What a scenario's run writes into its work directory (:func:`running_sitl`)."""


@dataclass(frozen=True)
class MissionTestSettings:
    """One ``navstack mission-test``: scenario files and where their runs go.

    Attributes:
        scenarios: the scenario files; none: the bundled ones.
        out: each scenario runs in ``out/<its name>``.
        force: run into directories that hold an earlier run's files
            (:data:`SCENARIO_OUTPUTS`), which are refused otherwise.

    Every scenario file is read (:func:`load_scenario`) and the output directories are
    checked on construction: a bad one raises ValueError, before any flight.
    """

    scenarios: tuple[Path, ...] = ()
    out: Path = Path("navstack-mission-test")
    force: bool = False
    loaded: tuple[Scenario, ...] = field(init=False, compare=False, repr=False)
    """The scenarios, read."""

    def __post_init__(self) -> None:
        for path in self.scenarios:
            checks.readable_file("scenario", path)
        loaded = tuple(load_scenario(path) for path in self.scenarios or bundled_scenarios())
        object.__setattr__(self, "loaded", loaded)
        checks.output_dir("--out", self.out, (), self.force)
        for scenario in loaded:
            checks.output_dir("--out", self.out / scenario.name, SCENARIO_OUTPUTS, self.force)


def run_scenario(
    scenario: Scenario,
    work_dir: Path,
    *,
    instance: int | None = None,
    gcs_port: int | None = None,
    offboard_port: int | None = None,
    tlog: Path | None = None,
    say: Any = print,
    policy: Policy | None = None,
) -> ScenarioResult:
    """Start the scenario's SITL, fly it, judge it (see the module docstring)."""
    policy = policy or load_policy(scenario.policy, robot=scenario.task.robot)
    extra = ["--seed", str(scenario.seed)]
    if scenario.start is not None:
        extra.append(f"--start={scenario.start[0]},{scenario.start[1]}")
    if tlog is not None:
        extra += ["--tlog", str(tlog)]
    speedup = f"{scenario.speedup:g}"
    with running_sitl(
        work_dir, scenario.vehicle, scenario.world, instance=instance, speedup=speedup,
        gcs_port=gcs_port, offboard_port=offboard_port, extra=extra,
    ) as sitl:  # fmt: skip
        say(
            f"SITL {scenario.vehicle} in {scenario.world} at {speedup}x; a ground station "
            f"can watch on udp 127.0.0.1:{sitl.gcs_port} (QGroundControl: add a UDP link "
            f"on that port; MAVProxy: mavproxy.py --master=udpin:127.0.0.1:{sitl.gcs_port})"
        )
        takeoff = scenario.takeoff_alt_m
        if takeoff is None and scenario.task.aerial:
            takeoff = -float(scenario.goals[0][2])
        settings = ControllerSettings(takeoff_alt_m=takeoff or 0.0)
        link = VehicleLink(sitl.offboard_url)
        try:
            report = OffboardController(link, policy, settings, say=say).fly(scenario.goals)
        finally:
            link.close()
    return judge(scenario, report)


def judge(scenario: Scenario, report: FlightReport) -> ScenarioResult:
    """Apply a scenario's criteria to a flight."""
    c = scenario.criteria
    time_s = sum(g.time_s for g in report.goals)
    path = sum(g.path_m for g in report.goals)
    clearance = min((g.min_lidar_m for g in report.goals), default=math.nan)
    failures = []
    if report.reason:
        failures.append(report.reason)
    if c.all_goals and report.reached < len(scenario.goals):
        failures.append(f"{report.reached} of {len(scenario.goals)} goals reached")
    if time_s > c.max_time_s:
        failures.append(f"took {time_s:.1f} s > {c.max_time_s:.1f} s")
    if not clearance >= c.min_clearance_m:
        failures.append(f"clearance {clearance:.2f} m < {c.min_clearance_m:.2f} m")
    return ScenarioResult(scenario, not failures, tuple(failures), report, time_s, path, clearance)
