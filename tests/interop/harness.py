"""Start a real `navstack sitl` process on loopback for a test, and stop it after.

Each SITL gets its own PX4 instance number, so its UDP ports (18570+i, 14580+i locally;
14550/14540+i remotely, overridden here to ports the test owns) never collide with another
test's or with a SITL a developer has running on the default ports.
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

_instances = itertools.count(20)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@dataclass(frozen=True)
class Sitl:
    """A running SITL: where it sends, and how it was started."""

    process: subprocess.Popen[str]
    instance: int
    sysid: int
    gcs_port: int
    offboard_port: int
    tcp_port: int | None
    log: Path

    def output(self) -> str:
        return self.log.read_text()


@contextmanager
def running_sitl(
    tmp_path: Path,
    vehicle: str = "copter",
    world: str | None = None,
    speedup: str = "4",
    extra: tuple[str, ...] = (),
    tcp: bool = False,
) -> Iterator[Sitl]:
    """A `navstack sitl` subprocess for the duration of the ``with`` block."""
    instance = next(_instances)
    gcs, offboard = free_udp_port(), free_udp_port()
    tcp_port = 5760 + instance if tcp else None
    log = tmp_path / f"sitl-{instance}.log"
    command = [
        sys.executable, "-m", "navstack", "sitl",
        "--vehicle", vehicle,
        "--instance", str(instance),
        "--speedup", speedup,
        "--gcs-port", str(gcs),
        "--offboard-port", str(offboard),
        "--params", str(tmp_path / f"params-{instance}.json"),
        *(("--world", world) if world else ()),
        *(("--tcp-port", str(tcp_port)) if tcp_port else ()),
        *extra,
    ]  # fmt: skip
    with log.open("w") as sink:
        process = subprocess.Popen(
            command, stdout=sink, stderr=subprocess.STDOUT, text=True, env=os.environ.copy()
        )
    sitl = Sitl(process, instance, instance + 1, gcs, offboard, tcp_port, log)
    try:
        deadline = time.monotonic() + 30
        while "offboard API" not in log.read_text():
            if process.poll() is not None:
                raise RuntimeError(f"navstack sitl exited:\n{log.read_text()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"navstack sitl did not start:\n{log.read_text()}")
            time.sleep(0.05)
        yield sitl
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
