"""The benchmarks page: each bench replaces its own section and leaves the others."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


@pytest.fixture
def page() -> ModuleType:
    spec = importlib.util.spec_from_file_location("page", BENCH / "page.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_section_is_replaced_or_appended(page: ModuleType) -> None:
    text = (
        "# B\n\n<!-- bench:a -->\nold a\n<!-- /bench:a -->\n\n"
        "<!-- bench:b -->\nb\n<!-- /bench:b -->\n"
    )
    replaced = page.replace_section(text, "a", "new a\n")
    assert replaced == text.replace("old a", "new a")
    appended = page.replace_section(replaced, "c", "c")
    assert appended.startswith(replaced.rstrip())
    assert appended.endswith("<!-- bench:c -->\nc\n<!-- /bench:c -->\n")
    # A body that looks like a regex replacement string is written as it is.
    assert "\\1 $0" in page.replace_section(text, "b", "\\1 $0")


def test_a_run_writes_what_it_printed_with_its_facts(
    page: ModuleType,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(page, "PAGE", tmp_path / "benchmarks.md")
    argv = ["--seconds", "2", "--write-docs", "--note", "What x means."]
    monkeypatch.setattr(sys, "argv", [str(BENCH / "x_speed.py"), *argv])
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds")
    page.add_arguments(parser)
    with page.section("x_speed", "X speed", parser.parse_args(argv[:2])):
        print("not written")
    assert not page.PAGE.exists()
    with page.section("x_speed", "X speed", parser.parse_args(argv)):
        print("ratio 1.50")
    assert "ratio 1.50" in capsys.readouterr().out
    written = page.PAGE.read_text()
    assert written.startswith(page.HEADER)
    assert "## X speed" in written and "What x means." in written
    assert "Command: `python bench/x_speed.py --seconds 2`; commit `" in written
    assert "```\nratio 1.50\n```\n<!-- /bench:x_speed -->" in written
