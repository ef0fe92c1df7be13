"""An untrained policy file of the authors' terrestrial task, for tests of what reads one."""

from __future__ import annotations

from pathlib import Path

from policy.envs import TerrestrialNavEnv
from policy.policy_file import TrainingRecord, save_policy
from policy.presets import preset
from policy.tasks import AUTHORS_TERRESTRIAL
from policy.td3 import TD3


def untrained_authors_policy(directory: Path) -> Path:
    """Write ``directory/authors.pt``: a fresh η = 2 actor of the authors' terrestrial preset
    (its output range of 4 puts most actions outside the bounds, where the clip decides
    them)."""
    env = TerrestrialNavEnv(protocol="authors")
    agent = TD3(env.observation_space, env.action_space, preset("authors-terrestrial", 2))
    record = TrainingRecord(2, 0, "authors-terrestrial", "terrestrial-authors-train", "fast",
                            1, 1, "test", "unknown", "final")  # fmt: skip
    path = directory / "authors.pt"
    save_policy(path, agent.actor_state(), AUTHORS_TERRESTRIAL, record)
    return path
