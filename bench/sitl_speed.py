"""SITL throughput and latency, measured in one run (a benchmark, never a test).

Prints, for copter and rover with the whole stack (physics, sensors, EKF, control,
commander, MAVLink services and both of `navstack sitl`'s UDP links) at ``--speedup
max``, the real-time factor and its ratio to the bare physics model measured alongside;
then the COMMAND_LONG -> COMMAND_ACK
round trip to a `navstack sitl` process on loopback, against a bare pymavlink echo
between two processes (the floor any MAVLink vehicle in Python could reach here).

    python bench/sitl_speed.py [--seconds S] [--pings N]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time

os.environ["MAVLINK20"] = "1"

import numpy as np
from pymavlink import mavutil

from autopilot.hardware import MotorCommands, WheelCommands
from autopilot.modes import VehicleKind
from sitl.clock import SimClock
from sitl.multirotor import Multirotor
from sitl.rover import Rover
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


def stack_rtf(kind: VehicleKind, sim_seconds: float) -> float:
    """The vehicle armed and holding, served at max speed on the two links of `navstack
    sitl` (ground station and offboard API), each to a peer socket that listens and never
    reads (the kernel drops what overflows it, as UDP does for a slow peer)."""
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
        vehicle.commander.arm()
        if kind is VehicleKind.COPTER:
            vehicle.commander.takeoff(2.0)
        start = time.perf_counter()
        server.run(sim_seconds)
        return sim_seconds / (time.perf_counter() - start)
    finally:
        server.close()
        for peer in peers:
            peer.close()


ECHO = """
import os, sys
os.environ["MAVLINK20"] = "1"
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim time per vehicle")
    parser.add_argument("--pings", type=int, default=200)
    args = parser.parse_args()
    for kind in VehicleKind:
        full, bare = stack_rtf(kind, args.seconds), physics_rtf(kind, args.seconds)
        print(
            f"{kind.value:6s} full stack at max speed: {full:6.1f}x real time "
            f"(physics alone {bare:6.1f}x, ratio {full / bare:4.2f})"
        )
    with tempfile.TemporaryDirectory() as workdir:
        sitl = sitl_round_trip(args.pings, workdir)
    echo = echo_round_trip(args.pings)
    print(f"COMMAND_LONG -> COMMAND_ACK, navstack sitl:  {describe(sitl)}")
    print(f"COMMAND_LONG -> COMMAND_ACK, pymavlink echo: {describe(echo)}")
    print(f"round-trip ratio sitl / echo: {statistics.median(sitl) / statistics.median(echo):.2f}")


if __name__ == "__main__":
    main()
