"""The paper's study, at scale: what ``navstack reproduce`` runs.

Grando et al., "Improving Generalization in Aerial and Terrestrial Mobile Robots Control
Through Delayed Policy Learning" (§IV) train one TD3 agent per delay η ∈ {2, 4, 8} and
robot, and test each on 100 episodes in the known (training) and an unknown world. This
module trains every (robot, η, seed) of a grid as an independent :func:`policy.train.train`
run, evaluates each run's best actor (the authors' selection: best 100-episode moving
average reward) and its final actor on the same fixed episodes in both worlds, and writes
into ``DIR``:

- ``runs/<robot>-eta<η>-seed<s>/``: the run directory of :mod:`policy.train`, plus
  ``trained.json`` (the :class:`~policy.train.TrainResult`), ``eval/<best|final>-<known|
  unknown>/`` (:func:`policy.evaluate.write_report`'s files) and ``study-run.json``, the
  run's summary, written last: a run that has it is finished and is skipped;
- ``tables/<robot>-<known|unknown>-<best|final>.csv`` and the same tables in the report:
  the paper's Tables I–IV (success rate, episode reward mean and std, and for the aerial
  task episode time mean and std) with our numbers beside the paper's;
- ``tables/<robot>-gap-<best|final>.csv``: the known-minus-unknown generalisation gap;
- ``figures/training-<robot>.png``: reward moving averages per η (the paper's training
  figures), ``figures/trajectories-<robot>-eta<η>-<known|unknown>.png``;
- ``study.json``: every number (configuration, the paper's values, each run's training
  result and evaluation reports, every aggregate);
- ``report.md``: all of it in one page.

Statistics (``docs/reproduce.md`` explains them): per run, each evaluation gives the
success rate, reward mean and std, time mean and std over its episodes. Across seeds
each metric is reported as the mean with a 95 % percentile-bootstrap interval
(:func:`policy.stats.bootstrap_ci`, 10 000 resamples, fixed generator seed) and the
interquartile mean (:func:`policy.stats.iqm`); the success rate also gets the Wilson
interval of all episodes of all seeds pooled. The gap is taken per seed (the same actor
in both worlds) and summarised the same way; its success-rate gap also gets Newcombe's
score interval for a difference of two proportions, from the pooled episodes.

``worlds="procedural"`` (beyond the paper): :func:`policy.train.train` trains on one
world, so the run of seed s trains on :func:`sitl.world.procedural_world` (s) — every η
of a seed on the same arena — and is tested on that arena ("known") and on
:data:`HELD_OUT_WORLDS` held-out procedural arenas (seeds from
:data:`HELD_OUT_SEED_BASE` on, disjoint from training seeds), the evaluation episodes
split evenly among them ("unknown").

The runs of one robot train together, their learning steps batched in one
:class:`policy.td3.TD3Batch` (:func:`policy.train.train_group`; each run is still the run
``navstack train`` makes alone), in groups no larger than keeps every worker busy
(:func:`_groups`). Backends: ``local``, a process pool (spawn context, one group per
worker at a time, one torch thread each) and ``ray``, one Ray task per group
(``address="auto"`` or ``"HOST:PORT"`` joins a running cluster, whose nodes must all
see ``DIR`` at the same path; without an address a local Ray instance is started and
stopped).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import ipaddress
import json
import math
import os
import shlex
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from policy.envs import FIDELITIES, Fidelity
from policy.precision import HIDDEN_MATMULS, matmul_overrides
from policy.stats import bootstrap_ci, iqm, wilson_interval

if TYPE_CHECKING:
    from policy.train import TrainSettings
from policy.tasks import PAPER_EPISODES, TASKS, Robot

Budget = Literal["paper", "quick", "tiny"]
WorldsMode = Literal["paper", "procedural"]
Backend = Literal["local", "ray"]
Selection = Literal["best", "final"]
Condition = Literal["known", "unknown"]

BUDGETS: tuple[Budget, ...] = ("paper", "quick", "tiny")
SELECTIONS: tuple[Selection, ...] = ("best", "final")
CONDITIONS: tuple[Condition, ...] = ("known", "unknown")
METRICS = ("success_rate", "reward_mean", "reward_std", "time_mean_s", "time_std_s")
"""The per-evaluation numbers of the paper's tables (fields of :class:`EvalReport`)."""
METRIC_LABELS = {
    "success_rate": "Success rate (%)",
    "reward_mean": "ER mean",
    "reward_std": "ER std",
    "time_mean_s": "ET mean [s]",
    "time_std_s": "ET std [s]",
}
TABLE_METRICS: dict[Robot, tuple[str, ...]] = {
    "aerial": METRICS,
    "terrestrial": METRICS[:3],  # the paper's terrestrial tables have no episode time
}

# The paper's Tables I–IV (Grando et al., "Improving Generalization in Aerial and
# Terrestrial Mobile Robots Control Through Delayed Policy Learning", §IV, tables
# "network-metrics-{known,unknown}-{aerial,terrestrial}"): one model per η, about 100
# test episodes each. Success rates as fractions (the paper prints percent); ER = episode
# reward, ET = episode time [s]. The terrestrial tables give no episode time.
PAPER_TABLES: dict[Robot, dict[Condition, dict[int, dict[str, float]]]] = {
    "aerial": {
        "known": {
            2: {"success_rate": 0.8298, "reward_mean": 162.55, "reward_std": 83.12,
                "time_mean_s": 33.53, "time_std_s": 12.86},
            4: {"success_rate": 1.0, "reward_mean": 200.00, "reward_std": 0.00,
                "time_mean_s": 27.25, "time_std_s": 5.90},
            8: {"success_rate": 1.0, "reward_mean": 200.00, "reward_std": 0.00,
                "time_mean_s": 22.89, "time_std_s": 1.64},
        },
        "unknown": {
            2: {"success_rate": 0.1633, "reward_mean": 21.63, "reward_std": 79.67,
                "time_mean_s": 45.43, "time_std_s": 40.05},
            4: {"success_rate": 0.7368, "reward_mean": 142.10, "reward_std": 97.39,
                "time_mean_s": 22.33, "time_std_s": 10.12},
            8: {"success_rate": 0.9867, "reward_mean": 197.07, "reward_std": 25.40,
                "time_mean_s": 34.60, "time_std_s": 21.65},
        },
    },
    "terrestrial": {
        "known": {
            2: {"success_rate": 0.94, "reward_mean": 93.4, "reward_std": 26.12},
            4: {"success_rate": 0.97, "reward_mean": 96.7, "reward_std": 18.76},
            8: {"success_rate": 0.99, "reward_mean": 98.9, "reward_std": 10.94},
        },
        "unknown": {
            2: {"success_rate": 0.71, "reward_mean": 68.1, "reward_std": 49.91},
            4: {"success_rate": 0.72, "reward_mean": 69.2, "reward_std": 49.39},
            8: {"success_rate": 0.85, "reward_mean": 83.5, "reward_std": 39.28},
        },
    },
}  # fmt: skip

