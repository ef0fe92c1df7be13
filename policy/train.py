"""Training one TD3 agent on one navigation task: what ``navstack train`` runs.

The paper's protocol (Algorithm 1): one environment, one learning step per environment
step once ``learning_starts`` transitions are stored, episodes until the budget is spent
(500 aerial, 5000 terrestrial episodes in the paper). A run directory holds:

- ``settings.json``: the run's :class:`TrainSettings` and TD3 configuration;
- ``episodes.csv``: one row per episode (:data:`CSV_FIELDS`): reward, outcome
  (success / collision / timeout / failsafe), steps, sim time [s], counters, the
  100-episode moving averages, wall time [s];
- ``tensorboard/``: the same per episode, and the losses, as TensorBoard scalars;
- ``checkpoint.pt``: everything an exact resume needs (agent with replay buffer,
  optimisers and generators, the env's random streams, the counters and moving windows),
  written atomically every ``checkpoint_every`` episodes and at the end;
- ``best_actor.pt``: the actor with the best 100-episode moving-average reward, saved
  when that average improves (the authors' selection), and ``final_actor.pt``: the last
  one; both policy files (:mod:`policy.policy_file`).

Resume (``resume=True``) continues from the checkpoint at an episode boundary: the CSV is
cut back to the checkpoint's episode and the run goes on as if never interrupted — the
same transitions, updates and weights, bit for bit, on the same machine and thread count.
The budget may be raised on resume; the other settings must be the same.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy.envs import AerialNavEnv, Fidelity, TerrestrialNavEnv
from policy.policy_file import TrainingRecord, atomic_save, git_commit, save_policy
from policy.presets import preset
from policy.tasks import TASKS, Outcome, Robot
from policy.td3 import TD3, TD3Config
from sitl.world import World, load_world

CSV_FIELDS = (
    "episode",
    "reward",
    "outcome",
    "steps",
    "sim_time_s",
    "env_steps",
    "learning_steps",
    "moving_reward",
    "moving_success",
    "wall_s",
)
PAPER_EPISODES: dict[Robot, int] = {"aerial": 500, "terrestrial": 5000}
"""The paper's training budgets (§III-B, §III-C)."""
MOVING_WINDOW = 100
"""Episodes in the moving averages (the authors' best-checkpoint window)."""


