"""MAVProxy's console against `navstack sitl`: what a person typing at it would see.

MAVProxy runs as a subprocess with its console on a pipe (no GUI modules, no state
directory); the test types commands on its stdin and reads what it prints. It connects,
names the mode as PX4's (AUTO.LOITER is "LOITER"), lists and sets parameters (a float,
and an integer in PX4's bytewise encoding), arms, changes mode and lands; a pymavlink
peer on the other link checks the vehicle's side.

Two things MAVProxy 1.8.75 does that are not navstack's doing:

- ``mode NAME`` (and the bare ``loiter``/``land``… commands) fail against any PX4
  vehicle with "required argument is not a float": MAVProxy hands pymavlink's PX4 mode
  tuple to ``set_mode``, which packs it into a float field. The PX4 way that works is
  ``long DO_SET_MODE 1 <main> <sub>`` (MAV_CMD_DO_SET_MODE with custom mode), used here.
- Parameters are first requested over MAVLink FTP, which navstack does not serve: after
  a 12 s timeout MAVProxy falls back to PARAM_REQUEST_LIST. ``set param_ftp 0`` skips
  the wait.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.interop.harness import Sitl, bytewise_int, copter_registry, mavlink, peer, running_sitl

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(180)]

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


class Console:
    """A MAVProxy process whose console is a pipe: type lines, wait for output."""

    def __init__(self, master: str, cwd: Path) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)  # never a window
        self.process = subprocess.Popen(
            [str(MAVPROXY), f"--master={master}", "--no-state", "--cmd=set param_ftp 0"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            cwd=cwd,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def type(self, command: str) -> int:
        """Type one command; the index of the first output line after it."""
        mark = len(self.lines)
        assert self.process.stdin is not None
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()
        return mark

    def expect(self, text: str, since: int = 0, timeout: float = 15.0) -> str:
        """The first output line (from line ``since``) containing ``text``."""
        deadline = time.monotonic() + timeout
        while True:
            for line in self.lines[since:]:
                if text in line:
                    return line
            if time.monotonic() > deadline or self.process.poll() is not None:
                tail = "\n".join(self.lines[-30:])
                raise AssertionError(f"MAVProxy never printed {text!r}; its output:\n{tail}")
            time.sleep(0.05)

    def prompt_mode(self, until: str, timeout: float = 20.0) -> str:
        """The mode MAVProxy's prompt shows ("LOITER> "), asked for again (each command
        is answered after a fresh prompt) until it is ``until``. The prompt follows every
        HEARTBEAT; MAVProxy's spoken "Mode X" lines are throttled to one per 2 s and may
        skip a short-lived mode, so they are not waited for."""
        deadline = time.monotonic() + timeout
        while True:
            line = self.expect("Available modes", self.type("mode"))
            prompts = re.findall(r"(\w+)> ", line.split("Available modes")[0])
            shown = prompts[-1] if prompts else ""
            if shown == until or time.monotonic() > deadline:
                return shown
            time.sleep(0.2)

    def param(self, name: str, until: str | None = None, timeout: float = 10.0) -> str:
        """What ``param show NAME`` prints as the value; with ``until``, shown again
        until it prints that (a PARAM_SET is answered asynchronously)."""
        deadline = time.monotonic() + timeout
        while True:
            line = self.expect(name, self.type(f"param show {name}"))
            value = line.split()[-1]
            if until is None or value == until or time.monotonic() > deadline:
                return value
            time.sleep(0.2)

    def close(self) -> None:
        """End of input (its console loop ends on EOF), then SIGTERM, then SIGKILL."""
        assert self.process.stdin is not None
        with contextlib.suppress(OSError):
            self.process.stdin.close()
        for stop in (None, signal.SIGTERM, signal.SIGKILL):
            if stop is not None and self.process.poll() is None:
                self.process.send_signal(stop)
            try:
                self.process.wait(timeout=5)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(timeout=5)


@pytest.fixture
def console(tmp_path: Path) -> Iterator[tuple[Sitl, Console]]:
    if not MAVPROXY.exists():
        pytest.skip("MAVProxy is not installed in this environment")
    with running_sitl(tmp_path, speedup="3", extra=("--start=-3,0",)) as sitl:
        mp = Console(f"udpin:127.0.0.1:{sitl.gcs_port}", tmp_path)
        try:
            yield sitl, mp
        finally:
            mp.close()


def test_mavproxy_console_connects_sets_params_arms_and_changes_mode(
    console: tuple[Sitl, Console],
) -> None:
    sitl, mp = console
    mp.expect(f"Detected vehicle {sitl.sysid}:1")
    mp.expect("LOITER>")  # the prompt: PX4's AUTO.LOITER, navstack's HOLD
    received = mp.expect("Received ")  # "Received 58 parameters"
    count = int(received.split("Received ")[1].split()[0])
    assert count == len(copter_registry())

    # Parameters: a float, and an integer (PX4 bytewise INT32), read and set.
    assert mp.param("MPC_XY_P") == "0.949999988079071"  # 0.95 as float32
    assert mp.param("COM_OBL_RC_ACT") == "4"
    mp.type("param set MPC_XY_P 1.2")
    mp.type("param set COM_OBL_RC_ACT 2")
    assert mp.param("MPC_XY_P", until="1.2000000476837158") == "1.2000000476837158"
    assert mp.param("COM_OBL_RC_ACT", until="2") == "2"

    # The mode list is PX4's.
    modes = mp.expect("Available modes:", mp.type("mode"))
    assert {"POSCTL", "LOITER", "OFFBOARD", "TAKEOFF", "LAND", "RTL", "MISSION"} <= {
        m.strip() for m in modes.split(":", 1)[1].split(",")
    }

    # Arm, take off, land, as a person would with PX4.
    mark = mp.type("arm throttle")
    mp.expect("COMPONENT_ARM_DISARM: ACCEPTED", mark)
    mp.expect("ARMED", mark)
    mark = mp.type("long DO_SET_MODE 1 4 2")  # AUTO.TAKEOFF
    mp.expect("DO_SET_MODE: ACCEPTED", mark)
    mp.expect("AP: Mode TAKEOFF", mark)
    mp.expect("AP: Mode HOLD", mark, timeout=20)  # PX4 loiters once the takeoff is done
    assert mp.prompt_mode(until="LOITER") == "LOITER"
    mark = mp.type("long DO_SET_MODE 1 6 0")  # OFFBOARD, with no setpoint stream
    mp.expect("DO_SET_MODE: DENIED", mark)
    mp.expect("no offboard setpoint stream", mark)
    mark = mp.type("long DO_SET_MODE 1 4 6")  # AUTO.LAND
    mp.expect("DO_SET_MODE: ACCEPTED", mark)
    mp.expect("AP: Mode LAND", mark)
    assert mp.prompt_mode(until="LAND") == "LAND"
    mp.expect("DISARMED", mark, timeout=30)

    # The vehicle's side, read over the offboard link.
    with peer(sitl.offboard_port, sitl.sysid) as check:
        hb = check.fresh_heartbeat()
        assert not check.armed and check.mode == "LAND", hb
        for name, expected in (("MPC_XY_P", 1.2), ("COM_OBL_RC_ACT", 2)):
            check.mav.param_request_read_send(check.sysid, 1, name.encode(), -1)
            value = check.wait_message("PARAM_VALUE", 3.0, lambda m, n=name: m.param_id == n)
            got = value.param_value  # type: ignore[attr-defined]
            if value.param_type == mavlink.MAV_PARAM_TYPE_INT32:  # type: ignore[attr-defined]
                got = bytewise_int(got)
            assert got == pytest.approx(expected), name
        lp = check.wait_message("LOCAL_POSITION_NED", 2.0)
        assert abs(lp.z) < 0.6  # type: ignore[attr-defined]
    shown = [line for line in mp.lines if "Mode " in line or "ARMED" in line or "AP:" in line]
    print("\nMAVProxy printed:\n  " + "\n  ".join(shown))
