"""The fast batched env and the single-env Gymnasium classes built on it."""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import policy  # noqa: F401  (registers the envs)
from policy.envs import AerialNavEnv, TerrestrialNavEnv
from policy.fast_env import MODELS, FastNavCore, FastNavVectorEnv
from policy.tasks import AERIAL, TERRESTRIAL, Outcome, Robot

ENVS = [AerialNavEnv, TerrestrialNavEnv]


@pytest.mark.parametrize("cls", ENVS)
def test_env_checkers(cls: type[AerialNavEnv] | type[TerrestrialNavEnv]) -> None:
    gym_check_env(cls(), skip_render_check=True)
    sb3_check_env(cls(), warn=False)


def test_registered() -> None:
    env = gym.make("navstack/TerrestrialNav-v0", world="terrestrial-unknown")
    assert env.observation_space.shape == (14,)
    assert gym.make("navstack/AerialNav-v0").observation_space.shape == (26,)
    with pytest.raises(ValueError, match="not aerial"):
        AerialNavEnv(world="terrestrial-train")


def _rollout(env: AerialNavEnv | TerrestrialNavEnv, seed: int, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(99)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        action = rng.uniform(*env.task.action_bounds()).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        out += [obs, np.array([reward, terminated, truncated])]
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs)
    return out


@pytest.mark.parametrize("cls", ENVS)
def test_same_seed_same_episodes(cls: type[AerialNavEnv] | type[TerrestrialNavEnv]) -> None:
    a, b = _rollout(cls(), 5, 300), _rollout(cls(), 5, 300)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    c = _rollout(cls(), 6, 300)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("robot", ["aerial", "terrestrial"])
def test_vector_equals_single_envs(robot: Robot) -> None:
    n, seed, steps = 4, 10, 300
    vec = FastNavVectorEnv(robot, n)
    cls = AerialNavEnv if robot == "aerial" else TerrestrialNavEnv
    singles = [cls() for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=seed + i)[0])
    rng = np.random.default_rng(1)
    low, high = vec.spec_task.action_bounds()
    done_last = np.zeros(n, dtype=bool)
    endings = 0
    for _ in range(steps):
        actions = rng.uniform(low, high, size=(n, len(low))).astype(np.float32)
        obs, reward, term, trunc, _ = vec.step(actions)
        for i, env in enumerate(singles):
            if done_last[i]:  # NEXT_STEP autoreset: this step resets env i
                o, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, _ = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (reward[i], term[i], trunc[i]) == (r, te, tr)
        done_last = term | trunc
        endings += int(done_last.sum())
    assert endings >= 2, "the rollout should cross episode boundaries"


def _core(env: AerialNavEnv | TerrestrialNavEnv) -> FastNavCore:
    assert env.fast is not None
    return env.fast


def _crafted(cls: type[AerialNavEnv] | type[TerrestrialNavEnv]) -> AerialNavEnv | TerrestrialNavEnv:
    env = cls()
    env.reset(seed=0)
    core = _core(env)
    core.position[0] = [0.0, 0.0, -2.0 if cls is AerialNavEnv else 0.0]
    core.goal[0] = [-1.5 if cls is AerialNavEnv else -0.9, 0.0, core.position[0, 2]]
    core.yaw[0] = np.pi  # facing the goal, due south
    return env


def _step(
    env: AerialNavEnv | TerrestrialNavEnv, action: list[float]
) -> tuple[float, bool, bool, Outcome]:
    _, r, te, tr, info = env.step(np.array(action, dtype=np.float32))
    return r, te, tr, info["outcome"]


@pytest.mark.parametrize("cls", ENVS)
def test_env_branches(cls: type[AerialNavEnv] | type[TerrestrialNavEnv]) -> None:
    spec = AERIAL if cls is AerialNavEnv else TERRESTRIAL
    idle = [0.0] * spec.action_dim
    env = _crafted(cls)
    assert _step(env, idle) == (0.0, False, False, Outcome.NONE)
    _core(env).goal[0] = _core(env).position[0] + [0.1, 0.0, 0.0]
    assert _step(env, idle) == (spec.success_reward, True, False, Outcome.SUCCESS)
    env = _crafted(cls)
    _core(env).steps[0] = spec.max_steps - 1
    assert _step(env, idle) == (spec.failure_reward, False, True, Outcome.TIMEOUT)
    # Facing a wall from close up: the LIDAR sees it first.
    env = _crafted(cls)
    half = _core(env).world.half_size
    _core(env).position[0, :2] = [half - spec.lidar_collision_m + 0.05, 0.0]
    _core(env).yaw[0] = 0.0
    assert _step(env, idle) == (spec.failure_reward, True, False, Outcome.COLLISION)


