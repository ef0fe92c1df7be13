"""The ``authors`` protocol's tasks: each of their rules, as their code has it.

The expectations are hand-computed from the authors' code (raulsteinmetz/ros2-rl for the
terrestrial task, ricardoGrando/hydrone_deep_rl_jint for the aerial group's), in their
frame where that is what they compute: angles counter-clockwise, as ROS counts them.
"""

import dataclasses
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import policy  # noqa: F401  (registers the envs)
from mission.bundled import bundled_policy
from policy.actions import action_to_setpoint, batched_commands
from policy.envs import AerialNavEnv, TerrestrialNavEnv
from policy.fast_env import FastNavCore, FastNavVectorEnv
from policy.observation import AUTHORS_NO_RETURN_M, build_observation, observation_names
from policy.tasks import (
    AERIAL,
    AUTHORS_AERIAL,
    AUTHORS_TERRESTRIAL,
    PROTOCOLS,
    TERRESTRIAL,
    Outcome,
    TaskSpec,
    task,
)
from tests.untrained import untrained_authors_policy


def test_protocols_and_their_gymnasium_ids() -> None:
    assert PROTOCOLS == ("navstack", "authors")
    assert task("terrestrial", "authors") is AUTHORS_TERRESTRIAL
    for env_id, spec in (
        ("navstack/TerrestrialNavAuthors-v0", AUTHORS_TERRESTRIAL),
        ("navstack/AerialNavAuthors-v0", AUTHORS_AERIAL),
    ):
        env = gym.make(env_id)
        assert env.unwrapped.task is spec  # type: ignore[attr-defined]
    keyword = gym.make("navstack/TerrestrialNav-v0", protocol="authors")
    assert keyword.unwrapped.task is AUTHORS_TERRESTRIAL  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="protocol must be one of"):
        task("terrestrial", "theirs")  # type: ignore[arg-type]


@pytest.mark.parametrize("cls", [TerrestrialNavEnv, AerialNavEnv])
def test_authors_envs_pass_the_gymnasium_checker(cls: type) -> None:
    check_env(cls(protocol="authors"), skip_render_check=True)


def test_terrestrial_rules_are_theirs() -> None:
    spec = AUTHORS_TERRESTRIAL
    assert (spec.goal_radius_m, spec.lidar_collision_m) == (0.3, 0.19)
    assert (spec.success_reward, spec.failure_reward) == (100.0, -10.0)
    assert (spec.control_period_s, spec.max_steps) == (0.2, 250)
    assert spec.action_low == (-0.25, -0.25) and spec.action_high == (0.25, 0.25)
    assert not spec.contact_ends_episode and spec.goals_per_episode == "one"
    assert (spec.default_world, spec.unknown_world) == (
        "terrestrial-authors-train",
        "terrestrial-authors-unknown",
    )


def test_aerial_rules_are_the_papers_where_explicit() -> None:
    spec = AUTHORS_AERIAL
    assert (spec.goal_radius_m, spec.lidar_collision_m) == (0.5, 0.5)
    assert (spec.success_reward, spec.failure_reward) == (200.0, -20.0)
    assert (spec.max_steps, spec.control_period_s) == (500, 0.2)
    assert spec.altitude_limits_m == (-0.1, 4.8)
    assert spec.action_low == (0.0, -0.25, -0.25) and spec.action_high == (0.25, 0.25, 0.25)
    assert spec.goals_per_episode == "many"


def test_terrestrial_action_map_is_abs_linear_and_twice_the_angular_counter_clockwise() -> None:
    spec = AUTHORS_TERRESTRIAL
    setpoint = action_to_setpoint(spec, [-0.2, 0.1])
    assert setpoint.velocity == (0.2, 0.0, 0.0)  # |a0|: backwards is forwards
    assert setpoint.yaw_rate_rad_s == pytest.approx(-0.2)  # 2·a1 to the left is −0.2 in NED
    aerial = action_to_setpoint(AUTHORS_AERIAL, [0.1, 0.2, 0.25])
    assert aerial.velocity == (0.1, 0.0, -0.2)
    assert aerial.yaw_rate_rad_s == pytest.approx(-0.25)  # a rate, not Δyaw per step


