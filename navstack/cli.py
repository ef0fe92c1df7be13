"""The `navstack` command: one entry point, one subcommand per job.

Each subcommand parses its arguments here and calls into the package that owns the
work, so this file stays a table of contents.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from sitl.world import WorldError, load_world, world_names

Handler = Callable[[argparse.Namespace], int]


def _worlds_list(args: argparse.Namespace) -> int:
    for name in world_names():
        world = load_world(name)
        print(f"{name:22s} {world.robot:12s} {world.description}")
    return 0


def _worlds_show(args: argparse.Namespace) -> int:
    from sitl.plot import world_picture

    world = load_world(args.name)
    print(world.to_toml(), end="")
    if args.png:
        world_picture(world, args.png, pairs=args.pairs, seed=args.seed)
        print(f"# picture written to {args.png}")
    return 0


def _simcheck(args: argparse.Namespace) -> int:
    from sitl.simcheck import run_simcheck

    return run_simcheck(seed=args.seed)


def _speedup(text: str) -> float | None:
    if text == "max":
        return None
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError("speedup must be positive or 'max'")
    return value


def _pair(text: str) -> tuple[float, float]:
    try:
        north, east = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("expected N,E") from None
    return north, east


def _home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("expected LAT,LON,ALT") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"{text}: latitude or longitude out of range")
    return lat, lon, alt


def _sitl(args: argparse.Namespace) -> int:
    from sitl.server import run_sitl

    return run_sitl(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="navstack",
        description="MAVLink drone and rover stack with a TD3 (η-delayed) offboard policy.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    worlds = commands.add_parser("worlds", help="list and draw the arenas")
    worlds_commands = worlds.add_subparsers(dest="worlds_command", required=True)
    listing = worlds_commands.add_parser("list", help="the shipped worlds")
    listing.set_defaults(handler=_worlds_list)
    show = worlds_commands.add_parser("show", help="print a world file, optionally draw it")
    show.add_argument("name", help="a shipped world's name or a world file's path")
    show.add_argument("--png", type=Path, help="write a top-down picture here")
    show.add_argument("--pairs", type=int, default=12, help="start/goal pairs to draw")
    show.add_argument("--seed", type=int, default=0, help="seed for the start/goal sample")
    show.set_defaults(handler=_worlds_show)

    sitl = commands.add_parser(
        "sitl", help="run a simulated vehicle that speaks MAVLink 2 like PX4 SITL"
    )
    sitl.add_argument("--vehicle", choices=("copter", "rover"), default="copter")
    sitl.add_argument("--world", default=None, help="world name or file (default per vehicle)")
    sitl.add_argument("--instance", type=int, default=0, help="PX4 instance: sysid I+1, ports")
    sitl.add_argument(
        "--speedup", type=_speedup, default=1.0, help="sim seconds per wall second, or 'max'"
    )
    sitl.add_argument("--home", type=_home, help="LAT,LON,ALT of the local origin")
    sitl.add_argument("--seed", type=int, default=0)
    sitl.add_argument("--start", type=_pair, help="N,E start position in the world [m]")
    sitl.add_argument("--signing-key", type=Path, help="32 raw bytes or 64 hex characters")
    sitl.add_argument("--tlog", type=Path, help="log every frame to this .tlog")
    sitl.add_argument("--tcp-port", type=int, help="also serve TCP here (e.g. 5760)")
    sitl.add_argument("--gcs-port", type=int, help="ground-station port (default 14550)")
    sitl.add_argument("--offboard-port", type=int, help="offboard port (default 14540+I)")
    sitl.add_argument("--host", default="127.0.0.1", help="address to bind and send to")
    sitl.add_argument("--params", type=Path, help="parameter file (default per instance)")
    sitl.add_argument("--ground-truth", action="store_true", help="stream SIM_STATE")
    sitl.add_argument("--duration", type=float, help="stop after this much sim time [s]")
    sitl.set_defaults(handler=_sitl)

    simcheck = commands.add_parser(
        "simcheck", help="a short open-loop copter flight and rover drive in the simulator"
    )
    simcheck.add_argument("--seed", type=int, default=0)
    simcheck.set_defaults(handler=_simcheck)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except WorldError as exc:
        print(f"navstack: {exc}", file=sys.stderr)
        return 2