@dataclass(frozen=True)
class TrainSettings:
    """One training run.

    Attributes:
        robot: "aerial" or "terrestrial".
        eta: the policy delay η.
        seed: seeds the agent and the env.
        episodes: stop after this many episodes; or
        steps: stop at the end of the episode in which this many env steps are reached.
        world: training world name or file; default the task's training world.
        fidelity: "fast" or "full".
        preset: TD3 preset (:mod:`policy.presets`); default the robot's.
        overrides: further :class:`TD3Config` fields.
        checkpoint_every: episodes between checkpoints.
        threads: torch threads (``None``: torch's default).
    """

    robot: Robot
    eta: int
    seed: int = 0
    episodes: int | None = None
    steps: int | None = None
    world: str | None = None
    fidelity: Fidelity = "fast"
    preset: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    checkpoint_every: int = 25
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.robot not in TASKS:
            raise ValueError(f"robot must be one of {sorted(TASKS)}, got {self.robot!r}")
        if (self.episodes is None) == (self.steps is None):
            raise ValueError("give exactly one budget: episodes or steps")
        if (self.episodes or self.steps or 0) < 1:
            raise ValueError("the budget must be at least 1")
        if self.eta < 1 or self.checkpoint_every < 1:
            raise ValueError("eta and checkpoint_every must be at least 1")

    def td3_config(self) -> TD3Config:
        return preset(self.preset or self.robot, self.eta, seed=self.seed, **self.overrides)

    def world_name(self) -> str:
        return self.world or TASKS[self.robot].default_world


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or resumed and finished) run reports."""

    out_dir: Path
    episodes: int
    env_steps: int
    learning_steps: int
    best_moving_reward: float
    final_moving_reward: float
    final_moving_success: float
    wall_s: float
    updates_per_s: float


def make_env(
    robot: Robot, world: World | str | None = None, fidelity: Fidelity = "fast"
) -> AerialNavEnv | TerrestrialNavEnv:
    """The single env of a task (the paper trains on one)."""
    cls = AerialNavEnv if robot == "aerial" else TerrestrialNavEnv
    return cls(world=world, fidelity=fidelity)


class _Run:
    """The mutable state of a run between episodes (what the checkpoint holds)."""

    def __init__(self) -> None:
        self.episodes = 0
        self.rewards: deque[float] = deque(maxlen=MOVING_WINDOW)
        self.successes: deque[bool] = deque(maxlen=MOVING_WINDOW)
        self.best_moving_reward = -math.inf
        self.wall_s = 0.0

    def moving(self) -> tuple[float, float]:
        return float(np.mean(self.rewards)), float(np.mean(self.successes))

    def state_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "rewards": list(self.rewards),
            "successes": list(self.successes),
            "best_moving_reward": self.best_moving_reward,
            "wall_s": self.wall_s,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episodes = state["episodes"]
        self.rewards.extend(state["rewards"])
        self.successes.extend(state["successes"])
        self.best_moving_reward = state["best_moving_reward"]
        self.wall_s = state["wall_s"]


def train(
    settings: TrainSettings,
    out_dir: Path,
    *,
    resume: bool = False,
    command: str = "",
    progress: bool = True,
) -> TrainResult:
    """Train (or resume) one run into ``out_dir`` (see the module docstring).

    Raises:
        FileExistsError: ``out_dir`` already holds a run and ``resume`` is false.
        ValueError: on resume, the settings differ from the run's (other than a budget).
    """
    out_dir = Path(out_dir)
    settings_path = out_dir / "settings.json"
    checkpoint_path = out_dir / "checkpoint.pt"
    if settings.threads is not None:
        torch.set_num_threads(settings.threads)
    config = settings.td3_config()
    spec = TASKS[settings.robot]
    env = make_env(settings.robot, load_world(settings.world_name()), settings.fidelity)
    agent = TD3(env.observation_space, env.action_space, config)
    run = _Run()
    if resume and checkpoint_path.exists():
        _check_same_run(settings_path, settings)
        # Our own file, with numpy generator states in it: not a weights-only load.
        state = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
        agent.load_state_dict(state["agent"])
        env.set_rng_state(state["env_rng"])
        run.load_state_dict(state["run"])
        _truncate_csv(out_dir / "episodes.csv", run.episodes)
    elif settings_path.exists() and not resume:
        raise FileExistsError(f"{out_dir} already holds a run; pass resume to continue it")
    out_dir.mkdir(parents=True, exist_ok=True)
    settings_path.write_text(
        json.dumps(
            {"settings": dataclasses.asdict(settings), "td3": dataclasses.asdict(config)},
            indent=2,
        )
        + "\n"
    )
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out_dir / "tensorboard"), purge_step=run.episodes)
    csv_file = (out_dir / "episodes.csv").open("a", newline="")
    rows = csv.DictWriter(csv_file, fieldnames=CSV_FIELDS)
    if run.episodes == 0:
        rows.writeheader()
    commit = git_commit()

    def record(selection: str) -> TrainingRecord:
        moving = run.moving()[0] if run.rewards else math.nan
        return TrainingRecord(
            eta=settings.eta,
            seed=settings.seed,
            preset=settings.preset or settings.robot,
            world=settings.world_name(),
            fidelity=settings.fidelity,
            episodes=run.episodes,
            env_steps=agent.env_steps,
            command=command,
            commit=commit,
            selection=selection,
            moving_average_reward=moving,
        )

    def checkpoint() -> None:
        atomic_save(
            {"agent": agent.state_dict(), "env_rng": env.rng_state(), "run": run.state_dict()},
            checkpoint_path,
        )

    bar = _progress_bar(settings, run.episodes, agent.env_steps) if progress else None
    first_reset_seed: int | None = settings.seed if run.episodes == 0 else None
    started = time.perf_counter()
    wall_at_start = run.wall_s
    updates_at_start = agent.learning_steps
    try:
        while not _budget_spent(settings, run.episodes, agent.env_steps):
            reward, outcome, steps, sim_time_s, metrics = _episode(agent, env, first_reset_seed)
            first_reset_seed = None
            run.episodes += 1
            run.rewards.append(reward)
            run.successes.append(outcome is Outcome.SUCCESS)
            run.wall_s = wall_at_start + time.perf_counter() - started
            moving_reward, moving_success = run.moving()
            rows.writerow(
                {
                    "episode": run.episodes,
                    "reward": reward,
                    "outcome": outcome.name.lower(),
                    "steps": steps,
                    "sim_time_s": f"{sim_time_s:.3f}",
                    "env_steps": agent.env_steps,
                    "learning_steps": agent.learning_steps,
                    "moving_reward": f"{moving_reward:.4f}",
                    "moving_success": f"{moving_success:.4f}",
                    "wall_s": f"{run.wall_s:.2f}",
                }
            )
            csv_file.flush()
            elapsed = time.perf_counter() - started
            updates_per_s = (agent.learning_steps - updates_at_start) / max(elapsed, 1e-9)
            _log_scalars(writer, run.episodes, reward, steps, moving_reward, moving_success,
                         updates_per_s, metrics)  # fmt: skip
            if len(run.rewards) == MOVING_WINDOW and moving_reward > run.best_moving_reward:
                run.best_moving_reward = moving_reward
                save_policy(out_dir / "best_actor.pt", agent.actor_state(), spec, record("best"))
            if run.episodes % settings.checkpoint_every == 0:
                checkpoint()
            if bar is not None:
                bar.update(1 if settings.episodes is not None else steps)
                bar.set_postfix_str(
                    f"ep {run.episodes} success {moving_success:.0%} "
                    f"reward {moving_reward:.1f} {updates_per_s:.0f} upd/s"
                )
    finally:
        if bar is not None:
            bar.close()
        csv_file.close()
        writer.close()
    checkpoint()
    window_never_full = run.best_moving_reward == -math.inf
    if window_never_full:  # the best of fewer episodes than the window: the last actor
        save_policy(out_dir / "best_actor.pt", agent.actor_state(), spec, record("best"))
    save_policy(out_dir / "final_actor.pt", agent.actor_state(), spec, record("final"))
    elapsed = time.perf_counter() - started
    final_reward, final_success = run.moving()
    return TrainResult(
        out_dir=out_dir,
        episodes=run.episodes,
        env_steps=agent.env_steps,
        learning_steps=agent.learning_steps,
        best_moving_reward=final_reward if window_never_full else run.best_moving_reward,
        final_moving_reward=final_reward,
        final_moving_success=final_success,
        wall_s=run.wall_s,
        updates_per_s=(agent.learning_steps - updates_at_start) / max(elapsed, 1e-9),
    )


def _episode(
    agent: TD3, env: AerialNavEnv | TerrestrialNavEnv, seed: int | None
) -> tuple[float, Outcome, int, float, dict[str, float]]:
    """One episode of Algorithm 1; returns (reward, outcome, steps, sim time, last losses)."""
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    metrics: dict[str, float] = {}
    learning_starts, gradient_steps = agent.config.learning_starts, agent.config.gradient_steps
    while True:
        action = agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        if agent.env_steps >= learning_starts:
            metrics = agent.update(gradient_steps) or metrics
        total += reward
        steps += 1
        obs = next_obs
        if terminated or truncated:
            return total, Outcome(info["outcome"]), steps, float(info["time_s"]), metrics


def _budget_spent(settings: TrainSettings, episodes: int, env_steps: int) -> bool:
    if settings.episodes is not None:
        return episodes >= settings.episodes
    assert settings.steps is not None
    return env_steps >= settings.steps


def _log_scalars(
    writer: Any,
    episode: int,
    reward: float,
    steps: int,
    moving_reward: float,
    moving_success: float,
    updates_per_s: float,
    metrics: dict[str, float],
) -> None:
    writer.add_scalar("episode/reward", reward, episode)
    writer.add_scalar("episode/steps", steps, episode)
    writer.add_scalar("episode/moving_reward", moving_reward, episode)
    writer.add_scalar("episode/moving_success", moving_success, episode)
    writer.add_scalar("speed/updates_per_s", updates_per_s, episode)
    for name, value in metrics.items():
        writer.add_scalar(f"loss/{name}", value, episode)


def _progress_bar(settings: TrainSettings, episodes: int, env_steps: int) -> Any:
    from tqdm import tqdm

    if settings.episodes is not None:
        return tqdm(total=settings.episodes, initial=episodes, unit="ep", dynamic_ncols=True)
    return tqdm(total=settings.steps, initial=env_steps, unit="step", dynamic_ncols=True)


def _check_same_run(settings_path: Path, settings: TrainSettings) -> None:
    saved = json.loads(settings_path.read_text())["settings"]
    mine = json.loads(json.dumps(dataclasses.asdict(settings)))  # as the file holds it
    budget = {"episodes", "steps", "threads"}
    differing = sorted(k for k in mine if k not in budget and saved.get(k) != mine[k])
    if differing:
        raise ValueError(f"resume with other settings than the run's: {differing}")


def _truncate_csv(path: Path, episodes: int) -> None:
    """Keep the header and the first ``episodes`` rows (those the checkpoint covers)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: 1 + episodes]))
