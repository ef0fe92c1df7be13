"""Per-step inference latency of an exported ONNX actor (onnxruntime, one thread) beside the
torch actor of its policy file (``Policy.act``, one torch thread), on the observations each
bundled policy meets flying its fast env: what ``navstack fly`` pays per control step (a
benchmark, never a test).

Both answer one observation at a time, as the controller asks; the timed rounds alternate,
so that whatever else the machine does falls on both, and each figure is the median (and
the 99th percentile) over all calls, in microseconds.

    python bench/onnx_speed.py [--calls N] [--rounds R]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime
import page
import torch

from mission.bundled import bundled_policy
from policy.onnx_export import export_onnx
from policy.onnx_policy import load_onnx_policy
from policy.policy_file import load_policy
from policy.train import make_env


def _observations(robot: str, count: int) -> list[np.ndarray]:
    policy = load_policy(bundled_policy(robot))
    env = make_env(policy.spec)
    obs, _ = env.reset(seed=0)
    seen: list[np.ndarray] = []
    while len(seen) < count:
        seen.append(obs.astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return seen


def _time_calls(act: Callable[[np.ndarray], object], observations: list[np.ndarray]) -> list[float]:
    """The wall time of each call [µs]."""
    times = []
    for obs in observations:
        start = time.perf_counter_ns()
        act(obs)
        times.append((time.perf_counter_ns() - start) / 1e3)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="observations per round")
    parser.add_argument("--rounds", type=int, default=5)
    page.add_arguments(parser)
    args = parser.parse_args()
    with page.section("onnx_speed", "ONNX actor against the torch actor, per step", args):
        race(args)


def race(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    print(f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"onnxruntime {onnxruntime.__version__}, one thread each, batch 1")  # fmt: skip
    print("| policy | torch actor median (p99) [µs] | ONNX median (p99) [µs] | torch / ONNX |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:
        for robot in ("aerial", "terrestrial"):
            policy = load_policy(bundled_policy(robot))
            path = Path(work) / f"{robot}.onnx"
            export_onnx(policy, path)
            exported = load_onnx_policy(path)
            observations = _observations(robot, args.calls)
            for obs in observations[:100]:  # warm both up
                policy.act(obs)
                exported.act(obs)
            ours: list[float] = []
            theirs: list[float] = []
            for _ in range(args.rounds):
                ours += _time_calls(policy.act, observations)
                theirs += _time_calls(exported.act, observations)
            t_med, o_med = statistics.median(ours), statistics.median(theirs)
            t_p99 = float(np.percentile(ours, 99))
            o_p99 = float(np.percentile(theirs, 99))
            print(f"| `{robot}.pt` | {t_med:.1f} ({t_p99:.1f}) | {o_med:.1f} ({o_p99:.1f}) "
                  f"| {t_med / o_med:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
