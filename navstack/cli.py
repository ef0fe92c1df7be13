"""The `navstack` command."""

import argparse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="navstack")
    parser.parse_args(argv)
    return 0
