"""The `navstack` command line."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from navstack.cli import main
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
    from mission.scenarios import bundled_policy
    from navstack.cli import _policy_file

    monkeypatch.chdir(tmp_path)
    assert _policy_file("aerial") == bundled_policy("aerial")
    assert _policy_file("aerial").is_file()
    assert _policy_file("runs/a8/best_actor.pt") == Path("runs/a8/best_actor.pt")
    (tmp_path / "terrestrial").write_text("a file of that name wins")
    assert _policy_file("terrestrial") == Path("terrestrial")
