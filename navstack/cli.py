"""The `navstack` command: one entry point, one subcommand per job.

Each subcommand's options are declared here, their choices taken from the registries that
define them (the tasks, the vehicle kinds, the fidelity levels, the study's budgets and
backends, the bundled policies). A handler turns its parsed options into the typed
settings object of the package that does the work (:class:`policy.train.TrainSettings`,
:class:`policy.study.StudySettings`, :class:`policy.evaluate.EvalSettings`,
:class:`mission.offboard.FlySettings`, :class:`sitl.server.SitlSettings`,
:class:`mission.demo.DemoSettings`), which refuses a bad value before anything runs, and
hands it over; so this file stays a table of contents. ``mission-test`` has
:class:`mission.scenarios.MissionTestSettings`; the few options of ``worlds``,
``simcheck`` and ``export`` are checked here, with the same checks (:mod:`navstack.checks`).

Every command-line error is one line on stderr, ``navstack COMMAND: what is wrong``, naming
the option and what it accepts, and exit status 2 (docs/errors.md); Ctrl-C ends a command
with one line and exit status 130.
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from autopilot.mavlink.telemetry.sensors import OBSTACLE_LAYOUTS
from autopilot.modes import VehicleKind
from autopilot.params import ParamError
from mission.bundled import bundled_policies, bundled_policy
from mission.offboard import MAX_UNKNOWN_FOV
from navstack import checks
from navstack.lifetime import honour_parent_request
from policy.envs import EVAL_FIDELITIES, FIDELITIES, PROCEDURES
from policy.precision import HIDDEN_MATMULS
from policy.study import BACKENDS, BUDGET_EPISODES, BUDGETS, WORLDS_MODES, StudyConfig
from policy.tasks import PAPER_EPISODES, PROTOCOLS, TASKS, Robot
from sitl.world import WorldError, load_world, world_names

Handler = Callable[[argparse.Namespace], int]

VEHICLES = tuple(kind.value for kind in VehicleKind)
BUNDLED_POLICIES = bundled_policies()
POLICY_HELP = (
    f"a policy file (.pt; for fly also an exported .onnx), or {' / '.join(BUNDLED_POLICIES)} "
    "for a bundled one"
)


EXIT_USAGE = 2
"""A command-line error: a bad option, a file that cannot be used, an earlier run in the way."""
EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT), as a shell reports a process it ended."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``navstack COMMAND: --option: what is wrong``."""

    def error(self, message: str) -> NoReturn:
        message = re.sub(r"^argument ([^:]+): ", r"\1: ", message)
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


HIDDEN_MATMUL_HELP = (
    "hidden layers' matmul operands in the learning step (bfloat16: faster on a CPU with "
    "AVX-512 bf16 or AMX, much slower without; docs/policy.md)"
)


def _refuse(command: str, exc: Exception) -> int:
    """Say why ``navstack COMMAND`` does not run, on one line; exit status 2."""
    print(f"navstack {command}: {exc}", file=sys.stderr)
    return EXIT_USAGE


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _worlds_list(args: argparse.Namespace) -> int:
    for name in world_names():
        world = load_world(name)
        print(f"{name:22s} {world.robot:12s} {world.description}")
    return 0


def _worlds_show(args: argparse.Namespace) -> int:
    from sitl.plot import world_picture

    try:
        checks.at_least("--pairs", args.pairs, 0)
        checks.at_least("--seed", args.seed, 0)
        if args.png:
            checks.writable_file("--png", args.png)
        world = load_world(args.name)
    except ValueError as exc:
        return _refuse("worlds show", exc)
    print(world.to_toml(), end="")
    if args.png:
        world_picture(world, args.png, pairs=args.pairs, seed=args.seed)
        print(f"# picture written to {args.png}")
    return 0


def _simcheck(args: argparse.Namespace) -> int:
    from sitl.simcheck import run_simcheck

    try:
        checks.at_least("--seed", args.seed, 0)
    except ValueError as exc:
        return _refuse("simcheck", exc)
    return run_simcheck(seed=args.seed)


def _speedup(text: str) -> float | None:
    """A positive number, or ``max`` (as fast as possible: ``None``)."""
    if text == "max":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'max', got {text!r}") from None


