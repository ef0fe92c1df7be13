"""The benchmarks' shared page, docs/benchmarks.md: each benchmark owns one section of it.

A section lies between two HTML comments that name its benchmark (invisible in the
rendered page), so that a benchmark rewrites its own figures and leaves the others' alone.
:func:`provenance` is the header each section starts with: when, on which commit and
machine, and with which command its figures were measured.
"""

from __future__ import annotations

import datetime
import os
import platform
import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BENCHMARKS = REPO / "docs" / "benchmarks.md"
PREAMBLE = """# Benchmarks

Each section below is written by the benchmark it names (`python bench/NAME.py --write`),
with the date, commit, machine and command of its run; a benchmark rewrites only its own
section. Figures from a machine shared with other work vary from run to run: compare the
ratios to the peers measured in the same run, or runs made side by side.
"""


def _markers(owner: str) -> tuple[str, str]:
    return f"<!-- begin {owner} -->", f"<!-- end {owner} -->"


def write_section(owner: str, body: str, path: Path = BENCHMARKS) -> None:
    """Put ``body`` (markdown) in ``owner``'s section of ``path``, in place of what it held,
    or at the end where it has none yet (the file is created where it is missing)."""
    begin, end = _markers(owner)
    section = f"{begin}\n{body.strip()}\n{end}"
    text = path.read_text() if path.exists() else PREAMBLE
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _: section, text, count=1)
    else:
        text = f"{text.rstrip()}\n\n{section}\n"
    path.write_text(text)


def _git(*args: str) -> str:
    result = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True)
    return result.stdout.strip() if result.returncode == 0 else ""


def _cpu_model() -> str:
    with open("/proc/cpuinfo") as cpuinfo:
        for line in cpuinfo:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def provenance() -> str:
    """Markdown lines: the date (UTC), the commit (``+changes`` where the tree differs from
    it), the machine (CPU model, cores, load average at the start) and the command."""
    commit = _git("rev-parse", "--short", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no"):
        commit += " +changes"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    command = shlex.join(["python", os.path.relpath(sys.argv[0], REPO), *sys.argv[1:]])
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"- date: {date}\n- commit: `{commit}`\n"
        f"- machine: {_cpu_model()}, {os.cpu_count()} cores, load average {load} at the start"
        f"\n- command: `{command}`"
    )
