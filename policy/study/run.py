"""Running a study: every run not yet finished, trained, tested, then the outputs.

:func:`run_study` plans the grid (:func:`policy.study.plan.plan_runs`), skips the runs
that are finished, hands the others to a backend (:mod:`policy.study.backends`), which
runs :func:`run_group` on each group of them, and writes the tables, figures,
``study.json`` and ``report.md`` (:func:`policy.study.report.write_outputs`). Each run
trains as :func:`policy.train.train_group` does and its best and final actors are
evaluated on the same fixed episodes (:data:`policy.study.plan.EVAL_SEED`) in both test
conditions. A run's directory holds, besides :mod:`policy.train`'s files,
``trained.json`` (its :class:`~policy.train.TrainResult`), ``eval/<best|final>-<known|
unknown>/`` (:func:`policy.evaluate.write_report`'s files) and ``study-run.json``, its
summary, written last: a run that has it is finished and is skipped.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from navstack import checks
from policy.envs import Fidelity
from policy.study.backends import BACKENDS, Backend, run_local, run_ray
from policy.study.paper import CONDITIONS, TRAINING_RANGES
from policy.study.plan import EVAL_SEED, SELECTIONS, EvalWorld, RunSpec, StudyConfig, plan_runs
from policy.study.report import write_json, write_outputs
from policy.study.tables import count
from policy.tasks import Robot

DONE_NAME = "study-run.json"
TRAINED_NAME = "trained.json"
CONFIG_NAME = "study-config.json"
ERROR_NAME = "error.txt"
"""A failed run's traceback, in its run directory."""
STUDY_OUTPUTS = (CONFIG_NAME, "runs", "worlds", "tables", "figures", "study.json", "report.md")
"""What a study writes into its directory (``--force`` removes another study's)."""
RESULT_FILES = (
    DONE_NAME, TRAINED_NAME, "settings.json", "episodes.csv", "eval/*/eval.json",
    "eval/*/eval.md", "eval/*/*/eval.json",
)  # fmt: skip
"""A finished run's small results (patterns in its directory): what a study keeps
besides its directory and resumes from (:attr:`StudySettings.results`)."""


def _keep_results(run_dir: Path, results: Path) -> None:
    """Copy a finished run's :data:`RESULT_FILES` to ``results/runs/<run>``, the study
    directory's and the results' absolute paths written ``<study>`` and ``<results>``:
    kept results are meant to be committed, and those paths are one machine's."""
    target = results / "runs" / run_dir.name
    local = {str(run_dir.parent.parent.resolve()): "<study>", str(results.resolve()): "<results>"}
    for pattern in RESULT_FILES:
        for path in run_dir.glob(pattern):
            copy = target / path.relative_to(run_dir)
            copy.parent.mkdir(parents=True, exist_ok=True)
            data = path.read_bytes()  # bytes: the CSVs' line ends stay as written
            for absolute in sorted(local, key=len, reverse=True):
                data = data.replace(absolute.encode(), local[absolute].encode())
            copy.write_bytes(data)


def _kept(run_dir: Path, results: Path) -> bool:
    """Whether ``results`` holds the finished run ``run_dir``."""
    return (results / "runs" / run_dir.name / DONE_NAME).exists()


def _restore_results(results: Path, out_dir: Path) -> None:
    """Copy the finished runs kept in ``results`` into ``out_dir`` where it lacks them."""
    for done in sorted((results / "runs").glob(f"*/{DONE_NAME}")):
        run_dir = out_dir / "runs" / done.parent.name
        if (run_dir / DONE_NAME).exists():
            continue
        if run_dir.exists():
            shutil.rmtree(run_dir)  # an unfinished run, finished elsewhere
        shutil.copytree(done.parent, run_dir)


