"""A bad radio link on loopback: a UDP proxy between a vehicle's offboard link and the
offboard controller that delays, jitters, loses, duplicates and reorders datagrams, each
draw from a seeded generator (one per direction), for tests and ``bench/link_impairment.py``.

The vehicle (``navstack sitl --offboard-port P``) sends to the proxy's port; the proxy
forwards to the controller's port (``navstack fly --connect udpin:127.0.0.1:C``) and sends
what the controller answers back to the address the vehicle last wrote from, as a radio
modem pair does. Each datagram, each way: lost with probability ``loss``; else delivered
after ``delay_s`` plus a uniform jitter in [−``jitter_s``, ``jitter_s``] (never before
now), a second copy with probability ``duplicate`` (its own delay), and with probability
``reorder`` held back a further ``reorder_s`` so that later datagrams overtake it;
:meth:`ImpairedLink.cut` drops everything for a while (a radio out of range). Delays
are wall-clock: against a SITL running at S× real time, a vehicle-time delay D is a proxy
delay D / S (:meth:`Impairment.at_speedup`). Nothing leaves 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import heapq
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

MAX_DATAGRAM = 65_535


@dataclass(frozen=True)
class Impairment:
    """What the link does to each datagram, each way (module docstring).

    Attributes:
        delay_s: one-way latency [s wall].
        jitter_s: half-width of the uniform jitter on the latency [s wall].
        loss: probability a datagram is lost (0 to 1).
        duplicate: probability a delivered datagram arrives twice.
        reorder: probability a datagram is held back by ``reorder_s`` more.
        reorder_s: how long a reordered datagram is held back [s wall].
        seed: seeds both directions' draws.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s", "reorder_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be at least 0, got {getattr(self, name)}")
        for name in ("loss", "duplicate", "reorder"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")

    def at_speedup(self, speedup: float) -> Impairment:
        """The same impairment in vehicle time against a SITL at ``speedup``× real time:
        every duration divided by it."""
        return replace(
            self,
            delay_s=self.delay_s / speedup,
            jitter_s=self.jitter_s / speedup,
            reorder_s=self.reorder_s / speedup,
        )


class _Direction:
    """One way through the proxy: its draws, its counts, and when [s, ``time.monotonic``]
    each lost datagram arrived."""

    def __init__(self, impairment: Impairment, rng: np.random.Generator) -> None:
        self.impairment = impairment
        self.rng = rng
        self.received = 0
        self.lost = 0
        self.lost_at: list[float] = []
        self.duplicated = 0
        self.reordered = 0

    def deliveries(self, now: float, cut: bool) -> list[float]:
        """When copies of a datagram received ``now`` leave (none if it is lost, or the
        link is ``cut``)."""
        imp = self.impairment
        self.received += 1
        if self.rng.random() < imp.loss or cut:
            self.lost += 1
            self.lost_at.append(now)
            return []
        copies = 1
        if self.rng.random() < imp.duplicate:
            copies, self.duplicated = 2, self.duplicated + 1
        times = []
        for _ in range(copies):
            latency = imp.delay_s + self.rng.uniform(-imp.jitter_s, imp.jitter_s)
            if self.rng.random() < imp.reorder:
                latency += imp.reorder_s
                self.reordered += 1
            times.append(now + max(latency, 0.0))
        return times


class ImpairedLink:
    """The proxy (module docstring), serving from a thread until :meth:`close`.

    Args:
        controller_port: where the controller listens on 127.0.0.1.
        impairment: what happens to each datagram, both ways.

    Attributes:
        port: the proxy's own port: give it to the vehicle as its offboard remote.
        to_controller, to_vehicle: each direction's counts (received, lost, duplicated,
            reordered) and the arrival times of its lost datagrams (``lost_at``).
    """

    def __init__(self, controller_port: int, impairment: Impairment) -> None:
        self.impairment = impairment
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.controller = ("127.0.0.1", controller_port)
        self.vehicle: tuple[str, int] | None = None
        seeds = np.random.SeedSequence(impairment.seed).spawn(2)
        self.to_controller = _Direction(impairment, np.random.default_rng(seeds[0]))
        self.to_vehicle = _Direction(impairment, np.random.default_rng(seeds[1]))
        self._queue: list[tuple[float, int, bytes, bool]] = []
        self._sequence = 0
        self._cut_until = 0.0
        self.listeners: list[Callable[[bytes, bool], None]] = []
        """Called with each datagram as it leaves (and whether it goes to the vehicle)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            wait = 0.05 if not self._queue else max(0.0, min(0.05, self._queue[0][0] - now))
            readable, _, _ = select.select([self.sock], [], [], wait)
            if readable:
                self._receive()
            self._release(time.monotonic())

    def _receive(self) -> None:
        while True:
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError):
                return
            to_vehicle = sender == self.controller
            if not to_vehicle:
                self.vehicle = sender
            direction = self.to_vehicle if to_vehicle else self.to_controller
            now = time.monotonic()
            for when in direction.deliveries(now, cut=now < self._cut_until):
                heapq.heappush(self._queue, (when, self._sequence, data, to_vehicle))
                self._sequence += 1

    def _release(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, data, to_vehicle = heapq.heappop(self._queue)
            destination = self.vehicle if to_vehicle else self.controller
            if destination is None:
                continue
            for listener in self.listeners:
                listener(data, to_vehicle)
            # Nobody listening yet: UDP drops it, as a radio would.
            with contextlib.suppress(OSError):
                self.sock.sendto(data, destination)

    def cut(self, seconds: float) -> None:
        """Drop every datagram, both ways, for ``seconds`` of wall time from now."""
        self._cut_until = time.monotonic() + seconds

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