UNKNOWN_WORLD: dict[Robot, str] = {"aerial": "aerial-unknown", "terrestrial": "terrestrial-unknown"}
"""The paper's unknown (test) worlds; the known ones are each task's training world."""

BUDGET_EPISODES: dict[Budget, dict[Robot, int]] = {
    "paper": dict(PAPER_EPISODES),
    "quick": {"aerial": 50, "terrestrial": 500},
    "tiny": {"aerial": 2, "terrestrial": 3},
}
"""Training episodes per run: the paper's, a tenth of them, and a smoke test."""
BUDGET_OVERRIDES: dict[Budget, dict[Robot, dict[str, Any]]] = {
    "paper": {"aerial": {}, "terrestrial": {}},
    # A tenth of the episodes with the paper's 25 000 random steps would leave the
    # terrestrial agent nothing but random steps, so the step counts scale with the budget.
    "quick": {
        "aerial": {"exploration_sigma_decay_steps": 10_000},
        "terrestrial": {"start_steps": 2_500, "learning_starts": 2_500},
    },
    "tiny": {
        robot: {
            "start_steps": 150,
            "learning_starts": 150,
            "hidden_sizes": (32, 32),
            "batch_size": 32,
            "buffer_size": 5000,
        }
        for robot in ("aerial", "terrestrial")
    },
}
"""TD3 preset overrides per budget (:class:`~policy.td3.TD3Config` fields)."""
EVAL_EPISODES: dict[Budget, int] = {"paper": 100, "quick": 100, "tiny": 4}
"""Evaluation episodes per (actor, world): the paper's 100, fewer for the smoke test."""
CHECKPOINT_EVERY: dict[Budget, int] = {"paper": 25, "quick": 25, "tiny": 1}
EVAL_SEED = 0
"""Seed of the fixed episode list (:func:`policy.evaluate.episode_seeds`), the same for
every run; ``navstack eval``'s default, so any cell can be redone by hand."""
HELD_OUT_WORLDS = 10
"""Held-out procedural worlds in the "unknown" condition of ``worlds="procedural"``."""
HELD_OUT_SEED_BASE = 1_000_000
"""The held-out procedural worlds' seeds: from here on (training worlds use the run seed)."""
TRAJECTORY_EPISODES = 12
"""Episodes drawn in each study trajectory picture (the run directories draw them all)."""
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
ETA_COLOURS = {1: "#ff7f0e", 2: "#1f77b4", 4: "#2ca02c", 8: "#9467bd", 16: "#d62728"}
"""The paper's colours where it has them (η = 2 blue, 4 green, 8 purple)."""
DONE_NAME = "study-run.json"
TRAINED_NAME = "trained.json"
CONFIG_NAME = "study-config.json"


# ------------------------------------------------------------------------------ the grid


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

    @property
    def cost(self) -> int:
        """Rough relative cost (env steps at most), to start the longest runs first."""
        assert self.settings.episodes is not None
        return self.settings.episodes * TASKS[self.settings.robot].max_steps


@dataclass(frozen=True)
class StudyConfig:
    """The grid and how to run it (the ``navstack reproduce`` options)."""

    robots: tuple[Robot, ...] = ("aerial", "terrestrial")
    etas: tuple[int, ...] = (2, 4, 8)
    seeds: int = 3
    budget: Budget = "paper"
    fidelity: Fidelity = "fast"
    worlds: WorldsMode = "paper"
    hidden_matmul: str = "float32"
    preset: str | None = None
    """TD3 preset (:data:`policy.presets.PRESETS`) of every run; ``None``: each robot's."""

    def __post_init__(self) -> None:
        if not self.robots or any(r not in TASKS for r in self.robots):
            raise ValueError(f"robots must be among {sorted(TASKS)}, got {self.robots}")
        if not self.etas or any(eta < 1 for eta in self.etas):
            raise ValueError(f"etas must be at least 1, got {self.etas}")
        if self.seeds < 1:
            raise ValueError(f"seeds must be at least 1, got {self.seeds}")
        if self.budget not in BUDGETS:
            raise ValueError(f"budget must be one of {BUDGETS}, got {self.budget!r}")
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")
        if self.worlds not in ("paper", "procedural"):
            raise ValueError(f"worlds must be paper or procedural, got {self.worlds!r}")
        if self.hidden_matmul not in HIDDEN_MATMULS:
            raise ValueError(f"hidden_matmul must be one of {HIDDEN_MATMULS}")
        if self.preset is not None:
            from policy.presets import PRESETS  # torch: only when a preset is named

            if self.preset not in PRESETS:
                raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {self.preset!r}")

    def fingerprint(self) -> dict[str, Any]:
        """What every run of one study directory must share."""
        return {
            "budget": self.budget,
            "fidelity": self.fidelity,
            "worlds": self.worlds,
            "hidden_matmul": self.hidden_matmul,
            "preset": self.preset,
        }

    def eval_episodes(self) -> int:
        return EVAL_EPISODES[self.budget]


