"""The fast fidelity level: N navigation envs batched in numpy, as one Gymnasium vector env.

The vehicle is a reduced-order closed-loop model of "autopilot + airframe":

- aerial: the commanded forward speed [m/s], climb rate [m/s] and yaw rate (the action's
  Δyaw over one control period) [rad/s] are each tracked through a first-order lag
  ``dx/dt = (x_cmd − x) / τ``; the body stays level;
- terrestrial: a unicycle whose linear speed [m/s] and yaw rate [rad/s] track the command
  through first-order lags.

Over sub-steps of ``VehicleModel.substep_s`` the lags are stepped exactly (command held
over the sub-step) and position and yaw trapezoidally. :data:`AERIAL_MODEL`'s time
constants are identified against the full stack by :mod:`policy.identify` (seed 1, ground
truth, rounded); :data:`TERRESTRIAL_MODEL`'s are PLACEHOLDERS, physically plausible values
not yet identified.

LIDAR: :class:`sitl.lidar.Lidar` over :class:`sitl.geometry.NumpyGeometry`, with the
range noise drawn from each env's own stream so a batch of N reproduces N single envs.
Contact: the world's plan-view clearance below the task's body radius.

Seeding: env i of ``reset(seed=s)`` uses seed ``s + i`` (a list gives one seed per env);
each env has a stream for its episodes (start, goal, initial yaw) and one for LIDAR noise
(:func:`sitl.seeding.rng_stream`). Autoreset follows Gymnasium 1.x ``NEXT_STEP``: the step
after an episode ends resets that env, ignores its action and returns its first
observation with reward 0 and both flags false.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from policy.observation import arena_diagonal_m, build_observation
from policy.tasks import TASKS, Robot, StepResult, TaskSpec, evaluate
from sitl.geometry import NumpyGeometry
from sitl.lidar import Lidar
from sitl.seeding import rng_stream
from sitl.world import World, load_world

Array = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleModel:
    """First-order closed-loop response of the vehicle to its commands.

    Attributes:
        tau_speed_s: forward (linear) speed time constant [s].
        tau_climb_s: climb rate time constant [s] (aerial only).
        tau_yaw_rate_s: yaw rate time constant [s].
        substep_s: integration step [s]; the control period is split into whole sub-steps.
    """

    tau_speed_s: float
    tau_climb_s: float
    tau_yaw_rate_s: float
    substep_s: float = 0.05

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if not getattr(self, f.name) > 0:
                raise ValueError(f"VehicleModel.{f.name} must be positive")


AERIAL_MODEL = VehicleModel(tau_speed_s=0.71, tau_climb_s=0.13, tau_yaw_rate_s=0.14)
"""Copter time constants [s], fitted by ``python -m policy.identify`` (seed 1)."""

TERRESTRIAL_MODEL = VehicleModel(tau_speed_s=0.1, tau_climb_s=0.1, tau_yaw_rate_s=0.1)
"""Placeholder rover time constants [s] (TurtleBot3-class wheel loop), to be identified."""

MODELS: dict[Robot, VehicleModel] = {"aerial": AERIAL_MODEL, "terrestrial": TERRESTRIAL_MODEL}


def fresh_seed() -> int:
    """A seed from OS entropy, for envs reset without one."""
    return int(np.random.SeedSequence().generate_state(1)[0])


class FastNavCore:
    """State, dynamics, sensing and judging of N envs; no Gymnasium semantics."""

    def __init__(
        self,
        spec: TaskSpec,
        num_envs: int,
        world: World | str | None = None,
        model: VehicleModel | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.spec = spec
        self.world = (
            load_world(world or spec.default_world) if not isinstance(world, World) else world
        )
        if self.world.robot != spec.robot:
            raise ValueError(
                f"world {self.world.name!r} is for {self.world.robot}, not {spec.robot}"
            )
        self.model = model or MODELS[spec.robot]
        self.num_envs = n = num_envs
        self.diagonal_m = arena_diagonal_m(spec, self.world)
        quiet = dataclasses.replace(spec.lidar, noise_std_m=0.0)
        self._lidar = Lidar(quiet, NumpyGeometry(self.world), np.random.default_rng(0))
        self._substeps = max(1, round(spec.control_period_s / self.model.substep_s))
        self.position = np.zeros((n, 3))
        self.yaw = np.zeros(n)
        self.speed = np.zeros(n)
        self.climb = np.zeros(n)
        self.yaw_rate = np.zeros(n)
        self.goal = np.zeros((n, 3))
        self.previous_action = np.zeros((n, spec.action_dim))
        self.steps = np.zeros(n, dtype=np.int64)
        self._episode_rngs: list[np.random.Generator] = [np.random.default_rng()] * n
        self._noise_rngs: list[np.random.Generator] = [np.random.default_rng()] * n
        self._seeded = False

    def seed(self, seeds: Sequence[int]) -> None:
        """Restart env i's random streams from ``seeds[i]``."""
        if len(seeds) != self.num_envs:
            raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        self._episode_rngs = [rng_stream(int(s), "policy.episodes") for s in seeds]
        self._noise_rngs = [rng_stream(int(s), "policy.lidar_noise") for s in seeds]
        self._seeded = True

    @property
    def seeded(self) -> bool:
        """Whether :meth:`seed` has been called."""
        return self._seeded

    def reset_envs(self, indices: NDArray[np.intp]) -> None:
        """New episodes for the listed envs: start, goal and yaw from their streams."""
        for i in indices:
            rng = self._episode_rngs[i]
            start, goal = self.world.sample_start_goal(rng)
            self.position[i], self.goal[i] = start, goal
            self.yaw[i] = rng.uniform(-math.pi, math.pi)
        self.speed[indices] = self.climb[indices] = self.yaw_rate[indices] = 0.0
        self.previous_action[indices] = 0.0
        self.steps[indices] = 0

    def check_actions(self, actions: NDArray[Any]) -> Array:
        """Actions (N, action_dim) clipped to their bounds; raises on bad shape or NaN."""
        a = np.asarray(actions, dtype=np.float64)
        expected = (self.num_envs, self.spec.action_dim)
        if a.shape != expected:
            raise ValueError(f"actions: expected shape {expected}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions: non-finite values")
        low, high = self.spec.action_bounds()
        clipped: Array = np.clip(a, low, high)
        return clipped

    def advance(self, actions: Array, moving: NDArray[np.bool_]) -> None:
        """Fly or drive the ``moving`` envs through one control period of ``actions``."""
        m, spec = self.model, self.spec
        aerial = spec.altitude_limits_m is not None
        speed_cmd = actions[:, 0]
        if aerial:
            climb_cmd = actions[:, 1]
            yaw_rate_cmd = actions[:, 2] / spec.control_period_s
        else:
            climb_cmd = np.zeros(self.num_envs)
            yaw_rate_cmd = actions[:, 1]
        dt = spec.control_period_s / self._substeps
        gain_v, gain_c, gain_r = (
            1.0 - math.exp(-dt / t) for t in (m.tau_speed_s, m.tau_climb_s, m.tau_yaw_rate_s)
        )
        pos, yaw, v, c, r = (
            self.position[moving], self.yaw[moving], self.speed[moving],
            self.climb[moving], self.yaw_rate[moving],
        )  # fmt: skip
        v_cmd, c_cmd, r_cmd = speed_cmd[moving], climb_cmd[moving], yaw_rate_cmd[moving]
        for _ in range(self._substeps):
            v_new = v + gain_v * (v_cmd - v)
            c_new = c + gain_c * (c_cmd - c)
            r_new = r + gain_r * (r_cmd - r)
            yaw_mid = yaw + 0.25 * (r + r_new) * dt
            v_mean = 0.5 * (v + v_new)
            pos[:, 0] += v_mean * np.cos(yaw_mid) * dt
            pos[:, 1] += v_mean * np.sin(yaw_mid) * dt
            pos[:, 2] -= 0.5 * (c + c_new) * dt
            yaw = yaw + 0.5 * (r + r_new) * dt
            v, c, r = v_new, c_new, r_new
        self.position[moving] = pos
        self.yaw[moving] = np.mod(yaw + math.pi, 2 * math.pi) - math.pi
        self.speed[moving], self.climb[moving], self.yaw_rate[moving] = v, c, r
        self.previous_action[moving] = actions[moving]
        self.steps[moving] += 1

    def sense(self) -> tuple[NDArray[np.float32], dict[str, Array]]:
        """Scan every env's LIDAR (with its own noise) and build the observations."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        rotations = np.zeros((self.num_envs, 3, 3))
        rotations[:, 0, 0], rotations[:, 0, 1] = c, -s
        rotations[:, 1, 0], rotations[:, 1, 1] = s, c
        rotations[:, 2, 2] = 1.0
        ranges = self._lidar.scan(self.position, rotations)
        p = self.spec.lidar
        if p.noise_std_m > 0:
            noise = np.stack([g.normal(0.0, p.noise_std_m, p.beams) for g in self._noise_rngs])
            hit = ranges < p.max_range_m
            ranges = np.where(hit, np.clip(ranges + noise, p.min_range_m, p.max_range_m), ranges)
        return build_observation(
            self.spec, ranges, self.position, self.yaw, self.goal,
            self.previous_action, self.speed, self.yaw_rate, self.diagonal_m,
        )  # fmt: skip

    def judge(self, raw: dict[str, Array]) -> StepResult:
        """Reward and termination of every env from its latest sensing."""
        contact = self.world.clearance_xy(self.position[:, :2]) < self.spec.body_radius_m
        return evaluate(
            self.spec, raw["distance_m"], raw["ranges_m"].min(axis=1), contact,
            -self.position[:, 2], self.steps,
        )  # fmt: skip


Space32 = gym.spaces.Space[NDArray[np.float32]]


def spaces_for(spec: TaskSpec) -> tuple[Space32, Space32]:
    """(observation space, action space) of one env: obs in [−1, 1], actions physical."""
    low, high = spec.action_bounds()
    obs = gym.spaces.Box(-1.0, 1.0, (spec.observation_size,), np.float32)
    act = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    return cast(Space32, obs), cast(Space32, act)


def vector_info(raw: dict[str, Array], outcome: NDArray[np.int8]) -> dict[str, Any]:
    """Gymnasium vector info: each array with its all-true ``_key`` mask."""
    info: dict[str, Any] = {}
    items: list[tuple[str, NDArray[Any]]] = [*raw.items(), ("outcome", outcome)]
    for key, value in items:
        info[key] = value
        info[f"_{key}"] = np.ones(len(value), dtype=bool)
    return info


class FastNavVectorEnv(VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]):
    """N envs of one task, batched (see the module docstring for model and semantics).

    Args:
        robot: "aerial" or "terrestrial".
        num_envs: N.
        world: a world or world name; default the task's training world.
        model: vehicle time constants; default :data:`MODELS` of the robot.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium declares it per instance)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        robot: Robot = "aerial",
        num_envs: int = 1,
        world: World | str | None = None,
        model: VehicleModel | None = None,
    ) -> None:
        self.spec_task = TASKS[robot]
        self.core = FastNavCore(self.spec_task, num_envs, world, model)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = spaces_for(self.spec_task)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset all envs; ``seed`` as in the module docstring."""
        n = self.num_envs
        if seed is None and not self.core.seeded:
            seed = fresh_seed()
        if isinstance(seed, int):
            self.core.seed([seed + i for i in range(n)])
        elif seed is not None:
            self.core.seed(seed)
        self.core.reset_envs(np.arange(n))
        self._autoreset[:] = False
        obs, raw = self.core.sense()
        return obs, vector_info(raw, np.zeros(n, dtype=np.int8))

    def step(
        self, actions: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], Array, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Step all envs; those whose episode ended last step are reset instead."""
        core = self.core
        a = core.check_actions(actions)
        resetting = self._autoreset
        core.advance(a, ~resetting)
        core.reset_envs(np.flatnonzero(resetting))
        obs, raw = core.sense()
        result = core.judge(raw)
        reward = np.where(resetting, 0.0, result.reward)
        terminated = result.terminated & ~resetting
        truncated = result.truncated & ~resetting
        outcome = np.where(resetting, 0, result.outcome).astype(np.int8)
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, vector_info(raw, outcome)