def _policy_file(text: str) -> Path:
    """A path, or the name of a bundled policy where no such file is here."""
    if text in BUNDLED_POLICIES and not Path(text).exists():
        return bundled_policy(text)
    return Path(text)


def _pair(text: str) -> tuple[float, float]:
    try:
        north, east = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E (two numbers), got {text!r}") from None
    return north, east


def _home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected LAT,LON,ALT (three numbers), got {text!r}"
        ) from None
    return lat, lon, alt


def _sitl(args: argparse.Namespace) -> int:
    from sitl.server import SitlSettings, run_sitl

    try:
        settings = SitlSettings(
            vehicle=VehicleKind(args.vehicle),
            world=args.world,
            instance=args.instance,
            speedup=args.speedup,
            home=args.home,
            seed=args.seed,
            start_ne_m=args.start,
            signing_key=args.signing_key,
            tlog=args.tlog,
            tcp_port=args.tcp_port,
            gcs_port=args.gcs_port,
            offboard_port=args.offboard_port,
            host=args.host,
            params=args.params,
            ground_truth=args.ground_truth,
            duration_s=args.duration,
            protocol=args.protocol,
            obstacle_layout=args.obstacle_layout,
        )
    except ValueError as exc:
        return _refuse("sitl", exc)
    return run_sitl(settings)


