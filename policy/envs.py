"""Single-env Gymnasium classes of the two navigation tasks.

``AerialNavEnv`` and ``TerrestrialNavEnv`` are registered as ``navstack/AerialNav-v0``
and ``navstack/TerrestrialNav-v0`` when :mod:`policy` is imported. Each wraps the fast
model of :mod:`policy.fast_env` with N = 1, so an env reset with seed s replays env i of a
:class:`policy.fast_env.FastNavVectorEnv` reset with seed s − i exactly.

Fidelity: only ``"fast"`` exists yet; ``"full"`` (JSBSim/rover physics, sensors, EKF and
controllers in process) raises :class:`NotImplementedError`.

Observations are in [−1, 1] (see :mod:`policy.observation`); actions are physical (see
:mod:`policy.tasks`); timeouts truncate the episode with the failure penalty. ``info``
carries the raw observation components and ``outcome`` (:class:`policy.tasks.Outcome`).
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from policy.fast_env import FastNavCore, VehicleModel, fresh_seed, spaces_for
from policy.tasks import AERIAL, TERRESTRIAL, Outcome, TaskSpec
from sitl.world import World

Fidelity = Literal["fast", "full"]


class _NavEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """One env of a task at a fidelity level."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (per instance in Env)

    def __init__(
        self,
        spec: TaskSpec,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
    ) -> None:
        if fidelity == "full":
            raise NotImplementedError(
                "fidelity='full' (in-process physics + sensors + EKF + controllers) is not "
                "implemented yet; use fidelity='fast'"
            )
        if fidelity != "fast":
            raise ValueError(f"fidelity must be 'fast' or 'full', got {fidelity!r}")
        self.task = spec
        self.core = FastNavCore(spec, 1, world, model)
        self.observation_space, self.action_space = spaces_for(spec)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """New episode; a seed restarts the env's random streams."""
        super().reset(seed=seed)
        if seed is not None or not self.core.seeded:
            self.core.seed([fresh_seed() if seed is None else seed])
        self.core.reset_envs(np.arange(1))
        obs, raw = self.core.sense()
        return obs[0], _info(raw, Outcome.NONE)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Apply one action for one control period."""
        a = self.core.check_actions(np.asarray(action, dtype=np.float64).reshape(1, -1))
        self.core.advance(a, np.ones(1, dtype=bool))
        obs, raw = self.core.sense()
        result = self.core.judge(raw)
        info = _info(raw, Outcome(int(result.outcome[0])))
        return (
            obs[0],
            float(result.reward[0]),
            bool(result.terminated[0]),
            bool(result.truncated[0]),
            info,
        )


def _info(raw: dict[str, NDArray[np.float64]], outcome: Outcome) -> dict[str, Any]:
    info: dict[str, Any] = {key: value[0] for key, value in raw.items()}
    info["outcome"] = outcome
    return info


class AerialNavEnv(_NavEnv):
    """The aerial task (26-dim observation, 3 actions); see :data:`policy.tasks.AERIAL`."""

    def __init__(
        self,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
    ) -> None:
        super().__init__(AERIAL, world, fidelity, model)


class TerrestrialNavEnv(_NavEnv):
    """The terrestrial task (14-dim observation, 2 actions); see
    :data:`policy.tasks.TERRESTRIAL`."""

    def __init__(
        self,
        world: World | str | None = None,
        fidelity: Fidelity = "fast",
        model: VehicleModel | None = None,
    ) -> None:
        super().__init__(TERRESTRIAL, world, fidelity, model)
