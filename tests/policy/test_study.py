"""`navstack reproduce` (policy.study): the study's outputs, resuming, and the Ray backend."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from navstack.cli import build_parser, main
from policy.study import (
    CONDITIONS,
    CONFIG_NAME,
    DONE_NAME,
    HELD_OUT_SEED_BASE,
    SELECTIONS,
    StudyConfig,
    StudySettings,
    group_runs,
    plan_runs,
    run_group,
    run_study,
    write_outputs,
)
from policy.tasks import Protocol, Robot
from policy.train import train
from tests.processes import alive, children

ROBOTS: tuple[Robot, ...] = ("aerial", "terrestrial")
ETAS = (2, 8)
SEEDS = 2
TINY_ARGS = ["--budget", "tiny", "--protocol", "authors", "--robots", "aerial,terrestrial",
             "--etas", "2,8", "--seeds", str(SEEDS), "--jobs", "2", "--no-progress"]  # fmt: skip


def _parse(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(["reproduce", *argv])


def _command(out: Path) -> str:
    """The command line the tiny study records (its policy files, its report)."""
    return shlex.join(["navstack", "reproduce", *TINY_ARGS, "--out", str(out)])


def _no_nan(text: str) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A whole tiny study, through the command-line entry point and the process pool (the
    command it records is the one ``main`` was given, not this process's arguments)."""
    out = tmp_path_factory.mktemp("study")
    assert main(["reproduce", *TINY_ARGS, "--out", str(out)]) == 0
    return out


def _assert_interval(stats: dict[str, Any]) -> None:
    low, high = stats["ci95"]
    values = stats["values"]
    tol = 1e-9
    assert low - tol <= stats["mean"] <= high + tol
    assert min(values) - tol <= low and high <= max(values) + tol
    assert min(values) - tol <= stats["iqm"] <= max(values) + tol
    assert stats["n"] == len(values) == SEEDS


