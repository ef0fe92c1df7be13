"""The offboard controller against a real `navstack sitl` process on loopback, with the
bundled policies: goals reached, no collision; and the SITL evaluation level."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mission.bundled import bundled_policy, bundled_scenarios
from mission.link import VehicleLink
from mission.offboard import EXIT_OK, ControllerSettings, OffboardController
from mission.scenarios import load_scenario, run_scenario
from mission.sitl_eval import evaluate_in_sitl
from policy.evaluate import episode_seeds
from policy.policy_file import load_policy
from tests.untrained import untrained_authors_policy

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


@pytest.mark.parametrize("name", ["rover-train", "demo-copter"])
def test_bundled_scenarios_pass(tmp_path: Path, name: str) -> None:
    path = next(p for p in bundled_scenarios() if p.stem == name)
    scenario = load_scenario(path)
    result = run_scenario(scenario, tmp_path, say=lambda _: None)
    assert result.passed, result.line()
    assert result.report.exit_code == EXIT_OK
    assert result.min_clearance_m >= scenario.criteria.min_clearance_m
    last = result.report.trajectory_ned[-1]
    goal = scenario.goals[-1]
    spec = load_policy(scenario.policy).spec
    # The estimate ended inside the arrival radius of the last goal.
    reach = np.asarray(last) - goal
    distance = np.linalg.norm(reach if spec.altitude_limits_m else reach[:2])
    assert distance < spec.goal_radius_m + 0.1


def test_refused_arming_is_reported(tmp_path: Path) -> None:
    """A vehicle that will not arm (here: a rover policy asked to fly a copter is refused
    before arming; a real refusal is the same exit path) ends with a clear reason."""
    from mission.sitl_process import running_sitl

    policy = load_policy(bundled_policy("terrestrial"))
    with running_sitl(tmp_path, "copter", "aerial-train", speedup="4") as sitl:
        link = VehicleLink(sitl.offboard_url)
        try:
            report = OffboardController(link, policy, ControllerSettings(), say=lambda _: None).fly(
                [np.zeros(3)]
            )
        finally:
            link.close()
    assert report.exit_code != EXIT_OK
    assert "cannot fly MAV_TYPE" in report.reason


def test_sitl_evaluation_is_the_fixed_episodes(tmp_path: Path) -> None:
    policy = load_policy(bundled_policy("terrestrial"))
    report, records = evaluate_in_sitl(
        policy, "terrestrial-train", episodes=3, seed=0, work_dir=tmp_path, say=lambda _: None
    )
    assert report.episodes == 3 and report.fidelity == "sitl"
    assert [r.seed for r in records] == episode_seeds(0, 3)
    assert all(len(r.path_ned) >= 1 for r in records)


def test_an_authors_policy_flies_in_the_sitl_in_its_protocol(tmp_path: Path) -> None:
    """The SITL level of the authors' terrestrial task: the SITL carries the authors' LIDAR
    (counter-clockwise beams, backwards on the wire), the episode starts at the world's
    fixed start, and the controller flies the policy's raw observations (an untrained actor:
    the path, not the skill)."""
    path = untrained_authors_policy(tmp_path)
    report, records = evaluate_in_sitl(
        load_policy(path), "terrestrial-authors-unknown", episodes=1, seed=0,
        work_dir=tmp_path / "sitl", say=lambda _: None,
    )  # fmt: skip
    assert report.episodes == 1 and report.fidelity == "sitl"
    start = records[0].path_ned[0]
    assert np.hypot(start[0], start[1]) < 0.3  # stage 2's spawn, the origin
    log = next((tmp_path / "sitl").glob("sitl-*.log")).read_text()
    assert "terrestrial-authors-unknown" in log


@pytest.mark.parametrize("layout", ["px4-72", "distance-sensors"])
@pytest.mark.parametrize(
    ("robot", "world"), [("terrestrial", "terrestrial-train"), ("aerial", "aerial-unknown")]
)
def test_the_bundled_policies_fly_any_obstacle_layout(
    tmp_path: Path, layout: str, robot: str, world: str
) -> None:
    """The SITL's other obstacle layouts (PX4's 72 north-aligned sectors, a ring of eight
    rangefinders) read through the obstacle map: the bundled policies fly the first four
    episodes end to end, without a failsafe, and reach at least two goals. With the task's
    own layout they reach all four; what the other layouts cost in success is measured
    over more episodes in mission/policies/README.md (the rover with the ring of
    rangefinders reaches the first two only)."""
    policy = load_policy(bundled_policy(robot))
    report, _ = evaluate_in_sitl(
        policy, world, episodes=4, seed=0, work_dir=tmp_path, say=lambda _: None,
        obstacle_layout=layout,
    )  # fmt: skip
    assert report.successes >= 2, report.summary_line()
    assert report.failsafes == 0, report.summary_line()
