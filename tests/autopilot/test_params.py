"""Parameters: declarations with limits, and the per-vehicle registry."""

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given

from autopilot.params import (
    ParamError,
    ParameterRegistry,
    check_params,
    param,
    param_specs,
    read_param_file,
)
from tests.fuzzing import FUZZ, mutated


@dataclass(frozen=True)
class Gains:
    xy_p: float = param(0.95, unit="1/s", min=0.0, max=2.0, doc="Position gain.", name="MPC_XY_P")
    loops: int = param(3, unit="", min=1, max=10, doc="Iterations.", name="TST_LOOPS")
    enabled: bool = param(True, unit="", doc="Switch.", name="TST_EN")
    offset: tuple[float, float] = param((0.0, 0.0), unit="m", min=-1.0, max=1.0, doc="Offset.")

    def __post_init__(self) -> None:
        check_params(self)


def test_limits_are_checked_on_construction() -> None:
    with pytest.raises(ParamError, match=r"Gains.xy_p = 2.5 above its maximum 2.0 1/s"):
        Gains(xy_p=2.5)
    with pytest.raises(ParamError, match="below its minimum"):
        Gains(offset=(0.0, -3.0))
    with pytest.raises(ParamError, match="NaN"):
        Gains(xy_p=math.nan)


def test_specs_describe_each_field() -> None:
    spec = {s.name: s for s in param_specs(Gains)}["xy_p"]
    assert (spec.vehicle_name, spec.default, spec.unit, spec.minimum, spec.maximum) == (
        "MPC_XY_P",
        0.95,
        "1/s",
        0.0,
        2.0,
    )


def test_vehicle_names_must_be_px4_style() -> None:
    with pytest.raises(ValueError, match="1-16"):
        param(1.0, unit="", doc="", name="much_too_long_for_mavlink")


def test_registry_sets_validates_and_notifies() -> None:
    registry = ParameterRegistry()
    seen: list[Gains] = []
    registry.add(Gains(), seen.append)
    assert registry.names() == ["MPC_XY_P", "TST_LOOPS", "TST_EN"]
    assert registry.set("MPC_XY_P", 1.5) == 1.5
    assert registry.get(Gains).xy_p == 1.5 and seen[-1].xy_p == 1.5
    for name, bad, reason in [
        ("MPC_XY_P", 3.0, "above its maximum"),
        ("MPC_XY_P", math.inf, "finite"),
        ("TST_LOOPS", 2.5, "integer"),
        ("TST_EN", 2.0, "0 or 1"),
        ("NOPE", 1.0, "no parameter"),
    ]:
        with pytest.raises(ParamError, match=reason):
            registry.set(name, bad)
    assert registry.get(Gains).xy_p == 1.5  # refused sets changed nothing
    assert registry.set("TST_LOOPS", 4.0) == 4 and registry.kind("TST_LOOPS") is int


def test_registry_persists_per_vehicle(tmp_path: Path) -> None:
    path = tmp_path / "vehicle-1" / "params.json"
    first = ParameterRegistry(path)
    first.add(Gains())
    first.set("MPC_XY_P", 1.25)
    again = ParameterRegistry(path)
    assert again.add(Gains()).xy_p == 1.25
    other = ParameterRegistry(tmp_path / "vehicle-2" / "params.json")
    assert other.add(Gains()).xy_p == 0.95


def test_corrupt_parameter_file_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    path.write_text("{not json")
    with pytest.raises(ParamError, match="unreadable parameter file"):
        ParameterRegistry(path)


# ---------------------------------------------------------------------------- fuzz

PARAM_FILE = json.dumps(
    {"COM_OF_LOSS_T": 1.5, "MPC_XY_P": 0.9, "GF_ACTION": 1, "GF_PREDICT": 0}, indent=1
)


@FUZZ
@given(mutated(PARAM_FILE))
def test_fuzz_mutated_parameter_files_load_or_are_refused(text: str) -> None:
    """A mutated parameter file is refused (ParamError, naming the file), or every value
    the copter's firmware takes from it is within its limits."""
    from autopilot.firmware import CopterFirmware
    from autopilot.geodesy import GeoReference
    from sitl.clock import SimClock

    with tempfile.TemporaryDirectory() as work:
        path = Path(work) / "params.json"
        path.write_text(text)
        try:
            stored = read_param_file(path)
            registry = CopterFirmware(SimClock(), GeoReference(), path).registry
        except ParamError as exc:
            assert str(exc).startswith(f"{path}: ")
            return
    for name, value in stored.items():
        if name in registry:
            spec = registry.spec(name)
            assert spec.minimum is None or registry.value(name) >= spec.minimum
            assert spec.maximum is None or registry.value(name) <= spec.maximum
            assert registry.value(name) == registry.kind(name)(value)