def _train(args: argparse.Namespace) -> int:
    from policy.precision import matmul_overrides
    from policy.run_dir import TrainingInterrupted
    from policy.train import TrainSettings, train

    episodes = args.episodes
    if episodes is None and args.steps is None:
        episodes = PAPER_EPISODES[args.robot]
    out = args.resume or args.out
    try:
        settings = TrainSettings(
            robot=args.robot,
            eta=args.eta,
            seed=args.seed,
            episodes=episodes,
            steps=args.steps,
            world=args.world,
            fidelity=args.fidelity,
            preset=args.preset,
            checkpoint_every=args.checkpoint_every,
            threads=args.threads,
            envs=args.envs,
            overrides=matmul_overrides(args.hidden_matmul),
            protocol=args.protocol,
        )
        result = train(settings, out, resume=args.resume is not None, command=args.command_line)
    except TrainingInterrupted as stop:
        print(
            f"navstack train: interrupted; {out} resumes from its checkpoint at episode "
            f"{stop.checkpoints[0]} (the same options with --resume {out})",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except (ValueError, FileExistsError) as exc:  # bad settings, no run to resume, a run in
        return _refuse("train", exc)  # the way, a resume with other settings than the run's
    print(
        f"trained {result.episodes} episodes, {result.env_steps} env steps, "
        f"{result.learning_steps} learning steps in {result.wall_s:.0f} s "
        f"({result.updates_per_s:.0f} updates/s); moving success "
        f"{result.final_moving_success:.0%}, moving reward {result.final_moving_reward:.1f}, "
        f"best {result.best_moving_reward:.1f}"
    )
    print(f"policies: {out / 'best_actor.pt'}, {out / 'final_actor.pt'}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from policy.evaluate import EvalSettings, authors_test, evaluate_policy, write_report
    from policy.policy_file import PolicyFileError, load_policy

    try:
        settings = EvalSettings(
            policy=args.policy,
            world=args.world,
            episodes=args.episodes,
            fidelity=args.fidelity,
            speedup=args.speedup,
            seed=args.seed,
            out=args.out,
            protocol=args.protocol,
            procedure=args.procedure,
            force=args.force,
        )
        policy = load_policy(settings.policy, protocol=settings.protocol)
        world = settings.world_for(policy)
    except (ValueError, PolicyFileError) as exc:
        return _refuse("eval", exc)
    out = settings.out
    if settings.fidelity == "sitl":
        import tempfile

        from mission.sitl_eval import evaluate_in_sitl

        work = out or Path(tempfile.mkdtemp(prefix="navstack-eval-"))
        report, records = evaluate_in_sitl(
            policy, world, settings.episodes, settings.seed, work / "sitl",
            speedup=settings.speedup, obstacle_layout=args.obstacle_layout,
        )  # fmt: skip
    elif settings.procedure == "authors":
        assert settings.fidelity != "sitl"  # EvalSettings refuses it
        report, records = authors_test(
            policy, world, settings.fidelity, settings.seed, progress=True
        )
    else:
        report, records = evaluate_policy(
            policy, world, settings.episodes, settings.fidelity, settings.seed, progress=True
        )
    print(report.summary_line())
    if out is not None:
        write_report(report, records, world, out)
        print(f"written: {out}/eval.json, eval.md, trajectories.npz, trajectories.png")
    return 0


def _export(args: argparse.Namespace) -> int:
    from policy.onnx_export import export_onnx
    from policy.policy_file import load_policy

    try:
        checks.readable_file("--policy", args.policy)
        checks.writable_file("--out", args.out)
        if args.out.exists() and not args.force:
            raise checks.OptionError(
                f"--out {args.out} exists (an earlier export?); pass --force to overwrite it"
            )
        policy = load_policy(args.policy)
    except ValueError as exc:  # PolicyFileError among them
        return _refuse("export", exc)
    export_onnx(policy, args.out)
    print(f"ONNX actor written to {args.out} (navstack fly --policy {args.out} flies it)")
    return 0


def _fly(args: argparse.Namespace) -> int:
    from mission.offboard import FlySettings, run_fly

    try:
        settings = FlySettings(
            connect=args.connect,
            policy=args.policy,
            goals=tuple(args.goal or ()),
            mission=args.mission,
            takeoff_alt_m=args.takeoff_alt,
            heartbeat_timeout_s=args.heartbeat_timeout,
            max_unknown_fov=args.max_unknown_fov,
        )
    except ValueError as exc:
        return _refuse("fly", exc)
    return run_fly(settings)


def _demo(args: argparse.Namespace) -> int:
    from mission.demo import DemoSettings, run_demo

    try:
        settings = DemoSettings(VehicleKind(args.vehicle), args.out, args.speedup, args.force)
    except ValueError as exc:
        return _refuse("demo", exc)
    return run_demo(settings)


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
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _reproduce(args: argparse.Namespace) -> int:
    """0 if every run finished, 1 if some failed (their tracebacks are in
    ``runs/<run>/error.txt``), 2 on bad options."""
    from policy.study import StudySettings, run_study

    try:
        settings = StudySettings(
            StudyConfig(
                robots=args.robots,
                etas=args.etas,
                seeds=args.seeds,
                budget=args.budget,
                fidelity=args.fidelity,
                worlds=args.worlds,
                hidden_matmul=args.hidden_matmul,
                preset=args.preset,
                protocol=args.protocol,
            ),
            args.out,
            backend=args.backend,
            jobs=args.jobs,
            address=args.address,
            progress=not args.no_progress,
            results=args.results,
            force=args.force,
        )
        result = run_study(settings, command=args.command_line)
    except ValueError as exc:
        return _refuse("reproduce", exc)
    print(result.summary_line())
    for key in result.failed:
        print(f"  failed: {key} (see {result.error_file(key)})", file=sys.stderr)
    print(f"report: {result.report}")
    return 1 if result.failed else 0


def _mission_test(args: argparse.Namespace) -> int:
    from mission.scenarios import MissionTestSettings, run_scenario

    try:
        settings = MissionTestSettings(tuple(args.scenarios), args.out, args.force)
    except ValueError as exc:  # ScenarioError among them
        return _refuse("mission-test", exc)
    results = []
    for scenario in settings.loaded:
        print(f"--- {scenario.name}")
        results.append(run_scenario(scenario, args.out / scenario.name))
    print("---")
    for result in results:
        print(result.line())
    passed = sum(r.passed for r in results)
    print(f"{passed}/{len(results)} scenarios passed")
    return 0 if passed == len(results) else 1


FORCE_HELP = "overwrite an earlier run's files there (refused otherwise)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="navstack",
        description="MAVLink drone and rover stack with a TD3 (η-delayed) offboard policy.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    worlds = commands.add_parser("worlds", help="list and draw the arenas")
    worlds_commands = worlds.add_subparsers(dest="worlds_command", required=True)
    listing = worlds_commands.add_parser("list", help="the shipped worlds")
    listing.set_defaults(handler=_worlds_list)
    show = worlds_commands.add_parser("show", help="print a world file, optionally draw it")
    show.add_argument("name", help="a shipped world's name or a world file's path")
    show.add_argument("--png", type=Path, help="write a top-down picture here")
    show.add_argument("--pairs", type=_integer, default=12, help="start/goal pairs to draw")
    show.add_argument("--seed", type=_integer, default=0, help="seed for the start/goal sample")
    show.set_defaults(handler=_worlds_show)

    sitl = commands.add_parser(
        "sitl", help="run a simulated vehicle that speaks MAVLink 2 like PX4 SITL"
    )
    sitl.add_argument("--vehicle", choices=VEHICLES, default=VehicleKind.COPTER.value)
    sitl.add_argument("--world", default=None, help="world name or file (default per vehicle)")
    sitl.add_argument("--instance", type=_integer, default=0, help="PX4 instance: sysid I+1, ports")
    sitl.add_argument(
        "--speedup", type=_speedup, default=1.0, help="sim seconds per wall second, or 'max'"
    )
    sitl.add_argument("--home", type=_home, help="LAT,LON,ALT of the local origin")
    sitl.add_argument("--seed", type=_integer, default=0)
    sitl.add_argument("--start", type=_pair, help="N,E start position in the world [m]")
    sitl.add_argument("--signing-key", type=Path, help="32 raw bytes or 64 hex characters")
    sitl.add_argument("--tlog", type=Path, help="log every frame to this .tlog")
    sitl.add_argument("--tcp-port", type=_integer, help="also serve TCP here (e.g. 5760)")
    sitl.add_argument("--gcs-port", type=_integer, help="ground-station port (default 14550)")
    sitl.add_argument("--offboard-port", type=_integer, help="offboard port (default 14540+I)")
    sitl.add_argument("--host", default="127.0.0.1", help="address to bind and send to")
    sitl.add_argument("--params", type=Path, help="parameter file (default per instance)")
    sitl.add_argument("--ground-truth", action="store_true", help="stream SIM_STATE")
    sitl.add_argument("--duration", type=_number, help="stop after this much sim time [s]")
    sitl.add_argument(
        "--protocol", choices=PROTOCOLS, default="navstack",
        help="whose LIDAR layout the vehicle carries (docs/protocols.md)",
    )  # fmt: skip
    sitl.add_argument(
        "--obstacle-layout", choices=OBSTACLE_LAYOUTS, default="task",
        help="how the vehicle reports obstacles: task (the task's beams in OBSTACLE_DISTANCE), "
        "px4-72 (72 sectors of 5 deg, north-aligned), distance-sensors (8 rangefinders)",
    )  # fmt: skip
    sitl.set_defaults(handler=_sitl)

    fly = commands.add_parser("fly", help="fly a policy over MAVLink as an offboard controller")
    fly.add_argument(
        "--connect", default="udpin:127.0.0.1:14540",
        help="pymavlink URL (default: PX4's offboard API link of instance 0)",
    )  # fmt: skip
    fly.add_argument("--policy", type=_policy_file, required=True, help=POLICY_HELP)
    goals = fly.add_mutually_exclusive_group(required=True)
    goals.add_argument(
        "--goal", action="append", help="X,Y[,Z]: north, east, altitude above home [m]"
    )
    goals.add_argument("--mission", type=Path, help="a .plan, QGC WPL 110 or TOML goal file")
    fly.add_argument("--takeoff-alt", type=_number, help="[m] (default: the first goal's)")
    fly.add_argument("--heartbeat-timeout", type=_number, default=30.0, help="[s]")
    fly.add_argument(
        "--max-unknown-fov", type=_number, default=MAX_UNKNOWN_FOV,
        help="largest share (0-1) of the policy's field of view allowed without obstacle "
        f"information: more refuses or stops the flight (default {MAX_UNKNOWN_FOV:g})",
    )  # fmt: skip
    fly.set_defaults(handler=_fly)

    demo = commands.add_parser(
        "demo", help="SITL + offboard controller + bundled policy: three goals over MAVLink"
    )
    demo.add_argument("--vehicle", choices=VEHICLES, default=VehicleKind.COPTER.value)
    demo.add_argument("--out", type=Path, default=Path("navstack-demo"), help="output folder")
    demo.add_argument("--speedup", type=_number, help="sim seconds per wall second (default 10)")
    demo.add_argument("--force", action="store_true", help=FORCE_HELP)
    demo.set_defaults(handler=_demo)

    mission_test = commands.add_parser(
        "mission-test", help="run SITL test missions (scenario files) and judge them"
    )
    mission_test.add_argument(
        "scenarios", nargs="*", type=Path, help="scenario files (default: the bundled ones)"
    )
    mission_test.add_argument("--out", type=Path, default=Path("navstack-mission-test"))
    mission_test.add_argument("--force", action="store_true", help=FORCE_HELP)
    mission_test.set_defaults(handler=_mission_test)

    train = commands.add_parser("train", help="train a TD3 agent with η-delayed updates")
    train.add_argument("--robot", choices=tuple(TASKS), required=True)
    train.add_argument(
        "--eta", type=_integer, required=True, help="policy delay η (paper: 2, 4, 8)"
    )
    train.add_argument("--seed", type=_integer, default=0)
    budget = train.add_mutually_exclusive_group()
    paper_budgets = " / ".join(str(n) for n in PAPER_EPISODES.values())
    budget.add_argument(
        "--episodes",
        type=_integer,
        help=f"training episodes (default: the paper's {paper_budgets})",
    )
    budget.add_argument("--steps", type=_integer, help="environment steps (ends the episode)")
    train.add_argument("--world", help="training world (default: the task's)")
    train.add_argument("--fidelity", choices=FIDELITIES, default="fast")
    train.add_argument(
        "--protocol", choices=PROTOCOLS, default="navstack",
        help="the task as navstack reads the paper, or as the authors' code ran it "
        "(docs/protocols.md)",
    )  # fmt: skip
    train.add_argument("--preset", help="TD3 preset (default: the robot's under the protocol)")
    train.add_argument("--checkpoint-every", type=_integer, default=25, help="episodes")
    train.add_argument("--threads", type=_integer, help="torch threads (default: torch's)")
    train.add_argument(
        "--hidden-matmul", choices=HIDDEN_MATMULS, default="float32",
        help=HIDDEN_MATMUL_HELP,
    )  # fmt: skip
    train.add_argument(
        "--envs", type=_integer, default=1,
        help="fast envs stepped together per run (default 1, the paper's protocol)",
    )  # fmt: skip
    where = train.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, help="new run directory")
    where.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR")
    train.set_defaults(handler=_train)

    evaluate = commands.add_parser("eval", help="evaluate a policy on fixed seeded episodes")
    evaluate.add_argument("--policy", type=_policy_file, required=True, help=POLICY_HELP)
    evaluate.add_argument("--world", help="world (default: the task's training world)")
    evaluate.add_argument("--episodes", type=_integer, default=100)
    evaluate.add_argument(
        "--fidelity", choices=EVAL_FIDELITIES, default="fast",
        help="sitl: the offboard controller against navstack sitl over MAVLink",
    )  # fmt: skip
    evaluate.add_argument("--speedup", type=_number, default=10.0, help="SITL speed-up")
    evaluate.add_argument(
        "--obstacle-layout", choices=OBSTACLE_LAYOUTS, default="task",
        help="how the SITL reports obstacles (sitl fidelity; see navstack sitl)",
    )  # fmt: skip
    evaluate.add_argument(
        "--protocol", choices=PROTOCOLS,
        help="refuse a policy trained for another protocol (default: the policy's own)",
    )  # fmt: skip
    evaluate.add_argument(
        "--procedure", choices=PROCEDURES, default="deterministic",
        help="deterministic: the policy alone on --episodes; authors: the authors' test, 120 "
        "episodes with their exploration noise on, the last 99 counted (fast or full)",
    )  # fmt: skip
    evaluate.add_argument("--seed", type=_integer, default=0, help="seed of the episode list")
    evaluate.add_argument("--out", type=Path, help="write JSON, markdown and pictures here")
    evaluate.add_argument("--force", action="store_true", help=FORCE_HELP)
    evaluate.set_defaults(handler=_eval)

    reproduce = commands.add_parser(
        "reproduce", help="re-run the paper's study: train and evaluate every (robot, η, seed)"
    )
    study = StudyConfig()  # the library's defaults are the command's
    reproduce.add_argument(
        "--robots", type=_robots, default=study.robots,
        help=f"comma-separated (default {','.join(study.robots)})",
    )  # fmt: skip
    reproduce.add_argument(
        "--etas", type=_etas, default=study.etas,
        help=f"comma-separated policy delays η (default {','.join(map(str, study.etas))})",
    )  # fmt: skip
    reproduce.add_argument(
        "--seeds", type=_positive, default=study.seeds,
        help=f"training seeds 0..K-1 per (robot, η) (default {study.seeds})",
    )  # fmt: skip
    paper_episodes = "/".join(str(n) for n in BUDGET_EPISODES["paper"].values())
    reproduce.add_argument(
        "--budget", choices=BUDGETS, default=study.budget,
        help=f"paper: {paper_episodes} episodes; quick: 1/10; tiny: a smoke test",
    )  # fmt: skip
    reproduce.add_argument(
        "--fidelity", choices=FIDELITIES, default=study.fidelity,
        help="training and evaluation fidelity",
    )  # fmt: skip
    reproduce.add_argument(
        "--backend", choices=BACKENDS, default="local",
        help="local: a process pool; ray: Ray tasks",
    )  # fmt: skip
    reproduce.add_argument(
        "--address",
        help="Ray cluster to join ('auto': the running one); default: a local Ray instance",
    )
    reproduce.add_argument(
        "--worlds", choices=WORLDS_MODES, default=study.worlds,
        help="paper: the known/unknown worlds; procedural: seeded arenas and held-out ones",
    )  # fmt: skip
    reproduce.add_argument(
        "--jobs", type=_positive, help="runs at once (default: one per core / Ray's CPUs)"
    )
    reproduce.add_argument(
        "--hidden-matmul", choices=HIDDEN_MATMULS, default=study.hidden_matmul,
        help=HIDDEN_MATMUL_HELP,
    )  # fmt: skip
    reproduce.add_argument(
        "--preset", help="TD3 preset of every run (policy/presets.py; default: each robot's)"
    )
    reproduce.add_argument(
        "--protocol", choices=PROTOCOLS, default=study.protocol,
        help=f"the tasks as navstack reads the paper, or as the authors' code ran them "
        f"(default {study.protocol}: the tables stand beside the paper's; docs/protocols.md)",
    )  # fmt: skip
    reproduce.add_argument("--no-progress", action="store_true", help="no progress bar")
    reproduce.add_argument(
        "--out", type=Path, required=True, help="study directory (re-run to resume it)"
    )
    reproduce.add_argument(
        "--results", type=Path,
        help="keep each finished run's small results here (episodes, evaluations; no "
        "weights) and resume from the runs found here (a directory to commit)",
    )  # fmt: skip
    reproduce.add_argument(
        "--force", action="store_true",
        help="replace another study (other settings) in --out: its files are removed first",
    )  # fmt: skip
    reproduce.set_defaults(handler=_reproduce)

    export = commands.add_parser(
        "export", help="export a policy's actor as ONNX (navstack fly runs it with onnxruntime)"
    )
    export.add_argument("--policy", type=_policy_file, required=True, help=POLICY_HELP)
    export.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    export.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    export.set_defaults(handler=_export)

    simcheck = commands.add_parser(
        "simcheck", help="a short open-loop copter flight and rover drive in the simulator"
    )
    simcheck.add_argument("--seed", type=_integer, default=0)
    simcheck.set_defaults(handler=_simcheck)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` (``None``: this process's arguments); its exit status."""
    honour_parent_request()
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(arguments)
    # What training and the study record, shell-quoted so that it runs again as it stands.
    args.command_line = shlex.join(["navstack", *arguments])
    handler: Handler = args.handler
    command = args.command if args.command != "worlds" else f"worlds {args.worlds_command}"
    try:
        return handler(args)
    except KeyboardInterrupt:
        print(f"navstack {command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (checks.OptionError, WorldError, ParamError, FileExistsError) as exc:
        return _refuse(command, exc)