def run_key(robot: str, eta: int, seed: int) -> str:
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
    return {**BUDGET_OVERRIDES[config.budget][robot], **matmul_overrides(config.hidden_matmul)}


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
                    known = (EvalWorld(TASKS[robot].default_world, n_eval),)
                    unknown = (EvalWorld(UNKNOWN_WORLD[robot], n_eval),)
                    label = UNKNOWN_WORLD[robot]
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
                )
                key = run_key(robot, eta, seed)
                specs.append(
                    RunSpec(
                        key,
                        str(out_dir / "runs" / key),
                        settings,
                        known,
                        unknown,
                        label,
                        f"{command} [run {key}]".strip(),
                    )
                )
    return specs


# ------------------------------------------------------------------------------ one run


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _clean(value: Any) -> Any:
    """JSON-safe: non-finite floats become null, tuples and paths lists and strings."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def _write_json(path: Path, data: Any) -> None:
    """Atomically (a reader sees the old file or the new one, never half of one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


def _evaluate_condition(
    policy: Any, worlds: tuple[EvalWorld, ...], label: str, fidelity: Fidelity, out: Path
) -> tuple[dict[str, Any], dict[str, str]]:
    """Evaluate ``policy`` on ``worlds``; returns the report (as a dict) and where the
    trajectories of the first world lie (relative to ``out``'s run directory)."""
    from policy.evaluate import evaluate_policy, summarise, write_report

    if len(worlds) == 1:
        (only,) = worlds
        report, records = evaluate_policy(policy, only.world, only.episodes, fidelity, EVAL_SEED)
        write_report(report, records, only.world, out)
        npz = out / "trajectories.npz"
    else:
        records = []
        for i, w in enumerate(worlds):
            part, part_records = evaluate_policy(policy, w.world, w.episodes, fidelity, EVAL_SEED)
            sub = out / Path(w.world).stem
            write_report(part, part_records, w.world, sub)
            records += part_records
            if i == 0:
                npz = sub / "trajectories.npz"
        report = summarise(policy, label, fidelity, EVAL_SEED, records)
        out.mkdir(parents=True, exist_ok=True)
        _write_json(out / "eval.json", dataclasses.asdict(report))
        (out / "eval.md").write_text(report.to_markdown())
    picture = {"npz": str(npz.relative_to(out.parent.parent)), "world": worlds[0].world}
    return dataclasses.asdict(report), picture


def run_group(specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """Train (or resume) the runs of one robot together and evaluate each; returns their
    summaries (``study-run.json``), in order.

    The runs still to train learn in lockstep with batched learning steps
    (:func:`policy.train.train_group`): each is the run ``navstack train`` would make
    alone. A run with ``study-run.json`` is returned as it is; a trained run
    (``trained.json``) is only evaluated; an interrupted run resumes from its checkpoint,
    and one interrupted before its first checkpoint starts again from scratch.
    """
    import torch

    from policy.train import train_group

    torch.set_num_threads(1)
    to_train = [
        spec
        for spec in specs
        if not (Path(spec.run_dir) / DONE_NAME).exists()
        and not (Path(spec.run_dir) / TRAINED_NAME).exists()
    ]
    resumed = {spec.key: (Path(spec.run_dir) / "checkpoint.pt").exists() for spec in to_train}
    for spec in to_train:
        if not resumed[spec.key] and Path(spec.run_dir).exists():
            shutil.rmtree(spec.run_dir)  # nothing to resume from: start it again
    if to_train:
        results = train_group(
            [spec.settings for spec in to_train],
            [Path(spec.run_dir) for spec in to_train],
            resume=True,
            command=[spec.command for spec in to_train],
            progress=False,
        )
        for spec, result in zip(to_train, results, strict=True):
            _write_json(Path(spec.run_dir) / TRAINED_NAME, dataclasses.asdict(result))
    return [_evaluate_run(spec, resumed.get(spec.key, False)) for spec in specs]


def _evaluate_run(spec: RunSpec, resumed: bool) -> dict[str, Any]:
    """Evaluate a trained run's best and final actors on the known and unknown worlds."""
    from policy.policy_file import load_policy

    run_dir = Path(spec.run_dir)
    done = run_dir / DONE_NAME
    if done.exists():
        summary: dict[str, Any] = json.loads(done.read_text())
        return summary
    started = time.perf_counter()
    train_result = json.loads((run_dir / TRAINED_NAME).read_text())
    evals: dict[str, Any] = {}
    pictures: dict[str, Any] = {}
    for selection in SELECTIONS:
        policy = load_policy(run_dir / f"{selection}_actor.pt", robot=spec.settings.robot)
        for condition in CONDITIONS:
            worlds = spec.known if condition == "known" else spec.unknown
            label = worlds[0].world if condition == "known" else spec.unknown_label
            out = run_dir / "eval" / f"{selection}-{condition}"
            evals[f"{selection}/{condition}"], pictures[f"{selection}/{condition}"] = (
                _evaluate_condition(policy, worlds, label, spec.settings.fidelity, out)
            )
    summary = {
        "key": spec.key,
        "robot": spec.settings.robot,
        "eta": spec.settings.eta,
        "seed": spec.settings.seed,
        "settings": dataclasses.asdict(spec.settings),
        "known_worlds": [dataclasses.asdict(w) for w in spec.known],
        "unknown_worlds": [dataclasses.asdict(w) for w in spec.unknown],
        "unknown_label": spec.unknown_label,
        "resumed": resumed,
        "train": train_result,
        "evals": evals,
        "trajectories": pictures,
        "eval_wall_s": time.perf_counter() - started,
    }
    _write_json(done, summary)
    return json.loads(done.read_text())  # as a skipped run would return it


# ------------------------------------------------------------------------------ backends

OnDone = Callable[[RunSpec, dict[str, Any] | None, BaseException | None], None]


def _cost(group: Sequence[RunSpec]) -> int:
    return sum(spec.cost for spec in group)


def _groups(specs: Sequence[RunSpec], workers: int) -> list[list[RunSpec]]:
    """The runs in groups of one robot (one batched learner each) for ``workers`` at once,
    longest first.

    A robot's runs start as one group; a group worth more than a worker's share of all
    the work is halved, again until none is or it holds one run, so that one long group
    does not keep one worker busy while the others idle: at the paper's budget on two
    workers the terrestrial group, five times the aerial one, becomes three runs of their
    own. Batching a group saves less than a parallel worker gives.
    """
    by_robot: dict[str, list[RunSpec]] = {}
    for spec in specs:
        by_robot.setdefault(spec.settings.robot, []).append(spec)
    groups = list(by_robot.values())
    share = _cost(specs) / max(1, workers)
    while too_big := [g for g in groups if len(g) > 1 and _cost(g) > share]:
        group = max(too_big, key=_cost)
        i, half = groups.index(group), (len(group) + 1) // 2
        groups[i : i + 1] = [group[:half], group[half:]]  # in place: η order among equals
    return sorted(groups, key=lambda group: -_cost(group))


def _report(
    group: Sequence[RunSpec], result: Any, exc: BaseException | None, on_done: OnDone
) -> None:
    for k, spec in enumerate(group):
        on_done(spec, None if exc is not None else result[k], exc)


def _end_with_parent(parent_pid: int) -> None:
    """Worker initialiser: on Linux, the kernel ends this worker when the study process
    dies. A SIGTERM (a batch scheduler's, ``kill``) or SIGKILL of ``navstack reproduce``
    runs none of its clean-up, and its workers would go on training, unseen, for hours;
    what they leave behind resumes from the last checkpoint next time."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1  # <linux/prctl.h>
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _run_local(groups: Sequence[list[RunSpec]], jobs: int, on_done: OnDone) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=context,
        initializer=_end_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        futures: dict[Future[list[dict[str, Any]]], list[RunSpec]] = {
            pool.submit(run_group, group): group for group in groups
        }
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    exc = future.exception()
                    _report(futures[future], None if exc else future.result(), exc, on_done)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _is_loopback(address: str) -> bool:
    """Whether a Ray ``HOST:PORT`` address names this machine's loopback interface."""
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _run_ray(
    specs: Sequence[RunSpec], jobs: int | None, address: str | None, on_done: OnDone
) -> None:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports
    if not address:
        # Ray nices its workers to 15; on a machine shared with other jobs that starves
        # the runs (two tiny runs: 140 s instead of 20 s here), and the runs are the
        # work. Read by the raylet ray.init starts.
        os.environ.setdefault("RAY_worker_niceness", "0")
    if not address or _is_loopback(address):
        # One machine, no cluster: every Ray socket on 127.0.0.1 (otherwise Ray binds the
        # address other hosts would reach it by, even when told 127.0.0.1, and rewrites
        # a 127.0.0.1 head address to that one, where a loopback head is not). Read
        # when ray is first imported.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    started_here = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(
                address="local",
                num_cpus=jobs or os.cpu_count() or 1,
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
            )
        started_here = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_group)
        cpus = jobs or int(ray.cluster_resources().get("CPU", 1))
        refs = {task.remote(group): group for group in _groups(specs, cpus)}
        pending = list(refs)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                try:
                    summaries = ray.get(ref)
                except Exception as exc:
                    _report(refs[ref], None, exc, on_done)
                else:
                    _report(refs[ref], summaries, None, on_done)
    finally:
        if started_here:
            ray.shutdown()


