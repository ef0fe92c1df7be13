"""Training one TD3 agent on one navigation task: what ``navstack train`` runs.

The paper's protocol (Algorithm 1): one environment, one learning step per environment
step once ``learning_starts`` transitions are stored, episodes until the budget is spent
(500 aerial, 5000 terrestrial episodes in the paper). A run directory holds:

- ``settings.json``: the run's :class:`TrainSettings` and TD3 configuration;
- ``episodes.csv``: one row per episode (:data:`CSV_FIELDS`): reward, outcome
  (success / collision / timeout / failsafe; an episode of several goals is a success if
  it reached one, its reward counts them), steps, sim time [s], counters, the
  100-episode moving averages, wall time [s];
- ``tensorboard/``: the same per episode, and the losses, as TensorBoard scalars;
- ``checkpoint.pt``: everything an exact resume needs (agent with replay buffer,
  optimisers and generators, the env's random streams, the counters and moving windows),
  written atomically when the run starts, every ``checkpoint_every`` episodes and at the
  end;
- ``best_actor.pt``: the actor with the best 100-episode moving-average reward, saved
  when that average improves (the authors' selection), and ``final_actor.pt``: the last
  one; both policy files (:mod:`policy.policy_file`).

Resume (``resume=True``) continues from the checkpoint at an episode boundary: the CSV is
cut back to the checkpoint's episode and the run goes on as if never interrupted — the
same transitions, updates and weights, bit for bit, on the same machine and thread count.
The budget may be raised on resume; the other settings must be the same. A directory
without a run to resume (none, no ``settings.json`` or no checkpoint), a damaged
checkpoint and other settings are refused before anything in it changes; a new run
refuses a directory that already holds a run's files (the checks: :mod:`policy.run_dir`).
Ctrl-C (SIGINT) ends training at the end of the step it comes in, with
:class:`~policy.run_dir.TrainingInterrupted`, the directory resuming from its last
checkpoint.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import torch

from navstack import checks
from policy.envs import FIDELITIES, AerialNavEnv, Fidelity, TerrestrialNavEnv
from policy.fast_env import FastNavVectorEnv
from policy.policy_file import TrainingRecord, atomic_save, git_commit, save_policy
from policy.presets import check_preset, default_preset, preset
from policy.run_dir import (
    CHECKPOINT_NAME,
    TrainingInterrupted,
    check_new_run,
    check_resumable,
    check_same_run,
    interrupt_between_steps,
    truncate_csv,
)
from policy.tasks import PROTOCOLS, TASKS, Outcome, Protocol, Robot, TaskSpec, task
from policy.td3 import TD3, TD3Batch, TD3Config
from sitl.world import World, WorldError, load_world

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
MOVING_WINDOW = 100
"""Episodes in the moving averages (the authors' best-checkpoint window)."""


def is_new_best(episodes_in_window: int, moving_reward: float, best: float) -> bool:
    """The best-model rule, the authors' (raulsteinmetz/ros2-rl@0cf21ba
    ``training/trainer.py``: ``if episode >= N - 1`` and ``np.mean(acum_rwds[-N:]) >
    best_moving_average``): a full window of :data:`MOVING_WINDOW` episodes whose mean
    reward is strictly above the best one so far (−∞ before the first)."""
    return episodes_in_window == MOVING_WINDOW and moving_reward > best


@dataclass(frozen=True)
class TrainSettings:
    """One training run.

    Attributes:
        robot: "aerial" or "terrestrial".
        eta: the policy delay η.
        protocol: the task's protocol (:func:`policy.tasks.task`).
        seed: seeds the agent and the env.
        episodes: stop after this many episodes; or
        steps: stop at the end of the episode in which this many env steps are reached.
        world: training world name or file; default the task's training world.
        fidelity: "fast" or "full".
        preset: TD3 preset (:mod:`policy.presets`); default the robot's under the protocol
            (:func:`policy.presets.default_preset`).
        overrides: further :class:`TD3Config` fields.
        checkpoint_every: episodes between checkpoints.
        threads: torch threads (``None``: torch's default).
        envs: environments per run (fast fidelity); with more than one, the learning
            steps per step (``gradient_steps``) are per step of all of them together.
            1 is the paper's protocol.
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
    envs: int = 1
    protocol: Protocol = "navstack"

    def __post_init__(self) -> None:
        if self.robot not in TASKS:
            raise checks.refuse("--robot", " or ".join(TASKS), self.robot)
        if self.protocol not in PROTOCOLS:
            raise checks.refuse("--protocol", " or ".join(PROTOCOLS), self.protocol)
        if self.fidelity not in FIDELITIES:
            raise checks.refuse("--fidelity", " or ".join(FIDELITIES), self.fidelity)
        if (self.episodes is None) == (self.steps is None):
            raise ValueError("give exactly one budget: --episodes or --steps")
        for option, value in (("--episodes", self.episodes), ("--steps", self.steps),
                              ("--eta", self.eta), ("--checkpoint-every", self.checkpoint_every),
                              ("--envs", self.envs), ("--threads", self.threads)):  # fmt: skip
            if value is not None:
                checks.at_least(option, value, 1)
        checks.at_least("--seed", self.seed, 0)
        if self.envs > 1 and self.fidelity != "fast":
            raise ValueError("several --envs per run need --fidelity fast")
        if self.preset is not None:
            try:
                check_preset(self.preset)
            except ValueError as exc:
                raise checks.OptionError(f"--{exc}") from None
        if self.envs > 1 and self.td3_config().noise_free_every:
            raise ValueError("noise-free episodes (the preset's) need one env per run: --envs 1")
        try:
            world = self.loaded_world
        except WorldError as exc:
            raise checks.OptionError(f"--world: {exc}") from None
        if world.robot != self.robot:
            raise checks.OptionError(
                f"--world {world.name} is a world of the {world.robot} robot, not {self.robot}"
            )

    @cached_property
    def loaded_world(self) -> World:
        """The training world."""
        return load_world(self.world_name())

    @property
    def spec(self) -> TaskSpec:
        """The task trained."""
        return task(self.robot, self.protocol)

    @property
    def preset_name(self) -> str:
        return self.preset or default_preset(self.robot, self.protocol)

    def td3_config(self) -> TD3Config:
        return preset(self.preset_name, self.eta, seed=self.seed, **self.overrides)

    def world_name(self) -> str:
        return self.world or self.spec.default_world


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
    spec: TaskSpec,
    world: World | str | None = None,
    fidelity: Fidelity = "fast",
    single_goal: bool = False,
) -> AerialNavEnv | TerrestrialNavEnv:
    """The single env of a task (the paper trains on one)."""
    cls = AerialNavEnv if spec.aerial else TerrestrialNavEnv
    return cls(world=world, fidelity=fidelity, protocol=spec.protocol, single_goal=single_goal)


class _Run:
    """The counters and moving windows of a run between episodes (in the checkpoint)."""

    def __init__(self) -> None:
        self.episodes = 0
        self.rewards: deque[float] = deque(maxlen=MOVING_WINDOW)
        self.successes: deque[bool] = deque(maxlen=MOVING_WINDOW)
        self.best_moving_reward = -math.inf
        self.wall_s = 0.0

    def moving(self) -> tuple[float, float]:
        if not self.rewards:
            return math.nan, math.nan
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


@dataclass(frozen=True)
class _Episode:
    """An episode that ended: its return, outcome, steps and sim time [s]."""

    reward: float
    outcome: Outcome
    steps: int
    time_s: float


class _SingleEnvLoop:
    """The paper's protocol: one env (either fidelity), reset when its episode ends."""

    def __init__(self, settings: TrainSettings, world: World) -> None:
        self.env = make_env(settings.spec, world, settings.fidelity)
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.obs: Any = None
        self.reward, self.steps, self.goals = 0.0, 0, 0

    def start(self, seed: int | None) -> None:
        self.obs, _ = self.env.reset(seed=seed)
        self.reward, self.steps, self.goals = 0.0, 0, 0

    def step(self, agent: TD3, noisy: bool = True) -> list[_Episode]:
        """One env step of Algorithm 1 (act, step, store); the episodes it ended.

        A noise-free episode (``noisy`` false, ``TD3Config.noise_free_every``) acts on μ(s)
        alone and is stored only while the buffer holds fewer than ``learning_starts``
        transitions; a step that reached the goal is stored ``success_copies`` times."""
        config = agent.config
        action = agent.act(self.obs, explore=noisy)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        store = noisy or len(agent.replay) < config.learning_starts
        copies = config.success_copies if info["outcome"] == Outcome.SUCCESS else 1
        agent.observe(
            self.obs, action, reward, next_obs, terminated, truncated, store=[store],
            copies=copies,
        )  # fmt: skip
        self.reward += reward
        self.steps += 1
        self.goals += info["outcome"] == Outcome.SUCCESS
        self.obs = next_obs
        if not (terminated or truncated):
            return []
        # An episode of several goals (its reward counts them) succeeded if it reached one.
        outcome = Outcome.SUCCESS if self.goals else Outcome(info["outcome"])
        return [_Episode(self.reward, outcome, self.steps, info["time_s"])]

    def next_episode(self) -> None:
        self.start(None)

    def snapshot(self) -> dict[str, Any]:
        """Between episodes only (the full level cannot snapshot a vehicle in flight)."""
        return {"env": self.env.snapshot()}

    def restore(self, state: dict[str, Any]) -> None:
        self.env.restore(state["env"])


class _VectorEnvLoop:
    """``envs`` fast envs stepped together (Gymnasium next-step autoreset); the autoreset
    steps store no transition."""

    def __init__(self, settings: TrainSettings, world: World) -> None:
        if settings.fidelity != "fast":
            raise ValueError("several envs per run need fidelity 'fast'")
        self.env = FastNavVectorEnv(
            settings.robot, settings.envs, world, protocol=settings.protocol
        )
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space
        n = settings.envs
        self.obs: Any = None
        self.reward = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.resetting = np.zeros(n, dtype=bool)
        self.period_s = settings.spec.control_period_s

    def start(self, seed: int | None) -> None:
        self.obs, _ = self.env.reset(seed=seed)

    def step(self, agent: TD3) -> list[_Episode]:
        actions = agent.act(self.obs, explore=True)
        next_obs, reward, terminated, truncated, info = self.env.step(actions)
        store = ~self.resetting
        agent.observe(self.obs, actions, reward, next_obs, terminated, truncated, store=store)
        self.reward[store] += reward[store]
        self.steps[store] += 1
        ended = (terminated | truncated) & store
        episodes = [
            _Episode(float(self.reward[i]), Outcome(int(info["outcome"][i])),
                     int(self.steps[i]), float(self.steps[i]) * self.period_s)
            for i in np.flatnonzero(ended)
        ]  # fmt: skip
        self.reward[ended], self.steps[ended] = 0.0, 0
        self.resetting = terminated | truncated
        self.obs = next_obs
        return episodes

    def next_episode(self) -> None:
        """Nothing to do: the vector env resets ended envs on its next step."""

    def snapshot(self) -> dict[str, Any]:
        """At any step."""
        return {
            "env": self.env.snapshot(),
            "obs": self.obs.copy(),
            "reward": self.reward.copy(),
            "steps": self.steps.copy(),
            "resetting": self.resetting.copy(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.env.restore(state["env"])
        self.obs = state["obs"].copy()
        self.reward[...], self.steps[...] = state["reward"], state["steps"]
        self.resetting[...] = state["resetting"]


class _Member:
    """One run of a (possibly one-member) group: its env, agent, files and episode."""

    def __init__(
        self, settings: TrainSettings, out_dir: Path, resume: bool, command: str, commit: str
    ) -> None:
        self.settings = settings
        self.out_dir = out_dir = Path(out_dir)
        self.command, self.commit = command, commit
        self.spec = settings.spec
        self.config = config = settings.td3_config()
        world = settings.loaded_world
        self.loop: _SingleEnvLoop | _VectorEnvLoop = (
            _SingleEnvLoop(settings, world)
            if settings.envs == 1
            else _VectorEnvLoop(settings, world)
        )
        self.agent = TD3(self.loop.observation_space, self.loop.action_space, config)
        self.run = _Run()
        settings_path = out_dir / "settings.json"
        checkpoint_path = out_dir / CHECKPOINT_NAME
        state: dict[str, Any] | None = None
        if resume and checkpoint_path.exists():
            check_same_run(settings_path, settings)
            state = _load_checkpoint(checkpoint_path, self.agent, self.run)
            truncate_csv(out_dir / "episodes.csv", self.run.episodes)
        else:
            check_new_run(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_episodes = self.run.episodes
        if state is None:  # a run stopped before its first checkpoint resumes from here
            atomic_save({"agent": self.agent.state_dict(), "loop": None,
                         "run": self.run.state_dict()}, checkpoint_path)  # fmt: skip
        record = {"settings": dataclasses.asdict(settings), "td3": dataclasses.asdict(config)}
        settings_path.write_text(json.dumps(record, indent=2) + "\n")
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(out_dir / "tensorboard"), purge_step=self.run.episodes)
        self.csv_file = (out_dir / "episodes.csv").open("a", newline="")
        self.rows = csv.DictWriter(self.csv_file, fieldnames=CSV_FIELDS)
        if self.csv_file.tell() == 0:
            self.rows.writeheader()
        self.done = _budget_spent(settings, self.run.episodes, self.agent.env_steps)
        self.updates_at_start = self.agent.learning_steps
        self.wall_at_start = self.run.wall_s
        self.metrics: dict[str, float] = {}
        self.ended: list[_Episode] = []
        if state is None or state["loop"] is None:
            self.loop.start(settings.seed)
        else:
            self.loop.restore(state["loop"])
            self.loop.next_episode()

    @property
    def noisy(self) -> bool:
        """Whether the episode under way explores (``TD3Config.noise_free_every``: the
        episodes 0, k, 2k, ... do not)."""
        every = self.config.noise_free_every
        return not every or self.run.episodes % every != 0

    def act_and_step(self) -> None:
        """One environment step of Algorithm 1 (the learning step is the group's)."""
        self.ended = (
            self.loop.step(self.agent, self.noisy)
            if isinstance(self.loop, _SingleEnvLoop)
            else self.loop.step(self.agent)
        )

    def after_learning(self, started: float) -> bool:
        """Book the episodes that ended on this step; True when the run's budget has just
        been spent."""
        # Every episode that ended on this step is booked, also past the budget (with
        # several envs a few may end at once): a resume then misses none of them.
        checkpoint_due = False
        for episode in self.ended:
            checkpoint_due |= self._book(episode, started)
        if checkpoint_due:
            self.checkpoint()  # before the next reset: a resume starts with that reset
        if self.ended and not self.done:
            self.loop.next_episode()
        return self.done

    def _book(self, episode: _Episode, started: float) -> bool:
        """Record one episode; True when a checkpoint is due."""
        run, agent = self.run, self.agent
        run.episodes += 1
        run.rewards.append(episode.reward)
        run.successes.append(episode.outcome is Outcome.SUCCESS)
        run.wall_s = self.wall_at_start + time.perf_counter() - started
        moving_reward, moving_success = run.moving()
        self.rows.writerow(
            {
                "episode": run.episodes,
                "reward": episode.reward,
                "outcome": episode.outcome.name.lower(),
                "steps": episode.steps,
                "sim_time_s": f"{episode.time_s:.3f}",
                "env_steps": agent.env_steps,
                "learning_steps": agent.learning_steps,
                "moving_reward": f"{moving_reward:.4f}",
                "moving_success": f"{moving_success:.4f}",
                "wall_s": f"{run.wall_s:.2f}",
            }
        )
        self.csv_file.flush()
        _log_scalars(self.writer, run.episodes, episode.reward, episode.steps,
                     moving_reward, moving_success, self.updates_per_s(started),
                     self.metrics)  # fmt: skip
        if is_new_best(len(run.rewards), moving_reward, run.best_moving_reward):
            run.best_moving_reward = moving_reward
            self.save_actor("best")
        self.done = _budget_spent(self.settings, run.episodes, agent.env_steps)
        return self.done or run.episodes % self.settings.checkpoint_every == 0

    def updates_per_s(self, started: float) -> float:
        elapsed = max(time.perf_counter() - started, 1e-9)
        return (self.agent.learning_steps - self.updates_at_start) / elapsed

    def checkpoint(self) -> None:
        """At an episode boundary of the run (of one of its envs, with several)."""
        state = {
            "agent": self.agent.state_dict(),
            "loop": self.loop.snapshot(),
            "run": self.run.state_dict(),
        }
        atomic_save(state, self.out_dir / CHECKPOINT_NAME)
        self.checkpoint_episodes = self.run.episodes

    def save_actor(self, selection: str) -> None:
        s, run = self.settings, self.run
        record = TrainingRecord(
            eta=s.eta,
            seed=s.seed,
            preset=s.preset_name,
            world=s.world_name(),
            fidelity=s.fidelity,
            episodes=run.episodes,
            env_steps=self.agent.env_steps,
            command=self.command,
            commit=self.commit,
            selection=selection,
            moving_average_reward=run.moving()[0],
        )
        path = self.out_dir / f"{selection}_actor.pt"
        save_policy(path, self.agent.actor_state(), self.spec, record)

    def finish(self, started: float) -> TrainResult:
        """The final actor (and the best one, if the window never filled)."""
        run = self.run
        window_never_full = run.best_moving_reward == -math.inf
        if window_never_full:  # the best of fewer episodes than the window: the last actor
            self.save_actor("best")
        self.save_actor("final")
        final_reward, final_success = run.moving()
        return TrainResult(
            out_dir=self.out_dir,
            episodes=run.episodes,
            env_steps=self.agent.env_steps,
            learning_steps=self.agent.learning_steps,
            best_moving_reward=final_reward if window_never_full else run.best_moving_reward,
            final_moving_reward=final_reward,
            final_moving_success=final_success,
            wall_s=run.wall_s,
            updates_per_s=self.updates_per_s(started),
        )

    def close(self) -> None:
        self.csv_file.close()
        self.writer.close()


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
        FileExistsError: ``out_dir`` is a file, or holds a run and ``resume`` is false.
        ValueError: on resume, ``out_dir`` holds no run to resume
            (:func:`policy.run_dir.check_resumable`), its checkpoint is damaged, or the
            settings differ from the run's (other than a budget); nothing in ``out_dir``
            is changed.
        TrainingInterrupted: Ctrl-C; ``out_dir`` resumes from its last checkpoint.
    """
    if resume:
        check_resumable(Path(out_dir))
    else:
        check_new_run(Path(out_dir))
    return train_group([settings], [out_dir], resume=resume, command=command,
                       progress=progress)[0]  # fmt: skip


def train_group(
    settings: Sequence[TrainSettings],
    out_dirs: Sequence[Path],
    *,
    resume: bool = False,
    command: str | Sequence[str] = "",
    progress: bool = True,
) -> list[TrainResult]:
    """Train (or resume) several independent runs in lockstep, their learning steps
    batched (:class:`policy.td3.TD3Batch`): every run steps its own env once and learns
    once per loop, so each is the run :func:`train` would make alone, at a fraction of
    the cost per run. The runs may differ only in η, seed, budget and checkpoint period
    (the batch's condition); each writes its own run directory. A run whose budget is
    spent leaves the group; the others go on. ``command`` (one, or one per run) is
    recorded in the policy files.
    """
    if len(settings) != len(out_dirs) or not settings:
        raise ValueError("one output directory per run, and at least one run")
    if settings[0].threads is not None:
        torch.set_num_threads(settings[0].threads)
    commit = git_commit()
    commands = [command] * len(settings) if isinstance(command, str) else list(command)
    with interrupt_between_steps() as interrupted:
        members = [
            _Member(s, d, resume, c, commit)
            for s, d, c in zip(settings, out_dirs, commands, strict=True)
        ]
        return _train_members(members, progress, interrupted)


def _train_members(
    members: list[_Member], progress: bool, interrupted: Callable[[], bool]
) -> list[TrainResult]:
    """The lockstep loop of :func:`train_group`; ``interrupted()`` says whether Ctrl-C
    came, looked at once a step."""
    started = time.perf_counter()
    bar = _progress_bar(members) if progress else None
    active = [m for m in members if not m.done]
    try:
        while active:
            batch = TD3Batch([m.agent for m in active]) if len(active) > 1 else None
            while True:
                if interrupted():
                    raise KeyboardInterrupt
                for m in active:
                    m.act_and_step()
                _learn(active, batch)
                finished = [m for m in active if m.after_learning(started)]
                if bar is not None and any(m.ended is not None for m in active):
                    _show_progress(bar, members, started)
                if finished:
                    active = [m for m in active if not m.done]
                    break
    except KeyboardInterrupt:
        raise TrainingInterrupted([m.checkpoint_episodes for m in members]) from None
    finally:
        if bar is not None:
            bar.close()
        for m in members:
            m.close()
    return [m.finish(started) for m in members]


def _learn(active: list[_Member], batch: TD3Batch | None) -> None:
    """One learning step per run whose buffer holds ``learning_starts`` transitions, in an
    episode that explores (the runs share it when all are ready)."""
    config = active[0].config
    ready = [len(m.agent.replay) >= m.config.learning_starts and m.noisy for m in active]
    if batch is not None and all(ready):
        for m, metrics in zip(active, batch.update(config.gradient_steps), strict=True):
            m.metrics = metrics or m.metrics
        return
    for m, is_ready in zip(active, ready, strict=True):
        if is_ready:
            m.metrics = m.agent.update(m.config.gradient_steps) or m.metrics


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


def _progress_bar(members: list[_Member]) -> Any:
    from tqdm import tqdm

    by_episodes = members[0].settings.episodes is not None
    total = sum((m.settings.episodes or m.settings.steps or 0) for m in members)
    done = sum((m.run.episodes if by_episodes else m.agent.env_steps) for m in members)
    return tqdm(total=total, initial=done, unit="ep" if by_episodes else "step",
                dynamic_ncols=True)  # fmt: skip


def _show_progress(bar: Any, members: list[_Member], started: float) -> None:
    """Episodes (or steps) of all runs; per run η, moving success and reward; updates/s."""
    by_episodes = members[0].settings.episodes is not None
    bar.n = sum((m.run.episodes if by_episodes else m.agent.env_steps) for m in members)
    parts = []
    for m in members:
        reward, success = m.run.moving()
        parts.append(f"η{m.settings.eta} ep {m.run.episodes} {success:.0%} {reward:.1f}")
    rate = sum(m.updates_per_s(started) for m in members)
    bar.set_postfix_str(f"{'; '.join(parts)}; {rate:.0f} upd/s", refresh=False)
    bar.refresh()


def _load_checkpoint(path: Path, agent: TD3, run: _Run) -> dict[str, Any]:
    """Restore ``agent`` and ``run`` from a checkpoint; ValueError for a file that is not a
    whole checkpoint (the directory is left as it is)."""
    try:
        # Our own file, with numpy generator states in it: not a weights-only load.
        state = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(state, dict) or "loop" not in state:
            raise TypeError("no checkpoint entries")
        agent.load_state_dict(state["agent"])
        run.load_state_dict(state["run"])
    except Exception as exc:  # torch raises many types for a damaged or foreign file
        raise ValueError(
            f"{path}: damaged or not a checkpoint of this run ({type(exc).__name__}); "
            "nothing was changed"
        ) from None
    return state
