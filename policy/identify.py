"""Identify the fast copter model's time constants from the full simulated stack.

Flies :class:`sitl.vehicle.SimulatedVehicle` (copter, physics + sensors + EKF + control,
``lidar_engine="numpy"``) in aerial-train: power on at (−3, 0) facing north, take off to
2 m, switch to OFFBOARD and apply three steps of body-frame setpoints from rest — forward
speed, climb rate, yaw rate — each at the aerial action's largest magnitude. A first-order
lag ``y(t) = y0 + (y_cmd − y0)(1 − exp(−t/τ))`` is fitted to each truth response by least
squares over a grid of τ.

Run as ``python -m policy.identify``; it prints the fitted :class:`VehicleModel`.
The rover is not identified yet (its model keeps the placeholder constants).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from autopilot.modes import FlightMode, VehicleKind
from autopilot.rotation import euler_from_quat
from autopilot.setpoints import TrajectorySetpoint
from policy.fast_env import VehicleModel
from policy.tasks import AERIAL
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

COMMAND_PERIOD_S = 0.02
"""Offboard setpoint period, the commander's [s]."""

TAU_GRID_S = np.linspace(0.01, 2.0, 400)
"""Candidate time constants [s]."""


def fit_first_order(
    t_s: NDArray[np.float64], y: NDArray[np.float64], y0: float, command: float
) -> float:
    """Least-squares τ [s] of a unit-gain first-order response from ``y0`` at t = 0 to
    ``command``, sampled as ``y`` at times ``t_s`` after the step."""
    model = y0 + (command - y0) * (1.0 - np.exp(-t_s[None, :] / TAU_GRID_S[:, None]))
    errors = np.sum((model - y[None, :]) ** 2, axis=1)
    return float(TAU_GRID_S[int(np.argmin(errors))])


def _hovering_copter(seed: int) -> SimulatedVehicle:
    world = load_world(AERIAL.default_world)
    config = VehicleConfig(
        VehicleKind.COPTER, world, seed=seed, start_ned=(-3.0, 0.0), lidar_engine="numpy"
    )
    vehicle = SimulatedVehicle(config)
    vehicle.run(3.0)  # the estimator aligns at rest
    if not (vehicle.commander.arm().accepted and vehicle.commander.takeoff(2.0).accepted):
        raise RuntimeError("the copter refused to arm or take off")
    vehicle.run(6.0)
    hold = TrajectorySetpoint(velocity=(0.0, 0.0, 0.0), frame="body")
    _stream(vehicle, hold, 1.0)
    if not vehicle.commander.set_mode(FlightMode.OFFBOARD).accepted:
        raise RuntimeError("the copter refused OFFBOARD")
    _stream(vehicle, hold, 2.0)
    return vehicle


def _stream(
    vehicle: SimulatedVehicle, setpoint: TrajectorySetpoint, seconds: float
) -> NDArray[np.float64]:
    """Send ``setpoint`` for ``seconds``; rows of (t [s], forward [m/s], climb [m/s],
    yaw rate [rad/s]) from ground truth after each command period."""
    rows = []
    for k in range(round(seconds / COMMAND_PERIOD_S)):
        vehicle.commander.offboard_setpoint(setpoint, vehicle.clock.now_us)
        vehicle.run(COMMAND_PERIOD_S)
        truth = vehicle.truth
        yaw = euler_from_quat(truth.quaternion)[2]
        v = truth.velocity_ned
        forward = v[0] * math.cos(yaw) + v[1] * math.sin(yaw)
        rows.append([(k + 1) * COMMAND_PERIOD_S, forward, -v[2], truth.angular_velocity_frd[2]])
    return np.array(rows)


def identify_copter(seed: int = 1) -> VehicleModel:
    """Fit the aerial :class:`VehicleModel` (see the module docstring)."""
    speed, climb = AERIAL.action_high[0], AERIAL.action_high[1]
    yaw_rate = AERIAL.action_high[2] / AERIAL.control_period_s
    hold = TrajectorySetpoint(velocity=(0.0, 0.0, 0.0), frame="body")
    steps = [
        (TrajectorySetpoint(velocity=(speed, 0.0, 0.0), frame="body"), 1, speed),
        (TrajectorySetpoint(velocity=(0.0, 0.0, -climb), frame="body"), 2, climb),
        (dataclasses.replace(hold, yaw_rate_rad_s=yaw_rate), 3, yaw_rate),
    ]
    taus = []
    for setpoint, column, command in steps:
        vehicle = _hovering_copter(seed)
        before = float(_stream(vehicle, hold, COMMAND_PERIOD_S)[-1, column])
        response = _stream(vehicle, setpoint, 3.0)
        if vehicle.collided or vehicle.commander.mode is not FlightMode.OFFBOARD:
            raise RuntimeError(f"step {column} left OFFBOARD or collided")
        taus.append(fit_first_order(response[:, 0], response[:, column], before, command))
    return VehicleModel(tau_speed_s=taus[0], tau_climb_s=taus[1], tau_yaw_rate_s=taus[2])


if __name__ == "__main__":
    print(identify_copter())
