"""SITL processes side by side: each job gets an instance whose ports are its own, and a
SITL started on ports another holds refuses to run instead of sharing them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mission.sitl_process import free_instance, running_sitl
from tests.processes import alive


def test_two_jobs_get_two_instances(tmp_path: Path) -> None:
    with (
        running_sitl(tmp_path / "a", "rover", None) as first,
        running_sitl(tmp_path / "b", "rover", None) as second,
    ):
        assert first.instance != second.instance
        assert second.sysid == second.instance + 1
        assert f"udp 127.0.0.1:{18570 + second.instance} ->" in second.output()
        assert free_instance() not in (first.instance, second.instance)


def test_a_sitl_on_taken_ports_exits_with_the_reason(tmp_path: Path) -> None:
    with running_sitl(tmp_path, "rover", None) as held:
        command = [
            sys.executable, "-m", "navstack", "sitl", "--vehicle", "rover",
            "--instance", str(held.instance), "--params", str(tmp_path / "other.json"),
        ]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert done.returncode != 0
        assert (
            f"cannot bind the ground station link to UDP 127.0.0.1:{18570 + held.instance}"
            in done.stderr
        )
        assert "another SITL of the same --instance?" in done.stderr
        with (
            pytest.raises(RuntimeError, match="another SITL of the same --instance"),
            running_sitl(tmp_path / "again", "rover", None, instance=held.instance),
        ):
            pass


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_sitl_ends_with_the_job_that_started_it_when_the_job_is_killed(tmp_path: Path) -> None:
    """SIGKILL of the job (no clean-up runs) still ends its SITL, which would otherwise go on
    holding its ports and a core."""
    job = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from mission.sitl_process import running_sitl
        with running_sitl(Path({str(tmp_path)!r}), "rover", None) as sitl:
            print(sitl.process.pid, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    repository = Path(__file__).resolve().parents[2]
    killed = subprocess.Popen(
        [sys.executable, "-c", job], cwd=repository, stdout=subprocess.PIPE, text=True
    )
    assert killed.stdout is not None
    sitl = int(killed.stdout.readline())
    try:
        killed.wait(30)
        deadline = time.monotonic() + 15
        while alive(sitl) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(sitl)
    finally:
        if alive(sitl):
            os.kill(sitl, signal.SIGKILL)
