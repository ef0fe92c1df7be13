"""Each compiled kernel gives the same bits as its own source run by the interpreter.

The interpreted source is what runs where numba cannot be installed, so these tests hold
the two paths equal; the SITL fingerprints (``bench/fingerprint.py``) hold the whole stack.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.compiled import NUMBA, interpreted
from autopilot.control.mixer import allocate, mix, thrust_to_command
from autopilot.control.multirotor.attitude import attitude_from_thrust, attitude_rates
from autopilot.control.multirotor.low_pass import low_pass_factor
from autopilot.control.multirotor.rate import rate_pid
from autopilot.estimation.copter_strapdown import strapdown_step
from autopilot.rotation import Quat, Vec3, quat_conjugate, quat_product

finite = st.floats(-20.0, 20.0, allow_nan=False)
torque = st.floats(-1.5, 1.5, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
flags = st.tuples(st.booleans(), st.booleans(), st.booleans())


@st.composite
def unit_quaternions(draw: st.DrawFn) -> Quat:
    w, x, y, z = (draw(st.floats(-1.0, 1.0, allow_nan=False)) for _ in range(4))
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n < 1e-3:
        return (1.0, 0.0, 0.0, 0.0)
    return (w / n, x / n, y / n, z / n)


def same_bits(compiled: object, source: object) -> bool:
    """Equal to the last bit, through nested tuples and arrays."""
    if isinstance(compiled, tuple | list | np.ndarray):
        assert isinstance(source, tuple | list | np.ndarray)
        return len(compiled) == len(source) and all(
            same_bits(a, b) for a, b in zip(compiled, source, strict=True)
        )
    if isinstance(compiled, bool | np.bool_):
        return bool(compiled) == bool(source)
    assert isinstance(compiled, float | np.floating) and isinstance(source, float | np.floating)
    return np.float64(compiled).tobytes() == np.float64(source).tobytes()


def check(kernel: Callable[..., object], *args: object) -> None:
    assert same_bits(kernel(*args), interpreted(kernel)(*args))


def test_the_kernels_are_compiled() -> None:
    """numba is a dependency: the tests below compare machine code with the interpreter."""
    assert NUMBA
    assert interpreted(allocate) is not allocate


@settings(max_examples=300, deadline=None)
@given(torque, torque, torque, st.floats(-0.2, 1.2, allow_nan=False), st.floats(0.0, 1.0))
def test_mixer(roll: float, pitch: float, yaw: float, thrust: float, factor: float) -> None:
    check(allocate, roll, pitch, yaw, thrust)
    check(mix, roll, pitch, yaw, thrust, factor)
    check(thrust_to_command, thrust, factor)


@settings(max_examples=300, deadline=None)
@given(vec3, st.floats(-4.0, 4.0, allow_nan=False), unit_quaternions(), unit_quaternions())
def test_attitude(thrust: Vec3, yaw: float, q: Quat, q_sp: Quat) -> None:
    check(attitude_from_thrust, thrust, yaw)
    gains = (6.5, 6.5, 2.8 / 0.4, 0.4, 3.8, 3.8, 3.5)
    check(attitude_rates, q, q_sp, yaw, gains)
    check(quat_product, q, q_sp)
    check(quat_conjugate, q)


def test_attitude_of_a_reversed_thrust() -> None:
    """The branches of an exactly reversed thrust, and of no thrust at all."""
    gains = (6.5, 6.5, 7.0, 0.4, 3.8, 3.8, 3.5)
    check(attitude_rates, (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), 0.0, gains)
    check(attitude_rates, (0.0, 0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), 0.3, gains)
    check(attitude_from_thrust, (0.0, 0.0, 0.0), 1.0)
    check(attitude_from_thrust, (0.0, 0.0, 9.81), -2.0)


@settings(max_examples=300, deadline=None)
@given(vec3, vec3, vec3, vec3, vec3, st.booleans(), st.booleans(), flags, flags)
def test_rate_pid(
    integral: Vec3,
    accel: Vec3,
    rates_prev: Vec3,
    rates: Vec3,
    rates_sp: Vec3,
    differentiate: bool,
    landed: bool,
    saturated_positive: tuple[bool, bool, bool],
    saturated_negative: tuple[bool, bool, bool],
) -> None:
    gains = ((0.15, 0.2, 0.003, 0.3), (0.15, 0.2, 0.003, 0.3), (0.2, 0.1, 0.0, 0.3))
    for cutoff_hz in (0.0, 30.0):
        check(
            rate_pid, gains, cutoff_hz, integral, accel, rates_prev, differentiate, 0.004,
            rates, rates_sp, landed, saturated_positive, saturated_negative,
        )  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(unit_quaternions(), vec3, vec3, st.booleans(), vec3, vec3, vec3, vec3)
def test_strapdown_step(
    q: Quat,
    rate0: Vec3,
    accel0: Vec3,
    has_accel0: bool,
    velocity: Vec3,
    position: Vec3,
    rate: Vec3,
    force: Vec3,
) -> None:
    for dt in (0.004, 0.0):  # a sample interval, and a repeated time stamp
        check(strapdown_step, q, rate0, accel0, has_accel0, velocity, position, rate, force, dt)
    tiny = (1e-9, -2e-9, 3e-9)  # the small-angle series of the rotation
    check(strapdown_step, q, tiny, accel0, has_accel0, velocity, position, tiny, force, 0.004)


@pytest.mark.parametrize("cutoff_hz", [0.0, 1.0, 30.0, 1000.0])
def test_low_pass_factor(cutoff_hz: float) -> None:
    check(low_pass_factor, cutoff_hz, 0.004)
