"""`navstack train` / `eval` / `export` and the policy files they write."""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from navstack.cli import main
from policy.evaluate import episode_seeds, evaluate_policy, write_report
from policy.policy_file import (
    DIGEST_KEY,
    PolicyFileError,
    load_policy,
    policy_digest,
    save_policy,
)
from policy.tasks import AERIAL, TERRESTRIAL
from policy.td3 import TD3
from policy.train import CSV_FIELDS, TrainSettings, make_env, train, train_group
from sitl.world import SpawnRules, World

TINY_START_STEPS = 150
TINY = {
    "start_steps": TINY_START_STEPS,
    "learning_starts": 150,
    "hidden_sizes": (32, 32),
    "batch_size": 32,
    "buffer_size": 5000,
}


def _tiny(episodes: int, **kw: object) -> TrainSettings:
    return TrainSettings(
        robot="terrestrial",
        eta=2,
        seed=3,
        episodes=episodes,
        overrides=TINY,
        checkpoint_every=2,
        threads=1,
        **kw,  # type: ignore[arg-type]
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def test_train_writes_the_run(tmp_path: Path) -> None:
    result = train(_tiny(6), tmp_path / "run", progress=False, command="test")
    out = tmp_path / "run"
    assert {p.name for p in out.iterdir()} >= {
        "settings.json", "episodes.csv", "tensorboard", "checkpoint.pt",
        "best_actor.pt", "final_actor.pt",
    }  # fmt: skip
    rows = _rows(out / "episodes.csv")
    assert len(rows) == result.episodes == 6
    assert list(rows[0]) == [f for f in CSV_FIELDS if f != "wall_s"]
    assert {r["outcome"] for r in rows} <= {"success", "collision", "timeout"}
    assert int(rows[-1]["env_steps"]) == result.env_steps
    assert result.learning_steps == result.env_steps - TINY_START_STEPS + 1
    assert any(p.name.startswith("events") for p in (out / "tensorboard").iterdir())
    policy = load_policy(out / "final_actor.pt", robot="terrestrial")
    assert policy.verified  # it carries its digest
    assert policy.training.eta == 2 and policy.training.seed == 3
    assert policy.training.command == "test" and policy.training.episodes == 6
    assert policy.training.commit  # the checkout's commit, or "unknown"
    with pytest.raises(FileExistsError):
        train(_tiny(6), out, progress=False)


def test_interrupted_and_resumed_equals_uninterrupted(tmp_path: Path) -> None:
    """A run stopped after 3 episodes and resumed to 8 is bitwise the uninterrupted run."""
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(_tiny(8), straight, progress=False)
    train(_tiny(3), split, progress=False)
    train(_tiny(8), split, resume=True, progress=False)
    assert _rows(straight / "episodes.csv") == _rows(split / "episodes.csv")
    a = torch.load(straight / "checkpoint.pt", weights_only=False)["agent"]
    b = torch.load(split / "checkpoint.pt", weights_only=False)["agent"]
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for key, tensor in a[name].items():
            assert torch.equal(tensor, b[name][key]), (name, key)
    assert a["env_steps"] == b["env_steps"] and a["learning_steps"] == b["learning_steps"]
    for name in ("final_actor.pt", "best_actor.pt"):
        wa = load_policy(straight / name).actor.state_dict()
        wb = load_policy(split / name).actor.state_dict()
        assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_resume_refuses_other_settings(tmp_path: Path) -> None:
    train(_tiny(2), tmp_path, progress=False)
    with pytest.raises(ValueError, match="eta"):
        train(
            TrainSettings(robot="terrestrial", eta=4, seed=3, episodes=4, overrides=TINY),
            tmp_path,
            resume=True,
            progress=False,
        )


def _saved_policy(tmp_path: Path, robot: str = "terrestrial") -> Path:
    run = train(
        TrainSettings(robot=robot, eta=2, seed=1, episodes=1, overrides=TINY),  # type: ignore[arg-type]
        tmp_path / robot,
        progress=False,
    )
    return run.out_dir / "final_actor.pt"


def test_policy_file_rejects_bad_files(tmp_path: Path) -> None:
    good = _saved_policy(tmp_path)
    with pytest.raises(PolicyFileError, match="no such file"):
        load_policy(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file at all")
    with pytest.raises(PolicyFileError, match=r"garbage\.pt: not a readable policy file"):
        load_policy(garbage)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(PolicyFileError, match=r"truncated\.pt"):
        load_policy(truncated)
    with pytest.raises(PolicyFileError, match="cannot fly the aerial task"):
        load_policy(good, robot="aerial")
    data = torch.load(good, weights_only=True)
    for mutate, message in (
        (lambda d: d.update(format="something-else"), "not a navstack policy file"),
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d["task"].update(lidar_max_range_m=10.0), "lidar_max_range_m"),
        (lambda d: d["task"].update(observation_size=15), "observation_size"),
        (lambda d: d["actor"].pop("net.0.weight"), "corrupt policy"),
        (lambda d: d["actor"]["net.0.weight"].fill_(float("nan")), "non-finite"),
    ):
        copy = torch.load(good, weights_only=True)
        mutate(copy)
        copy[DIGEST_KEY] = policy_digest(copy)  # consistent: the check under test refuses it
        bad = tmp_path / "bad.pt"
        torch.save(copy, bad)
        with pytest.raises(PolicyFileError, match=message):
            load_policy(bad)
    # An aerial actor in a terrestrial file: the shapes give it away.
    aerial_env = make_env(AERIAL)
    aerial = TD3(aerial_env.observation_space, aerial_env.action_space).actor_state()
    path = tmp_path / "mismatched.pt"
    save_policy(path, aerial, TERRESTRIAL, load_policy(good).training)
    with pytest.raises(PolicyFileError, match="26 inputs"):
        load_policy(path)
    assert data["task"]["robot"] == "terrestrial"


def test_eval_is_reproducible_and_written(tmp_path: Path) -> None:
    policy = load_policy(_saved_policy(tmp_path))
    assert episode_seeds(0, 5) == episode_seeds(0, 5) != episode_seeds(1, 5)
    report, records = evaluate_policy(policy, "terrestrial-unknown", episodes=12, seed=4)
    again, records_again = evaluate_policy(policy, "terrestrial-unknown", episodes=12, seed=4)
    assert report == again
    assert all(
        np.array_equal(a.path_ned, b.path_ned) for a, b in zip(records, records_again, strict=True)
    )
    assert report.successes + report.collisions + report.timeouts == 12
    low, high = report.success_ci95
    assert low <= report.success_rate <= high
    write_report(report, records, "terrestrial-unknown", tmp_path / "eval")
    for name in ("eval.json", "eval.md", "trajectories.npz", "trajectories.png"):
        assert (tmp_path / "eval" / name).stat().st_size > 0
    paths = np.load(tmp_path / "eval" / "trajectories.npz")
    assert len(paths["seeds"]) == 12 and paths["path_000"].shape[1] == 3


def test_cli_train_eval_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["train", "--robot", "terrestrial", "--eta", "4", "--episodes", "2",
                 "--out", str(out), "--threads", "1"]) == 0  # fmt: skip
    assert "trained 2 episodes" in capsys.readouterr().out
    assert main(["train", "--robot", "terrestrial", "--eta", "4", "--episodes", "3",
                 "--resume", str(out)]) == 0  # fmt: skip
    assert len(_rows(out / "episodes.csv")) == 3
    policy = out / "best_actor.pt"
    assert load_policy(policy).training.command.startswith("navstack")
    assert main(["eval", "--policy", str(policy), "--episodes", "3", "--out",
                 str(tmp_path / "ev")]) == 0  # fmt: skip
    assert "success" in capsys.readouterr().out
    assert (tmp_path / "ev" / "eval.md").exists()
    assert main(["export", "--policy", str(policy), "--out", str(tmp_path / "a.onnx")]) == 0
    assert main(["eval", "--policy", str(tmp_path / "ev" / "eval.json")]) == 2
    assert "not a readable policy file" in capsys.readouterr().err


