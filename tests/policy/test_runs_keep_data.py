"""Runs never lose data: ``--resume`` refuses what it cannot resume and changes nothing,
Ctrl-C leaves a directory that resumes exactly, and the output commands refuse an earlier
run's files unless told to overwrite them."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from navstack.cli import main
from policy.policy_file import load_policy

REPO = Path(__file__).resolve().parents[2]
TRAIN = ["train", "--robot", "terrestrial", "--eta", "2", "--seed", "5", "--threads", "1",
         "--preset", "authors-terrestrial", "--protocol", "navstack"]  # fmt: skip
"""A run that learns from its 64th transition on: a few seconds for a few episodes."""


def tree(directory: Path) -> dict[str, str]:
    """Every file and directory under ``directory`` with its contents' SHA-256."""
    return {
        str(p.relative_to(directory)): "dir"
        if p.is_dir()
        else hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
    }


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def one_line(err: str, start: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(start) and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished two-episode run."""
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main([*TRAIN, "--episodes", "2", "--checkpoint-every", "1", "--out", str(out)]) == 0
    return out


def resume_refused(
    out: Path, capsys: pytest.CaptureFixture[str], *options: str, eta: str = "2"
) -> str:
    argv = [*TRAIN, "--episodes", "3", "--checkpoint-every", "1", *options, "--resume", str(out)]
    argv[argv.index("--eta") + 1] = eta
    capsys.readouterr()
    assert main(argv) == 2
    return one_line(capsys.readouterr().err, "navstack train: ")


def test_resume_refuses_other_settings_and_changes_nothing(
    run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = tree(run)
    assert "other settings than the run's: ['eta']" in resume_refused(run, capsys, eta="4")
    assert tree(run) == before


def test_resume_refuses_a_truncated_checkpoint_and_changes_nothing(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damaged = tmp_path / "run"
    damaged.mkdir()
    for path in run.iterdir():
        if path.is_file():
            (damaged / path.name).write_bytes(path.read_bytes())
    checkpoint = damaged / "checkpoint.pt"
    checkpoint.write_bytes(checkpoint.read_bytes()[: checkpoint.stat().st_size // 2])
    before = tree(damaged)
    line = resume_refused(damaged, capsys)
    assert "checkpoint.pt: damaged or not a checkpoint of this run" in line
    assert tree(damaged) == before


def test_resume_refuses_a_directory_without_a_checkpoint_and_changes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """What a run stopped before its first checkpoint left, in navstack before runs wrote
    one when they start: it used to start again, a second header in episodes.csv."""
    old = tmp_path / "old"
    old.mkdir()
    (old / "settings.json").write_text(json.dumps({"settings": {}}))
    (old / "episodes.csv").write_text("episode,reward\n1,-10\n")
    before = tree(old)
    assert "no checkpoint.pt, so no run to resume there" in resume_refused(old, capsys)
    assert tree(old) == before
    (old / "checkpoint.pt").write_bytes(b"")
    (old / "settings.json").write_text("{not json")
    before = tree(old)
    assert "settings.json: not a run's settings" in resume_refused(old, capsys)
    assert tree(old) == before


def test_resume_refuses_a_missing_directory_and_creates_none(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert "no such directory" in resume_refused(tmp_path / "nowhere", capsys)
    assert not (tmp_path / "nowhere").exists()


# ---------------------------------------------------------------------------- Ctrl-C


def interrupt_after(out: Path, episodes: int, extra: list[str]) -> tuple[int, str]:
    """Start ``navstack train`` into ``out``, SIGINT it once ``episodes`` rows are in its
    CSV; its exit status and stderr."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    argv = [sys.executable, "-m", "navstack", *TRAIN, *extra, "--out", str(out)]
    # SIGINT at its default in the child, as a terminal's Ctrl-C finds it, however the suite
    # was started: a shell's background job inherits SIGINT ignored, and navstack train
    # leaves an ignored SIGINT ignored.
    process = subprocess.Popen(
        argv,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    csv_path = out / "episodes.csv"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > episodes:
            process.send_signal(signal.SIGINT)
            break
        time.sleep(0.02)
    _, err = process.communicate(timeout=120)
    return process.returncode, err


@pytest.mark.slow
def test_ctrl_c_leaves_a_directory_that_resumes_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Stopped before its first periodic checkpoint (from the one a run starts with) and
    after one, a run resumes to the run never stopped."""
    budget = ["--episodes", "8", "--checkpoint-every", "3"]
    straight = tmp_path / "straight"
    assert main([*TRAIN, *budget, "--out", str(straight)]) == 0
    resumed_from = set()
    for stop_after in (1, 4):
        stopped = tmp_path / f"stopped-after-{stop_after}"
        code, err = interrupt_after(stopped, stop_after, budget)
        assert code == 130, err
        # The progress bar shares stderr: the command's own line is the one of its kind.
        (line,) = [line for line in err.splitlines() if line.startswith("navstack")]
        assert "Traceback" not in err
        match = re.fullmatch(
            rf"navstack train: interrupted; {re.escape(str(stopped))} resumes from its "
            rf"checkpoint at episode (\d+) \(the same options with --resume "
            rf"{re.escape(str(stopped))}\)",
            line,
        )
        assert match, line
        episode = int(match[1])
        saved = torch.load(stopped / "checkpoint.pt", weights_only=False)["run"]["episodes"]
        assert episode == saved and episode % 3 == 0
        assert len(rows(stopped / "episodes.csv")) >= max(stop_after, episode)
        resumed_from.add(episode)
        assert main([*TRAIN, *budget, "--resume", str(stopped)]) == 0
        assert rows(stopped / "episodes.csv") == rows(straight / "episodes.csv")
        for name in ("best_actor.pt", "final_actor.pt"):
            a, b = (load_policy(d / name).actor.state_dict() for d in (stopped, straight))
            assert all(torch.equal(a[k], b[k]) for k in a), name
    assert 0 in resumed_from  # once from the checkpoint the run starts with


# ---------------------------------------------------------------------------- outputs


def test_eval_and_export_refuse_an_earlier_runs_files_unless_forced(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    policy = str(run / "final_actor.pt")
    out = tmp_path / "eval"
    evaluate = ["eval", "--policy", policy, "--episodes", "2", "--out", str(out)]
    assert main(evaluate) == 0
    before = tree(out)
    capsys.readouterr()
    assert main(evaluate) == 2
    line = one_line(capsys.readouterr().err, "navstack eval: --out ")
    earlier = "eval.json, eval.md, trajectories.npz, trajectories.png"
    assert f"holds an earlier run's files ({earlier})" in line
    assert tree(out) == before
    assert main([*evaluate, "--force"]) == 0
    exported = tmp_path / "actor.onnx"
    export = ["export", "--policy", policy, "--out", str(exported)]
    assert main(export) == 0
    written = exported.read_bytes()
    capsys.readouterr()
    assert main(export) == 2
    assert "pass --force to overwrite it" in one_line(capsys.readouterr().err, "navstack export")
    assert exported.read_bytes() == written
    assert main([*export, "--force"]) == 0


def test_reproduce_force_replaces_another_study_and_only_then(tmp_path: Path) -> None:
    from policy.study import StudyConfig, StudySettings

    other = tmp_path / "study"
    (other / "runs" / "x").mkdir(parents=True)
    (other / "runs" / "x" / "settings.json").write_text("{}")
    (other / "study-config.json").write_text(json.dumps({"budget": "quick"}))
    config = StudyConfig(budget="tiny")
    with pytest.raises(ValueError, match=r"holds a study with .* pass --force"):
        StudySettings(config, other)
    assert StudySettings(config, other, force=True).replaces_a_study
    (other / "study-config.json").write_text(json.dumps(config.fingerprint()))
    assert not StudySettings(config, other, force=True).replaces_a_study  # its own: resumed


def test_demo_and_mission_test_refuse_an_earlier_runs_files_unless_forced(
    tmp_path: Path,
) -> None:
    """Checked when their settings are made, before a SITL starts; --force lets them in."""
    from mission.bundled import bundled_scenarios
    from mission.demo import DemoSettings
    from mission.scenarios import MissionTestSettings

    demo = tmp_path / "demo"
    demo.mkdir()
    DemoSettings(out=demo)  # an empty directory is no earlier run
    (demo / "sitl-0.log").write_text("")
    with pytest.raises(ValueError, match=r"earlier run's files \(sitl-0.log\); pass --force"):
        DemoSettings(out=demo)
    assert DemoSettings(out=demo, force=True).force
    (scenario,) = (p for p in bundled_scenarios() if p.stem == "demo-rover")
    (tmp_path / "tests" / "demo-rover").mkdir(parents=True)
    (tmp_path / "tests" / "demo-rover" / "params-1.json").write_text("{}")
    with pytest.raises(ValueError, match=r"demo-rover holds an earlier run's files"):
        MissionTestSettings((scenario,), tmp_path / "tests")
    assert MissionTestSettings((scenario,), tmp_path / "tests", force=True).force