# ------------------------------------------------------------------------------ the study


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` did."""

    out_dir: Path
    ran: list[str]
    skipped: list[str]
    failed: dict[str, str]
    wall_s: float
    report: Path


def _check_config(out_dir: Path, config: StudyConfig) -> None:
    path = out_dir / CONFIG_NAME
    mine = config.fingerprint()
    if path.exists():
        # Studies from before the precision and preset options ran in fp32, each robot
        # with its own preset.
        saved = {"hidden_matmul": "float32", "preset": None, **json.loads(path.read_text())}
        if saved != mine:
            raise ValueError(
                f"{out_dir} holds a study with {saved}; this one has {mine}: use another --out"
            )
    else:
        _write_json(path, mine)


def run_study(
    config: StudyConfig,
    out_dir: Path,
    *,
    backend: Backend = "local",
    jobs: int | None = None,
    address: str | None = None,
    command: str = "",
    progress: bool = True,
) -> StudyResult:
    """Train and evaluate every run not yet finished, then write the tables, figures,
    ``study.json`` and ``report.md`` (module docstring).

    Raises:
        ValueError: ``out_dir`` holds a study of another budget, fidelity or world mode.
    """
    out_dir = Path(out_dir)
    started = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_config(out_dir, config)
    specs = plan_runs(config, out_dir, command)
    summaries: dict[str, dict[str, Any]] = {}
    skipped = []
    for spec in specs:
        done = Path(spec.run_dir) / DONE_NAME
        if done.exists():
            summaries[spec.key] = json.loads(done.read_text())
            skipped.append(spec.key)
    pending = sorted((s for s in specs if s.key not in summaries), key=lambda s: -s.cost)
    failed: dict[str, str] = {}
    ran: list[str] = []
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(skipped), unit="run", dynamic_ncols=True)

    def on_done(spec: RunSpec, summary: dict[str, Any] | None, exc: BaseException | None) -> None:
        if exc is not None or summary is None:
            text = "".join(traceback.format_exception(exc)) if exc else "no result"
            failed[spec.key] = text
            Path(spec.run_dir).mkdir(parents=True, exist_ok=True)
            (Path(spec.run_dir) / "error.txt").write_text(text)
            note = f"{spec.key} FAILED ({type(exc).__name__})"
        else:
            summaries[spec.key] = summary
            ran.append(spec.key)
            known = summary["evals"]["best/known"]["success_rate"]
            unknown = summary["evals"]["best/unknown"]["success_rate"]
            note = f"{spec.key}: known {known:.0%} unknown {unknown:.0%}"
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(note)

    try:
        if pending:
            if backend == "local":
                cores = jobs or os.cpu_count() or 1
                groups = _groups(pending, cores)
                _run_local(groups, min(cores, len(groups)), on_done)
            elif backend == "ray":
                _run_ray(pending, jobs, address, on_done)
            else:
                raise ValueError(f"backend must be local or ray, got {backend!r}")
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.perf_counter() - started
    ordered = [summaries[s.key] for s in specs if s.key in summaries]
    report = write_outputs(config, out_dir, ordered, command=command, wall_s=wall_s, failed=failed)
    return StudyResult(out_dir, ran, skipped, failed, wall_s, report)


# ------------------------------------------------------------------------------ statistics


def describe(values: Sequence[float]) -> dict[str, Any]:
    """Across-seed summary: the per-seed values, mean, 95 % bootstrap interval of the
    mean, IQM, and the sample standard deviation (null below two seeds)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0 or not np.all(np.isfinite(x)):
        return {
            "values": list(x),
            "n": int(x.size),
            "mean": None,
            "ci95": None,
            "iqm": None,
            "std": None,
        }
    low, high = (
        bootstrap_ci(x, np.mean, 0.95, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
        if x.size > 1
        else (float(x[0]), float(x[0]))
    )
    return {
        "values": [float(v) for v in x],
        "n": int(x.size),
        "mean": float(x.mean()),
        "ci95": [low, high],
        "iqm": float(iqm(x)),
        "std": float(x.std(ddof=1)) if x.size > 1 else None,
    }


def newcombe_interval(
    successes_a: int, n_a: int, successes_b: int, n_b: int
) -> tuple[float, float]:
    """95 % interval of p_a − p_b for two independent proportions: Newcombe's hybrid
    score interval (method 10 of R. G. Newcombe, "Interval estimation for the difference
    between independent proportions", Statistics in Medicine 17, 873–890, 1998), built
    from the two Wilson intervals."""
    pa, pb = successes_a / n_a, successes_b / n_b
    la, ua = wilson_interval(successes_a, n_a)
    lb, ub = wilson_interval(successes_b, n_b)
    d = pa - pb
    return d - math.hypot(pa - la, ub - pb), d + math.hypot(ua - pa, pb - lb)


def aggregate(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Every across-seed number: ``cells[robot][selection][condition][η]`` and
    ``gaps[robot][selection][η]`` (module docstring)."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for s in sorted(summaries, key=lambda s: (s["robot"], s["eta"], s["seed"])):
        groups.setdefault((s["robot"], s["eta"]), []).append(s)
    cells: dict[str, Any] = {}
    gaps: dict[str, Any] = {}
    for (robot, eta), runs in groups.items():
        for selection in SELECTIONS:
            reports = {c: [r["evals"][f"{selection}/{c}"] for r in runs] for c in CONDITIONS}
            for condition in CONDITIONS:
                rows = reports[condition]
                successes = sum(r["successes"] for r in rows)
                episodes = sum(r["episodes"] for r in rows)
                cell: dict[str, Any] = {m: describe([r[m] for r in rows]) for m in METRICS}
                cell["seeds"] = [r["seed"] for r in runs]
                cell["pooled"] = {
                    "successes": successes,
                    "episodes": episodes,
                    "success_rate": successes / episodes,
                    "wilson95": list(wilson_interval(successes, episodes)),
                }
                paper = PAPER_TABLES.get(robot, {}).get(condition, {}).get(eta)  # type: ignore[call-overload]
                cell["paper"] = paper
                cells.setdefault(robot, {}).setdefault(selection, {}).setdefault(condition, {})[
                    str(eta)
                ] = cell
            known, unknown = reports["known"], reports["unknown"]
            gap: dict[str, Any] = {
                m: describe([k[m] - u[m] for k, u in zip(known, unknown, strict=True)])
                for m in ("success_rate", "reward_mean")
            }
            sk, nk = sum(r["successes"] for r in known), sum(r["episodes"] for r in known)
            su, nu = sum(r["successes"] for r in unknown), sum(r["episodes"] for r in unknown)
            gap["pooled_success_rate"] = {
                "gap": sk / nk - su / nu,
                "newcombe95": list(newcombe_interval(sk, nk, su, nu)),
            }
            pk = PAPER_TABLES.get(robot, {}).get("known", {}).get(eta)  # type: ignore[call-overload]
            pu = PAPER_TABLES.get(robot, {}).get("unknown", {}).get(eta)  # type: ignore[call-overload]
            gap["paper"] = (
                {m: round(pk[m] - pu[m], 6) for m in ("success_rate", "reward_mean")}
                if pk and pu
                else None
            )
            gaps.setdefault(robot, {}).setdefault(selection, {})[str(eta)] = gap
    return {"cells": cells, "gaps": gaps}


# ------------------------------------------------------------------------------ outputs


def _fmt(value: float | None, percent: bool = False, digits: int | None = None) -> str:
    """Percent with one decimal (``digits`` for others), else two decimals; None as —."""
    if value is None:
        return "—"
    if percent:
        return f"{100 * value:.{1 if digits is None else digits}f}"
    return f"{value:.{2 if digits is None else digits}f}"


def _ours(stats: dict[str, Any], percent: bool) -> str:
    """``mean [low, high] · IQM x`` (one seed: the value alone)."""
    if stats["mean"] is None:
        return "—"
    mean = _fmt(stats["mean"], percent)
    if stats["n"] < 2:
        return mean
    low, high = stats["ci95"]
    return (
        f"{mean} [{_fmt(low, percent)}, {_fmt(high, percent)}] · IQM {_fmt(stats['iqm'], percent)}"
    )


def _table_rows(robot: str, cells: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """CSV header and rows of one table (one η per row; paper values beside ours)."""
    metrics = TABLE_METRICS[robot]  # type: ignore[index]
    header = ["eta", "seeds"]
    for m in metrics:
        header += [f"{m}_mean", f"{m}_ci95_low", f"{m}_ci95_high", f"{m}_iqm", f"{m}_paper"]
    header += ["success_pooled_wilson95_low", "success_pooled_wilson95_high"]
    rows = []
    for eta, cell in sorted(cells.items(), key=lambda kv: int(kv[0])):
        row: list[Any] = [int(eta), len(cell["seeds"])]
        for m in metrics:
            s = cell[m]
            low, high = s["ci95"] or (None, None)
            paper = cell["paper"][m] if cell["paper"] else None
            row += [s["mean"], low, high, s["iqm"], paper]
        row += cell["pooled"]["wilson95"]
        rows.append(row)
    return header, rows


def _markdown_table(robot: str, condition: str, selection: str, cells: dict[str, Any]) -> str:
    metrics = TABLE_METRICS[robot]  # type: ignore[index]
    head = ["η", "seeds"]
    for m in metrics:
        head += [METRIC_LABELS[m], "paper"]
    head.append("success, all episodes pooled (95 % Wilson)")
    lines = [
        f"**{robot.capitalize()} mobile robot metrics for different update delays (η) in "
        f"{condition} scenarios** ({selection} actor; ours: mean over seeds [95 % bootstrap "
        f"interval] · IQM; paper: one model)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for eta, cell in sorted(cells.items(), key=lambda kv: int(kv[0])):
        row = [eta, str(len(cell["seeds"]))]
        for m in metrics:
            percent = m == "success_rate"
            paper = cell["paper"][m] if cell["paper"] else None
            row += [_ours(cell[m], percent), _fmt(paper, percent, 2)]
        pooled = cell["pooled"]
        low, high = pooled["wilson95"]
        row.append(
            f"{pooled['successes']}/{pooled['episodes']} = {_fmt(pooled['success_rate'], True)} "
            f"[{_fmt(low, True)}, {_fmt(high, True)}]"
        )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _gap_rows(gaps: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    header = ["eta"]
    for m in ("success_rate", "reward_mean"):
        header += [
            f"{m}_gap_mean",
            f"{m}_gap_ci95_low",
            f"{m}_gap_ci95_high",
            f"{m}_gap_iqm",
            f"{m}_gap_paper",
        ]
    header += ["success_rate_gap_pooled", "newcombe95_low", "newcombe95_high"]
    rows = []
    for eta, gap in sorted(gaps.items(), key=lambda kv: int(kv[0])):
        row: list[Any] = [int(eta)]
        for m in ("success_rate", "reward_mean"):
            s = gap[m]
            low, high = s["ci95"] or (None, None)
            row += [s["mean"], low, high, s["iqm"], gap["paper"][m] if gap["paper"] else None]
        pooled = gap["pooled_success_rate"]
        row += [pooled["gap"], *pooled["newcombe95"]]
        rows.append(row)
    return header, rows


def _markdown_gaps(robot: str, selection: str, gaps: dict[str, Any]) -> str:
    lines = [
        f"**{robot.capitalize()}: generalisation gap, known minus unknown** ({selection} "
        "actor; per seed, then mean over seeds [95 % bootstrap interval] · IQM; success in "
        "percentage points)",
        "",
        "| η | success gap | paper | pooled episodes (95 % Newcombe) | ER mean gap | paper |",
        "|---|---|---|---|---|---|",
    ]
    for eta, gap in sorted(gaps.items(), key=lambda kv: int(kv[0])):
        paper = gap["paper"] or {}
        pooled = gap["pooled_success_rate"]
        low, high = pooled["newcombe95"]
        lines.append(
            f"| {eta} | {_ours(gap['success_rate'], True)} | "
            f"{_fmt(paper.get('success_rate'), True, 2)} | {_fmt(pooled['gap'], True)} "
            f"[{_fmt(low, True)}, {_fmt(high, True)}] | {_ours(gap['reward_mean'], False)} | "
            f"{_fmt(paper.get('reward_mean'))} |"
        )
    return "\n".join(lines) + "\n"


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if v is None else v for v in row])


def _read_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(episode rewards, 100-episode moving average) of a run's ``episodes.csv``."""
    with (run_dir / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    rewards = np.array([float(r["reward"]) for r in rows])
    moving = np.array([float(r["moving_reward"]) for r in rows])
    return rewards, moving


def _rolling(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` episodes (as the CSV's moving average)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, x.size + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def training_figure(robot: str, runs: Sequence[dict[str, Any]], out_dir: Path, path: Path) -> None:
    """Reward moving averages per η: the mean over seeds, shaded between the seeds' lowest
    and highest; over 100 episodes (the authors' window) and over 10 (the paper's
    "reduced interval", which shows the late oscillations)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 7), dpi=120)
    axes = fig.subplots(2, 1, sharex=True)
    by_eta: dict[int, list[dict[str, Any]]] = {}
    for run in runs:
        by_eta.setdefault(run["eta"], []).append(run)
    for eta, group in sorted(by_eta.items()):
        curves = [_read_curve(out_dir / "runs" / r["key"]) for r in group]
        n = min(len(rewards) for rewards, _ in curves)
        colour = ETA_COLOURS.get(eta)
        for ax, series in zip(
            axes,
            (
                np.array([moving[:n] for _, moving in curves]),
                np.array([_rolling(rewards[:n], 10) for rewards, _ in curves]),
            ),
            strict=True,
        ):
            episodes = np.arange(1, n + 1)
            ax.plot(
                episodes,
                series.mean(axis=0),
                color=colour,
                lw=1.2,
                label=f"η = {eta} ({_count(len(group), 'seed')})",
            )
            if len(group) > 1:
                ax.fill_between(
                    episodes, series.min(axis=0), series.max(axis=0), color=colour, alpha=0.2, lw=0
                )
    axes[0].set_title(f"{robot}: reward moving average (mean over seeds, band: min–max)")
    axes[0].set_ylabel("reward, 100-episode average")
    axes[1].set_ylabel("reward, 10-episode average")
    axes[1].set_xlabel("episode")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def _load_records(npz_path: Path, count: int) -> list[Any]:
    from policy.evaluate import EpisodeRecord
    from policy.tasks import Outcome

    with np.load(npz_path) as data:
        n = min(count, len(data["seeds"]))
        return [
            EpisodeRecord(
                seed=int(data["seeds"][i]),
                outcome=Outcome[str(data["outcomes"][i]).upper()],
                reward=float(data["rewards"][i]),
                steps=len(data[f"path_{i:03d}"]) - 1,
                time_s=math.nan,
                goal_ned=data["goals_ned"][i],
                path_ned=data[f"path_{i:03d}"],
            )
            for i in range(n)
        ]


def trajectory_figures(
    robot: str, runs: Sequence[dict[str, Any]], out_dir: Path, figures: Path
) -> list[Path]:
    """Per η and condition: the first :data:`TRAJECTORY_EPISODES` evaluation episodes of
    the lowest seed's best actor (the paper's trajectory figures)."""
    from policy.evaluate import trajectory_picture
    from sitl.world import load_world

    paths = []
    by_eta: dict[int, dict[str, Any]] = {}
    for run in sorted(runs, key=lambda r: r["seed"]):
        by_eta.setdefault(run["eta"], run)
    for eta, run in sorted(by_eta.items()):
        for condition in CONDITIONS:
            picture = run["trajectories"][f"best/{condition}"]
            records = _load_records(
                out_dir / "runs" / run["key"] / picture["npz"], TRAJECTORY_EPISODES
            )
            report = run["evals"][f"best/{condition}"]
            world = load_world(picture["world"])
            path = figures / f"trajectories-{robot}-eta{eta}-{condition}.png"
            title = (
                f"{robot} η = {eta}, seed {run['seed']}, best actor, {condition} world "
                f"{world.name}: first {len(records)} episodes; over all "
                f"{report['episodes']}: success {report['success_rate']:.0%}"
            )
            trajectory_picture(world, records, path, title=title)
            paths.append(path)
    return paths


def write_outputs(
    config: StudyConfig,
    out_dir: Path,
    summaries: Sequence[dict[str, Any]],
    *,
    command: str = "",
    wall_s: float = math.nan,
    failed: dict[str, str] | None = None,
) -> Path:
    """Tables, figures, ``study.json`` and ``report.md`` from the runs' summaries."""
    failed = failed or {}
    stats = aggregate(summaries)
    tables, figures = out_dir / "tables", out_dir / "figures"
    sections: list[tuple[str, str]] = []
    figure_lines: list[str] = []
    for robot in config.robots:
        runs = [s for s in summaries if s["robot"] == robot]
        if not runs:
            continue
        for selection in SELECTIONS:
            for condition in CONDITIONS:
                cells = stats["cells"][robot][selection][condition]
                _write_csv(
                    tables / f"{robot}-{condition}-{selection}.csv", *_table_rows(robot, cells)
                )
                sections.append((selection, _markdown_table(robot, condition, selection, cells)))
            gaps = stats["gaps"][robot][selection]
            _write_csv(tables / f"{robot}-gap-{selection}.csv", *_gap_rows(gaps))
            sections.append((selection, _markdown_gaps(robot, selection, gaps)))
        training = figures / f"training-{robot}.png"
        training_figure(robot, runs, out_dir, training)
        figure_lines.append(f"![{robot} training]({training.relative_to(out_dir)})")
        for path in trajectory_figures(robot, runs, out_dir, figures):
            figure_lines.append(f"![{path.stem}]({path.relative_to(out_dir)})")
    data = {
        "config": dataclasses.asdict(config),
        "command": command,
        "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "wall_s": wall_s,
        "eval_seed": EVAL_SEED,
        "eval_episodes": config.eval_episodes(),
        "budget_episodes": BUDGET_EPISODES[config.budget],
        "budget_overrides": BUDGET_OVERRIDES[config.budget],
        "bootstrap": {"resamples": BOOTSTRAP_RESAMPLES, "seed": BOOTSTRAP_SEED},
        "paper": PAPER_TABLES,
        "failed": sorted(failed),
        "runs": list(summaries),
        **stats,
    }
    _write_json(out_dir / "study.json", data)
    report = out_dir / "report.md"
    report.write_text(_report_markdown(config, summaries, sections, figure_lines, data))
    return report


