"""The study's grid: what runs, on which budget, and where each run is tested.

:class:`StudyConfig` is the grid (robots × η × seeds) and what every run of one study
directory shares (budget, fidelity, worlds, precision, preset); :func:`plan_runs` turns it
into one :class:`RunSpec` per (robot, η, seed): the :class:`~policy.train.TrainSettings`
of the run and the worlds of its two test conditions. The budgets are the paper's
(:data:`policy.tasks.PAPER_EPISODES`), a tenth of it, and a smoke test.

``worlds="procedural"`` (beyond the paper): :func:`policy.train.train` trains on one
world, so the run of seed s trains on :func:`sitl.world.procedural_world` (s) — every η
of a seed on the same arena — and is tested on that arena ("known") and on
:data:`HELD_OUT_WORLDS` held-out procedural arenas (seeds from
:data:`HELD_OUT_SEED_BASE` on, disjoint from training seeds), the evaluation episodes
split evenly among them ("unknown").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from navstack import checks
from policy.envs import FIDELITIES, Fidelity
from policy.precision import HIDDEN_MATMULS, matmul_overrides
from policy.tasks import PAPER_EPISODES, PROTOCOLS, TASKS, Protocol, Robot, task

if TYPE_CHECKING:
    from policy.train import TrainSettings

Budget = Literal["paper", "quick", "tiny"]
WorldsMode = Literal["paper", "procedural"]
Selection = Literal["best", "final"]

BUDGETS: tuple[Budget, ...] = ("paper", "quick", "tiny")
WORLDS_MODES: tuple[WorldsMode, ...] = ("paper", "procedural")
SELECTIONS: tuple[Selection, ...] = ("best", "final")
"""The actors of a run that are tested: the best (the authors' selection: best
100-episode moving average reward) and the final one."""

BUDGET_EPISODES: dict[Budget, dict[Robot, int]] = {
    "paper": dict(PAPER_EPISODES),
    "quick": {"aerial": 50, "terrestrial": 500},
    "tiny": {"aerial": 2, "terrestrial": 3},
}
"""Training episodes per run: the paper's, a tenth of them, and a smoke test."""
_TINY = {"start_steps": 150, "learning_starts": 150, "hidden_sizes": (32, 32),
         "batch_size": 32, "buffer_size": 5000}  # fmt: skip
BUDGET_OVERRIDES: dict[Protocol, dict[Budget, dict[Robot, dict[str, Any]]]] = {
    "navstack": {
        "paper": {"aerial": {}, "terrestrial": {}},
        # A tenth of the episodes with the paper's 25 000 random steps would leave the
        # terrestrial agent nothing but random steps, so the step counts scale with the
        # budget.
        "quick": {
            "aerial": {"exploration_sigma_decay_steps": 10_000},
            "terrestrial": {"start_steps": 2_500, "learning_starts": 2_500},
        },
        "tiny": {robot: _TINY for robot in TASKS},
    },
    # The authors' warm-ups are short already (1 000 steps, none), and their aerial σ
    # decays by episode steps, not by the budget.
    "authors": {
        "paper": {"aerial": {}, "terrestrial": {}},
        "quick": {"aerial": {}, "terrestrial": {}},
        "tiny": {
            "aerial": {**_TINY, "learning_starts": 151},
            "terrestrial": {**_TINY, "start_steps": 100, "learning_starts": 32},
        },
    },
}
"""TD3 preset overrides per protocol and budget (:class:`~policy.td3.TD3Config` fields)."""
EVAL_EPISODES: dict[Budget, int] = {"paper": 100, "quick": 100, "tiny": 4}
"""Evaluation episodes per (actor, world): the paper's 100, fewer for the smoke test."""
AUTHORS_TEST_KEPT: dict[Budget, int] = {"paper": 99, "quick": 99, "tiny": 4}
"""Episodes the authors' test procedure keeps (:func:`policy.evaluate.authors_test`): their
99, fewer for the smoke test; it runs on the terrestrial task of the authors' protocol."""
CHECKPOINT_EVERY: dict[Budget, int] = {"paper": 25, "quick": 25, "tiny": 1}
EVAL_SEED = 0
"""Seed of the fixed episode list (:func:`policy.evaluate.episode_seeds`), the same for
every run; ``navstack eval``'s default, so any cell can be redone by hand."""
HELD_OUT_WORLDS = 10
"""Held-out procedural worlds in the "unknown" condition of ``worlds="procedural"``."""
HELD_OUT_SEED_BASE = 1_000_000
"""The held-out procedural worlds' seeds: from here on (training worlds use the run seed)."""


