"""Every command-line error: one line, exit status 2, naming the option and what it
accepts, never a traceback, and nothing run. One table per command over its options'
bad values (negative, zero, NaN, text, out-of-range ports, missing, unreadable and
wrong-kind paths).

Each case is ``(options, option, accepted)``: ``option`` and ``accepted`` must both be in
the one line. Paths in the options are relative to a work directory of the test's
(:func:`workdir`), which holds the files the cases point at.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mission.bundled import bundled_policy
from navstack.cli import main

Case = tuple[list[str], str, str]


def _never(*args: object, **kwargs: object) -> object:
    raise AssertionError("the command ran")


@pytest.fixture()
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A work directory with the files the cases point at."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-dir").mkdir()
    (tmp_path / "text.txt").write_text("not what the option wants\n")
    (tmp_path / "short.key").write_bytes(b"12345")
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "nan.json").write_text('{"COM_OF_LOSS_T": NaN}')
    (tmp_path / "broken.json").write_text('{"COM_OF_LOSS_T": ')
    (tmp_path / "huge.json").write_text('{"COM_OF_LOSS_T": 1e9}')
    (tmp_path / "world.toml").write_text('name = "w"\nrobot = "boat"\n')
    run = tmp_path / "a-run"
    run.mkdir()
    (run / "settings.json").write_text("{}")
    (tmp_path / "no-run").mkdir()
    for name in ("eval.json", "trajectories.png"):  # an earlier evaluation's
        (tmp_path / "a-dir" / name).write_text("")
    (tmp_path / "a-dir" / "demo.tlog").write_text("")  # an earlier demo's
    (tmp_path / "old.onnx").write_text("")
    study = tmp_path / "a-study"
    study.mkdir()
    (study / "study-config.json").write_text(json.dumps({"budget": "quick"}))
    (tmp_path / "outside.toml").write_text(
        (bundled_scenario_text()).replace("north = 3.0", "north = 30.0", 1)
    )
    yield tmp_path


def bundled_scenario_text() -> str:
    from mission.bundled import bundled_scenarios

    (demo,) = (p for p in bundled_scenarios() if p.stem == "demo-copter")
    return demo.read_text().replace('policy = "aerial"', f'policy = "{bundled_policy("aerial")}"')


def refused(
    command: str, options: list[str], option: str, accepted: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``navstack COMMAND OPTIONS`` refuses on one line naming ``option`` and ``accepted``."""
    argv = [*command.split(), *options]
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own refusals
        code = exit_.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    assert code == 2, (argv, code, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    (line,) = lines
    assert line.startswith(f"navstack {command}: "), line
    assert option in line and accepted in line, line


def never_runs(monkeypatch: pytest.MonkeyPatch, *targets: str) -> None:
    for target in targets:
        module, name = target.rsplit(".", 1)
        monkeypatch.setattr(importlib.import_module(module), name, _never)


# ---------------------------------------------------------------------------- sitl

SITL: list[Case] = [
    (["--instance=-1"], "--instance", "0-254 (system id 1-255)"),
    (["--instance", "255"], "--instance", "0-254"),
    (["--instance", "x"], "--instance", "expected an integer"),
    (["--speedup", "0"], "--speedup", "a positive number"),
    (["--speedup=-1"], "--speedup", "a positive number"),
    (["--speedup", "nan"], "--speedup", "a positive number"),
    (["--speedup", "inf"], "--speedup", "a positive number"),
    (["--speedup", "fast"], "--speedup", "a number or 'max'"),
    (["--seed=-1"], "--seed", "at least 0"),
    (["--seed", "1.5"], "--seed", "expected an integer"),
    (["--start=nan,nan"], "--start", "not a finite position"),
    (["--start=2,2"], "--start", "inside an obstacle of aerial-train"),
    (["--start=2,1.35"], "--start", "copter's body (radius 0.3 m) touches"),
    (["--start=9,0"], "--start", "outside the arena (±5 m)"),
    (["--start=1"], "--start", "N,E (two numbers)"),
    (["--start=a,b"], "--start", "N,E (two numbers)"),
    (["--home", "91,0,0"], "--home latitude", "between -90 and 90"),
    (["--home", "0,181,0"], "--home longitude", "between -180 and 180"),
    (["--home", "0,0,nan"], "--home altitude", "finite"),
    (["--home", "here"], "--home", "LAT,LON,ALT (three numbers)"),
    (["--tcp-port", "0"], "--tcp-port", "a port number (1-65535)"),
    (["--tcp-port", "70000"], "--tcp-port", "a port number (1-65535)"),
    (["--gcs-port=-5"], "--gcs-port", "a port number (1-65535)"),
    (["--offboard-port", "65536"], "--offboard-port", "a port number (1-65535)"),
    (["--offboard-port", "port"], "--offboard-port", "expected an integer"),
    (["--duration=-1"], "--duration", "at least 0"),
    (["--duration", "nan"], "--duration", "at least 0"),
    (["--duration", "long"], "--duration", "expected a number"),
    (["--host", "bogus"], "--host", "an IPv4 address"),
    (["--host", "999.1.1.1"], "--host", "an IPv4 address"),
    (["--signing-key", "missing.key"], "--signing-key", "no such file"),
    (["--signing-key", "a-dir"], "--signing-key", "not a file"),
    (["--signing-key", "short.key"], "--signing-key", "32 raw bytes or 64 hex characters"),
    (["--tlog", "a-dir"], "--tlog", "a directory, not a file"),
    (["--tlog", "nowhere/x.tlog"], "--tlog", "no directory nowhere"),
    (["--params", "a-dir"], "--params", "not a file"),
    (["--params", "broken.json"], "--params", "unreadable parameter file"),
    (["--params", "list.json"], "--params", "a JSON object of names and numbers"),
    (["--params", "nan.json"], "--params", "COM_OF_LOSS_T: expected a finite number"),
    (["--params", "huge.json"], "--params huge.json: COM_OF_LOSS_T", "above its maximum 60"),
    (["--world", "nowhere"], "--world", "no world named 'nowhere'"),
    (["--world", "world.toml"], "--world", "robot: must be one of"),
    (["--world", "terrestrial-train"], "--world", "a world of the terrestrial robot"),
    (["--vehicle", "boat"], "--vehicle", "invalid choice"),
    (["--protocol", "mine"], "--protocol", "invalid choice"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), SITL)
def test_sitl(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    # No stand-in for run_sitl: the vehicle's own checks are in it. Should a case not be
    # refused, it serves for no sim time on ports of its own.
    guard = ["--duration", "0", "--instance", "207"] if "--instance" not in option else []
    params = [] if option == "--params" else ["--params", "params.json"]
    refused("sitl", [*guard, *params, *options], option, accepted, capsys)
    assert not (workdir / "params.json").exists()


# ---------------------------------------------------------------------------- train

TRAIN: list[Case] = [
    (["--eta", "0"], "--eta", "at least 1"),
    (["--eta=-2"], "--eta", "at least 1"),
    (["--eta", "two"], "--eta", "expected an integer"),
    (["--seed=-1"], "--seed", "at least 0"),
    (["--episodes", "0"], "--episodes", "at least 1"),
    (["--episodes", "nan"], "--episodes", "expected an integer"),
    (["--steps", "0"], "--steps", "at least 1"),
    (["--checkpoint-every", "0"], "--checkpoint-every", "at least 1"),
    (["--threads", "0"], "--threads", "at least 1"),
    (["--threads=-1"], "--threads", "at least 1"),
    (["--envs", "0"], "--envs", "at least 1"),
    (["--envs", "2", "--fidelity", "full"], "--envs", "need --fidelity fast"),
    (["--preset", "bogus"], "--preset", "must be one of"),
    (["--world", "nowhere"], "--world", "no world named"),
    (["--world", "aerial-train"], "--world", "a world of the aerial robot"),
    (["--robot", "boat"], "--robot", "invalid choice"),
    (["--fidelity", "gazebo"], "--fidelity", "invalid choice"),
    (["--hidden-matmul", "int4"], "--hidden-matmul", "invalid choice"),
    (["--out", "text.txt"], "text.txt", "a file, not a run directory"),
    (["--out", "a-run"], "a-run", "already holds a run (settings.json)"),
    (["--resume", "missing"], "--resume missing", "no such directory"),
    (["--resume", "text.txt"], "--resume text.txt", "not a directory"),
    (["--resume", "no-run"], "--resume no-run", "no settings.json"),
    (["--resume", "a-run"], "--resume a-run", "no checkpoint.pt"),
    (["--out", "x", "--resume", "y"], "--resume", "not allowed with argument --out"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), TRAIN)
def test_train(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "policy.train.train_group")
    where = [] if {"--out", "--resume"} & set(options) else ["--out", "new-run"]
    robot = [] if "--robot" in options else ["--robot", "terrestrial"]
    eta = [] if "--eta" in options else ["--eta", "2"]
    budget = [] if "--steps" in options else ["--episodes", "1"]
    refused("train", [*robot, *eta, *budget, *where, *options], option, accepted, capsys)
    assert not (workdir / "new-run").exists()


# ---------------------------------------------------------------------------- eval

EVAL: list[Case] = [
    (["--policy", "missing.pt"], "--policy missing.pt", "no such file"),
    (["--policy", "a-dir"], "--policy a-dir", "not a file"),
    (["--policy", "text.txt"], "text.txt", "not a readable policy file"),
    (["--episodes", "0"], "--episodes", "at least 1"),
    (["--episodes=-3"], "--episodes", "at least 1"),
    (["--episodes", "many"], "--episodes", "expected an integer"),
    (["--fidelity", "sitl", "--speedup", "0"], "--speedup", "a positive number"),
    (["--fidelity", "sitl", "--speedup", "nan"], "--speedup", "a positive number"),
    (["--speedup", "fast"], "--speedup", "expected a number"),
    (["--seed=-1"], "--seed", "at least 0"),
    (["--world", "nowhere"], "--world", "no world named"),
    (["--world", "aerial-train"], "--world", "a world of the aerial robot"),
    (["--out", "text.txt"], "--out text.txt", "a file, not a directory"),
    (["--out", "a-dir"], "--out a-dir", "holds an earlier run's files (eval.json"),
    (["--procedure", "authors", "--fidelity", "sitl"], "--procedure authors", "fast or full"),
    (["--protocol", "authors"], "protocol", "not 'authors'"),
    (["--fidelity", "gazebo"], "--fidelity", "invalid choice"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), EVAL)
def test_eval(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "policy.evaluate.evaluate_policy", "policy.evaluate.authors_test",
               "mission.sitl_eval.evaluate_in_sitl")  # fmt: skip
    policy = [] if "--policy" in options else ["--policy", "terrestrial"]
    refused("eval", [*policy, *options], option, accepted, capsys)


# ---------------------------------------------------------------------------- fly

FLY: list[Case] = [
    (["--connect", "bogus:xyz"], "--connect", "udpin / udpout / udp / udpbcast / tcp / tcpin"),
    (["--connect", "udpin:127.0.0.1:0"], "--connect", "(port 1-65535)"),
    (["--connect", "udpin:127.0.0.1:70000"], "--connect", "(port 1-65535)"),
    (["--connect", "tcp:localhost"], "--connect", "HOST:PORT"),
    (["--connect", "/dev/null,fast"], "--connect", "(DEVICE or DEVICE,BAUD)"),
    (["--connect", "/no/such/tty,57600"], "--connect", "(DEVICE or DEVICE,BAUD)"),
    (["--policy", "missing.pt"], "--policy missing.pt", "no such file"),
    (["--policy", "a-dir"], "--policy a-dir", "not a file"),
    (["--goal", "1,x"], "--goal", "expected numbers X,Y[,Z]"),
    (["--goal", "1,2,3,4"], "--goal", "expected X,Y or X,Y,Z"),
    (["--goal", "nan,0,1"], "--goal", "expected X,Y or X,Y,Z"),
    (["--goal", "1,2,1", "--takeoff-alt", "0"], "--takeoff-alt", "a positive number"),
    (["--goal", "1,2,1", "--takeoff-alt=-1"], "--takeoff-alt", "a positive number"),
    (["--goal", "1,2,1", "--takeoff-alt", "nan"], "--takeoff-alt", "a positive number"),
    (["--goal", "1,2,1", "--heartbeat-timeout", "0"], "--heartbeat-timeout", "a positive"),
    (["--goal", "1,2,1", "--heartbeat-timeout", "soon"], "--heartbeat-timeout", "a number"),
    (["--mission", "missing.plan"], "--mission missing.plan", "no such file"),
    (["--mission", "a-dir"], "--mission a-dir", "not a file"),
    (["--goal", "1,2,1", "--mission", "m.plan"], "--mission", "not allowed with argument"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), FLY)
def test_fly(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "mission.offboard.run_fly")
    policy = [] if "--policy" in options else ["--policy", "aerial"]
    goal = [] if {"--goal", "--mission"} & set(options) else ["--goal", "1,2,1"]
    refused("fly", [*policy, *goal, *options], option, accepted, capsys)


# ---------------------------------------------------------------------------- demo

DEMO: list[Case] = [
    (["--speedup", "0"], "--speedup", "a positive number"),
    (["--speedup=-1"], "--speedup", "a positive number"),
    (["--speedup", "nan"], "--speedup", "a positive number"),
    (["--speedup", "quick"], "--speedup", "expected a number"),
    (["--out", "text.txt"], "--out text.txt", "a file, not a directory"),
    (["--out", "a-dir"], "--out a-dir", "holds an earlier run's files (demo.tlog)"),
    (["--vehicle", "boat"], "--vehicle", "invalid choice"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), DEMO)
def test_demo(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "mission.demo.run_demo")
    refused("demo", options, option, accepted, capsys)


# ---------------------------------------------------------------------------- mission-test

MISSION_TEST: list[Case] = [
    (["missing.toml"], "scenario missing.toml", "no such file"),
    (["a-dir"], "scenario a-dir", "not a file"),
    (["text.txt"], "text.txt", "not valid TOML"),
    (["outside.toml"], "goal[0]", "outside the arena"),
    (["--out", "text.txt"], "--out text.txt", "a file, not a directory"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), MISSION_TEST)
def test_mission_test(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "mission.scenarios.run_scenario")
    refused("mission-test", options, option, accepted, capsys)


def test_mission_test_refuses_an_earlier_runs_directory(
    workdir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    never_runs(monkeypatch, "mission.scenarios.run_scenario")
    (workdir / "navstack-mission-test" / "demo-rover").mkdir(parents=True)
    (workdir / "navstack-mission-test" / "demo-rover" / "sitl-3.log").write_text("")
    refused("mission-test", [], "--out navstack-mission-test/demo-rover", "sitl-3.log", capsys)


# ---------------------------------------------------------------------------- reproduce

REPRODUCE: list[Case] = [
    (["--seeds", "0"], "--seeds", "at least 1"),
    (["--seeds", "three"], "--seeds", "expected an integer"),
    (["--etas", "0,2"], "--etas", "at least 1"),
    (["--etas", "two"], "--etas", "expected integers"),
    (["--robots", "boat"], "--robots", "robots are aerial,terrestrial"),
    (["--jobs", "0"], "--jobs", "at least 1"),
    (["--jobs=-1"], "--jobs", "at least 1"),
    (["--budget", "huge"], "--budget", "invalid choice"),
    (["--address", "auto"], "--address", "needs --backend ray"),
    (["--preset", "bogus"], "--preset", "must be one of"),
    (["--out", "text.txt"], "--out text.txt", "a file, not a directory"),
    (["--out", "a-study"], "--out a-study", "holds a study with"),
    (["--results", "text.txt"], "--results text.txt", "a file, not a directory"),
    (["--results", "a-study"], "--results a-study", "holds a study with"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), REPRODUCE)
def test_reproduce(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "policy.study.run_study")
    out = [] if "--out" in options else ["--out", "study"]
    refused("reproduce", ["--budget", "tiny", *out, *options], option, accepted, capsys)
    assert not (workdir / "study").exists()


# ---------------------------------------------------------------------------- export

EXPORT: list[Case] = [
    (["--policy", "missing.pt", "--out", "a.onnx"], "--policy missing.pt", "no such file"),
    (["--policy", "text.txt", "--out", "a.onnx"], "text.txt", "not a readable policy file"),
    (["--policy", "aerial", "--out", "old.onnx"], "--out old.onnx", "pass --force"),
    (["--policy", "aerial", "--out", "a-dir"], "--out a-dir", "a directory, not a file"),
    (["--policy", "aerial", "--out", "nowhere/a.onnx"], "--out nowhere/a.onnx", "no directory"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), EXPORT)
def test_export(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "policy.onnx_export.export_onnx")
    refused("export", options, option, accepted, capsys)


# ---------------------------------------------------------------------------- worlds, simcheck

WORLDS_SHOW: list[Case] = [
    (["nowhere"], "nowhere", "no world named"),
    (["world.toml"], "world.toml: robot", "must be one of"),
    (["aerial-train", "--pairs=-1"], "--pairs", "at least 0"),
    (["aerial-train", "--pairs", "x"], "--pairs", "expected an integer"),
    (["aerial-train", "--seed=-1"], "--seed", "at least 0"),
    (["aerial-train", "--png", "a-dir"], "--png a-dir", "a directory, not a file"),
    (["aerial-train", "--png", "nowhere/w.png"], "--png nowhere/w.png", "no directory"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), WORLDS_SHOW)
def test_worlds_show(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    refused("worlds show", options, option, accepted, capsys)


SIMCHECK: list[Case] = [
    (["--seed=-1"], "--seed", "at least 0"),
    (["--seed", "x"], "--seed", "expected an integer"),
]


@pytest.mark.parametrize(("options", "option", "accepted"), SIMCHECK)
def test_simcheck(
    workdir: Path, options: list[str], option: str, accepted: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    never_runs(monkeypatch, "sitl.simcheck.run_simcheck")
    refused("simcheck", options, option, accepted, capsys)


# ---------------------------------------------------------------------------- unreadable

UNREADABLE: list[tuple[str, list[str], str]] = [
    ("sitl", ["--duration", "0", "--instance", "207", "--signing-key"], "--signing-key"),
    ("eval", ["--policy"], "--policy"),
    ("fly", ["--goal", "1,2,1", "--policy"], "--policy"),
    ("mission-test", [], "scenario"),
]


@pytest.mark.parametrize(("command", "options", "option"), UNREADABLE)
def test_unreadable_files(
    workdir: Path, command: str, options: list[str], option: str,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    locked = workdir / "locked"
    locked.write_text("")
    locked.chmod(0)
    if os.geteuid() == 0:
        # Root may read a file whatever its mode: the permission check answers as it would
        # for any other user.
        access = os.access

        def user_access(path: Any, mode: int, **kwargs: Any) -> bool:
            if Path(path).resolve() == locked.resolve() and mode & os.R_OK:
                return False
            return access(path, mode, **kwargs)

        monkeypatch.setattr(os, "access", user_access)
    refused(command, [*options, "locked"], f"{option} locked", "not readable", capsys)
