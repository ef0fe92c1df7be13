"""The bundled policies over a bad link: SITL episodes of ``navstack eval --fidelity sitl``
with the offboard link through :class:`mission.impairment.ImpairedLink`, one-way delay
0 / 50 / 150 ms (with a uniform jitter of a fifth of it) and loss 0 / 5 / 20 % each way, in
vehicle time (the proxy's wall-clock delays divided by the SITL's speed-up). A benchmark,
never a test: it prints the markdown table of docs/mission.md.

Each cell flies the same first episodes of the fixed list (seed 0) in its own SITL. An
episode that does not reach its goal ended in one of three ways: a collision (the LIDAR
below the task's threshold, or a crash the vehicle reported), a time-out (the task's step
limit), or a safe stop — the vehicle's own failsafe (PX4's offboard loss: HOLD) or the
controller's (a command never answered, obstacle information lost), the vehicle left
holding or landing.

    python bench/link_impairment.py [--episodes N] [--speedup S] [--robots aerial,terrestrial]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mission.bundled import bundled_policy
from mission.impairment import Impairment
from mission.sitl_eval import evaluate_in_sitl
from policy.policy_file import load_policy

DELAYS_MS = (0, 50, 150)
LOSSES = (0.0, 0.05, 0.20)
WORLDS = {"aerial": "aerial-unknown", "terrestrial": "terrestrial-unknown"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--speedup", type=float, default=4.0)
    parser.add_argument("--robots", default="terrestrial,aerial")
    parser.add_argument("--seed", type=int, default=0, help="seeds the link's draws")
    args = parser.parse_args()
    stops: list[str] = []
    print(f"{args.episodes} episodes per cell, SITL at {args.speedup:g}x, jitter = delay / 5")
    print()
    print("| policy | world | delay [ms] | loss | success | collisions | time-outs "
          "| safe stops | wall [s] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for robot in args.robots.split(","):
        policy = load_policy(bundled_policy(robot))
        world = WORLDS[robot]
        for delay_ms in DELAYS_MS:
            for loss in LOSSES:
                link = Impairment(
                    delay_s=delay_ms / 1e3, jitter_s=delay_ms / 5e3, loss=loss, seed=args.seed
                )
                start = time.monotonic()
                cell = f"{robot}, {delay_ms} ms, {loss:.0%}"

                def note(line: str, cell: str = cell) -> None:
                    if ": failsafe in" in line:
                        stops.append(f"{cell}: {line.split(': ', 1)[1]}")

                with tempfile.TemporaryDirectory() as work:
                    report, _ = evaluate_in_sitl(
                        policy, world, args.episodes, 0, Path(work), speedup=args.speedup,
                        say=note, impairment=link,
                    )  # fmt: skip
                print(
                    f"| `{robot}.pt` | `{world}` | {delay_ms} | {loss:.0%} "
                    f"| {report.successes}/{report.episodes} | {report.collisions} "
                    f"| {report.timeouts} | {report.failsafes} "
                    f"| {time.monotonic() - start:.0f} |",
                    flush=True,
                )

    print()
    print("Safe stops, why:")
    for stop in stops:
        print(f"- {stop}")


if __name__ == "__main__":
    main()
