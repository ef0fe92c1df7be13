"""The `navstack` command line."""

import argparse
import importlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from autopilot.modes import VehicleKind
from navstack.cli import build_parser, main
from sitl.world import world_names


def test_worlds_list_prints_every_world(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["worlds", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == world_names()


@pytest.mark.parametrize("name", world_names())
def test_worlds_show_draws_the_arena(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / f"{name}.png"
    assert main(["worlds", "show", name, "--png", str(png)]) == 0
    assert f'name = "{name}"' in capsys.readouterr().out
    image = imread(png)[..., :3]
    assert image.shape[0] > 500 and image.shape[1] > 500
    obstacle = np.array([0x5B, 0x67, 0x70]) / 255
    assert np.any(np.all(np.abs(image - obstacle) < 0.02, axis=-1))  # obstacles drawn
    goal = np.array([0xD6, 0x27, 0x28]) / 255
    assert np.any(np.all(np.abs(image - goal) < 0.02, axis=-1))  # goals drawn


def test_a_malformed_world_file_exits_2_with_the_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nrobot = "boat"\n')
    assert main(["worlds", "show", str(bad)]) == 2
    assert f"{bad}: robot: must be one of" in capsys.readouterr().err


def test_simcheck_flies_drives_and_passes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simcheck"]) == 0
    out = capsys.readouterr().out
    assert "FAIL" not in out
    assert out.strip().endswith("9 passed, 0 failed")


def test_policy_options_take_a_bundled_name_or_a_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mission.bundled import bundled_policy
    from navstack.cli import _policy_file

    monkeypatch.chdir(tmp_path)
    assert _policy_file("aerial") == bundled_policy("aerial")
    assert _policy_file("aerial").is_file()
    assert _policy_file("runs/a8/best_actor.pt") == Path("runs/a8/best_actor.pt")
    (tmp_path / "terrestrial").write_text("a file of that name wins")
    assert _policy_file("terrestrial") == Path("terrestrial")


# --- each command's settings, built from its options (their bad values: test_cli_errors.py)


def _capture(monkeypatch: pytest.MonkeyPatch, target: str) -> list[Any]:
    """Replace ``module.function`` by one that records the settings it is handed."""
    module, name = target.rsplit(".", 1)
    handed: list[Any] = []

    def record(settings: Any) -> int:
        handed.append(settings)
        return 0

    monkeypatch.setattr(importlib.import_module(module), name, record)
    return handed


def test_sitl_builds_its_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    from sitl.server import SitlSettings

    handed = _capture(monkeypatch, "sitl.server.run_sitl")
    argv = ["sitl", "--vehicle", "rover", "--speedup", "max", "--start", "1,-2",
            "--home", "47.4,8.5,400", "--gcs-port", "15000", "--duration", "3"]  # fmt: skip
    assert main(argv) == 0
    (settings,) = handed
    assert settings == SitlSettings(
        vehicle=VehicleKind.ROVER, speedup=None, start_ne_m=(1.0, -2.0),
        home=(47.4, 8.5, 400.0), gcs_port=15000, duration_s=3.0,
    )  # fmt: skip
    gcs, offboard = settings.endpoints()
    assert gcs.remote == ("127.0.0.1", 15000) and offboard.remote == ("127.0.0.1", 14540)
    assert settings.params_path == Path.home() / ".navstack" / "instance-0" / "params.json"


def test_sitl_settings_check_what_the_options_cannot() -> None:
    from sitl.server import SitlSettings

    with pytest.raises(ValueError, match="--speedup must be a positive number"):
        SitlSettings(speedup=0.0)
    with pytest.raises(ValueError, match="boat"):
        SitlSettings(vehicle="boat")  # type: ignore[arg-type]
    assert SitlSettings(vehicle="rover").vehicle is VehicleKind.ROVER  # type: ignore[arg-type]


def test_fly_builds_its_settings(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from mission.bundled import bundled_policy
    from mission.offboard import FlySettings

    handed = _capture(monkeypatch, "mission.offboard.run_fly")
    assert main(["fly", "--policy", "aerial", "--goal", "1,2,1.5", "--goal=0,0,1"]) == 0
    assert handed == [
        FlySettings(
            connect="udpin:127.0.0.1:14540", policy=bundled_policy("aerial"),
            goals=("1,2,1.5", "0,0,1"), heartbeat_timeout_s=30.0,
        )
    ]  # fmt: skip
    handed.clear()
    policy, plan = tmp_path / "x.pt", tmp_path / "m.plan"
    policy.write_bytes(b"")  # what is in the files is run_fly's to read
    plan.write_text("")
    argv = ["fly", "--policy", str(policy), "--mission", str(plan), "--takeoff-alt", "2"]
    assert main(argv) == 0
    assert handed == [FlySettings("udpin:127.0.0.1:14540", policy, mission=plan, takeoff_alt_m=2.0)]


def test_demo_builds_its_settings(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from mission.demo import DemoSettings

    monkeypatch.chdir(tmp_path)
    handed = _capture(monkeypatch, "mission.demo.run_demo")
    assert main(["demo", "--vehicle", "rover", "--speedup", "4"]) == 0
    assert handed == [DemoSettings(VehicleKind.ROVER, Path("navstack-demo"), 4.0)]


def test_eval_settings_take_the_commands_defaults() -> None:
    from mission.bundled import bundled_policy
    from policy.evaluate import EvalSettings

    policy = bundled_policy("aerial")
    assert EvalSettings(policy, episodes=1, speedup=0.0).fidelity == "fast"  # speedup unused
    with pytest.raises(ValueError, match="--fidelity must be fast or full or sitl"):
        EvalSettings(policy, fidelity="gazebo")  # type: ignore[arg-type]


def test_choices_come_from_the_registries() -> None:
    from policy.envs import EVAL_FIDELITIES, FIDELITIES
    from policy.study import BACKENDS, BUDGETS, WORLDS_MODES
    from policy.tasks import TASKS

    def choices(command: str, option: str) -> tuple[str, ...]:
        sub = next(
            a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)
        ).choices[command]
        (action,) = (a for a in sub._actions if option in a.option_strings)
        return tuple(action.choices or ())

    vehicles = tuple(kind.value for kind in VehicleKind)
    assert choices("sitl", "--vehicle") == choices("demo", "--vehicle") == vehicles
    assert choices("train", "--robot") == tuple(TASKS)
    assert choices("train", "--fidelity") == choices("reproduce", "--fidelity") == FIDELITIES
    assert choices("eval", "--fidelity") == EVAL_FIDELITIES
    assert choices("reproduce", "--budget") == BUDGETS
    assert choices("reproduce", "--backend") == BACKENDS
    assert choices("reproduce", "--worlds") == WORLDS_MODES
