"""SITL throughput and latency, measured in one run (a benchmark, never a test).

Prints, for copter and rover with the whole stack (physics, sensors, EKF, control,
commander, MAVLink services and both of `navstack sitl`'s UDP links) at ``--speedup
max``, the real-time factor and its ratio to the bare physics model measured alongside;
then the COMMAND_LONG -> COMMAND_ACK round trip to a `navstack sitl` process on loopback,
against a bare pymavlink echo between two processes (the floor any MAVLink vehicle in
Python could reach here). ``--breakdown`` then runs each vehicle once more with its parts
timed (:data:`PARTS`) and prints what each costs per second of sim time, and once more
under cProfile to count the Python calls a sim second takes: a figure the machine's load
does not move, from which follows what the targets (:data:`TARGETS`) leave per call beside
the physics alone. From that profile it also counts the calls no Python of the stack's can
make cheaper (:data:`FIXED_CALLS`), times each alone, and prints the floor they make with
the physics, what each target leaves above it, and how much faster the rest would have to
run.

The real-time factors are the medians of ``--runs`` runs (each alternating the stack and
the physics, after a short run that is not counted); beside them stands the stack's CPU
time per sim second, which on a machine shared with other work says what one core of its
own would give. ``--write-docs`` puts the figures in this benchmark's section of
docs/benchmarks.md (:mod:`page`).

    python bench/sitl_speed.py [--seconds S] [--runs N] [--pings N] [--breakdown] [--write-docs]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import itertools
import pstats
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import autopilot.mavlink  # noqa: F401  (first: it selects MAVLink 2 before pymavlink loads)

# isort: split
import numpy as np
import page
from filterpy.kalman import ExtendedKalmanFilter
from pymavlink import mavutil

from autopilot.estimation.core import DelayedHorizonFilter
from autopilot.firmware import Firmware
from autopilot.hardware import MotorCommands, WheelCommands
from autopilot.modes import VehicleKind
from sitl.airframes import Airframe
from sitl.clock import SimClock
from sitl.multirotor import Multirotor
from sitl.rover import Rover
from sitl.sensors import Gps, Imu
from sitl.server import SitlServer, UdpEndpoint
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

WORLDS = {VehicleKind.COPTER: "aerial-train", VehicleKind.ROVER: "terrestrial-train"}


def physics_rtf(kind: VehicleKind, sim_seconds: float) -> float:
    clock = SimClock()
    if kind is VehicleKind.COPTER:
        copter = Multirotor(clock=clock)
        copter.set_motor_commands(MotorCommands(np.full(4, copter.hover_throttle)))
        step, sample = copter.step, copter.sample
    else:
        rover = Rover(clock=clock, world=load_world(WORLDS[kind]))
        rover.reset(np.array([-1.8, -1.8, 0.0]), 0.0)
        rover.set_wheel_commands(WheelCommands(5.0, 4.0))
        step, sample = rover.step, rover.sample
    start = time.perf_counter()
    for _ in range(round(sim_seconds * 500)):
        step()
        sample()  # the full stack reads the truth (in plain floats) every step too
    return sim_seconds / (time.perf_counter() - start)


@dataclass
class Served:
    """A served vehicle and the two peer sockets its links send to."""

    server: SitlServer
    peers: list[socket.socket]

    def frames(self) -> list[bytes]:
        """The datagrams the peers' sockets hold (the first the kernel kept of those sent)."""
        frames = []
        for peer in self.peers:
            peer.setblocking(False)
            with contextlib.suppress(BlockingIOError):
                while True:
                    frames.append(peer.recv(65536))
        return frames


@contextlib.contextmanager
def served_vehicle(kind: VehicleKind) -> Iterator[Served]:
    """The vehicle armed and holding (the copter taking off to 2 m), served at max speed on
    the two links of `navstack sitl` (ground station and offboard API), each to a peer
    socket that listens and never reads (the kernel drops what overflows it, as UDP does
    for a slow peer)."""
    vehicle = SimulatedVehicle(VehicleConfig(kind, load_world(WORLDS[kind]), seed=0))
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for peer in peers:
        peer.bind(("127.0.0.1", 0))
    endpoints = [
        UdpEndpoint(name, ("127.0.0.1", 0), peer.getsockname())
        for name, peer in zip(("ground station", "offboard API"), peers, strict=True)
    ]
    server = SitlServer(vehicle, instance=30, endpoints=endpoints, speedup=None)
    try:
        server.run(3.0)  # the estimator aligns
        vehicle.firmware.commander.arm()
        if kind is VehicleKind.COPTER:
            vehicle.firmware.commander.takeoff(2.0)
        yield Served(server, peers)
    finally:
        server.close()
        for peer in peers:
            peer.close()