@pytest.mark.parametrize("spec", [TERRESTRIAL, AERIAL, AUTHORS_TERRESTRIAL, AUTHORS_AERIAL])
def test_batched_commands_are_what_the_setpoint_asks(spec: TaskSpec) -> None:
    low, high = spec.action_bounds()
    actions = np.random.default_rng(0).uniform(low, high, (50, len(low)))
    batched = batched_commands(spec, actions)
    for action, command in zip(actions, batched, strict=True):
        sp = action_to_setpoint(spec, action)
        assert sp.velocity is not None
        np.testing.assert_allclose(command, [sp.velocity[0], -sp.velocity[2], sp.yaw_rate_rad_s])


def test_terrestrial_observation_is_raw_with_commanded_velocities() -> None:
    spec = AUTHORS_TERRESTRIAL
    ranges = np.full((1, 10), 3.5)
    ranges[0, 3] = 0.7
    # At the origin heading north; the goal 1 m west: to the robot's left, +90° in theirs.
    obs, raw = build_observation(
        spec, ranges, np.zeros((1, 3)), np.zeros(1), np.array([[0.0, -1.0, 0.0]]),
        np.array([[-0.2, 0.1]]), np.zeros(1), np.zeros(1), 1.0,
    )  # fmt: skip
    assert obs.shape == (1, 14) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[0, :10], ranges[0])  # metres, not normalised
    np.testing.assert_allclose(obs[0, 10:], [1.0, math.pi / 2, 0.2, 0.2], rtol=1e-6)
    assert observation_names(spec)[10:] == [
        "distance", "heading_ccw", "commanded_speed", "commanded_yaw_rate_ccw",
    ]  # fmt: skip
    assert raw["distance_m"][0] == pytest.approx(1.0)


def test_aerial_observation_order_units_and_no_return() -> None:
    spec = AUTHORS_AERIAL
    ranges = np.full((1, 20), spec.lidar.max_range_m)
    ranges[0, 5] = 2.0
    goal = np.array([[3.0, 0.0, -4.0]])  # 3 m ahead and 4 m up from (0, 0, 0) facing north
    obs, _ = build_observation(
        spec, ranges, np.zeros((1, 3)), np.zeros(1), goal, np.array([[0.1, -0.2, 0.05]]),
        np.zeros(1), np.zeros(1), 1.0,
    )  # fmt: skip
    expected_ranges = np.full(20, AUTHORS_NO_RETURN_M)
    expected_ranges[5] = 2.0
    np.testing.assert_allclose(obs[0, :20], expected_ranges)
    np.testing.assert_allclose(obs[0, 20:23], [0.1, -0.2, 0.05], rtol=1e-6)
    np.testing.assert_allclose(obs[0, 23:], [0.0, math.atan2(4, 3), 5.0], rtol=1e-6)
    assert observation_names(spec)[23:] == ["heading_ccw", "elevation", "distance"]


def _core(spec: TaskSpec, world: str | None = None, single_goal: bool = False) -> FastNavCore:
    core = FastNavCore(spec, 1, world, single_goal=single_goal)
    core.seed([0])
    core.reset_envs(np.arange(1))
    return core


def test_terrestrial_episodes_start_at_their_spawn_and_a_turn_left_is_left() -> None:
    core = _core(AUTHORS_TERRESTRIAL)
    start = core.world.spawn.start
    assert start is not None
    np.testing.assert_array_equal(core.position[0], [1.6, -1.6, 0.0])
    assert core.yaw[0] == pytest.approx(start.yaw)
    yaw_before = core.yaw[0]
    core.advance(np.array([[0.0, 0.25]]), np.ones(1, dtype=bool))  # a1 > 0: turn left
    turned = math.remainder(core.yaw[0] - yaw_before, math.tau)
    assert turned < -0.05  # left is counter-clockwise from above: negative NED yaw


