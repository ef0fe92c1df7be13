"""Scenario files: the bundled ones load, bad ones are refused with their field, and the
criteria judge a flight."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mission.bundled import bundled_policies, bundled_policy, bundled_scenarios
from mission.offboard import FlightReport, GoalResult
from mission.scenarios import Criteria, ScenarioError, judge, load_scenario
from policy.tasks import TASKS
from sitl.world import load_world
from tests.fuzzing import FUZZ, mutated


def test_one_bundled_policy_per_robot() -> None:
    assert bundled_policies() == tuple(sorted(TASKS))
    assert all(bundled_policy(name).is_file() for name in bundled_policies())


def test_bundled_scenarios_load_and_their_goals_are_in_free_space() -> None:
    paths = bundled_scenarios()
    assert {p.stem for p in paths} >= {"demo-copter", "demo-rover"}
    for path in paths:
        scenario = load_scenario(path)
        world = load_world(scenario.world)
        assert world.robot == {"copter": "aerial", "rover": "terrestrial"}[scenario.vehicle]
        assert scenario.policy.name in ("aerial.pt", "terrestrial.pt")
        points = [*(g[:2] for g in scenario.goals)]
        if scenario.start is not None:
            points.append(np.array(scenario.start))
        for point in points:
            assert world.is_clear(float(point[0]), float(point[1]), world.spawn.clearance)


GOOD = """
name = "t"
vehicle = "copter"
world = "aerial-unknown"
policy = "aerial"
[[goal]]
north = 1.0
east = 2.0
up = 1.5
"""


@pytest.mark.parametrize(
    ("text", "where"),
    [
        (GOOD.replace('vehicle = "copter"', 'vehicle = "boat"'), "vehicle"),
        (GOOD.replace("up = 1.5", ""), "goal[0].up"),
        (GOOD.replace("north = 1.0", 'north = "one"'), "goal[0].north"),
        ("colour = 3\n" + GOOD, "colour"),
        (GOOD + "colour = 3\n", "goal[0].colour"),
        (GOOD + "[criteria]\nfastest = true\n", "criteria.fastest"),
        (GOOD.replace('world = "aerial-unknown"\n', ""), "world"),
        ("start = [1.0]\n" + GOOD, "start"),
        ("vehicle = [", "t.toml"),
    ],
)
def test_bad_scenarios_are_refused_with_their_field(tmp_path: Path, text: str, where: str) -> None:
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=where.replace("[", r"\[").replace(".", r"\.")):
        load_scenario(path)


BAD_VALUES = [
    (GOOD.replace("north = 1.0", "north = nan"), "goal[0].north", "must be finite"),
    (GOOD.replace("east = 2.0", "east = inf"), "goal[0].east", "must be finite"),
    (GOOD.replace("north = 1.0", "north = 7.0"), "goal[0]", "outside the arena"),
    (GOOD.replace("north = 1.0", "north = 0.2").replace("east = 2.0", "east = 0.5"), "goal[0]",
     "inside an obstacle"),
    (GOOD.replace("up = 1.5", "up = 0"), "goal[0]", "altitude 0 m is not between"),
    (GOOD.replace("up = 1.5", "up = 6"), "goal[0]", "altitude 6 m is not between"),
    (GOOD.replace("up = 1.5", "up = true"), "goal[0].up", "expected a number"),
    (GOOD + "[[goal]]\nnorth = 1\n", "goal[1].east", "missing"),
    ("goal = 5\n" + GOOD.split("[[goal]]")[0], "goal", "expected an array"),
    ("goal = [1, 2]\n" + GOOD.split("[[goal]]")[0], "goal[0]", "expected an object/table"),
    ("goal = []\n" + GOOD.split("[[goal]]")[0], "goal", "at least one"),
    ("start = [0.0, 0.5]\n" + GOOD, "start", "inside an obstacle"),
    ("start = [0.0, 1.15]\n" + GOOD, "start", "body (radius 0.3 m) touches"),
    ("start = [9.0, 0.0]\n" + GOOD, "start", "outside the arena"),
    ("start = [true, 1.0]\n" + GOOD, "start[0]", "expected a number"),
    ("start = [nan, 1.0]\n" + GOOD, "start[0]", "must be finite"),
    ('start = "here"\n' + GOOD, "start", "expected an array"),
    ("speedup = 0\n" + GOOD, "speedup", "must be above 0"),
    ("speedup = nan\n" + GOOD, "speedup", "must be finite"),
    ('speedup = "fast"\n' + GOOD, "speedup", "expected a number"),
    ("seed = -1\n" + GOOD, "seed", "must be at least 0"),
    ("seed = 1.5\n" + GOOD, "seed", "expected an integer"),
    ("takeoff_alt = nan\n" + GOOD, "takeoff_alt", "must be finite"),
    ("takeoff_alt = -1\n" + GOOD, "takeoff_alt", "must be above 0"),
    ("takeoff_alt = 9\n" + GOOD, "takeoff_alt", "not below the arena"),
    (GOOD.replace('name = "t"', "name = 3"), "name", "expected a string"),
    (GOOD.replace('policy = "aerial"', 'policy = "nowhere.pt"'), "policy", "no such file"),
    (GOOD.replace('policy = "aerial"', "policy = 1"), "policy", "expected a string"),
    (GOOD.replace('world = "aerial-unknown"', 'world = "atlantis"'), "world", "no world named"),
    (GOOD.replace('world = "aerial-unknown"', 'world = "terrestrial-train"'), "world",
     "world of the terrestrial robot"),
    (GOOD + "[criteria]\nmax_time_s = 0\n", "criteria.max_time_s", "must be above 0"),
    (GOOD + "[criteria]\nmax_time_s = \"long\"\n", "criteria.max_time_s", "expected a number"),
    (GOOD + "[criteria]\nmin_clearance_m = -1\n", "criteria.min_clearance_m", "at least 0"),
    (GOOD + "[criteria]\nall_goals = 1\n", "criteria.all_goals", "expected true or false"),
    ("criteria = 1\n" + GOOD, "criteria", "expected an object/table"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "where", "reason"), BAD_VALUES)
def test_scenario_values_are_checked_against_their_world(
    tmp_path: Path, text: str, where: str, reason: str
) -> None:
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: {where}: ") and reason in str(info.value)


def test_rover_goals_need_no_altitude(tmp_path: Path) -> None:
    path = tmp_path / "r.toml"
    path.write_text(
        GOOD.replace("copter", "rover").replace("aerial-unknown", "terrestrial-unknown")
        .replace('"aerial"', '"terrestrial"').replace("up = 1.5", "")
    )  # fmt: skip
    scenario = load_scenario(path)
    np.testing.assert_array_equal(scenario.goals[0], [1.0, 2.0, 0.0])


def test_judge_applies_every_criterion(tmp_path: Path) -> None:
    path = tmp_path / "t.toml"
    path.write_text(GOOD)
    scenario = load_scenario(path)
    goal = GoalResult(np.zeros(3), "reached", time_s=30.0, path_m=4.0, min_lidar_m=0.8)
    report = FlightReport(goals=[goal])
    assert judge(scenario, report).passed
    strict = type(scenario)(**{**scenario.__dict__, "criteria": Criteria(True, 20.0, 1.0)})
    result = judge(strict, report)
    assert not result.passed
    assert any("took 30.0 s" in f for f in result.failures)
    assert any("clearance 0.80 m" in f for f in result.failures)
    missed = FlightReport(goals=[GoalResult(np.zeros(3), "timeout", 99.0, 1.0, math.inf)])
    assert "0 of 1 goals reached" in judge(scenario, missed).failures


# ---------------------------------------------------------------------------- fuzz

SCENARIO_TEXTS = sorted(path.read_text() for path in bundled_scenarios())


@FUZZ
@given(st.data())
def test_fuzz_mutated_scenario_files_load_or_are_refused(data: st.DataObject) -> None:
    """A mutated bundled scenario is refused (ScenarioError), or every goal and the start
    of the scenario it is lie in its world's free space."""
    text = data.draw(mutated(data.draw(st.sampled_from(SCENARIO_TEXTS))))
    with tempfile.TemporaryDirectory() as work:
        path = Path(work) / "fuzz.toml"
        path.write_text(text)
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            assert str(exc).startswith(f"{path}: ")
            return
    world = load_world(scenario.world)
    up = (lambda goal: -goal[2]) if scenario.task.aerial else (lambda goal: None)
    assert all(world.point_problem(g[0], g[1], up(g)) is None for g in scenario.goals)
    assert scenario.start is None or world.point_problem(*scenario.start) is None
    assert scenario.speedup > 0 and scenario.seed >= 0
