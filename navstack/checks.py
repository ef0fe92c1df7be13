"""Checks of the values a command is given, for the commands' settings objects.

Each check raises :class:`OptionError` (a ValueError) whose message names the option, what
it accepts and what it got — ``--instance must be 0-254 (system id 1-255), got -1`` — so
that ``navstack`` can print it as the command's one line. Paths are checked for what the
command will do with them: read a file, write one, or write into a directory without
overwriting an earlier run's files (unless told to).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path


class OptionError(ValueError):
    """A value a command cannot take; the message names the option and the range."""


def refuse(option: str, accepted: str, value: object) -> OptionError:
    """The error for ``option`` given ``value`` where it accepts ``accepted``."""
    return OptionError(f"{option} must be {accepted}, got {value!r}")


def at_least(option: str, value: float, low: float) -> None:
    """``value`` is at least ``low`` (and a number: NaN is refused)."""
    if not value >= low:
        raise refuse(option, f"at least {low:g}", value)


def within(option: str, value: float, low: float, high: float, accepted: str = "") -> None:
    """``low <= value <= high``."""
    if not low <= value <= high:
        raise refuse(option, accepted or f"between {low:g} and {high:g}", value)


def positive(option: str, value: float) -> None:
    """``value`` is finite and above 0."""
    if not (math.isfinite(value) and value > 0):
        raise refuse(option, "a positive number", value)


def finite(option: str, *values: float) -> None:
    """Every value is a finite number."""
    if not all(math.isfinite(v) for v in values):
        shown = values[0] if len(values) == 1 else ",".join(f"{v:g}" for v in values)
        raise refuse(option, "finite", shown)


def port(option: str, value: int) -> None:
    """A UDP or TCP port number."""
    within(option, value, 1, 65_535, "a port number (1-65535)")


def readable_file(option: str, path: Path) -> None:
    """``path`` is a file this process can read."""
    if not path.exists():
        raise OptionError(f"{option} {path}: no such file")
    if not path.is_file():
        raise OptionError(f"{option} {path}: not a file")
    if not os.access(path, os.R_OK):
        raise OptionError(f"{option} {path}: not readable")


def writable_file(option: str, path: Path) -> None:
    """``path`` can be written: not a directory, in a directory that exists."""
    if path.is_dir():
        raise OptionError(f"{option} {path}: a directory, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise OptionError(f"{option} {path}: no directory {parent}")
    if not os.access(parent, os.W_OK):
        raise OptionError(f"{option} {path}: directory {parent} is not writable")


def output_dir(option: str, path: Path, outputs: Iterable[str], force: bool) -> None:
    """``path`` can hold a command's outputs: a directory (or none yet, in a writable
    place) that holds none of ``outputs`` (glob patterns) from an earlier run, unless
    ``force``."""
    if path.exists() and not path.is_dir():
        raise OptionError(f"{option} {path}: a file, not a directory")
    existing = next((p for p in [path, *path.parents] if p.exists()), None)
    if existing is not None and not os.access(existing, os.W_OK | os.X_OK):
        raise OptionError(f"{option} {path}: {existing} is not writable")
    if force or not path.is_dir():
        return
    earlier = sorted({str(p.relative_to(path)) for pattern in outputs for p in path.glob(pattern)})
    if earlier:
        shown = ", ".join(earlier[:4]) + (", …" if len(earlier) > 4 else "")
        raise OptionError(
            f"{option} {path} holds an earlier run's files ({shown}); pass --force to "
            "overwrite them, or choose another directory"
        )


MAVLINK_URL_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
"""The network connections of pymavlink's ``mavlink_connection``: ``SCHEME:HOST:PORT``."""


def mavlink_url(option: str, url: str) -> None:
    """A pymavlink connection: ``SCHEME:HOST:PORT`` (:data:`MAVLINK_URL_SCHEMES`), or the
    path of a serial device that exists, with its baud rate as pymavlink takes it
    (``DEVICE,BAUD``) or without."""
    scheme, _, address = url.partition(":")
    if scheme in MAVLINK_URL_SCHEMES:
        host, _, port_text = address.rpartition(":")
        if host and port_text.isdigit() and 1 <= int(port_text) <= 65_535:
            return
    elif Path(url).exists():
        return
    else:
        device, _, baud = url.rpartition(",")
        if device and Path(device).exists() and baud.isdigit() and int(baud) > 0:
            return
    accepted = (
        f"{' / '.join(MAVLINK_URL_SCHEMES)}:HOST:PORT (port 1-65535) or a serial device "
        "(DEVICE or DEVICE,BAUD)"
    )
    raise refuse(option, accepted, url)