@dataclass(frozen=True)
class StudySettings:
    """One ``navstack reproduce``: the grid, the study directory, and how its runs go.

    Attributes:
        config: the grid and what its runs share.
        out_dir: the study directory (run again to resume it).
        backend: ``local`` (a process pool) or ``ray`` (Ray tasks;
            :mod:`policy.study.backends`).
        jobs: runs at once, at least 1 (``None``: one per core, or the Ray cluster's
            CPUs).
        address: the Ray cluster to join (``"auto"``: the running one, or ``HOST:PORT``);
            ``None``: a local Ray instance. Only with ``backend="ray"``.
        progress: draw a progress bar.
        results: where each finished run's small results are kept (:data:`RESULT_FILES`:
            no weights, a few hundred kB; meant to be committed), and from where finished
            runs are restored into ``out_dir`` before the study starts, so that it resumes
            on a machine that has only them; ``None``: nowhere. It must hold this study's
            results or none.
        force: start this study in an ``out_dir`` that holds another study (of other
            settings, or files of one without its configuration): that study's files
            (:data:`STUDY_OUTPUTS`) are removed first. Refused otherwise.

    The directories are checked on construction (ValueError naming the option), before
    any run.
    """

    config: StudyConfig
    out_dir: Path
    backend: Backend = "local"
    jobs: int | None = None
    address: str | None = None
    progress: bool = True
    results: Path | None = None
    force: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.results is not None:
            object.__setattr__(self, "results", Path(self.results))
        if self.backend not in BACKENDS:
            raise checks.refuse("--backend", " or ".join(BACKENDS), self.backend)
        if self.jobs is not None:
            checks.at_least("--jobs", self.jobs, 1)
        if self.address and self.backend != "ray":
            raise ValueError("--address needs --backend ray")
        for option, path in (("--out", self.out_dir), ("--results", self.results)):
            if path is not None and path.exists() and not path.is_dir():
                raise checks.OptionError(f"{option} {path}: a file, not a directory")
        other = _other_study(self.out_dir, self.config)
        if other and not self.force:
            raise checks.OptionError(
                f"--out {self.out_dir} {other}: pass --force to replace it, or choose another "
                "directory"
            )
        if self.results is not None:
            other = _other_study(self.results, self.config)
            if other:
                raise checks.OptionError(f"--results {self.results} {other}: choose another")

    @property
    def replaces_a_study(self) -> bool:
        """Whether :func:`run_study` removes another study's files from ``out_dir`` first."""
        return self.force and bool(_other_study(self.out_dir, self.config))


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` did."""

    out_dir: Path
    ran: list[str]
    skipped: list[str]
    failed: dict[str, str]
    wall_s: float
    report: Path

    def summary_line(self) -> str:
        """Runs trained, skipped and failed, and the wall time, in one line."""
        return (
            f"{count(len(self.ran), 'run')} trained and evaluated, {len(self.skipped)} "
            f"already finished, {len(self.failed)} failed, in {self.wall_s:.0f} s"
        )

    def error_file(self, key: str) -> Path:
        """Where the traceback of failed run ``key`` is."""
        return self.out_dir / "runs" / key / ERROR_NAME


def _saved_config(out_dir: Path) -> dict[str, Any] | None:
    """What the study in ``out_dir`` was made with; ``None`` where none is recorded."""
    path = out_dir / CONFIG_NAME
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"unreadable": str(path)}
    if not isinstance(saved, dict):
        return {"unreadable": str(path)}
    # Studies from before the precision, preset and protocol options ran in fp32, each
    # robot with its own preset, in the navstack protocol.
    return {"hidden_matmul": "float32", "preset": None, "protocol": "navstack", **saved}


def _other_study(out_dir: Path, config: StudyConfig) -> str:
    """What in ``out_dir`` is not this study's to resume (a file, a study of other
    settings, a study's files without their configuration), as the rest of a sentence
    about it; "" when nothing is."""
    if out_dir.exists() and not out_dir.is_dir():
        return "is a file, not a directory"
    saved = _saved_config(out_dir)
    if saved is None:
        held = sorted(name for name in STUDY_OUTPUTS if (out_dir / name).exists())
        return (
            f"holds a study's files ({', '.join(held)}) but not its {CONFIG_NAME}" if held else ""
        )
    mine = config.fingerprint()
    return "" if saved == mine else f"holds a study with {saved}; this one has {mine}"


def _check_config(out_dir: Path, config: StudyConfig) -> None:
    """Record what the runs of ``out_dir`` share, or refuse a study that differs."""
    other = _other_study(out_dir, config)
    if other:
        raise ValueError(f"{out_dir} {other}: use another directory")
    if _saved_config(out_dir) is None:
        write_json(out_dir / CONFIG_NAME, config.fingerprint())


def run_study(settings: StudySettings, command: str = "") -> StudyResult:
    """Train and evaluate every run not yet finished, then write the tables, figures,
    ``study.json`` and ``report.md`` (module docstring). ``command`` is recorded in the
    policy files and the report.

    Raises:
        ValueError: the study directory holds a study of another budget, fidelity, world
            mode, precision or preset.
    """
    config, out_dir = settings.config, settings.out_dir
    started = time.perf_counter()
    if settings.replaces_a_study:
        for name in STUDY_OUTPUTS:
            target = out_dir / name
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink(missing_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_config(out_dir, config)
    if settings.results is not None:
        _check_config(settings.results, config)
        _restore_results(settings.results, out_dir)
    specs = plan_runs(config, out_dir, command)
    summaries: dict[str, dict[str, Any]] = {}
    skipped = []
    for spec in specs:
        done = Path(spec.run_dir) / DONE_NAME
        if done.exists():
            summaries[spec.key] = json.loads(done.read_text())
            skipped.append(spec.key)
            if settings.results is not None and not _kept(Path(spec.run_dir), settings.results):
                # Finished while the results were not kept (stopped before, or no --results).
                _keep_results(Path(spec.run_dir), settings.results)
    pending = sorted((s for s in specs if s.key not in summaries), key=lambda s: -s.cost)
    failed: dict[str, str] = {}
    ran: list[str] = []
    bar: Any = None
    if settings.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(skipped), unit="run", dynamic_ncols=True)

    def on_done(spec: RunSpec, summary: dict[str, Any] | None, exc: BaseException | None) -> None:
        if exc is not None or summary is None:
            text = "".join(traceback.format_exception(exc)) if exc else "no result"
            failed[spec.key] = text
            Path(spec.run_dir).mkdir(parents=True, exist_ok=True)
            (Path(spec.run_dir) / ERROR_NAME).write_text(text)
            note = f"{spec.key} FAILED ({type(exc).__name__})"
        else:
            summaries[spec.key] = summary
            ran.append(spec.key)
            if settings.results is not None:
                _keep_results(Path(spec.run_dir), settings.results)
            known = summary["evals"]["best/known"]["success_rate"]
            unknown = summary["evals"]["best/unknown"]["success_rate"]
            note = f"{spec.key}: known {known:.0%} unknown {unknown:.0%}"
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(note)

    try:
        if pending:
            if settings.backend == "local":
                run_local(run_group, pending, settings.jobs, on_done)
            else:
                run_ray(run_group, pending, settings.jobs, settings.address, on_done)
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.perf_counter() - started
    ordered = [summaries[s.key] for s in specs if s.key in summaries]
    report = write_outputs(config, out_dir, ordered, command=command, wall_s=wall_s, failed=failed)
    return StudyResult(out_dir, ran, skipped, failed, wall_s, report)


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
        write_json(out / "eval.json", dataclasses.asdict(report))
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
            write_json(Path(spec.run_dir) / TRAINED_NAME, dataclasses.asdict(result))
    return [_evaluate_run(spec, resumed.get(spec.key, False)) for spec in specs]


def training_success(episodes_csv: Path, robot: Robot) -> list[float | None]:
    """The fraction of successful training episodes in each of the robot's
    :data:`policy.study.paper.TRAINING_RANGES` (None past the run's last episode)."""
    with episodes_csv.open() as f:
        success = [row["outcome"] == "success" for row in csv.DictReader(f)]
    return [
        sum(success[first:last]) / (last - first) if len(success) >= last else None
        for first, last in TRAINING_RANGES[robot]
    ]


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
    if spec.authors_test_kept:
        from policy.evaluate import authors_test, write_report

        policy = load_policy(run_dir / "best_actor.pt", robot=spec.settings.robot)
        for condition in CONDITIONS:
            (world,) = spec.known if condition == "known" else spec.unknown
            report, records = authors_test(
                policy, world.world, spec.settings.fidelity, EVAL_SEED,
                kept=spec.authors_test_kept,
            )  # fmt: skip
            write_report(report, records, world.world, run_dir / "eval" / f"authors-{condition}")
            evals[f"authors-test/best/{condition}"] = dataclasses.asdict(report)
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
        "training_success": training_success(run_dir / "episodes.csv", spec.settings.robot),
        "evals": evals,
        "trajectories": pictures,
        "eval_wall_s": time.perf_counter() - started,
    }
    write_json(done, summary)
    return json.loads(done.read_text())  # as a skipped run would return it