def stack_rtf(kind: VehicleKind, sim_seconds: float) -> tuple[float, float]:
    """The full stack's real-time factor, and its CPU time per sim second [ms]."""
    with served_vehicle(kind) as served:
        start, cpu_start = time.perf_counter(), time.process_time()
        served.server.run(sim_seconds)
        cpu = time.process_time() - cpu_start
        return sim_seconds / (time.perf_counter() - start), cpu / sim_seconds * 1e3


PARTS: dict[str, list[tuple[type, str]]] = {
    "control (cascade or guidance, commander)": [(Firmware, "control")],
    "estimator prediction": [(DelayedHorizonFilter, "predict")],
    "physics step": [(Multirotor, "step"), (Rover, "step")],
    "truth read": [(Multirotor, "sample"), (Rover, "sample")],
    "IMU and GPS polls": [(Imu, "poll"), (Gps, "poll")],
    "slow sensors": [(Airframe, "_poll_slow_sensors")],
    "MAVLink service tick": [(SitlServer, "_tick")],
}
"""What a sim second is split into; what else the vehicle's step does (collision test,
GPS fusion, the battery) is its rest, and what the server does outside the step and the tick its
loop."""


@contextlib.contextmanager
def timing(parts: dict[str, list[tuple[type, str]]]) -> Iterator[dict[str, float]]:
    """Wall time spent in each part's methods [s] while the block runs (each wrapped in a
    timer, which adds its own fraction of a microsecond per call)."""
    totals = dict.fromkeys(parts, 0.0)
    originals = [(cls, name, cls.__dict__[name]) for methods in parts.values()
                 for cls, name in methods]  # fmt: skip

    def timed(method: Callable[..., Any], label: str) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                totals[label] += time.perf_counter() - start

        return wrapper

    for label, methods in parts.items():
        for cls, name in methods:
            setattr(cls, name, timed(cls.__dict__[name], label))
    try:
        yield totals
    finally:
        for cls, name, method in originals:
            setattr(cls, name, method)


def breakdown(kind: VehicleKind, sim_seconds: float) -> tuple[float, dict[str, float]]:
    """The real-time factor of a run with its parts timed, and where a sim second of it
    goes [ms of one core] (printed too)."""
    parts: dict[str, list[tuple[type, str]]] = {
        **PARTS,
        "vehicle step": [(SimulatedVehicle, "step")],
    }
    with served_vehicle(kind) as served, timing(parts) as totals:
        start = time.perf_counter()
        served.server.run(sim_seconds)
        wall = time.perf_counter() - start
    step = totals.pop("vehicle step")
    nested = sum(t for label, t in totals.items() if label != "MAVLink service tick")
    totals["rest of the vehicle step"] = step - nested
    totals["the server's loop"] = wall - step - totals["MAVLink service tick"]
    totals["total"] = wall
    ms = {label: seconds / sim_seconds * 1e3 for label, seconds in totals.items()}
    print(f"{kind.value}: where a sim second goes at {sim_seconds / wall:.1f}x real time")
    for label, part_ms in ms.items():
        print(f"  {label:42s} {part_ms:6.2f} ms")
    return sim_seconds / wall, ms


TARGETS = {VehicleKind.COPTER: 100.0, VehicleKind.ROVER: 200.0}
"""The real-time factors asked of the whole stack (ArduPilot's C++ SITL runs its autotests
at about 100x)."""


FIXED_CALLS = {
    "datagrams sent": ("~", "<method 'sendto' of '_socket.socket' objects>"),
    "link polls": ("~", "<built-in method select.select>"),
    "filterpy predictions": ("filterpy/kalman/EKF.py", "predict"),
}
"""What the stack calls that its Python cannot make cheaper: the kernel's UDP send of each
telemetry frame (one datagram a frame, as PX4 sends), the server's poll of its links, and
filterpy's EKF prediction (the issue keeps filterpy as the filter); each as the end of its
file's path and its name in cProfile's statistics ("~" is the file of C functions)."""


