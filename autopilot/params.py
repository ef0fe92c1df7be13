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
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any


class ParamError(ValueError):
    """A parameter value outside its declared limits, or of the wrong kind."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """What is declared about one parameter.

    Attributes:
        name: field name.
        default: default value.
        unit: SI unit, ``""`` when dimensionless.
        minimum, maximum: inclusive limits, ``None`` when unbounded.
        doc: one-line description.
    """

    name: str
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
) -> Any:
    """Declare a dataclass field as a parameter with unit, limits and description.

    Tuple defaults (vectors) are checked element-wise against the same limits.
    """
    metadata = {"unit": unit, "min": min, "max": max, "doc": doc}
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