def test_contact_in_lidar_blind_sector() -> None:
    """Contact ends the episode even where no beam sees it: the aerial LIDAR's 90° gap
    behind, with a cylinder (r 0.6 m at (2, 2)) 0.25 m from the body centre."""
    env = _crafted(AerialNavEnv)
    _core(env).position[0, :2] = [2.85, 2.0]
    _core(env).yaw[0] = 0.0  # facing north, the cylinder due south
    ranges = _core(env).sense()[1]["ranges_m"]
    assert ranges.min() >= AERIAL.lidar_collision_m
    assert _step(env, [0.0, 0.0, 0.0]) == (-20.0, True, False, Outcome.COLLISION)


def test_aerial_altitude_limits() -> None:
    for z, climb in ((-0.11, -0.25), (-4.79, 0.25)):
        env = _crafted(AerialNavEnv)
        _core(env).position[0, 2] = _core(env).goal[0, 2] = z
        _core(env).climb[0] = climb
        assert _step(env, [0.0, climb, 0.0]) == (-20.0, True, False, Outcome.COLLISION)


def _pi_climb(
    kp: float, ki: float, command: float, delay_s: float, seconds: float
) -> tuple[float, float]:
    """The PI climb loop from rest, integrated finely by Euler: (climb rate, height)."""
    dt = 1e-5
    c = integral = height = 0.0
    for k in range(round(seconds / dt)):
        u = command if k * dt >= delay_s else 0.0
        c_dot = kp * (u - c) + ki * integral
        integral += (u - c) * dt
        height += c * dt
        c += c_dot * dt
    return c, height


def test_climb_loop_is_stepped_exactly() -> None:
    """Climb rate and height over a control period match a fine integration of the PI
    loop (dead time, overshoot and all), whatever the sub-steps."""
    env = _crafted(AerialNavEnv)
    core, model = _core(env), MODELS["aerial"]
    z0 = core.position[0, 2]
    env.step(np.array([0.0, 0.25, 0.0], dtype=np.float32))
    climb, height = _pi_climb(model.climb_p_gain, model.climb_i_gain, 0.25, model.delay_s, 0.2)
    assert core.climb[0] == pytest.approx(climb, abs=1e-4)
    assert z0 - core.position[0, 2] == pytest.approx(height, abs=1e-5)
    for _ in range(10):
        env.step(np.array([0.0, 0.25, 0.0], dtype=np.float32))
    assert core.climb[0] > 0.25  # a PI loop overshoots
    finer = FastNavCore(AERIAL, 1, model=dataclasses.replace(model, substep_s=0.01))
    finer.position[0] = [0.0, 0.0, -2.0]
    finer.advance(np.array([[0.0, 0.25, 0.0]]), np.ones(1, dtype=bool))
    assert finer.climb[0] == pytest.approx(climb, abs=1e-4)


def test_yaw_sink() -> None:
    """A new yaw-rate command drops the climb rate when it takes effect, by the model's
    sink of the change, which saturates; the climb loop then recovers."""
    model = MODELS["aerial"]
    drops = model.yaw_sink(np.array([0.0, 0.5, -0.5, 1.0, 2.5, 5.0]))
    assert drops[0] == 0.0 and drops[1] == drops[2] and 0 < drops[1] < drops[3]
    assert drops[4] == drops[5] == pytest.approx(model.yaw_sink_mps)
    env = _crafted(AerialNavEnv)
    core = _core(env)
    z0 = core.position[0, 2]
    env.step(np.array([0.0, 0.0, 0.25], dtype=np.float32))  # yaw rate 0 -> 1.25 rad/s
    assert core.climb[0] < -0.5 * model.yaw_sink_mps
    assert core.position[0, 2] > z0  # it sank
    for _ in range(25):
        env.step(np.array([0.0, 0.0, 0.25], dtype=np.float32))
    assert core.climb[0] == pytest.approx(0.0, abs=0.01)
    assert core.position[0, 2] == pytest.approx(z0, abs=0.01)  # the integral won it back


def test_vehicle_tracks_commands() -> None:
    env = _crafted(TerrestrialNavEnv)
    for _ in range(20):
        env.step(np.array([0.2, 0.1], dtype=np.float32))
    assert _core(env).speed[0] == pytest.approx(0.2, rel=1e-3)
    assert _core(env).yaw_rate[0] == pytest.approx(0.1, rel=1e-3)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))


def test_throughput() -> None:
    lines = []
    robots: tuple[Robot, ...] = ("aerial", "terrestrial")
    for robot in robots:
        for n in (1, 64, 256):
            vec = FastNavVectorEnv(robot, n)
            vec.reset(seed=0)
            actions = np.tile(vec.spec_task.action_bounds()[1], (n, 1)).astype(np.float32)
            steps = 200 if n == 1 else 40
            t0 = time.perf_counter()
            for _ in range(steps):
                vec.step(actions)
            rate = n * steps / (time.perf_counter() - t0)
            lines.append(f"{robot:11s} N={n:3d}: {rate:9.0f} env-steps/s")
    print("\nfast env throughput\n" + "\n".join(lines))