@dataclass
class CallCounts:
    """One profiled run of the whole stack, per sim second."""

    total: float
    """Python calls (and calls of C functions from Python), counted by cProfile: a count
    that, unlike a time, does not depend on the machine's load."""
    fixed: dict[str, float]
    """The calls of :data:`FIXED_CALLS`."""
    frames: list[bytes]
    """Datagrams the links sent (those the peers' sockets kept)."""
    filter_state: tuple[Any, Any, Any]
    """The estimator's F, P and Q at the end of the run, for its predictions timed alone."""


def profiled_calls(kind: VehicleKind, sim_seconds: float) -> CallCounts:
    """Count the calls of ``sim_seconds`` of the whole stack under cProfile."""
    with served_vehicle(kind) as served:
        served.frames()  # drop what the start sent: keep the frames of the profiled run
        profile = cProfile.Profile()
        profile.enable()
        served.server.run(sim_seconds)
        profile.disable()
        kf = served.server.vehicle.firmware.ekf._kf
        filter_state = (kf.F.copy(), kf.P.copy(), kf.Q.copy())
        frames = served.frames()
    stats = pstats.Stats(profile)
    entries = stats.stats.items()  # type: ignore[attr-defined]
    fixed = {
        label: sum(entry[1] for (path, _, name), entry in entries
                   if path.endswith(file) and name == function) / sim_seconds
        for label, (file, function) in FIXED_CALLS.items()
    }  # fmt: skip
    total = float(stats.total_calls) / sim_seconds  # type: ignore[attr-defined]
    return CallCounts(total, fixed, frames, filter_state)


class _PredictionOnly(ExtendedKalmanFilter):
    """filterpy's EKF with no motion model of its own: its ``predict`` is its covariance
    step and copies, the part of a prediction that is filterpy's."""

    def predict_x(self, u: Any = 0) -> None:
        pass


def per_call_us(call: Callable[[], object], calls: int = 20_000) -> float:
    """The fastest of five runs of ``calls`` calls, per call [µs], less what calling an
    empty function costs (the timing's own wrapper)."""

    def fastest(function: Callable[[], object]) -> float:
        return min(timeit.repeat(function, number=calls, repeat=5)) / calls * 1e6

    return fastest(call) - fastest(lambda: None)


def fixed_costs(counts: CallCounts) -> dict[str, tuple[float, float]]:
    """Each of :data:`FIXED_CALLS` timed alone, here and now: (calls per sim second, µs a
    call), with the run's own frames (sent to a peer that never reads, as in the run) and
    the run's own filter matrices."""
    sender, peer = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        peer.bind(("127.0.0.1", 0))
        address = peer.getsockname()
        frames = itertools.cycle(counts.frames or [bytes(40)])
        polled = [sender, peer]
        F, P, Q = counts.filter_state
        kf = _PredictionOnly(dim_x=len(P), dim_z=1)
        kf.F, kf.P, kf.Q = F, P, Q

        def predict() -> None:
            kf.P = P  # each call from the same covariance, as the stack's are near it
            kf.predict()

        per_call = {
            "datagrams sent": per_call_us(lambda: sender.sendto(next(frames), address)),
            "link polls": per_call_us(lambda: select.select(polled, [], [], 0.0)),
            "filterpy predictions": per_call_us(predict, calls=2_000),
        }
    finally:
        sender.close()
        peer.close()
    return {label: (counts.fixed[label], per_call[label]) for label in FIXED_CALLS}


def sim_second_costs(
    kind: VehicleKind, runs: list[tuple[float, float, float]]
) -> tuple[float, float, float]:
    """What a sim second costs [ms of one core]: the whole stack (the median of the runs'
    CPU times), the physics alone (of their real-time factors), and what the target allows."""
    cpu_ms = statistics.median(run[1] for run in runs)
    physics_ms = 1e3 / statistics.median(run[2] for run in runs)
    return cpu_ms, physics_ms, 1e3 / TARGETS[kind]