def test_cli_train_records_the_matmul_precision_and_resumes_only_in_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["train", "--robot", "terrestrial", "--eta", "2", "--episodes", "1",
                 "--hidden-matmul", "bfloat16", "--out", str(out)]) == 0  # fmt: skip
    record = json.loads((out / "settings.json").read_text())
    assert record["td3"]["hidden_matmul"] == "bfloat16"
    assert main(["train", "--robot", "terrestrial", "--eta", "2", "--episodes", "2",
                 "--resume", str(out)]) == 2  # fmt: skip
    assert "other settings than the run's: ['overrides']" in capsys.readouterr().err
    assert main(["train", "--robot", "terrestrial", "--eta", "2", "--episodes", "2",
                 "--hidden-matmul", "bfloat16", "--resume", str(out)]) == 0  # fmt: skip


@pytest.mark.slow
def test_td3_learns_an_easy_case(tmp_path: Path) -> None:
    """The open 2.5 m arena with goals 0.5–1.3 m away: TD3 (η = 2, small networks) learns
    to drive to the goal; its final actor succeeds in ≥ 80 % of 50 fixed episodes. About
    50 s of training on the project's 2-core machine (the issue's bound is 2 minutes;
    timings are printed, never asserted)."""
    world = World(
        name="easy-open",
        robot="terrestrial",
        description="open 2.5 m arena, near goals",
        half_size=1.25,
        height=0.5,
        obstacles=(),
        spawn=SpawnRules(clearance=0.4, min_start_goal=0.5, altitude=None),
    )
    world_file = tmp_path / "easy-open.toml"
    world_file.write_text(world.to_toml())
    overrides = {
        "start_steps": 1000,
        "learning_starts": 1000,
        "hidden_sizes": (64, 64),
        "batch_size": 64,
        "buffer_size": 50_000,
    }
    settings = TrainSettings(
        robot="terrestrial", eta=2, seed=0, episodes=300, world=str(world_file),
        overrides=overrides, threads=1,
    )  # fmt: skip
    started = time.perf_counter()
    result = train(settings, tmp_path / "run", progress=False)
    print(f"trained {result.episodes} episodes in {time.perf_counter() - started:.0f} s")
    report, _ = evaluate_policy(load_policy(tmp_path / "run" / "final_actor.pt"),
                                str(world_file), episodes=50, seed=1)  # fmt: skip
    print(report.summary_line())
    assert report.success_rate >= 0.8


