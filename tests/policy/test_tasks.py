"""Reward/termination branches of the two tasks and the observation's layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policy.observation import arena_diagonal_m, build_observation, wrap_angle
from policy.tasks import AERIAL, TASKS, TERRESTRIAL, Outcome, TaskSpec, evaluate
from sitl.world import load_world


def _judge(
    spec: TaskSpec, distance: float, lidar: float, contact: bool, alt: float, steps: int
) -> tuple[float, bool, bool, int]:
    r = evaluate(
        spec,
        np.array([distance]),
        np.array([lidar]),
        np.array([contact]),
        np.array([alt]),
        np.array([steps]),
    )
    return float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), int(r.outcome[0])


@pytest.mark.parametrize("spec", [AERIAL, TERRESTRIAL])
def test_branches(spec: TaskSpec) -> None:
    ok_alt = 2.0
    far, clear = 3.0, 3.0
    win, lose = spec.success_reward, spec.failure_reward
    assert _judge(spec, far, clear, False, ok_alt, 1) == (0.0, False, False, Outcome.NONE)
    inside = spec.goal_radius_m * 0.99
    assert _judge(spec, inside, clear, False, ok_alt, 1) == (win, True, False, Outcome.SUCCESS)
    near = spec.lidar_collision_m * 0.99
    assert _judge(spec, far, near, False, ok_alt, 1) == (lose, True, False, Outcome.COLLISION)
    assert _judge(spec, far, clear, True, ok_alt, 1) == (lose, True, False, Outcome.COLLISION)
    timeout = _judge(spec, far, clear, False, ok_alt, spec.max_steps)
    assert timeout == (lose, False, True, Outcome.TIMEOUT)
    assert _judge(spec, far, clear, False, ok_alt, spec.max_steps - 1)[3] == Outcome.NONE
    # Collision on the last step is a collision, not a timeout.
    assert _judge(spec, far, near, False, ok_alt, spec.max_steps)[3] == Outcome.COLLISION


def test_aerial_altitude_bounds() -> None:
    low, high = AERIAL.altitude_limits_m or (0.0, 0.0)
    assert (low, high) == (0.1, 4.8)
    for alt in (low - 0.01, high + 0.01):
        assert _judge(AERIAL, 3.0, 3.0, False, alt, 1) == (-20.0, True, False, Outcome.COLLISION)
    assert _judge(AERIAL, 3.0, 3.0, False, low + 0.01, 1)[3] == Outcome.NONE
    # Ground robots ignore altitude.
    assert _judge(TERRESTRIAL, 3.0, 3.0, False, -5.0, 1)[3] == Outcome.NONE


def test_table_values() -> None:
    assert (AERIAL.success_reward, AERIAL.failure_reward, AERIAL.max_steps) == (200, -20, 500)
    assert (TERRESTRIAL.success_reward, TERRESTRIAL.failure_reward) == (100, -10)
    assert TERRESTRIAL.max_steps == 250
    assert (AERIAL.control_period_s, TERRESTRIAL.control_period_s) == (0.2, 0.15)
    assert AERIAL.action_low == (0.0, -0.25, -0.25) and AERIAL.action_high == (0.25,) * 3
    assert TERRESTRIAL.action_low == (0.0, -0.25) and TERRESTRIAL.action_high == (0.25, 0.25)
    assert (AERIAL.observation_size, TERRESTRIAL.observation_size) == (26, 14)
    assert set(TASKS) == {"aerial", "terrestrial"}


def test_wrap_angle() -> None:
    a = wrap_angle(np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, 7.0]))
    np.testing.assert_allclose(a, [0.0, math.pi, math.pi, -math.pi / 2, 7.0 - 2 * math.pi])


def test_aerial_observation_layout() -> None:
    world = load_world("aerial-train")
    diag = arena_diagonal_m(AERIAL, world)
    assert diag == pytest.approx(math.hypot(10, 10, 5))
    ranges = np.full((2, 20), 5.0)
    ranges[1, 3] = 0.1
    pos = np.array([[0.0, 0.0, -1.0], [1.0, 1.0, -2.0]])
    # Goal 3 m north, 4 m east of env 0 and 1 m higher; env 1 faces it exactly.
    goal = np.array([[3.0, 4.0, -2.0], [1.0, 4.0, -2.0]])
    yaw = np.array([0.0, math.pi / 2])
    prev = np.array([[0.0, -0.25, 0.25], [0.125, 0.0, 0.0]])
    obs, raw = build_observation(
        AERIAL, ranges, pos, yaw, goal, prev, np.zeros(2), np.zeros(2), diag
    )
    assert obs.shape == (2, 26) and obs.dtype == np.float32
    assert np.all(obs >= -1) and np.all(obs <= 1)
    np.testing.assert_allclose(obs[0, :20], 0.5)
    assert obs[1, 3] == pytest.approx(0.01)
    np.testing.assert_allclose(obs[:, 20:23], [[-1, -1, 1], [0, 0, 0]], atol=1e-7)
    assert raw["distance_m"][0] == pytest.approx(math.sqrt(26))
    assert obs[0, 23] == pytest.approx(math.sqrt(26) / diag)
    assert raw["heading_rad"][0] == pytest.approx(math.atan2(4, 3))
    assert obs[0, 24] == pytest.approx(math.atan2(4, 3) / math.pi)
    assert obs[1, 24] == pytest.approx(0.0, abs=1e-7)
    assert raw["elevation_rad"][0] == pytest.approx(math.atan2(1, 5))
    assert obs[0, 25] == pytest.approx(math.atan2(1, 5) / math.pi)


def test_terrestrial_observation_layout() -> None:
    world = load_world("terrestrial-train")
    diag = arena_diagonal_m(TERRESTRIAL, world)
    assert diag == pytest.approx(math.hypot(5, 5))
    ranges = np.full((1, 10), 3.5)
    pos, goal = np.zeros((1, 3)), np.array([[-1.0, 0.0, 0.0]])
    obs, raw = build_observation(
        TERRESTRIAL, ranges, pos, np.zeros(1), goal, np.zeros((1, 2)),
        np.array([0.125]), np.array([-0.25]), diag,
    )  # fmt: skip
    assert obs.shape == (1, 14)
    np.testing.assert_allclose(obs[0, :10], 1.0)
    np.testing.assert_allclose(obs[0, 10:], [1 / diag, 1.0, 0.5, -1.0], rtol=1e-6)
    assert raw["speed_mps"][0] == 0.125 and raw["yaw_rate_radps"][0] == -0.25


def test_observation_rejects_bad_input() -> None:
    args = (np.zeros((1, 3)), np.zeros(1), np.ones((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="ranges_m"):
        build_observation(AERIAL, np.ones((1, 19)), *args, np.zeros(1), np.zeros(1), 1.0)
    bad = np.ones((1, 20))
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        build_observation(AERIAL, bad, *args, np.zeros(1), np.zeros(1), 1.0)
