"""A `navstack sitl` process started for a job (a test mission, the demo) and stopped
after it, on loopback ports of its own; on Linux it ends with the job even when the job is
killed (:mod:`navstack.lifetime`)."""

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

from navstack.lifetime import child_environment

START_TIMEOUT_S = 30.0


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 nobody holds now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_instance(start: int = 0) -> int:
    """The lowest PX4 instance number from ``start`` whose local UDP ports
    (:func:`sitl.server.px4_endpoints`) nobody holds now."""
    from sitl.server import px4_endpoints  # here: importing the simulator takes ~1 s

    instance = start
    while not all(_udp_port_free(e.local[1]) for e in px4_endpoints(instance)):
        instance += 1
    return instance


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


def _listening(process: subprocess.Popen[str], log: Path) -> bool:
    """Wait until the SITL listens (True) or has exited because its ports were taken
    (False); anything else that ends it raises."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while "offboard API" not in log.read_text():
        if process.poll() is not None:
            from sitl.server import PORT_TAKEN_HINT

            if PORT_TAKEN_HINT in log.read_text():
                return False
            raise RuntimeError(f"navstack sitl exited:\n{log.read_text()}")
        if time.monotonic() > deadline:
            process.kill()
            process.wait()
            raise TimeoutError(f"navstack sitl did not start:\n{log.read_text()}")
        time.sleep(0.05)
    return True


@contextmanager
def running_sitl(
    work_dir: Path,
    vehicle: str,
    world: str | None,
    *,
    instance: int | None = None,
    speedup: str = "1",
    gcs_port: int | None = None,
    offboard_port: int | None = None,
    extra: Sequence[str] = (),
) -> Iterator[SitlProcess]:
    """Start ``navstack sitl`` (ports: free ones unless given; ``instance=None``: the
    lowest one whose local ports are free, the next if another process takes them first;
    ``world=None``: the vehicle's training world), wait until it listens, yield it, and
    stop it (SIGTERM, then kill) when the block ends."""
    work_dir.mkdir(parents=True, exist_ok=True)
    gcs = gcs_port or free_udp_port()
    offboard = offboard_port or free_udp_port()
    number = free_instance() if instance is None else instance
    while True:
        log = work_dir / f"sitl-{number}.log"
        command = [
            sys.executable, "-m", "navstack", "sitl",
            "--vehicle", vehicle, *(("--world", world) if world else ()),
            "--instance", str(number), "--speedup", speedup,
            "--gcs-port", str(gcs), "--offboard-port", str(offboard),
            "--params", str(work_dir / f"params-{number}.json"),
            *extra,
        ]  # fmt: skip
        with log.open("w") as sink:
            process = subprocess.Popen(
                command, stdout=sink, stderr=subprocess.STDOUT, text=True, env=child_environment()
            )
        if _listening(process, log):
            break
        if instance is not None:
            raise RuntimeError(f"navstack sitl exited:\n{log.read_text()}")
        number = free_instance(number + 1)  # taken between the probe and the bind
    try:
        yield SitlProcess(process, number, gcs, offboard, log)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