@dataclass(frozen=True)
class EvalWorld:
    """One world of an evaluation condition: a world name or file, and its episodes."""

    world: str
    episodes: int


@dataclass(frozen=True)
class RunSpec:
    """One (robot, η, seed) of the study: everything a worker needs, picklable."""

    key: str
    run_dir: str
    settings: TrainSettings
    known: tuple[EvalWorld, ...]
    unknown: tuple[EvalWorld, ...]
    unknown_label: str
    command: str
    authors_test_kept: int = 0
    """Episodes the authors' test keeps, of the best actor in both conditions; 0: none."""

    @property
    def cost(self) -> int:
        """Rough relative cost (env steps at most), to start the longest runs first."""
        assert self.settings.episodes is not None
        return self.settings.episodes * self.settings.spec.max_steps


@dataclass(frozen=True)
class StudyConfig:
    """The grid and what its runs share (the ``navstack reproduce`` options but where and
    how the runs go: :class:`policy.study.run.StudySettings`).

    Attributes:
        robots: the tasks (:data:`policy.tasks.TASKS`).
        etas: the policy delays η (the paper's 2, 4, 8).
        seeds: training seeds 0 … seeds − 1 per (robot, η).
        budget: the training budget (:data:`BUDGET_EPISODES`, :data:`BUDGET_OVERRIDES`).
        fidelity: training and evaluation fidelity (:data:`policy.envs.FIDELITIES`).
        worlds: the paper's known and unknown worlds, or procedural ones (module
            docstring).
        hidden_matmul: the hidden layers' matmul operands in the learning step
            (:data:`policy.precision.HIDDEN_MATMULS`).
        preset: TD3 preset (:data:`policy.presets.PRESETS`) of every run; ``None``: each
            robot's under the protocol (:func:`policy.presets.default_preset`).
        protocol: the tasks' protocol (:func:`policy.tasks.task`); the authors' by default,
            as the tables stand beside the paper's.
    """

    robots: tuple[Robot, ...] = tuple(TASKS)
    etas: tuple[int, ...] = (2, 4, 8)
    seeds: int = 3
    budget: Budget = "paper"
    fidelity: Fidelity = "fast"
    worlds: WorldsMode = "paper"
    hidden_matmul: str = "float32"
    preset: str | None = None
    protocol: Protocol = "authors"

    def __post_init__(self) -> None:
        choices = (("--protocol", self.protocol, PROTOCOLS), ("--budget", self.budget, BUDGETS),
                   ("--fidelity", self.fidelity, FIDELITIES),
                   ("--worlds", self.worlds, WORLDS_MODES),
                   ("--hidden-matmul", self.hidden_matmul, HIDDEN_MATMULS))  # fmt: skip
        for option, value, known in choices:
            if value not in known:
                raise checks.refuse(option, " or ".join(known), value)
        if not self.robots or any(r not in TASKS for r in self.robots):
            raise checks.refuse("--robots", f"among {','.join(sorted(TASKS))}", self.robots)
        if not self.etas or any(eta < 1 for eta in self.etas):
            raise checks.refuse("--etas", "at least 1 each", self.etas)
        checks.at_least("--seeds", self.seeds, 1)
        if self.preset is not None:
            from policy.presets import check_preset  # torch: only when a preset is named

            try:
                check_preset(self.preset)
            except ValueError as exc:
                raise checks.OptionError(f"--{exc}") from None

    def fingerprint(self) -> dict[str, Any]:
        """What every run of one study directory must share."""
        return {
            "budget": self.budget,
            "fidelity": self.fidelity,
            "worlds": self.worlds,
            "hidden_matmul": self.hidden_matmul,
            "preset": self.preset,
            "protocol": self.protocol,
        }

    def eval_episodes(self) -> int:
        """Evaluation episodes per (actor, condition)."""
        return EVAL_EPISODES[self.budget]


