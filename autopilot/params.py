"""Parameters declared beside the code that uses them.

A component's tunables are a frozen dataclass whose fields are declared with
:func:`param`: default, unit, limits and a description live on the field itself, so the
code, its documentation and (later) the MAVLink PARAM protocol read one source. An
instance checks its own limits on construction; an out-of-range value raises
:class:`ParamError` naming the parameter, the value and the allowed range.

Example::

    @dataclass(frozen=True)
    class ImuParams:
        rate_hz: float = param(250.0, unit="Hz", min=50.0, max=1000.0, doc="Sample rate.")

        def __post_init__(self) -> None:
            check_params(self)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

_VEHICLE_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")


class ParamError(ValueError):
    """A parameter value outside its declared limits, or of the wrong kind."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """What is declared about one parameter.

    Attributes:
        name: field name.
        vehicle_name: the vehicle-parameter name (e.g. ``MPC_XY_P``), ``None`` for a
            tunable that is not exposed as a vehicle parameter.
        default: default value.
        unit: SI unit, ``""`` when dimensionless.
        minimum, maximum: inclusive limits, ``None`` when unbounded.
        doc: one-line description.
    """

    name: str
    vehicle_name: str | None
    default: Any
    unit: str
    minimum: float | None
    maximum: float | None
    doc: str


def param(
    default: Any,
    *,
    unit: str,
    doc: str,
    min: float | None = None,
    max: float | None = None,
    name: str | None = None,
) -> Any:
    """Declare a dataclass field as a parameter with unit, limits and description.

    Tuple defaults (vectors) are checked element-wise against the same limits. ``name``
    makes the field a vehicle parameter (see :class:`ParameterRegistry`); those must be
    a single int, float or bool.
    """
    if name is not None:
        if not _VEHICLE_NAME.fullmatch(name):
            raise ValueError(f"vehicle parameter name {name!r}: 1-16 of A-Z, 0-9, _")
        if isinstance(default, tuple):
            raise TypeError(f"vehicle parameter {name} must be a scalar")
    metadata = {"unit": unit, "min": min, "max": max, "doc": doc, "name": name}
    if isinstance(default, list | dict):
        raise TypeError("parameter defaults must be immutable (use a tuple)")
    return dataclasses.field(default=default, metadata=metadata)


def param_specs(obj_or_cls: Any) -> list[ParamSpec]:
    """The declared parameters of a parameter dataclass (class or instance)."""
    specs = []
    for f in dataclasses.fields(obj_or_cls):
        if "unit" not in f.metadata:
            continue
        specs.append(
            ParamSpec(
                name=f.name,
                vehicle_name=f.metadata["name"],
                default=f.default,
                unit=f.metadata["unit"],
                minimum=f.metadata["min"],
                maximum=f.metadata["max"],
                doc=f.metadata["doc"],
            )
        )
    return specs


def _values(value: Any) -> Iterable[Any]:
    return value if isinstance(value, tuple) else (value,)


def check_params(obj: Any) -> None:
    """Raise :class:`ParamError` if any declared parameter of ``obj`` is out of range."""
    owner = type(obj).__name__
    for spec in param_specs(obj):
        value = getattr(obj, spec.name)
        for element in _values(value):
            if isinstance(element, bool) or not isinstance(element, int | float):
                continue
            where = f"{owner}.{spec.name} = {value!r}"
            if math.isnan(element):
                raise ParamError(f"{where}: NaN is not a valid value")
            if spec.minimum is not None and element < spec.minimum:
                raise ParamError(f"{where} below its minimum {spec.minimum} {spec.unit}".rstrip())
            if spec.maximum is not None and element > spec.maximum:
                raise ParamError(f"{where} above its maximum {spec.maximum} {spec.unit}".rstrip())


def read_param_file(path: Path) -> dict[str, float]:
    """The values a parameter file stores: a JSON object of parameter names and finite
    numbers. Raises :class:`ParamError` naming the file, and the entry, if it is not one."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ParamError(f"{path}: unreadable parameter file: {exc}") from None
    if not isinstance(data, dict):
        raise ParamError(
            f"{path}: a parameter file is a JSON object of names and numbers, "
            f"not a {type(data).__name__}"
        )
    values: dict[str, float] = {}
    for name, value in data.items():
        try:
            number = float(value) if isinstance(value, int | float) else math.nan
        except OverflowError:  # an integer beyond any float
            number = math.inf
        if isinstance(value, bool) or not math.isfinite(number):
            raise ParamError(f"{path}: {name}: expected a finite number, got {value!r}")
        values[name] = number
    return values


