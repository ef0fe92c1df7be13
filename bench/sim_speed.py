"""Simulator throughput, measured in one run (a benchmark, never a test).

Prints the real-time factor of the copter FDM and of the rover, each stepped at its
physics rate with its motors commanded, and the LIDAR ray throughput of the numpy
caster against pybullet's ``rayTestBatch`` on the same rays, with their ratio.

    python bench/sim_speed.py [--seconds S] [--rays N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import page

from autopilot.hardware import MotorCommands, WheelCommands
from autopilot.rotation import dcm_from_quat, quat_from_euler
from sitl.clock import SimClock
from sitl.geometry import BulletGeometry, NumpyGeometry
from sitl.lidar import AERIAL_LIDAR, Lidar
from sitl.multirotor import Multirotor
from sitl.rover import Rover
from sitl.world import load_world


def copter_rtf(sim_seconds: float) -> float:
    clock = SimClock()
    copter = Multirotor(clock=clock)
    copter.set_motor_commands(MotorCommands(np.full(4, copter.hover_throttle * 1.05)))
    steps = round(sim_seconds * 500)
    start = time.perf_counter()
    for _ in range(steps):
        copter.step()
    return clock.now_s / (time.perf_counter() - start)


def rover_rtf(sim_seconds: float) -> float:
    clock = SimClock()
    rover = Rover(clock=clock, world=load_world("terrestrial-train"))
    rover.reset(np.array([-1.8, -1.8, 0.0]), 0.0)
    rover.set_wheel_commands(WheelCommands(5.0, 4.0))  # a gentle right-hand circle
    steps = round(sim_seconds * 500)
    start = time.perf_counter()
    for _ in range(steps):
        rover.step()
    return clock.now_s / (time.perf_counter() - start)


def ray_rates(n_vehicles: int) -> tuple[float, float]:
    """Rays per second of each engine for aerial LIDAR scans of ``n_vehicles`` poses."""
    world = load_world("aerial-train")
    rng = np.random.default_rng(0)
    positions = np.column_stack(
        [rng.uniform(-4.5, 4.5, (n_vehicles, 2)), -rng.uniform(0.5, 4.0, n_vehicles)]
    )
    rotations = np.stack(
        [dcm_from_quat(quat_from_euler(0.0, 0.0, yaw)) for yaw in rng.uniform(-3, 3, n_vehicles)]
    )
    rates = []
    for engine in (NumpyGeometry(world), BulletGeometry(world)):
        lidar = Lidar(AERIAL_LIDAR, engine, np.random.default_rng(0))
        lidar.scan(positions, rotations)  # warm up
        repeats, start = 0, time.perf_counter()
        while time.perf_counter() - start < 1.0:
            lidar.scan(positions, rotations)
            repeats += 1
        rates.append(repeats * n_vehicles * AERIAL_LIDAR.beams / (time.perf_counter() - start))
    return rates[0], rates[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time per vehicle")
    page.add_arguments(parser)
    args = parser.parse_args()
    with page.section("sim_speed", "Simulator throughput", args):
        print_rates(args.seconds)


def print_rates(seconds: float) -> None:
    print(f"copter FDM (JSBSim, 500 Hz):  {copter_rtf(seconds):8.0f}x real time")
    print(f"rover (500 Hz):               {rover_rtf(seconds):8.0f}x real time")
    for n in (1, 256):
        ours, bullet = ray_rates(n)
        print(
            f"LIDAR rays/s, {n:3d} x 20 beams: numpy {ours:11,.0f}  pybullet {bullet:11,.0f}"
            f"  ratio {ours / bullet:5.2f}"
        )


if __name__ == "__main__":
    main()
