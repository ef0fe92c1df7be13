"""Environment throughput, measured in one run (a benchmark: printed, never asserted).

For each task and N in (1, 64, 256): env-steps per second of the fast batched env
(:class:`policy.fast_env.FastNavVectorEnv`) and of its peer measured beside it, Gymnasium's
``SyncVectorEnv`` of N single fast envs (:class:`policy.envs.AerialNavEnv` /
``TerrestrialNavEnv``), with their ratio. Both take the same seeded random actions and
autoreset on the next step.

    python bench/env_speed.py [--seconds S]

Each row of the table is one :class:`Row`; a further fidelity level adds a function that
returns its rows and one line in :func:`main`. The full-fidelity rows step one in-process
vehicle (physics, sensors, EKF, controllers; episode resets with their takeoff included)
and are measured for at least 5 s.
"""

from __future__ import annotations

import argparse
import functools
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import page
from gymnasium.vector import AutoresetMode

from policy.envs import AerialNavEnv, TerrestrialNavEnv
from policy.fast_env import FastNavVectorEnv
from policy.tasks import TASKS, Robot

ROBOTS: tuple[Robot, ...] = ("aerial", "terrestrial")
SIZES = (1, 64, 256)


@dataclass(frozen=True)
class Row:
    """One line of the table: what was measured, its rate and its peer's (if any)."""

    label: str
    rate: float
    peer_label: str = ""
    peer_rate: float = float("nan")


def steps_per_second(env: Any, num_envs: int, robot: Robot, seconds: float) -> float:
    """Env-steps/s of a vector env stepped with seeded random actions for ``seconds``."""
    low, high = TASKS[robot].action_bounds()
    rng = np.random.default_rng(0)
    actions = rng.uniform(low, high, (64, num_envs, len(low))).astype(np.float32)
    env.reset(seed=0)
    for k in range(3):  # warm up
        env.step(actions[k])
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for k in range(8):
            env.step(actions[(steps + k) % len(actions)])
        steps += 8
    return steps * num_envs / elapsed


def single_env(robot: Robot) -> type[AerialNavEnv] | type[TerrestrialNavEnv]:
    return AerialNavEnv if robot == "aerial" else TerrestrialNavEnv


def fast_rates(seconds: float) -> list[Row]:
    """The fast env against SyncVectorEnv of N single fast envs, per task and N."""
    rows = []
    for robot in ROBOTS:
        for n in SIZES:
            fast = steps_per_second(FastNavVectorEnv(robot, n), n, robot, seconds)
            sync = gym.vector.SyncVectorEnv(
                [single_env(robot)] * n, autoreset_mode=AutoresetMode.NEXT_STEP
            )
            peer = steps_per_second(sync, n, robot, seconds)
            rows.append(Row(f"fast {robot:11s} N={n:3d}", fast, "SyncVectorEnv", peer))
    return rows


def full_rates(seconds: float) -> list[Row]:
    """The full-fidelity env (episode resets included), against the fast env at N = 1;
    the label gives its real-time factor (sim seconds per wall second)."""
    rows = []
    for robot in ROBOTS:
        full = gym.vector.SyncVectorEnv(
            [functools.partial(single_env(robot), fidelity="full")],
            autoreset_mode=AutoresetMode.NEXT_STEP,
        )
        rate = steps_per_second(full, 1, robot, seconds)
        peer = steps_per_second(FastNavVectorEnv(robot, 1), 1, robot, seconds)
        realtime = rate * TASKS[robot].control_period_s
        rows.append(Row(f"full {robot:11s} ({realtime:3.0f}x rt)", rate, "fast N=1", peer))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    page.add_arguments(parser)
    args = parser.parse_args()
    with page.section("env_speed", "Environment steps per second", args):
        print_rates(args.seconds)


def print_rates(seconds: float) -> None:
    rows: list[Row] = []
    rows += fast_rates(seconds)
    rows += full_rates(max(seconds, 5.0))
    print(f"{'':26s} {'env-steps/s':>12s}   {'peer':13s} {'env-steps/s':>12s}  ratio")
    for row in rows:
        peer = ""
        if row.peer_label:
            ratio = row.rate / row.peer_rate
            peer = f"{row.peer_label:13s} {row.peer_rate:12,.0f}  {ratio:5.1f}x"
        print(f"{row.label:26s} {row.rate:12,.0f}   {peer}")


if __name__ == "__main__":
    main()
