"""The SITL server's pacing, with the wall clock under the test's control."""

from __future__ import annotations

import types
from collections.abc import Iterator
from pathlib import Path

import pytest

import sitl.server as server_module
from autopilot.modes import VehicleKind
from sitl.server import CATCH_UP_LIMIT_S, SitlServer, UdpEndpoint
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

SPEEDUP = 10.0
WALL_PER_LOOP_S = 5e-4
"""How far the fake wall clock moves each time the server reads it."""
STALL_S = 1.0
"""A pause of the whole process (descheduled, a collection): the wall clock jumps."""


class FakeWall:
    def __init__(self) -> None:
        self.now_s = 0.0

    def monotonic(self) -> float:
        self.now_s += WALL_PER_LOOP_S  # one read per turn of the server's loop
        return self.now_s


@pytest.fixture()
def rover_server(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[tuple[SitlServer, FakeWall]]:
    vehicle = SimulatedVehicle(
        VehicleConfig(VehicleKind.ROVER, load_world("terrestrial-train"), seed=0,
                      params_path=tmp_path / "params.json")
    )  # fmt: skip
    endpoints = [UdpEndpoint("ground station", ("127.0.0.1", 0), ("127.0.0.1", 9))]
    server = SitlServer(vehicle, instance=40, endpoints=endpoints, speedup=SPEEDUP)
    # Only the pacing reads the fake clock (the mission protocol keeps its own timers).
    wall = FakeWall()
    monkeypatch.setattr(server_module, "time", types.SimpleNamespace(monotonic=wall.monotonic))
    yield server, wall
    server.close()


def test_a_paced_sitl_does_not_race_to_make_up_a_stall(
    rover_server: tuple[SitlServer, FakeWall],
) -> None:
    server, wall = rover_server
    clock = server.vehicle.clock
    samples: list[tuple[float, float]] = []  # (wall, sim) at each turn of the loop
    stalled = False

    def observe() -> bool:
        nonlocal stalled
        samples.append((wall.now_s, clock.now_s))
        if not stalled and wall.now_s >= 0.5:
            stalled = True
            wall.now_s += STALL_S
        return wall.now_s >= 0.5 + STALL_S + 0.5

    server.run(should_stop=observe)
    before = [sim for w, sim in samples if w < 0.5]
    after = [(w, sim) for w, sim in samples if w > 0.5 + STALL_S]
    # Before the stall the sim keeps the pace.
    assert before[-1] == pytest.approx(0.5 * SPEEDUP, abs=0.02)
    # After it, the sim goes on at the pace from where it was: it makes up at most the
    # catch-up limit, not the stall's 10 s of sim time at whatever speed it can.
    (w0, sim0), (w1, sim1) = after[0], after[-1]
    gained = sim1 - sim0
    assert gained <= (w1 - w0) * SPEEDUP + CATCH_UP_LIMIT_S * SPEEDUP + 0.02
    assert gained >= (w1 - w0) * SPEEDUP - 0.02