_Group = TypeVar("_Group")


@dataclass(slots=True)
class _Entry:
    spec: ParamSpec
    kind: type
    group: type


class ParameterRegistry:
    """All vehicle parameters of one vehicle, by name, in a stable order.

    Components hand their parameter dataclass instances to :meth:`add` with a callback
    that installs a changed instance; :meth:`set` validates a new value against the
    declaration, builds the changed instance (which re-checks every limit), and only
    then installs it, so a refused set changes nothing. With a ``path``, every accepted
    set is written atomically to that JSON file and values found there are applied when
    a group is added: parameters persist per vehicle instance.
    """

    def __init__(self, path: Path | None = None) -> None:
        self._path = path
        self._entries: dict[str, _Entry] = {}
        self._groups: dict[type, Any] = {}
        self._listeners: dict[type, Callable[[Any], None]] = {}
        self._stored: dict[str, float] = {}
        if path is not None and path.exists():
            self._stored = read_param_file(path)

    def add(self, group: _Group, on_change: Callable[[_Group], None] | None = None) -> _Group:
        """Register a parameter group; returns it with stored values applied."""
        cls = type(group)
        if cls in self._groups:
            raise ValueError(f"{cls.__name__} is already registered")
        for spec in param_specs(group):
            if spec.vehicle_name is None:
                continue
            if spec.vehicle_name in self._entries:
                raise ValueError(f"vehicle parameter {spec.vehicle_name} declared twice")
            kind = type(spec.default)
            self._entries[spec.vehicle_name] = _Entry(spec, kind, cls)
        self._groups[cls] = group
        if on_change is not None:
            self._listeners[cls] = on_change
        for name, value in self._stored.items():
            entry = self._entries.get(name)
            if entry is not None and entry.group is cls:
                try:
                    self._install(entry, value, persist=False)
                except ParamError as exc:
                    raise ParamError(f"{self._path}: {exc}") from None
        installed: _Group = self._groups[cls]
        return installed

    def get(self, cls: type[_Group]) -> _Group:
        """The current instance of a registered group."""
        group: _Group = self._groups[cls]
        return group

    def __len__(self) -> int:
        return len(self._entries)

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def names(self) -> list[str]:
        """Parameter names in index order (the PARAM protocol's param_index)."""
        return list(self._entries)

    def spec(self, name: str) -> ParamSpec:
        """The declaration of a parameter."""
        return self._entry(name).spec

    def kind(self, name: str) -> type:
        """The Python type of a parameter's value: int, float or bool."""
        return self._entry(name).kind

    def value(self, name: str) -> float | int | bool:
        entry = self._entry(name)
        value: float | int | bool = getattr(self._groups[entry.group], entry.spec.name)
        return value

    def set(self, name: str, value: float) -> float | int | bool:
        """Set a parameter; raises :class:`ParamError` (and changes nothing) if refused."""
        return self._install(self._entry(name), value, persist=True)

    def _entry(self, name: str) -> _Entry:
        try:
            return self._entries[name]
        except KeyError:
            raise ParamError(f"no parameter named {name!r}") from None

    def _install(self, entry: _Entry, value: float, *, persist: bool) -> float | int | bool:
        spec = entry.spec
        if not math.isfinite(value):
            raise ParamError(f"{spec.vehicle_name} = {value!r}: not a finite number")
        typed: float | int | bool
        if entry.kind is bool:
            if value not in (0, 1):
                raise ParamError(f"{spec.vehicle_name} = {value!r}: must be 0 or 1")
            typed = bool(value)
        elif entry.kind is int:
            if value != int(value):
                raise ParamError(f"{spec.vehicle_name} = {value!r}: must be an integer")
            typed = int(value)
        else:
            typed = float(value)
        try:
            changed = dataclasses.replace(self._groups[entry.group], **{spec.name: typed})
        except ParamError as exc:
            raise ParamError(f"{spec.vehicle_name}: {exc}") from None
        self._groups[entry.group] = changed
        listener = self._listeners.get(entry.group)
        if listener is not None:
            listener(changed)
        if persist and self._path is not None:
            self._persist()
        return typed

    def _persist(self) -> None:
        assert self._path is not None
        # Values stored for groups not registered yet are kept, not dropped.
        changed = dict(self._stored)
        for name, entry in self._entries.items():
            if self.value(name) == entry.spec.default:
                changed.pop(name, None)
            else:
                changed[name] = float(self.value(name))
        self._stored = changed
        self._path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self._path.parent, prefix=self._path.name, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(changed, f, indent=1, sort_keys=True)
        os.replace(tmp, self._path)
