"""Typed reads from JSON or TOML values (``.plan``, goal-list and scenario files), each
failure a :class:`~mission.files.items.MissionFileError` (or the reader's own error)
naming the file and the field path (``mission.items[2].params[6]``, ``goal[1].north``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from mission.files.items import MissionFileError


class Fields:
    """Typed reads from JSON or TOML values, each failure naming the file and field path.

    ``error`` is the exception raised, :class:`MissionFileError` for mission files (the
    scenario files of :mod:`mission.scenarios` raise their own)."""

    def __init__(self, source: str, error: type[ValueError] = MissionFileError) -> None:
        self.source = source
        self._error = error

    def error(self, where: str, reason: str) -> ValueError:
        return self._error(f"{self.source}: {where or 'top level'}: {reason}")

    def table(self, value: Any, where: str) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.error(where, f"expected an object/table, got {type(value).__name__}")
        return value

    def get(self, table: Mapping[str, Any], key: str, where: str) -> Any:
        if key not in table:
            raise self.error(join(where, key), "missing")
        return table[key]

    def integer(self, value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(where, f"expected an integer, got {value!r}")
        return value

    def flag(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.error(where, f"expected true or false, got {value!r}")
        return value

    def number(self, value: Any, where: str, *, null: bool = False) -> float:
        if value is None and null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = "a number or null" if null else "a number"
            raise self.error(where, f"expected {kind}, got {value!r}")
        if not math.isfinite(value):
            raise self.error(where, f"must be finite, got {value!r}")
        return float(value)

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.error(where, f"expected a string, got {value!r}")
        return value

    def array(self, value: Any, where: str, length: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.error(where, f"expected an array, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(where, f"expected {length} values, got {len(value)}")
        return value

    def goal(self, value: Any, where: str) -> tuple[Mapping[str, Any], float, float]:
        """A ``[[goal]]`` table of ``north``, ``east`` and ``up`` [m]: the table, its north
        and its east [m]. ``up`` is left to the caller, whose vehicle says whether it is
        needed."""
        goal = self.table(value, where)
        self.reject_unknown(goal, {"north", "east", "up"}, where)
        north = self.number(self.get(goal, "north", where), f"{where}.north")
        east = self.number(self.get(goal, "east", where), f"{where}.east")
        return goal, north, east

    def reject_unknown(self, table: Mapping[str, Any], known: set[str], where: str) -> None:
        unknown = sorted(set(table) - known)
        if unknown:
            known_list = ", ".join(sorted(known))
            raise self.error(join(where, unknown[0]), f"unknown field (known: {known_list})")


def join(where: str, key: str) -> str:
    """The field path of ``key`` inside ``where`` (``mission.items[2]`` + ``params``)."""
    return f"{where}.{key}" if where else key
