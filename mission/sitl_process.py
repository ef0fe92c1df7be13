"""A `navstack sitl` process started for a job (a test mission, the demo) and stopped
after it, on loopback ports of its own."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

START_TIMEOUT_S = 30.0


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 nobody holds now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@dataclass(frozen=True)
class SitlProcess:
    """A running SITL: where it sends, and its log."""

    process: subprocess.Popen[str]
    instance: int
    gcs_port: int
    offboard_port: int
    log: Path

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def offboard_url(self) -> str:
        """Where an offboard controller listens for this vehicle."""
        return f"udpin:127.0.0.1:{self.offboard_port}"

    def output(self) -> str:
        return self.log.read_text()


@contextmanager
def running_sitl(
    work_dir: Path,
    vehicle: str,
    world: str | None,
    *,
    instance: int = 0,
    speedup: str = "1",
    gcs_port: int | None = None,
    offboard_port: int | None = None,
    extra: Sequence[str] = (),
) -> Iterator[SitlProcess]:
    """Start ``navstack sitl`` (ports: free ones unless given; ``world=None``: the
    vehicle's training world), wait until it listens, yield it, and stop it (SIGTERM,
    then kill) when the block ends."""
    work_dir.mkdir(parents=True, exist_ok=True)
    gcs = gcs_port or free_udp_port()
    offboard = offboard_port or free_udp_port()
    log = work_dir / f"sitl-{instance}.log"
    command = [
        sys.executable, "-m", "navstack", "sitl",
        "--vehicle", vehicle, *(("--world", world) if world else ()),
        "--instance", str(instance), "--speedup", speedup,
        "--gcs-port", str(gcs), "--offboard-port", str(offboard),
        "--params", str(work_dir / f"params-{instance}.json"),
        *extra,
    ]  # fmt: skip
    with log.open("w") as sink:
        process = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT, text=True)
    sitl = SitlProcess(process, instance, gcs, offboard, log)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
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
