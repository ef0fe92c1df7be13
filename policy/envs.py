"""Single-env Gymnasium classes of the two navigation tasks, at either fidelity level, in
either protocol.

``AerialNavEnv`` and ``TerrestrialNavEnv`` are registered when :mod:`policy` is imported
as ``navstack/AerialNav-v0`` and ``navstack/TerrestrialNav-v0`` (``protocol="navstack"``
unless the keyword says otherwise) and as ``navstack/AerialNavAuthors-v0`` and
``navstack/TerrestrialNavAuthors-v0`` (``protocol="authors"``); :func:`policy.tasks.task`
has the protocols.

- ``fidelity="fast"`` (default): the batched reduced-order model of
  :mod:`policy.fast_env` with N = 1, so an env reset with seed s replays env i of a
  :class:`policy.fast_env.FastNavVectorEnv` reset with seed s − i exactly.
- ``fidelity="full"``: the whole simulated vehicle in process (physics, sensors, EKF,
  controllers, commander; :mod:`policy.full_env`). The same seed gives the same starts,
  goals and initial headings as the fast level.

Observations are the protocol's (normalised to [−1, 1] in ``navstack``, raw in
``authors``; see :mod:`policy.observation`); actions are physical (see
:mod:`policy.actions`); timeouts truncate the episode with the failure penalty. A task
with several goals per episode (the authors' aerial one) goes on after a goal;
``single_goal=True`` ends the episode there (as evaluations do). ``info``
carries the raw observation components, ``outcome`` (:class:`policy.tasks.Outcome`),
``position_ned`` (the referee's position: the model's, or ground truth at full fidelity
[m]) and ``time_s`` (sim time since the episode started [s]).
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from policy.fast_env import FastNavCore, VehicleModel, fresh_seed, spaces_for
from policy.full_env import FullNavCore
from policy.tasks import Outcome, Protocol, TaskSpec, task
from sitl.world import World

Fidelity = Literal["fast", "full"]
FIDELITIES: tuple[Fidelity, ...] = ("fast", "full")
EvalFidelity = Literal["fast", "full", "sitl"]
EVAL_FIDELITIES: tuple[EvalFidelity, ...] = (*FIDELITIES, "sitl")
"""The levels a policy is evaluated at: in process, and ``sitl``, the offboard controller
against ``navstack sitl`` over MAVLink (:mod:`mission.sitl_eval`)."""
PROCEDURES = ("deterministic", "authors")
"""The evaluation procedures of :class:`policy.evaluate.EvalSettings` (here, beside the
levels, so that the command line offers them without importing torch)."""


class _NavEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """One env of a task at a fidelity level."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (per instance in Env)

    def __init__(
        self,
        spec: TaskSpec,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
        single_goal: bool = False,
    ) -> None:
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {fidelity!r}")
        if fidelity == "full" and model is not None:
            raise ValueError("a reduced-order model applies to fidelity='fast' only")
        self.task = spec
        self.fidelity = fidelity
        self.fast: FastNavCore | None = None
        self.full: FullNavCore | None = None
        if fidelity == "fast":
            self.fast = FastNavCore(spec, 1, world, model, single_goal)
        else:
            self.full = FullNavCore(spec, world, single_goal=single_goal)
        self.observation_space, self.action_space = spaces_for(spec)
        self._low, self._high = spec.action_bounds()

    @property
    def world(self) -> World:
        """The arena."""
        core = self.fast or self.full
        assert core is not None
        return core.world

    @property
    def goal_ned(self) -> NDArray[np.float64]:
        """The current episode's goal [m]."""
        if self.fast is not None:
            return np.array(self.fast.goal[0])
        assert self.full is not None
        return np.array(self.full.goal)

    def snapshot(self) -> dict[str, Any]:
        """The env's state and random streams for an exact resume of training: at any step
        at the fast level, between episodes at the full level (the vehicle's physical
        state is not captured). After :meth:`restore`, a step or a :meth:`reset` without
        a seed continues as the snapshotted env would have."""
        core = self.fast or self.full
        assert core is not None
        return core.snapshot()

    def restore(self, state: dict[str, Any]) -> None:
        core = self.fast or self.full
        assert core is not None
        core.restore(state)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """New episode; a seed restarts the env's random streams."""
        super().reset(seed=seed)
        if self.fast is not None:
            fast = self.fast
            if seed is not None or not fast.seeded:
                fast.seed([fresh_seed() if seed is None else seed])
            fast.reset_envs(np.arange(1))
            obs, raw = fast.sense()
            return obs[0], _info(raw, Outcome.NONE, fast.position[0], 0.0)
        full = self.full
        assert full is not None
        if seed is not None or not full.seeded:
            full.seed(fresh_seed() if seed is None else seed)
        full.reset()
        obs, raw = full.sense()
        truth = full.truth()
        return obs[0], _info(raw, Outcome.NONE, truth.position_ned, truth.time_s)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Apply one action for one control period (clipped to the action bounds)."""
        if self.fast is not None:
            fast = self.fast
            a = fast.check_actions(np.asarray(action, dtype=np.float64).reshape(1, -1))
            fast.advance(a, np.ones(1, dtype=bool))
            obs, raw = fast.sense()
            result = fast.judge(raw)
            time_s = float(fast.steps[0]) * self.task.control_period_s
            position = fast.position[0]
        else:
            full = self.full
            assert full is not None
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != (self.task.action_dim,) or not np.all(np.isfinite(a)):
                raise ValueError(f"action: expected {self.task.action_dim} finite values")
            full.advance(np.clip(a, self._low, self._high))
            obs, raw = full.sense()
            truth = full.truth()
            result = full.judge(raw, truth)
            time_s, position = truth.time_s, truth.position_ned
        info = _info(raw, Outcome(int(result.outcome[0])), position, time_s)
        return (
            obs[0],
            float(result.reward[0]),
            bool(result.terminated[0]),
            bool(result.truncated[0]),
            info,
        )


def _info(
    raw: dict[str, NDArray[np.float64]],
    outcome: Outcome,
    position_ned: NDArray[np.float64],
    time_s: float,
) -> dict[str, Any]:
    info: dict[str, Any] = {key: value[0] for key, value in raw.items()}
    info["outcome"] = outcome
    info["position_ned"] = np.array(position_ned, dtype=np.float64)
    info["time_s"] = time_s
    return info


class AerialNavEnv(_NavEnv):
    """The aerial task (26-dim observation, 3 actions); see :data:`policy.tasks.AERIAL`
    and :data:`policy.tasks.AUTHORS_AERIAL`."""

    def __init__(
        self,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
        protocol: Protocol = "navstack",
        single_goal: bool = False,
    ) -> None:
        super().__init__(task("aerial", protocol), world, fidelity, model, single_goal)


class TerrestrialNavEnv(_NavEnv):
    """The terrestrial task (14-dim observation, 2 actions); see
    :data:`policy.tasks.TERRESTRIAL` and :data:`policy.tasks.AUTHORS_TERRESTRIAL`."""

    def __init__(
        self,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
        protocol: Protocol = "navstack",
        single_goal: bool = False,
    ) -> None:
        super().__init__(task("terrestrial", protocol), world, fidelity, model, single_goal)