def test_terrestrial_contact_blocks_and_only_the_lidar_collides() -> None:
    # The 0.1 m cube under the LIDAR in stage 4: driving into it stops the robot, and since
    # no beam sees it, the episode goes on.
    core = _core(AUTHORS_TERRESTRIAL)
    cube = core.world.boxes[3]
    core.position[0] = [cube.x - 0.2, cube.y, 0.0]
    core.yaw[0] = 0.0  # north, straight at it
    for _ in range(10):
        core.advance(np.array([[0.25, 0.0]]), np.ones(1, dtype=bool))
        _, raw = core.sense()
        result = core.judge(raw)
        assert result.outcome[0] != Outcome.COLLISION
    clearance = float(core.world.clearance_xy(core.position[0, :2]))
    assert 0 <= clearance - AUTHORS_TERRESTRIAL.body_radius_m < 0.06  # stopped at it
    assert raw["ranges_m"][0].min() > AUTHORS_TERRESTRIAL.lidar_collision_m


def test_terrestrial_timeout_is_the_250th_step() -> None:
    core = _core(AUTHORS_TERRESTRIAL, "terrestrial-authors-unknown")
    core.goal[0] = [1.9, 1.9, 0.0]  # far; stand still
    for step in range(1, 251):
        core.advance(np.zeros((1, 2)), np.ones(1, dtype=bool))
        _, raw = core.sense()
        result = core.judge(raw)
        assert bool(result.truncated[0]) == (step == 250)
    assert result.reward[0] == -10.0


def test_aerial_goal_goes_back_to_the_start_with_a_new_goal_and_goes_on() -> None:
    core = _core(AUTHORS_AERIAL)
    start = core.world.spawn.start
    assert start is not None
    core.goal[0] = core.position[0] + [0.2, 0.0, 0.0]  # within the 0.5 m arrival radius
    old_goal = core.goal[0].copy()
    core.advance(np.array([[0.0, 0.0, 0.0]]), np.ones(1, dtype=bool))
    _, raw = core.sense()
    result = core.judge(raw)
    assert result.outcome[0] == Outcome.SUCCESS and result.reward[0] == 200.0
    assert not result.terminated[0] and not result.truncated[0]
    assert core.steps[0] == 1
    core.advance(np.array([[0.25, 0.0, 0.0]]), np.ones(1, dtype=bool))
    assert not np.array_equal(core.goal[0], old_goal)
    assert core.steps[0] == 2  # the episode went on
    assert core.position[0, 0] == pytest.approx(start.north + 0.2 * 0.25, abs=0.05)


def test_aerial_evaluation_ends_at_the_first_goal() -> None:
    core = _core(AUTHORS_AERIAL, single_goal=True)
    core.goal[0] = core.position[0] + [0.2, 0.0, 0.0]
    core.advance(np.zeros((1, 3)), np.ones(1, dtype=bool))
    _, raw = core.sense()
    assert core.judge(raw).terminated[0]


def test_a_batch_of_authors_envs_replays_single_envs() -> None:
    vector = FastNavVectorEnv("aerial", 3, protocol="authors")
    singles = [AerialNavEnv(protocol="authors") for _ in range(3)]
    obs, _ = vector.reset(seed=5)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(seed=5 + i)
        np.testing.assert_array_equal(single_obs, obs[i])
    rng = np.random.default_rng(1)
    for _ in range(60):
        actions = rng.uniform(AUTHORS_AERIAL.action_low, AUTHORS_AERIAL.action_high, (3, 3))
        obs, reward, terminated, truncated, _ = vector.step(actions.astype(np.float32))
        for i, env in enumerate(singles):
            single_obs, single_reward, *_ = env.step(actions[i].astype(np.float32))
            np.testing.assert_array_equal(single_obs, obs[i])
            assert single_reward == reward[i]
        if (terminated | truncated).any():
            break


