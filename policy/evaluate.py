"""Evaluating a policy on a fixed, seeded list of episodes: what ``navstack eval`` runs.

Episode i of an evaluation with seed s is the env's episode after ``reset(seed=seeds[i])``
where ``seeds`` = :func:`episode_seeds` (s, n): the same start, goal and initial heading
for every policy evaluated with the same (world, s, n), at either fidelity level. The
policy acts without exploration noise, and an episode ends at its first goal (also in a
task of several goals per episode).

The report (:class:`EvalReport`): success rate with its 95 % Wilson score interval,
episode reward mean and standard deviation, episode time mean and standard deviation
[s of sim time, over all episodes], and the counts of each outcome. Standard deviations
are population ones (ddof 0), as :func:`policy.stats.mean_std` computes them.
:func:`write_report` saves it as JSON and markdown, the trajectories as ``.npz`` and a
top-down picture of them in the world, like the paper's trajectory figures.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from navstack import checks
from navstack.seeding import rng_stream
from policy.envs import EVAL_FIDELITIES, PROCEDURES, EvalFidelity, Fidelity
from policy.policy_file import Policy
from policy.stats import mean_std, wilson_interval
from policy.tasks import PROTOCOLS, Outcome, Protocol
from policy.train import make_env
from sitl.world import World, WorldError, load_world

OUTCOME_COLOURS = {
    Outcome.SUCCESS: "#2ca02c",
    Outcome.COLLISION: "#d62728",
    Outcome.TIMEOUT: "#ff7f0e",
    Outcome.FAILSAFE: "#9467bd",
}


EVAL_OUTPUTS = ("eval.json", "eval.md", "trajectories.npz", "trajectories.png", "sitl")
"""What an evaluation writes into its ``--out`` (:func:`write_report`; ``sitl``: the SITL
level's logs)."""


@dataclass(frozen=True)
class EvalSettings:
    """One ``navstack eval``.

    Attributes:
        policy: the policy file (.pt).
        world: world name or file; ``None``: the task's training world.
        episodes: the fixed episodes (:func:`episode_seeds`), at least 1.
        fidelity: one of :data:`policy.envs.EVAL_FIDELITIES`.
        speedup: sim seconds per wall second of the SITL (fidelity ``sitl``), positive.
        seed: seed of the episode list.
        out: write the report, the trajectories and their picture here; ``None``: only
            print the summary.
        protocol: the protocol the policy must have been trained for; ``None``: its own.
        procedure: ``"deterministic"`` (navstack's: the policy without noise, every
            episode counted) or ``"authors"`` (the authors' test, :func:`authors_test`;
            fast and full fidelity).
        force: write into an ``out`` that holds an earlier evaluation's files
            (:data:`EVAL_OUTPUTS`), which are refused otherwise.

    Every value (the files and directories too) is checked on construction: a bad one
    raises ValueError naming its option, before any episode runs.
    """

    policy: Path
    world: str | None = None
    episodes: int = 100
    fidelity: EvalFidelity = "fast"
    speedup: float = 10.0
    seed: int = 0
    out: Path | None = None
    protocol: Protocol | None = None
    procedure: str = "deterministic"
    force: bool = False

    def __post_init__(self) -> None:
        checks.at_least("--episodes", self.episodes, 1)
        if self.fidelity not in EVAL_FIDELITIES:
            raise checks.refuse("--fidelity", " or ".join(EVAL_FIDELITIES), self.fidelity)
        if self.fidelity == "sitl":
            checks.positive("--speedup", self.speedup)
        checks.at_least("--seed", self.seed, 0)
        if self.protocol is not None and self.protocol not in PROTOCOLS:
            raise checks.refuse("--protocol", " or ".join(PROTOCOLS), self.protocol)
        if self.procedure not in PROCEDURES:
            raise checks.refuse("--procedure", " or ".join(PROCEDURES), self.procedure)
        if self.procedure == "authors" and self.fidelity == "sitl":
            raise ValueError("--procedure authors runs at --fidelity fast or full")
        checks.readable_file("--policy", self.policy)
        if self.world is not None:
            try:
                load_world(self.world)
            except WorldError as exc:
                raise checks.OptionError(f"--world: {exc}") from None
        if self.out is not None:
            checks.output_dir("--out", self.out, EVAL_OUTPUTS, self.force)

    def world_for(self, policy: Policy) -> str:
        """The world ``policy`` is evaluated in: ``world``, or its task's default; a world
        of another robot is refused (ValueError)."""
        world = self.world or policy.spec.default_world
        robot = load_world(world).robot
        if robot != policy.robot:
            raise checks.OptionError(
                f"--world {world} is a world of the {robot} robot; the policy flies the "
                f"{policy.robot} task"
            )
        return world


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The fixed list of episode seeds of an evaluation with ``seed``."""
    rng = rng_stream(seed, "policy.eval.episodes")
    return [int(s) for s in rng.integers(0, 2**31, size=episodes)]


def episode_layout(
    world: World, seed: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Start [m], goal [m] and initial heading [rad] of the episode an env of either level
    begins after ``reset(seed=seed)`` (the first draws of its episode stream), for a
    level that has no env of its own: the SITL."""
    return world.sample_episode(rng_stream(seed, "policy.episodes"))


@dataclass(frozen=True)
class EpisodeRecord:
    """One evaluation episode: its seed, how it ended, and the path flown.

    Attributes:
        seed: the env reset seed.
        outcome: success, collision, timeout or failsafe.
        reward: undiscounted return.
        steps: policy steps.
        time_s: sim time [s].
        goal_ned: the goal [m].
        path_ned: (steps + 1, 3) positions from the start [m] (the referee's: the fast
            model's, or ground truth at full fidelity).
    """

    seed: int
    outcome: Outcome
    reward: float
    steps: int
    time_s: float
    goal_ned: NDArray[np.float64]
    path_ned: NDArray[np.float64]


@dataclass(frozen=True)
class EvalReport:
    """The numbers of an evaluation (module docstring)."""

    policy: str
    robot: str
    world: str
    fidelity: str
    seed: int
    episodes: int
    successes: int
    success_rate: float
    success_ci95: tuple[float, float]
    reward_mean: float
    reward_std: float
    time_mean_s: float
    time_std_s: float
    collisions: int
    timeouts: int
    failsafes: int
    training: dict[str, Any] = field(default_factory=dict)

    def to_markdown(self) -> str:
        low, high = self.success_ci95
        return "\n".join(
            [
                f"# Evaluation: {self.policy}",
                "",
                f"{self.robot} policy in `{self.world}` at {self.fidelity} fidelity, "
                f"{self.episodes} fixed episodes (seed {self.seed}).",
                "",
                "| metric | value |",
                "|---|---|",
                f"| success rate | {self.success_rate:.2%} "
                f"({self.successes}/{self.episodes}; 95 % Wilson {low:.2%}–{high:.2%}) |",
                f"| episode reward | {self.reward_mean:.2f} ± {self.reward_std:.2f} |",
                f"| episode time | {self.time_mean_s:.2f} ± {self.time_std_s:.2f} s |",
                f"| collisions | {self.collisions} |",
                f"| timeouts | {self.timeouts} |",
                f"| failsafes | {self.failsafes} |",
                "",
            ]
        )

    def summary_line(self) -> str:
        low, high = self.success_ci95
        return (
            f"success {self.success_rate:.1%} [{low:.1%}, {high:.1%}] "
            f"({self.successes}/{self.episodes}), reward {self.reward_mean:.1f} ± "
            f"{self.reward_std:.1f}, time {self.time_mean_s:.1f} ± {self.time_std_s:.1f} s, "
            f"collisions {self.collisions}, timeouts {self.timeouts}, failsafes {self.failsafes}"
        )


def run_episodes(
    policy: Policy,
    world: World | str,
    episodes: int = 100,
    fidelity: Fidelity = "fast",
    seed: int = 0,
    progress: bool = False,
    act: Callable[[NDArray[np.float32]], NDArray[np.float32]] | None = None,
) -> list[EpisodeRecord]:
    """Fly ``policy`` through the fixed episodes (module docstring); ``act`` (default the
    policy's own, noise-free) chooses each action."""
    act = act or policy.act
    env = make_env(policy.spec, world, fidelity, single_goal=True)
    seeds = episode_seeds(seed, episodes)
    iterator: Any = seeds
    if progress:
        from tqdm import tqdm

        iterator = tqdm(seeds, unit="ep", dynamic_ncols=True)
    records = []
    for episode_seed in iterator:
        obs, info = env.reset(seed=episode_seed)
        path = [info["position_ned"]]
        total = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            total += reward
            path.append(info["position_ned"])
            if terminated or truncated:
                break
        records.append(
            EpisodeRecord(
                seed=episode_seed,
                outcome=Outcome(info["outcome"]),
                reward=total,
                steps=len(path) - 1,
                time_s=float(info["time_s"]),
                goal_ned=env.goal_ned,
                path_ned=np.array(path),
            )
        )
    return records


AUTHORS_TEST_EPISODES = 120
"""Episodes of the authors' test (``tester.test(agent, 100, 250, ..., warmup=20)``)."""
AUTHORS_TEST_KEPT_FROM = 21
"""The first episode the authors' test keeps (``if episode > warmup``): 99 are kept."""
AUTHORS_TEST_WARMUP_STEPS = 1000
"""The authors' fresh test agent acts with N(0, noise) samples for this many steps (its
``time_step < warmup``)."""
AUTHORS_TEST_NOISE = 0.1
"""The σ of their exploration noise, left on in their test [action units]."""


class AuthorsTestActor:
    """The authors' test-time agent (raulsteinmetz/ros2-rl@5339794 ``training/tester.py``
    with ``td3_torch.py``'s ``choose_action``): a fresh agent whose first
    :data:`AUTHORS_TEST_WARMUP_STEPS` actions are N(0, :data:`AUTHORS_TEST_NOISE`) samples
    in place of the actor's output, every action then plus one N(0,
    :data:`AUTHORS_TEST_NOISE`) sample shared by its components, clipped to the bounds.
    Seeded (theirs seeds numpy with 42).
    """

    def __init__(self, policy: Policy, rng: np.random.Generator) -> None:
        self.policy = policy
        self.rng = rng
        self.steps = 0

    def __call__(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        spec = self.policy.spec
        if self.steps < AUTHORS_TEST_WARMUP_STEPS:
            mu = self.rng.normal(0.0, AUTHORS_TEST_NOISE, spec.action_dim)
        else:
            actor = self.policy.actor
            with torch.no_grad():
                batch = torch.from_numpy(np.asarray(obs, np.float32).reshape(1, -1))
                mu = actor.to_env(actor(batch), clip=False).double().numpy()[0]
        self.steps += 1
        low, high = spec.action_bounds()
        noisy = mu + self.rng.normal(0.0, AUTHORS_TEST_NOISE)
        return np.clip(noisy, low, high).astype(np.float32)


def authors_test(
    policy: Policy,
    world: str,
    fidelity: Fidelity = "fast",
    seed: int = 0,
    progress: bool = False,
    kept: int = AUTHORS_TEST_EPISODES - AUTHORS_TEST_KEPT_FROM,
) -> tuple[EvalReport, list[EpisodeRecord]]:
    """The authors' test procedure, beside the deterministic evaluation: episodes as the
    evaluation draws them (:func:`episode_seeds`), flown by an :class:`AuthorsTestActor`,
    the first :data:`AUTHORS_TEST_KEPT_FROM` left out and the ``kept`` after them (theirs:
    99 of :data:`AUTHORS_TEST_EPISODES`) summarised."""
    actor = AuthorsTestActor(policy, rng_stream(seed, "policy.eval.authors_test"))
    episodes = AUTHORS_TEST_KEPT_FROM + kept
    records = run_episodes(policy, load_world(world), episodes, fidelity, seed, progress, act=actor)
    counted = records[AUTHORS_TEST_KEPT_FROM:]
    return summarise(policy, world, fidelity, seed, counted), counted


def summarise(
    policy: Policy, world: str, fidelity: str, seed: int, records: list[EpisodeRecord]
) -> EvalReport:
    """The report of a list of episodes."""
    n = len(records)
    outcomes = [r.outcome for r in records]
    successes = outcomes.count(Outcome.SUCCESS)
    reward_mean, reward_std = mean_std([r.reward for r in records])
    time_mean, time_std = mean_std([r.time_s for r in records])
    return EvalReport(
        policy=str(policy.path) if policy.path is not None else "(in memory)",
        robot=policy.robot,
        world=world,
        fidelity=fidelity,
        seed=seed,
        episodes=n,
        successes=successes,
        success_rate=successes / n if n else math.nan,
        success_ci95=wilson_interval(successes, n),
        reward_mean=reward_mean,
        reward_std=reward_std,
        time_mean_s=time_mean,
        time_std_s=time_std,
        collisions=outcomes.count(Outcome.COLLISION),
        timeouts=outcomes.count(Outcome.TIMEOUT),
        failsafes=outcomes.count(Outcome.FAILSAFE),
        training=asdict(policy.training),
    )


def evaluate_policy(
    policy: Policy,
    world: str,
    episodes: int = 100,
    fidelity: Fidelity = "fast",
    seed: int = 0,
    progress: bool = False,
) -> tuple[EvalReport, list[EpisodeRecord]]:
    """Run the fixed episodes and summarise them."""
    records = run_episodes(policy, load_world(world), episodes, fidelity, seed, progress)
    return summarise(policy, world, fidelity, seed, records), records


def write_report(
    report: EvalReport, records: list[EpisodeRecord], world: World | str, out_dir: Path
) -> None:
    """``eval.json``, ``eval.md``, ``trajectories.npz`` and ``trajectories.png`` in
    ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "eval.json").write_text(json.dumps(asdict(report), indent=2) + "\n")
    (out_dir / "eval.md").write_text(report.to_markdown())
    arrays: dict[str, Any] = {
        "seeds": np.array([r.seed for r in records]),
        "outcomes": np.array([r.outcome.name.lower() for r in records]),
        "rewards": np.array([r.reward for r in records]),
        "goals_ned": np.array([r.goal_ned for r in records]),
    }
    arrays |= {f"path_{i:03d}": r.path_ned for i, r in enumerate(records)}
    np.savez_compressed(out_dir / "trajectories.npz", **arrays)
    world = load_world(world) if isinstance(world, str) else world
    trajectory_picture(world, records, out_dir / "trajectories.png", title=report.summary_line())


def trajectory_picture(
    world: World, records: list[EpisodeRecord], path: Path, title: str = ""
) -> None:
    """A top-down picture of the paths flown (north up, east right), coloured by outcome,
    with each start (circle) and goal (star)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from sitl.plot import draw_world

    fig = Figure(figsize=(6.4, 6.8), dpi=120)
    ax = fig.subplots()
    draw_world(ax, world)
    for record in records:
        colour = OUTCOME_COLOURS[record.outcome]
        north, east = record.path_ned[:, 0], record.path_ned[:, 1]
        ax.plot(east, north, color=colour, lw=0.9, alpha=0.8, zorder=2)
        ax.scatter(east[0], north[0], marker="o", s=12, color="#1f77b4", zorder=3)
        ax.scatter(record.goal_ned[1], record.goal_ned[0], marker="*", s=40, color=colour,
                   zorder=3)  # fmt: skip
    handles = [Line2D([], [], color=c, label=o.name.lower()) for o, c in OUTCOME_COLOURS.items()]
    ax.legend(handles=handles, loc="upper right", fontsize=7)
    if title:
        ax.set_title(title, fontsize=7, wrap=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