def budget_table(
    speeds: dict[VehicleKind, list[tuple[float, float, float]]],
    calls: dict[VehicleKind, CallCounts],
) -> str:
    """Markdown: per vehicle, what a sim second costs, in CPU time (the median of the runs)
    and in calls, and what its target leaves for those calls beside the physics."""
    lines = [
        "| vehicle | CPU per sim second [ms] | calls per sim second | per call [µs] "
        "| target [x] | target [ms per sim second] | of it the physics alone [ms] "
        "| left per call at these calls [µs] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind, runs in speeds.items():
        cpu_ms, physics_ms, target_ms = sim_second_costs(kind, runs)
        total = calls[kind].total
        left_us = (target_ms - physics_ms) * 1e3 / total
        lines.append(
            f"| {kind.value} | {cpu_ms:.1f} | {total:,.0f} "
            f"| {cpu_ms * 1e3 / total:.2f} | {TARGETS[kind]:.0f} | {target_ms:.1f} "
            f"| {physics_ms:.1f} | {left_us:.3f} |"
        )
    return "\n".join(lines)


def floor_table(
    speeds: dict[VehicleKind, list[tuple[float, float, float]]],
    costs: dict[VehicleKind, dict[str, tuple[float, float]]],
) -> str:
    """Markdown: per vehicle, the floor no Python of the stack's can lower (the physics
    alone and :data:`FIXED_CALLS`, each call timed alone), what the target leaves above it,
    and how much faster the rest of the stack would have to run."""
    lines = [
        "| vehicle | target [ms per sim second] | physics alone [ms] | "
        + " | ".join(f"{label} [calls × µs]" for label in FIXED_CALLS)
        + " | floor [ms] | left above it [ms] | the rest [ms] | the rest faster by |",
        "|---|---|---|" + "---|" * len(FIXED_CALLS) + "---|---|---|---|",
    ]
    for kind, runs in speeds.items():
        cpu_ms, physics_ms, target_ms = sim_second_costs(kind, runs)
        fixed_ms = {label: n * us * 1e-3 for label, (n, us) in costs[kind].items()}
        floor_ms = physics_ms + sum(fixed_ms.values())
        left_ms, rest_ms = target_ms - floor_ms, cpu_ms - floor_ms
        cells = " | ".join(
            f"{n:.0f} × {us:.2f} = {fixed_ms[label]:.2f} ms"
            for label, (n, us) in costs[kind].items()
        )
        faster = f"{rest_ms / left_ms:.0f}x" if left_ms > 0 else "no time is left"
        lines.append(
            f"| {kind.value} | {target_ms:.1f} | {physics_ms:.1f} | {cells} | {floor_ms:.1f} "
            f"| {left_ms:.1f} | {rest_ms:.1f} | {faster} |"
        )
    return "\n".join(lines)


ECHO = """
import autopilot.mavlink  # MAVLink 2, as the vehicle
from pymavlink import mavutil
link = mavutil.mavlink_connection("udpin:127.0.0.1:{port}", source_system=1)
while True:
    msg = link.recv_match(type="COMMAND_LONG", blocking=True)
    link.mav.command_ack_send(msg.command, 0)
"""


def ping(link: mavutil.mavfile, pings: int) -> list[float]:
    """Round-trip times of COMMAND_LONG (REQUEST_MESSAGE HOME_POSITION) to its ACK [s]."""
    times = []
    for _ in range(pings):
        start = time.perf_counter()
        link.mav.command_long_send(link.target_system, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
        if link.recv_match(type="COMMAND_ACK", blocking=True, timeout=2) is not None:
            times.append(time.perf_counter() - start)
    return times


def sitl_round_trip(pings: int, workdir: str) -> list[float]:
    listen = 24650
    sitl = subprocess.Popen(
        [sys.executable, "-m", "navstack", "sitl", "--instance", "31", "--gcs-port",
         str(listen), "--offboard-port", "24651", "--params", f"{workdir}/params.json"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{listen}", source_system=255)
    try:
        link.wait_heartbeat(timeout=30)
        return ping(link, pings)
    finally:
        link.close()
        sitl.terminate()
        sitl.wait()


def echo_round_trip(pings: int) -> list[float]:
    port = 24660
    echo = subprocess.Popen([sys.executable, "-c", ECHO.format(port=port)])
    link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    link.target_system = 1
    try:
        time.sleep(1.0)  # the echo process starts listening
        return ping(link, pings)
    finally:
        link.close()
        echo.terminate()
        echo.wait()


def describe(times: list[float]) -> str:
    ms = sorted(t * 1e3 for t in times)
    return f"median {statistics.median(ms):6.2f} ms, p95 {ms[int(0.95 * len(ms))]:6.2f} ms"


def speed_table(speeds: dict[VehicleKind, list[tuple[float, float, float]]]) -> str:
    """Markdown: per vehicle the median and the runs of (full stack, CPU ms, physics)."""
    lines = [
        "| vehicle | full stack [x real time] | runs | CPU per sim second [ms] "
        "| physics alone [x] | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for kind, runs in speeds.items():
        full, cpu, bare = (statistics.median(column) for column in zip(*runs, strict=True))
        each = ", ".join(f"{run[0]:.1f}" for run in runs)
        lines.append(
            f"| {kind.value} | **{full:.1f}** | {each} | {cpu:.1f} ({1e3 / cpu:.0f}x on a core "
            f"of its own) | {bare:.1f} | {full / bare:.2f} |"
        )
    return "\n".join(lines)


def breakdown_table(parts: dict[VehicleKind, tuple[float, dict[str, float]]]) -> str:
    """Markdown: ms of one core per sim second, by part (rows) and vehicle (columns)."""
    kinds = list(parts)
    lines = [
        "| part | " + " | ".join(f"{k.value} ({parts[k][0]:.1f}x) [ms]" for k in kinds) + " |",
        "|---|" + "---|" * len(kinds),
    ]
    for label in parts[kinds[0]][1]:
        row = " | ".join(f"{parts[k][1][label]:.2f}" for k in kinds)
        lines.append(f"| {label} | {row} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim time per vehicle")
    parser.add_argument("--runs", type=int, default=3, help="runs per vehicle (median)")
    parser.add_argument("--pings", type=int, default=200)
    parser.add_argument(
        "--breakdown", action="store_true",
        help="then time each part of the stack in a further run per vehicle",
    )  # fmt: skip
    page.add_arguments(parser)
    args = parser.parse_args()
    header = page.facts()
    speeds: dict[VehicleKind, list[tuple[float, float, float]]] = {}
    for kind in VehicleKind:
        speeds[kind] = []
        stack_rtf(kind, 1.0)  # not counted: loads the compiled kernels, as any process does once
        for _ in range(args.runs):
            full, cpu_ms = stack_rtf(kind, args.seconds)
            bare = physics_rtf(kind, args.seconds)
            speeds[kind].append((full, cpu_ms, bare))
            print(
                f"{kind.value:6s} full stack at max speed: {full:6.1f}x real time, "
                f"{cpu_ms:5.1f} ms CPU per sim second "
                f"(physics alone {bare:6.1f}x, ratio {full / bare:4.2f})"
            )
    with tempfile.TemporaryDirectory() as workdir:
        sitl = sitl_round_trip(args.pings, workdir)
    echo = echo_round_trip(args.pings)
    round_trips = [
        f"COMMAND_LONG -> COMMAND_ACK, navstack sitl:  {describe(sitl)}",
        f"COMMAND_LONG -> COMMAND_ACK, pymavlink echo: {describe(echo)}",
        f"round-trip ratio sitl / echo: {statistics.median(sitl) / statistics.median(echo):.2f}",
    ]
    print("\n".join(round_trips))
    parts = {kind: breakdown(kind, args.seconds) for kind in VehicleKind} if args.breakdown else {}
    budget = ""
    if parts:
        calls = {kind: profiled_calls(kind, args.seconds) for kind in VehicleKind}
        costs = {kind: fixed_costs(calls[kind]) for kind in VehicleKind}
        budget = budget_table(speeds, calls)
        floor = floor_table(speeds, costs)
        print(budget, floor, sep="\n\n")
    if args.write_docs:
        body = [
            f"The whole stack at `--speedup max`, {args.seconds:g} s of sim time per run, "
            f"median of {args.runs} runs:",
            speed_table(speeds),
            "Round trip on loopback:\n\n" + "\n".join(f"    {line}" for line in round_trips),
        ]
        if parts:
            body += ["Where a sim second goes (one more run per vehicle, parts timed):"]
            body += [breakdown_table(parts)]
            body += [
                "What the targets leave (calls counted by cProfile in one more run per "
                "vehicle; the physics alone from the runs above):",
                budget,
                "The floor under each target: the physics alone, and the calls of the stack "
                "that no Python of its own can make cheaper (the kernel's send of each UDP "
                "datagram, the poll of the links, filterpy's prediction), counted in that "
                "profiled run and each timed alone after it:",
                floor,
            ]
        page.write_section("sitl_speed", "SITL speed", "\n\n".join(body), args, header)


if __name__ == "__main__":
    main()
