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