def test_tiny_study_writes_every_table_and_figure(tiny_study: Path) -> None:
    out = tiny_study
    data = _no_nan((out / "study.json").read_text())
    assert len(data["runs"]) == len(ROBOTS) * len(ETAS) * SEEDS and not data["failed"]
    assert data["paper"]["aerial"]["known"]["2"]["success_rate"] == 0.8298
    for robot in ROBOTS:
        for selection in SELECTIONS:
            for condition in CONDITIONS:
                cells = data["cells"][robot][selection][condition]
                assert sorted(cells, key=int) == [str(e) for e in ETAS]
                for cell in cells.values():
                    for metric in ("success_rate", "reward_mean", "reward_std"):
                        _assert_interval(cell[metric])
                    assert 0 <= cell["success_rate"]["mean"] <= 1
                    pooled = cell["pooled"]
                    assert pooled["episodes"] == SEEDS * data["eval_episodes"]
                    low, high = pooled["wilson95"]
                    assert low <= pooled["success_rate"] <= high
                    assert cell["paper"] is not None
            for gap in data["gaps"][robot][selection].values():
                _assert_interval(gap["success_rate"])
                low, high = gap["pooled_success_rate"]["newcombe95"]
                assert low <= gap["pooled_success_rate"]["gap"] <= high
                assert gap["paper"] is not None

    tables = out / "tables"
    for robot in ROBOTS:
        for selection in SELECTIONS:
            for condition in CONDITIONS:
                with (tables / f"{robot}-{condition}-{selection}.csv").open() as f:
                    rows = list(csv.DictReader(f))
                assert [int(r["eta"]) for r in rows] == list(ETAS)
                assert ("time_mean_s_mean" in rows[0]) == (robot == "aerial")  # as the paper
                for row in rows:
                    numbers = {k: float(v) for k, v in row.items()}  # every cell parses
                    assert all(math.isfinite(v) for v in numbers.values())
                    for metric in ("success_rate", "reward_mean"):
                        low, high = numbers[f"{metric}_ci95_low"], numbers[f"{metric}_ci95_high"]
                        assert low - 1e-9 <= numbers[f"{metric}_mean"] <= high + 1e-9
            with (tables / f"{robot}-gap-{selection}.csv").open() as f:
                assert len(list(csv.DictReader(f))) == len(ETAS)

    figures = out / "figures"
    expected = [f"training-{robot}.png" for robot in ROBOTS] + [
        f"trajectories-{robot}-eta{eta}-{condition}.png"
        for robot in ROBOTS
        for eta in ETAS
        for condition in CONDITIONS
    ]
    for name in expected:
        assert (figures / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name

    report = (out / "report.md").read_text()
    for title in ("Aerial", "Terrestrial"):
        for condition in CONDITIONS:
            assert (
                f"{title} mobile robot metrics for different update delays (η) in {condition}"
                in report
            )
        assert f"{title}: generalisation gap" in report
    for name in expected:
        assert f"(figures/{name})" in report
    assert f"Command: `{_command(out)}`" in report
    # The authors' protocol: their test procedure beside ours, their own counts, the training
    # success by episode range, and whether unknown success rises with η.
    assert "protocol `authors`" in report
    assert "Terrestrial: the authors' test procedure" in report
    assert "93/99" in report and "84/99" in report
    assert "Terrestrial: training episodes that reached the goal" in report
    assert "Jonckheere–Terpstra" in report
    for eta in ETAS:
        cell = data["authors_test"]["terrestrial"]["unknown"][str(eta)]
        assert cell["episodes"] == [4] * SEEDS  # the tiny budget keeps 4
        assert cell["authors"]["episodes"] == 99
    assert "aerial" not in data["authors_test"]
    ordering = data["ordering"]["terrestrial"]["best"]
    assert ordering["etas"] == list(ETAS) and 0 < ordering["test"]["p_value"] <= 1

    run = out / "runs" / "terrestrial-eta8-seed1"
    with (run / "episodes.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 3
    settings = json.loads((run / "settings.json").read_text())
    assert settings["settings"]["protocol"] == "authors"
    assert settings["td3"]["hidden_sizes"] == [32, 32]  # the tiny budget's
    assert settings["td3"]["actor_output_range"] == 4.0  # the authors' preset's
    for condition in CONDITIONS:
        assert (run / "eval" / f"authors-{condition}" / "eval.json").exists()
    for selection in SELECTIONS:
        for condition in CONDITIONS:
            report_json = _no_nan(
                (run / "eval" / f"{selection}-{condition}" / "eval.json").read_text()
            )
            assert report_json["episodes"] == data["eval_episodes"]
            assert (
                report_json["training"]["command"]
                == f"{_command(out)} [run terrestrial-eta8-seed1]"
            )


def test_a_second_invocation_skips_finished_runs(tiny_study: Path) -> None:
    out = tiny_study
    markers = sorted((out / "runs").glob(f"*/{DONE_NAME}"))
    assert len(markers) == len(ROBOTS) * len(ETAS) * SEEDS
    before = {p: p.stat().st_mtime_ns for p in markers}
    config = StudyConfig(robots=ROBOTS, etas=ETAS, seeds=SEEDS, budget="tiny")
    result = run_study(StudySettings(config, out, jobs=2, progress=False))
    assert result.ran == [] and not result.failed
    assert len(result.skipped) == len(markers)
    assert {p: p.stat().st_mtime_ns for p in markers} == before
    assert result.wall_s < 30  # no training, no evaluation: only the tables and figures
    # Another budget or matmul precision in the same directory is refused, not mixed in.
    assert main(["reproduce", "--budget", "quick", "--out", str(out)]) == 2
    assert main(["reproduce", *TINY_ARGS, "--hidden-matmul", "bfloat16", "--out", str(out)]) == 2
    assert main(["reproduce", *TINY_ARGS, "--preset", "sb3", "--out", str(out)]) == 2
    # A study directory from before the precision and preset options is an fp32 one with
    # each robot's own preset.
    saved = json.loads((out / CONFIG_NAME).read_text())
    (out / CONFIG_NAME).write_text(
        json.dumps({k: v for k, v in saved.items() if k not in ("hidden_matmul", "preset")})
    )
    assert run_study(StudySettings(config, out, jobs=2, progress=False)).ran == []


def test_groups_keep_every_worker_busy(tmp_path: Path) -> None:
    specs = plan_runs(StudyConfig(seeds=1, budget="paper"), tmp_path)
    keys = [[spec.key for spec in group] for group in group_runs(specs, 2)]
    # The terrestrial group (3 × 5000 × 250 env steps at most) is over half the work of
    # the aerial one (3 × 500 × 500) and its own: its runs go on their own, longest first.
    assert keys == [
        ["terrestrial-eta2-seed0"],
        ["terrestrial-eta4-seed0"],
        ["terrestrial-eta8-seed0"],
        ["aerial-eta2-seed0", "aerial-eta4-seed0", "aerial-eta8-seed0"],
    ]
    one_worker = [[spec.key for spec in group] for group in group_runs(specs, 1)]
    assert [len(group) for group in one_worker] == [3, 3]
    assert sorted(key for group in one_worker for key in group) == sorted(s.key for s in specs)
    eight = group_runs(plan_runs(StudyConfig(seeds=3, budget="paper"), tmp_path), 8)
    assert len(eight) >= 8 and all(len({s.settings.robot for s in g}) == 1 for g in eight)


def test_the_matmul_precision_reaches_every_run(tmp_path: Path) -> None:
    config = StudyConfig(robots=ROBOTS, etas=ETAS, seeds=1, hidden_matmul="bfloat16")
    specs = plan_runs(config, tmp_path)
    assert {spec.settings.td3_config().hidden_matmul for spec in specs} == {"bfloat16"}
    fp32 = plan_runs(dataclasses.replace(config, hidden_matmul="float32"), tmp_path)
    assert {spec.settings.td3_config().hidden_matmul for spec in fp32} == {"float32"}
    assert all("hidden_matmul" not in spec.settings.overrides for spec in fp32)


def test_a_named_preset_reaches_every_run_and_the_default_is_each_robots(
    tmp_path: Path,
) -> None:
    config = StudyConfig(robots=ROBOTS, etas=ETAS, seeds=1, preset="aerial-fujimoto")
    named = {spec.settings.td3_config().hidden_sizes for spec in plan_runs(config, tmp_path)}
    assert named == {(256, 256)}
    cases: tuple[tuple[Protocol, dict[str, tuple[int, ...]]], ...] = (
        ("navstack", {"aerial": (512, 512), "terrestrial": (400, 300)}),
        ("authors", {"aerial": (512, 512), "terrestrial": (150, 256)}),
    )
    for protocol, expected in cases:
        default = plan_runs(dataclasses.replace(config, preset=None, protocol=protocol), tmp_path)
        sizes = {s.settings.robot: s.settings.td3_config().hidden_sizes for s in default}
        assert sizes == expected
        presets = {s.settings.robot: s.settings.preset_name for s in default}
        assert presets == (
            {"aerial": "aerial", "terrestrial": "terrestrial"}
            if protocol == "navstack"
            else {"aerial": "authors-aerial", "terrestrial": "authors-terrestrial"}
        )
    with pytest.raises(ValueError, match="preset"):
        StudyConfig(preset="submarine")


def test_interrupted_runs_resume_or_restart(tmp_path: Path) -> None:
    config = StudyConfig(robots=("terrestrial",), etas=ETAS, seeds=1, budget="tiny")
    interrupted, broken = plan_runs(config, tmp_path)
    # Stopped after one episode (tiny checkpoints every episode): resumed from there.
    settings = interrupted.settings
    assert settings.episodes == 3 and settings.checkpoint_every == 1
    short = dataclasses.replace(settings, episodes=1)
    train(short, Path(interrupted.run_dir), progress=False)
    summary = run_group([interrupted])[0]
    assert summary["resumed"] and summary["train"]["episodes"] == 3
    with (Path(interrupted.run_dir) / "episodes.csv").open() as f:
        assert [int(r["episode"]) for r in csv.DictReader(f)] == [1, 2, 3]
    # Stopped before its first checkpoint: started again.
    Path(broken.run_dir).mkdir(parents=True)
    (Path(broken.run_dir) / "episodes.csv").write_text("half a row")
    summary = run_group([broken])[0]
    assert not summary["resumed"] and summary["train"]["episodes"] == 3
    assert run_group([broken])[0] == summary  # finished: returned as it is


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_killing_the_study_ends_its_workers(tmp_path: Path) -> None:
    """SIGKILL of the study process (no clean-up runs) still ends the training workers."""
    out = tmp_path / "study"
    argv = ["--budget", "quick", "--robots", "terrestrial", "--etas", "2", "--seeds", "1",
            "--jobs", "1", "--no-progress", "--out", str(out)]  # fmt: skip
    study = subprocess.Popen([sys.executable, "-m", "navstack", "reproduce", *argv])
    try:
        deadline = time.monotonic() + 120
        while not (out / "runs" / "terrestrial-eta2-seed0" / "episodes.csv").exists():
            assert study.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        workers = children(study.pid)
        assert workers
        study.kill()
        study.wait(10)
        deadline = time.monotonic() + 15
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [w for w in workers if alive(w)]
    finally:
        if study.poll() is None:
            study.kill()


def test_procedural_worlds_train_on_one_arena_and_test_on_held_out_ones(tmp_path: Path) -> None:
    config = StudyConfig(
        robots=("terrestrial",), etas=(2,), seeds=1, budget="tiny", worlds="procedural"
    )
    (spec,) = plan_runs(config, tmp_path)
    assert spec.settings.world == str(tmp_path.resolve() / "worlds/procedural-terrestrial-0.toml")
    assert [w.world for w in spec.known] == [spec.settings.world]
    held_out = [Path(w.world).stem for w in spec.unknown]
    assert held_out == [f"procedural-terrestrial-{HELD_OUT_SEED_BASE + i}" for i in range(4)]
    assert sum(w.episodes for w in spec.unknown) == config.eval_episodes()
    summary = run_group([spec])[0]
    unknown = summary["evals"]["best/unknown"]
    assert unknown["episodes"] == config.eval_episodes() and "held-out" in unknown["world"]
    for stem in held_out:
        assert (Path(spec.run_dir) / "eval" / "best-unknown" / stem / "eval.json").exists()
    report = write_outputs(config, tmp_path, [summary])
    assert "held-out procedural worlds" in report.read_text()
    assert (tmp_path / "figures" / "trajectories-terrestrial-eta2-unknown.png").exists()


def test_bad_options(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        _parse(["--etas", "0,2", "--out", "x"])
    with pytest.raises(SystemExit):
        _parse(["--robots", "boat", "--out", "x"])
    assert _parse(["--etas", "16,1,2,4,8", "--out", "x"]).etas == (1, 2, 4, 8, 16)
    # Refused while the settings are built, before the study directory exists.
    out = tmp_path / "x"
    assert main(["reproduce", "--address", "auto", "--out", str(out)]) == 2
    assert main(["reproduce", "--preset", "submarine", "--out", str(out)]) == 2
    assert not out.exists()
    with pytest.raises(ValueError, match="jobs"):
        StudySettings(StudyConfig(), out, jobs=0)
    with pytest.raises(ValueError, match="backend"):
        StudySettings(StudyConfig(), out, backend="slurm")  # type: ignore[arg-type]


@pytest.mark.slow
def test_ray_backend_runs_a_sweep_on_a_local_head(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """run_study starts a local Ray head on 127.0.0.1 (2 CPUs, no dashboard, no usage
    reports, workers not niced), runs one task per run through it, and shuts it down.

    ray is imported here first, before run_study sets the variable that keeps it on
    loopback, as by a caller that imported it itself: the head must still be on
    127.0.0.1."""
    # What run_study sets (restored after the test): no usage reports, workers not niced,
    # loopback only.
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch.setenv("RAY_worker_niceness", "0")
    monkeypatch.delenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", raising=False)
    ray = pytest.importorskip("ray")
    from ray._private import ray_constants

    monkeypatch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", True)  # as read without it
    assert not ray.is_initialized()
    shutdown = ray.shutdown
    addresses: list[str] = []

    def recording_shutdown() -> None:
        addresses.extend(node["NodeManagerAddress"] for node in ray.nodes())
        shutdown()

    monkeypatch.setattr(ray, "shutdown", recording_shutdown)
    config = StudyConfig(robots=("terrestrial",), etas=ETAS, seeds=1, budget="tiny")
    result = run_study(StudySettings(config, tmp_path, backend="ray", jobs=2, progress=False))
    assert not ray.is_initialized()
    assert addresses == ["127.0.0.1"]  # one node, on loopback
    assert not result.failed and sorted(result.ran) == [
        "terrestrial-eta2-seed0",
        "terrestrial-eta8-seed0",
    ]
    data = _no_nan((tmp_path / "study.json").read_text())
    assert len(data["runs"]) == 2


def _free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@pytest.mark.slow
def test_ray_backend_joins_a_running_head_on_loopback(tmp_path: Path) -> None:
    """`navstack reproduce --address 127.0.0.1:PORT` joins a head started with `ray
    start`, as a user would start one (Ray would otherwise rewrite the address to the
    host's routable one, where a loopback head is not, and wait for it forever)."""
    pytest.importorskip("ray")
    ray_cli = str(Path(sys.executable).parent / "ray")
    quiet = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_worker_niceness": "0"}
    driver_env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")} | quiet
    head_env = driver_env | {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # its sockets on loopback
    # `ray start --head` refuses to start without a token; the driver reads the same file.
    subprocess.run([ray_cli, "get-auth-token", "--generate"], check=True, capture_output=True)
    port = _free_tcp_port()
    head = [
        ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
        "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
    ]  # fmt: skip
    subprocess.run(head, check=True, capture_output=True, env=head_env, timeout=120)
    try:
        study = [
            sys.executable, "-m", "navstack", "reproduce", "--robots", "terrestrial",
            "--etas", "2", "--seeds", "1", "--budget", "tiny", "--backend", "ray",
            "--address", f"127.0.0.1:{port}", "--no-progress", "--out", str(tmp_path),
        ]  # fmt: skip
        done = subprocess.run(study, capture_output=True, text=True, env=driver_env, timeout=180)
        output = done.stdout + done.stderr
        assert done.returncode == 0, output
        assert f"Connecting to existing Ray cluster at address: 127.0.0.1:{port}" in output
        assert "1 run trained and evaluated, 0 already finished, 0 failed" in output
        assert len(_no_nan((tmp_path / "study.json").read_text())["runs"]) == 1
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=60)


def test_results_keep_finished_runs_and_a_fresh_directory_resumes_from_them(
    tmp_path: Path,
) -> None:
    """A study on a machine that has only the kept results of a finished one skips every run
    and writes the same tables."""
    results = tmp_path / "results"
    argv = ["reproduce", *TINY_ARGS, "--robots", "terrestrial", "--etas", "2", "--seeds", "1"]
    first = tmp_path / "first"
    assert main([*argv, "--out", str(first), "--results", str(results)]) == 0
    kept = results / "runs" / "terrestrial-eta2-seed0"
    assert (kept / "study-run.json").exists() and (kept / "episodes.csv").exists()
    assert not list(kept.rglob("*.pt")) and not list(kept.rglob("*.npz"))  # no weights
    kept_text = "".join(f.read_text() for f in kept.rglob("*") if f.is_file())
    assert str(tmp_path) not in kept_text and "<study>" in kept_text  # no machine paths
    fresh = tmp_path / "fresh"
    assert main([*argv, "--out", str(fresh), "--results", str(results)]) == 0
    assert not (fresh / "runs" / "terrestrial-eta2-seed0" / "checkpoint.pt").exists()
    for name in ("terrestrial-known-best.csv", "terrestrial-unknown-best.csv"):
        assert (fresh / "tables" / name).read_text() == (first / "tables" / name).read_text()
    other = tmp_path / "other"
    assert (
        main([*argv, "--protocol", "navstack", "--out", str(other), "--results", str(results)]) == 2
    )


def test_results_keep_runs_that_finished_before_they_were_asked_for(tmp_path: Path) -> None:
    """A run that finished in the study directory but never reached the results (a study
    stopped between a run's end and its keeping, or one started without ``--results``) is
    kept when the study runs again with them."""
    argv = ["reproduce", *TINY_ARGS, "--robots", "terrestrial", "--etas", "2", "--seeds", "1",
            "--out", str(tmp_path / "study")]  # fmt: skip
    assert main(argv) == 0
    results = tmp_path / "results"
    assert main([*argv, "--results", str(results)]) == 0
    kept = results / "runs" / "terrestrial-eta2-seed0"
    assert (kept / "study-run.json").exists() and (kept / "episodes.csv").exists()