def test_group_runs_equal_solo_runs(tmp_path: Path) -> None:
    """Runs trained together (batched learning steps) are the runs trained alone, and a
    group stopped and resumed is the uninterrupted group."""
    group = [_tiny(5), dataclasses.replace(_tiny(4), eta=4, seed=9)]
    dirs = [tmp_path / "g2", tmp_path / "g4"]
    results = train_group(group, dirs, progress=False)
    assert [r.episodes for r in results] == [5, 4]
    for settings, directory in zip(group, dirs, strict=True):
        solo = tmp_path / f"solo-{settings.eta}"
        train(settings, solo, progress=False)
        assert _rows(solo / "episodes.csv") == _rows(directory / "episodes.csv")
        a = load_policy(solo / "final_actor.pt").actor.state_dict()
        b = load_policy(directory / "final_actor.pt").actor.state_dict()
        assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    split = [tmp_path / "s2", tmp_path / "s4"]
    train_group([dataclasses.replace(s, episodes=2) for s in group], split, progress=False)
    train_group(group, split, resume=True, progress=False)
    for directory, resumed in zip(dirs, split, strict=True):
        assert _rows(directory / "episodes.csv") == _rows(resumed / "episodes.csv")


def test_vector_env_runs_resume_exactly(tmp_path: Path) -> None:
    """With several envs per run, checkpoints fall mid-episode for the other envs: the
    snapshot carries them, and a resumed run is the uninterrupted one."""
    settings = dataclasses.replace(_tiny(12), envs=4, checkpoint_every=3)
    straight, split = tmp_path / "straight", tmp_path / "split"
    result = train(settings, straight, progress=False)
    assert 12 <= result.episodes < 12 + 4  # those ending on the last step all count
    rows = _rows(straight / "episodes.csv")
    assert int(rows[-1]["env_steps"]) == result.env_steps
    train(dataclasses.replace(settings, episodes=5), split, progress=False)
    train(settings, split, resume=True, progress=False)
    assert _rows(split / "episodes.csv") == rows
    a = load_policy(straight / "final_actor.pt").actor.state_dict()
    b = load_policy(split / "final_actor.pt").actor.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="need --fidelity fast"):
        dataclasses.replace(settings, fidelity="full")