def run_key(robot: str, eta: int, seed: int) -> str:
    """A run's name: its directory under ``runs/``."""
    return f"{robot}-eta{eta}-seed{seed}"


def _procedural_file(out_dir: Path, robot: Robot, seed: int) -> Path:
    """Write (once) and return the world file of procedural world ``seed``."""
    from sitl.world import procedural_world

    path = out_dir / "worlds" / f"procedural-{robot}-{seed}.toml"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(procedural_world(seed, robot).to_toml())
        tmp.replace(path)
    return path


def _overrides(config: StudyConfig, robot: Robot) -> dict[str, Any]:
    """The TD3 overrides of a run: its budget's and its matmul precision's."""
    budget = BUDGET_OVERRIDES[config.protocol][config.budget][robot]
    return {**budget, **matmul_overrides(config.hidden_matmul)}


def plan_runs(config: StudyConfig, out_dir: Path, command: str = "") -> list[RunSpec]:
    """Every run of the grid, in (robot, η, seed) order."""
    from policy.train import TrainSettings

    out_dir = out_dir.resolve()
    n_eval = config.eval_episodes()
    specs = []
    for robot in config.robots:
        held_out: tuple[EvalWorld, ...] = ()
        if config.worlds == "procedural":
            count = min(HELD_OUT_WORLDS, n_eval)
            share = [n_eval // count + (1 if i < n_eval % count else 0) for i in range(count)]
            held_out = tuple(
                EvalWorld(str(_procedural_file(out_dir, robot, HELD_OUT_SEED_BASE + i)), n)
                for i, n in enumerate(share)
            )
        for eta in config.etas:
            for seed in range(config.seeds):
                if config.worlds == "procedural":
                    world: str | None = str(_procedural_file(out_dir, robot, seed))
                    known = (EvalWorld(str(world), n_eval),)
                    unknown = held_out
                    label = (
                        f"{len(held_out)} held-out procedural worlds (seeds "
                        f"{HELD_OUT_SEED_BASE}–{HELD_OUT_SEED_BASE + len(held_out) - 1})"
                    )
                else:
                    world = None
                    spec = task(robot, config.protocol)
                    known = (EvalWorld(spec.default_world, n_eval),)
                    unknown = (EvalWorld(spec.unknown_world, n_eval),)
                    label = spec.unknown_world
                settings = TrainSettings(
                    robot=robot,
                    eta=eta,
                    seed=seed,
                    episodes=BUDGET_EPISODES[config.budget][robot],
                    world=world,
                    fidelity=config.fidelity,
                    preset=config.preset,
                    overrides=_overrides(config, robot),
                    checkpoint_every=CHECKPOINT_EVERY[config.budget],
                    threads=1,
                    protocol=config.protocol,
                )
                key = run_key(robot, eta, seed)
                # The authors' test runs in their terrestrial worlds' fixed start and goals.
                authors_test = (
                    config.protocol == "authors"
                    and config.worlds == "paper"
                    and not settings.spec.aerial
                )
                specs.append(
                    RunSpec(
                        key,
                        str(out_dir / "runs" / key),
                        settings,
                        known,
                        unknown,
                        label,
                        f"{command} [run {key}]".strip(),
                        AUTHORS_TEST_KEPT[config.budget] if authors_test else 0,
                    )
                )
    return specs