def test_the_best_model_rule_is_a_full_window_strictly_above_the_best() -> None:
    from policy.train import MOVING_WINDOW, is_new_best

    assert not is_new_best(MOVING_WINDOW - 1, 100.0, -math.inf)  # theirs: episode >= N - 1
    assert is_new_best(MOVING_WINDOW, -10.0, -math.inf)  # the first full window always saves
    assert not is_new_best(MOVING_WINDOW, 50.0, 50.0)  # strictly: a tie keeps the old one
    assert is_new_best(MOVING_WINDOW, 50.1, 50.0)


def test_a_policy_refuses_a_protocol_it_was_not_trained_for(tmp_path: Path) -> None:
    from policy.policy_file import PolicyFileError, load_policy

    path = untrained_authors_policy(tmp_path)
    loaded = load_policy(path, protocol="authors")
    assert loaded.spec is AUTHORS_TERRESTRIAL and loaded.actor.output_range == 4.0
    with pytest.raises(PolicyFileError, match="trained for the 'authors' protocol, not 'navstack'"):
        load_policy(path, protocol="navstack")
    bundled = load_policy(bundled_policy("terrestrial"))  # from before protocols: navstack's
    assert bundled.spec is TERRESTRIAL
    with pytest.raises(PolicyFileError, match="not 'authors'"):
        load_policy(bundled_policy("terrestrial"), protocol="authors")


def test_the_authors_test_actor_warms_up_then_adds_one_shared_sample() -> None:
    from policy.evaluate import AUTHORS_TEST_NOISE, AUTHORS_TEST_WARMUP_STEPS, AuthorsTestActor
    from policy.policy_file import Policy, TrainingRecord
    from policy.presets import preset
    from policy.td3 import TD3

    env = TerrestrialNavEnv(protocol="authors")
    agent = TD3(env.observation_space, env.action_space, preset("authors-terrestrial", 2))
    record = TrainingRecord(2, 0, "p", "w", "fast", 1, 1, "c", "unknown", "final")
    flown = Policy(actor=agent.actor, spec=AUTHORS_TERRESTRIAL, training=record)
    actor = AuthorsTestActor(flown, np.random.default_rng(3))
    expected_rng = np.random.default_rng(3)
    obs = np.ones(14, np.float32)
    for _ in range(AUTHORS_TEST_WARMUP_STEPS):  # N(0, 0.1) in place of μ, plus the noise
        mu = expected_rng.normal(0.0, AUTHORS_TEST_NOISE, 2)
        expected = np.clip(mu + expected_rng.normal(0.0, AUTHORS_TEST_NOISE), -0.25, 0.25)
        np.testing.assert_allclose(actor(obs), expected, rtol=1e-6)
    with torch.no_grad():  # then the actor's unclipped output: 4·tanh normalised, tanh in m/s
        mu = agent.actor.net(torch.from_numpy(obs[None])).double().numpy()[0]
    noise = expected_rng.normal(0.0, AUTHORS_TEST_NOISE)
    np.testing.assert_allclose(actor(obs), np.clip(mu + noise, -0.25, 0.25), rtol=1e-5)


def test_turning_obstacles_move_past_a_robot_standing_still() -> None:
    """In the turning stage 4 a robot that stands still sees the obstacles come and go:
    its scan changes with the episode's time as the world turned to that time predicts."""
    from sitl.geometry import NumpyGeometry
    from sitl.lidar import Lidar

    core = _core(AUTHORS_TERRESTRIAL, "terrestrial-authors-train-turning")
    scans = []
    for _ in range(30):
        core.advance(np.zeros((1, 2)), np.ones(1, dtype=bool))
        scans.append(core.sense()[1]["ranges_m"][0])
    assert np.ptp(np.array(scans), axis=0).max() > 0.3  # something moved past
    quiet = Lidar(
        dataclasses.replace(AUTHORS_TERRESTRIAL.lidar, noise_std_m=0.0),
        NumpyGeometry(core.world.turned(30 * 0.2)),
        np.random.default_rng(0),
    )
    expected = quiet.scan_level(core.position, core.yaw)[0]
    np.testing.assert_allclose(scans[-1], expected, atol=0.05)  # σ 1 cm noise aside