def _overrides_text(config: StudyConfig) -> str:
    return "; ".join(
        f"{robot} "
        + ", ".join(f"{k} = {v}" for k, v in BUDGET_OVERRIDES[config.budget][robot].items())
        for robot in config.robots
    )


def _report_markdown(
    config: StudyConfig,
    summaries: Sequence[dict[str, Any]],
    sections: Sequence[tuple[str, str]],
    figure_lines: Sequence[str],
    data: dict[str, Any],
) -> str:
    episodes = ", ".join(f"{r} {BUDGET_EPISODES[config.budget][r]}" for r in config.robots)
    worlds = (
        "the paper's worlds: known = each task's training world, unknown = "
        + ", ".join(UNKNOWN_WORLD[r] for r in config.robots)
        if config.worlds == "paper"
        else (
            f"procedural: seed s trains on procedural world s (known); unknown = "
            f"{HELD_OUT_WORLDS} held-out procedural worlds from seed {HELD_OUT_SEED_BASE}, "
            "the episodes split evenly among them. The paper columns are the paper's "
            "fixed worlds, not this test."
        )
    )
    lines = [
        "# Reproduction: delayed policy updates (η) in aerial and terrestrial navigation",
        "",
        f"Command: `{data['command'] or '(library call)'}`  ",
        f"Written {data['written']}"
        + (
            f"; this invocation took {data['wall_s']:.0f} s."
            if data["wall_s"] is not None and math.isfinite(data["wall_s"])
            else "."
        ),
        "",
        f"- robots {', '.join(config.robots)}; η {', '.join(map(str, config.etas))}; "
        f"{_count(config.seeds, 'seed')} (0–{config.seeds - 1}); {config.fidelity} fidelity; "
        f"hidden layers' learning-step matmuls in {config.hidden_matmul}; TD3 preset "
        + (f"`{config.preset}` for every robot" if config.preset else "each robot's own"),
        f"- budget `{config.budget}`: {episodes} training episodes per run"
        + (f"; TD3 overrides: {_overrides_text(config)}" if config.budget != "paper" else ""),
        f"- evaluation: {config.eval_episodes()} fixed episodes per actor and condition "
        f"(episode seed {EVAL_SEED}), no exploration noise",
        f"- worlds: {worlds}",
        f"- runs finished: {len(summaries)}; failed: {', '.join(data['failed']) or 'none'}",
        "",
        "Across seeds: mean [95 % percentile bootstrap interval of the mean, "
        f"{BOOTSTRAP_RESAMPLES} resamples] · interquartile mean. With one seed only the "
        "value is shown; the pooled Wilson (success) and Newcombe (gap) intervals are then "
        "the only uncertainty, and they cover the evaluation episodes, not the training "
        "seed. ER/ET std: each run's standard deviation over its episodes (population), "
        "then averaged over seeds like the other metrics.",
        "",
        "## The paper's tables, best actor (the authors' selection)",
        "",
    ]
    lines += [text for selection, text in sections if selection == "best"]
    lines += ["## Figures", "", *[f"{line}\n" for line in figure_lines]]
    lines += ["## Final actor (the last weights of each run)", ""]
    lines += [text for selection, text in sections if selection == "final"]
    lines += [
        "## Runs",
        "",
        "| run | episodes | env steps | train wall [s] | best moving reward | "
        "best: known success | best: unknown success | resumed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        t = s["train"]
        lines.append(
            f"| {s['key']} | {t['episodes']} | {t['env_steps']} | {t['wall_s']:.0f} | "
            f"{_fmt(t['best_moving_reward'])} | "
            f"{_fmt(s['evals']['best/known']['success_rate'], True)} % | "
            f"{_fmt(s['evals']['best/unknown']['success_rate'], True)} % | "
            f"{'yes' if s['resumed'] else 'no'} |"
        )
    lines += [
        "",
        "Every number above is in `study.json`; the tables are also CSV files in `tables/`; "
        "each run's evaluations (JSON, markdown, all trajectories) are in "
        "`runs/<run>/eval/`.",
        "",
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ command line


def _robots(text: str) -> tuple[Robot, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    bad = [n for n in names if n not in TASKS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"robots are {','.join(sorted(TASKS))}, got {text!r}")
    return names  # type: ignore[return-value]


def _etas(text: str) -> tuple[int, ...]:
    try:
        etas = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers like 2,4,8, got {text!r}") from None
    if not etas or min(etas) < 1:
        raise argparse.ArgumentTypeError(f"etas must be at least 1, got {text!r}")
    return tuple(sorted(set(etas)))


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """The ``navstack reproduce`` options (and ``handler`` = :func:`run_from_args`)."""
    parser.add_argument(
        "--robots",
        type=_robots,
        default=("aerial", "terrestrial"),
        help="comma-separated (default aerial,terrestrial)",
    )
    parser.add_argument(
        "--etas",
        type=_etas,
        default=(2, 4, 8),
        help="comma-separated policy delays η (default 2,4,8)",
    )
    parser.add_argument(
        "--seeds",
        type=_positive,
        default=3,
        help="training seeds 0..K-1 per (robot, η) (default 3)",
    )
    parser.add_argument(
        "--budget",
        choices=BUDGETS,
        default="paper",
        help="paper: 500/5000 episodes; quick: 1/10; tiny: a smoke test",
    )
    parser.add_argument(
        "--fidelity", choices=FIDELITIES, default="fast", help="training and evaluation fidelity"
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool; ray: Ray tasks",
    )
    parser.add_argument(
        "--address",
        help="Ray cluster to join ('auto': the running one); default: a local Ray instance",
    )
    parser.add_argument(
        "--worlds",
        choices=("paper", "procedural"),
        default="paper",
        help="paper: the known/unknown worlds; procedural: seeded arenas and held-out ones",
    )
    parser.add_argument(
        "--jobs", type=_positive, help="runs at once (default: one per core / Ray's CPUs)"
    )
    parser.add_argument(
        "--hidden-matmul",
        choices=HIDDEN_MATMULS,
        default="float32",
        help="hidden layers' matmul operands in the learning step (bfloat16: faster)",
    )
    parser.add_argument(
        "--preset",
        help="TD3 preset of every run (policy/presets.py; default: each robot's)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--out", type=Path, required=True, help="study directory (re-run to resume it)"
    )
    parser.set_defaults(handler=run_from_args)


def _command_line() -> str:
    program = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "navstack"
    if program in ("navstack", "__main__.py", "cli.py"):
        return shlex.join(["navstack", *sys.argv[1:]])
    return shlex.join(["python", "-m", "policy.study", *sys.argv[1:]])


def run_from_args(args: argparse.Namespace, *, command: str | None = None) -> int:
    """Run the study the parsed options describe; 0 if every run finished, 1 if some
    failed (their tracebacks are in ``runs/<run>/error.txt``), 2 on bad options.

    ``command`` is recorded in the policy files and the report (default: ``sys.argv``)."""
    try:
        if args.address and args.backend != "ray":
            raise ValueError("--address needs --backend ray")
        config = StudyConfig(
            robots=tuple(args.robots),
            etas=tuple(args.etas),
            seeds=args.seeds,
            budget=args.budget,
            fidelity=args.fidelity,
            worlds=args.worlds,
            hidden_matmul=args.hidden_matmul,
            preset=args.preset,
        )
        result = run_study(
            config,
            args.out,
            backend=args.backend,
            jobs=args.jobs,
            address=args.address,
            command=command or _command_line(),
            progress=not args.no_progress,
        )
    except ValueError as exc:
        print(f"navstack reproduce: {exc}", file=sys.stderr)
        return 2
    print(
        f"{_count(len(result.ran), 'run')} trained and evaluated, {len(result.skipped)} already "
        f"finished, {len(result.failed)} failed, in {result.wall_s:.0f} s"
    )
    for key in result.failed:
        print(f"  failed: {key} (see {args.out / 'runs' / key / 'error.txt'})", file=sys.stderr)
    print(f"report: {result.report}")
    return 1 if result.failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m policy.study", description="Reproduce the paper's η study."
    )
    configure_parser(parser)
    args = parser.parse_args(argv)
    if argv is None:
        return run_from_args(args)
    return run_from_args(args, command=shlex.join(["python", "-m", "policy.study", *argv]))


if __name__ == "__main__":
    sys.exit(main())
