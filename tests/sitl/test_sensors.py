"""Simulated sensors: noise statistics, rates, GPS latency, fault injection, determinism."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from autopilot.geodesy import GeoReference
from autopilot.hardware import GpsFixType, GpsSample, MagSample
from autopilot.params import ParamError
from autopilot.rotation import dcm_from_quat, quat_from_euler
from sitl.sensors import (
    NO_FIX_POSITION_ACCURACY_M,
    WHITE_GPS,
    Barometer,
    BaroParams,
    FaultWindow,
    Gps,
    GpsParams,
    Imu,
    ImuParams,
    MagFailure,
    Magnetometer,
    MagParams,
    WheelEncoderParams,
    WheelEncoders,
    isa_pressure_altitude_m,
    isa_pressure_pa,
    isa_temperature_c,
)
from sitl.state import VehicleState

G = 9.80665
LEVEL = (1.0, 0.0, 0.0, 0.0)
PHYSICS_STEP_US = 2000  # 500 Hz
GEO = GeoReference()
N_SAMPLES = 10_000


def make_state(
    time_us: int,
    position: Any = (0.0, 0.0, 0.0),
    velocity: Any = (0.0, 0.0, 0.0),
    quaternion: Any = LEVEL,
    angular_velocity: Any = (0.0, 0.0, 0.0),
    specific_force: Any = (0.0, 0.0, -G),
) -> VehicleState:
    """A truth state; the defaults are at rest, level, at the origin."""
    return VehicleState(
        time_us=time_us,
        position_ned=np.array(position, dtype=np.float64),
        velocity_ned=np.array(velocity, dtype=np.float64),
        quaternion=np.array(quaternion, dtype=np.float64),
        angular_velocity_frd=np.array(angular_velocity, dtype=np.float64),
        specific_force_frd=np.array(specific_force, dtype=np.float64),
        on_ground=False,
    )


def moving_state(time_us: int, start: Any, velocity: Any) -> VehicleState:
    """Constant velocity from ``start`` at time 0."""
    v = np.array(velocity, dtype=np.float64)
    return make_state(time_us, position=np.array(start) + v * (time_us * 1e-6), velocity=v)


def times(duration_s: float, step_us: int = PHYSICS_STEP_US) -> Iterator[int]:
    """Physics step times over ``[0, duration_s)``."""
    return iter(range(0, round(duration_s * 1e6), step_us))


def relative_error(measured: float, expected: float) -> float:
    return abs(measured - expected) / expected


def values(sample: Any) -> list[float]:
    """Every number in a sample, for exact comparison."""
    out: list[float] = []
    for field in dataclasses.fields(sample):
        out.extend(np.atleast_1d(np.asarray(getattr(sample, field.name), dtype=float)).tolist())
    return out


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# --- shared machinery -------------------------------------------------------------------


def test_fault_window_is_half_open() -> None:
    window = FaultWindow(1000, 500)
    assert not window.contains(999)
    assert window.contains(1000)
    assert window.contains(1499)
    assert not window.contains(1500)
    forever = FaultWindow(1000)
    assert not forever.contains(999)
    assert forever.contains(10**12)


@pytest.mark.parametrize("start_us, duration_us", [(-1, 10), (0, 0), (0, -5)])
def test_fault_window_rejects_bad_spans(start_us: int, duration_us: int) -> None:
    with pytest.raises(ValueError):
        FaultWindow(start_us, duration_us)


def test_sample_rates_with_physics_at_500_hz() -> None:
    imu = Imu(ImuParams(), rng(1))
    gps = Gps(GpsParams(), rng(2), GEO)
    baro = Barometer(BaroParams(), rng(3), GEO)
    mag = Magnetometer(MagParams(), rng(4))
    wheels = WheelEncoders(WheelEncoderParams(), rng(5))
    stamps: dict[str, list[int]] = {name: [] for name in ("imu", "gps", "baro", "mag", "wheels")}
    for t in times(10.0):
        state = moving_state(t, (0.0, 0.0, -10.0), (1.0, 0.0, 0.0))
        for name, sample in (
            ("imu", imu.poll(state)),
            ("gps", gps.poll(state)),
            ("baro", baro.poll(state)),
            ("mag", mag.poll(state)),
            ("wheels", wheels.poll(t, 0.001 * t, 0.002 * t)),
        ):
            if sample is not None:
                stamps[name].append(sample.time_us)
    expected = {"imu": 250, "gps": 5, "baro": 50, "mag": 50, "wheels": 50}
    for name, rate_hz in expected.items():
        assert len(stamps[name]) == 10 * rate_hz, name
        assert set(np.diff(stamps[name]).tolist()) == {1_000_000 // rate_hz}, name
        assert stamps[name][0] == 0, name


# --- IMU --------------------------------------------------------------------------------


def imu_run(imu: Imu, state: VehicleState, n: int) -> tuple[np.ndarray, ...]:
    """Accel, gyro and the true biases of ``n`` samples taken at the IMU's own rate."""
    period = round(1e6 / imu.params.rate_hz)
    accel, gyro, accel_bias, gyro_bias = (np.empty((n, 3)) for _ in range(4))
    for k in range(n):
        sample = imu.poll(dataclasses.replace(state, time_us=k * period))
        assert sample is not None
        accel[k], gyro[k] = sample.accel_frd, sample.gyro_frd
        accel_bias[k], gyro_bias[k] = imu.accel_bias, imu.gyro_bias
    return accel, gyro, accel_bias, gyro_bias


def test_imu_white_noise_sigma_and_mean_at_rest() -> None:
    params = ImuParams(gyro_turn_on_bias_sigma=0.01, accel_turn_on_bias_sigma=0.2)
    rate = np.array([0.1, -0.2, 0.3])
    accel, gyro, accel_bias, gyro_bias = imu_run(
        Imu(params, rng(7)), make_state(0, angular_velocity=rate), N_SAMPLES
    )
    accel_noise = accel - accel_bias - np.array([0.0, 0.0, -G])
    gyro_noise = gyro - gyro_bias - rate
    accel_sigma = params.accel_noise_density * math.sqrt(params.rate_hz)
    gyro_sigma = params.gyro_noise_density * math.sqrt(params.rate_hz)
    for axis in range(3):
        assert relative_error(accel_noise[:, axis].std(), accel_sigma) < 0.1
        assert relative_error(gyro_noise[:, axis].std(), gyro_sigma) < 0.1
    assert np.all(np.abs(accel_noise.mean(axis=0)) < 4 * accel_sigma / math.sqrt(N_SAMPLES))
    assert np.all(np.abs(gyro_noise.mean(axis=0)) < 4 * gyro_sigma / math.sqrt(N_SAMPLES))


def test_imu_reads_truth_plus_bias() -> None:
    params = ImuParams(
        gyro_noise_density=0.0,
        accel_noise_density=0.0,
        gyro_turn_on_bias_sigma=0.01,
        accel_turn_on_bias_sigma=0.2,
    )
    imu = Imu(params, rng(3))
    turn_on = imu.accel_bias
    assert np.all(turn_on != 0.0)
    state = make_state(0, angular_velocity=(0.5, 0.0, -1.0), specific_force=(1.0, 2.0, -9.0))
    accel, gyro, accel_bias, gyro_bias = imu_run(imu, state, 100)
    assert np.array_equal(accel, state.specific_force_frd + accel_bias)
    assert np.array_equal(gyro, state.angular_velocity_frd + gyro_bias)
    assert np.all(np.abs(accel_bias[0] - turn_on) < 0.01)


def test_imu_bias_random_walk_increments() -> None:
    params = ImuParams()
    _, _, accel_bias, gyro_bias = imu_run(Imu(params, rng(11)), make_state(0), N_SAMPLES)
    dt = 1.0 / params.rate_hz
    for bias, density in (
        (accel_bias, params.accel_bias_random_walk),
        (gyro_bias, params.gyro_bias_random_walk),
    ):
        steps = np.diff(bias, axis=0)
        for axis in range(3):
            assert relative_error(steps[:, axis].std(), density * math.sqrt(dt)) < 0.1


def test_imu_turn_on_bias_sigma_across_power_ons() -> None:
    params = ImuParams(gyro_turn_on_bias_sigma=0.0087, accel_turn_on_bias_sigma=0.196)
    imus = [Imu(params, rng(seed)) for seed in range(400)]
    accel = np.array([imu.accel_bias for imu in imus])
    gyro = np.array([imu.gyro_bias for imu in imus])
    assert relative_error(accel.std(), 0.196) < 0.1
    assert relative_error(gyro.std(), 0.0087) < 0.1


# --- GPS --------------------------------------------------------------------------------


def gps_ned(sample: GpsSample) -> np.ndarray:
    return GEO.to_ned(sample.lat_deg, sample.lon_deg, sample.alt_m)


QUIET_GPS = GpsParams(
    horizontal_sigma_m=0.0,
    vertical_sigma_m=0.0,
    velocity_sigma_mps=0.0,
    horizontal_drift_sigma_m=0.0,
    vertical_drift_sigma_m=0.0,
)


def test_white_gps_noise_sigma_and_reported_accuracy() -> None:
    """The white-noise receiver: independent errors at EKF2's default σ."""
    params = WHITE_GPS
    gps = Gps(params, rng(5), GEO)
    truth = np.array([12.0, -30.0, -25.0])
    period = round(1e6 / params.rate_hz)
    positions: list[np.ndarray] = []
    velocities: list[np.ndarray] = []
    k = 0
    while len(positions) < N_SAMPLES:
        sample = gps.poll(make_state(k * period, position=truth))
        k += 1
        assert sample is not None
        if sample.fix_type != GpsFixType.FIX_3D:
            continue
        positions.append(gps_ned(sample))
        velocities.append(sample.vel_ned)
        assert sample.eph_m == params.horizontal_sigma_m
        assert sample.epv_m == params.vertical_sigma_m
        assert sample.speed_accuracy_mps == params.velocity_sigma_mps
        assert sample.satellites == params.satellites
    position_error = np.array(positions) - truth
    velocity_error = np.array(velocities)
    sigmas = (params.horizontal_sigma_m, params.horizontal_sigma_m, params.vertical_sigma_m)
    for axis, sigma in enumerate(sigmas):
        assert relative_error(position_error[:, axis].std(), sigma) < 0.1
        assert abs(position_error[:, axis].mean()) < 4 * sigma / math.sqrt(N_SAMPLES)
        assert relative_error(velocity_error[:, axis].std(), params.velocity_sigma_mps) < 0.1
        # White: consecutive errors are uncorrelated.
        e = position_error[:, axis] - position_error[:, axis].mean()
        assert abs(np.mean(e[1:] * e[:-1]) / np.var(e)) < 4 / math.sqrt(N_SAMPLES)


def _static_gps_errors(params: GpsParams, seed: int, seconds: float) -> tuple[np.ndarray, ...]:
    """Position and velocity errors of a receiver at rest, and its reported accuracies."""
    gps = Gps(params, rng(seed), GEO)
    truth = np.array([12.0, -30.0, -25.0])
    period = round(1e6 / params.rate_hz)
    positions, velocities, accuracies = [], [], []
    for k in range(round(seconds * params.rate_hz)):
        sample = gps.poll(make_state(k * period, position=truth))
        assert sample is not None
        if sample.fix_type != GpsFixType.FIX_3D:
            continue
        positions.append(gps_ned(sample) - truth)
        velocities.append(sample.vel_ned)
        accuracies.append((sample.eph_m, sample.epv_m, sample.speed_accuracy_mps))
    return np.array(positions), np.array(velocities), np.array(accuracies)


def test_default_gps_error_wanders_slowly_with_small_white_noise() -> None:
    """The default receiver: a Gauss-Markov position error (σ 0.25 / 0.375 m, τ 300 s) from
    zero at power-on, with centimetres of white noise on top, white Doppler velocity, and
    its total σ reported."""
    params = GpsParams()
    tau, rate = params.drift_correlation_s, params.rate_hz
    drift = np.array([params.horizontal_drift_sigma_m] * 2 + [params.vertical_drift_sigma_m])
    white = np.array([params.horizontal_sigma_m] * 2 + [params.vertical_sigma_m])
    # Over many receivers (seeds), the error after t grows as the Gauss-Markov process's
    # σ·√(1 − exp(−2t/τ)) from zero, plus the white noise.
    first, last = [], []
    for seed in range(400):
        position, _, accuracy = _static_gps_errors(params, seed, 60.2)
        first.append(position[0])
        last.append(position[-1])
        assert accuracy[0] == pytest.approx(
            [params.horizontal_accuracy_m, params.vertical_accuracy_m, params.velocity_sigma_mps]
        )
    t_first, t_last = 0.2, (len(position) + 0) / rate
    for errors, t in ((np.array(first), t_first), (np.array(last), t_last)):
        expected = np.sqrt(drift**2 * (1 - math.exp(-2 * t / tau)) + white**2)
        assert np.all(np.abs(errors.std(axis=0) / expected - 1.0) < 0.12)
    assert np.all(np.sqrt(drift**2 * (1 - math.exp(-2 * 10 / tau)) + white**2) < 0.12)
    # One long run: white velocity noise, and position steps of a few centimetres.
    position, velocity, _ = _static_gps_errors(params, 1000, 200.0)
    for axis in range(3):
        assert relative_error(velocity[:, axis].std(), params.velocity_sigma_mps) < 0.1
    steps = np.diff(position, axis=0)
    assert np.all(np.abs(steps.std(axis=0) / (math.sqrt(2) * white) - 1.0) < 0.15)


def test_gps_drift_keeps_evolving_through_a_fix_loss() -> None:
    """Faults leave the wandering error (and every later draw) as without them."""
    faulty, clean = Gps(GpsParams(), rng(3), GEO), Gps(GpsParams(), rng(3), GEO)
    faulty.inject_fix_loss(1_000_000, 2_000_000)
    gps_run(faulty)
    gps_run(clean)
    np.testing.assert_array_equal(faulty.drift_m, clean.drift_m)


@pytest.mark.parametrize("step_us", [PHYSICS_STEP_US, 100])
@pytest.mark.parametrize("delay_s", [0.110, 0.111])
def test_gps_reports_truth_from_delay_earlier(step_us: int, delay_s: float) -> None:
    # 111 ms is not a multiple of the 2 ms step, so the receiver must interpolate; the
    # 10 kHz physics needs more history rows than the receiver starts with.
    gps = Gps(dataclasses.replace(QUIET_GPS, delay_s=delay_s), rng(0), GEO)
    start, velocity = np.array([5.0, -3.0, -20.0]), np.array([4.0, -2.5, 0.5])
    fixes = 0
    for t in times(20.0 if step_us == PHYSICS_STEP_US else 2.0, step_us):
        sample = gps.poll(moving_state(t, start, velocity))
        if sample is None:
            continue
        assert sample.time_us == t
        if t < delay_s * 1e6:
            assert sample.fix_type == GpsFixType.NO_FIX
            continue
        assert sample.fix_type == GpsFixType.FIX_3D
        fixes += 1
        expected = start + velocity * (t * 1e-6 - delay_s)
        np.testing.assert_allclose(gps_ned(sample), expected, rtol=0, atol=1e-6)
        np.testing.assert_allclose(sample.vel_ned, velocity, rtol=0, atol=1e-12)
    assert fixes > 0


def test_gps_history_survives_truth_arrays_updated_in_place() -> None:
    gps = Gps(QUIET_GPS, rng(0), GEO)
    position, velocity = np.zeros(3), np.array([3.0, 0.0, 0.0])
    for t in times(1.0):
        position[:] = velocity * (t * 1e-6)
        sample = gps.poll(
            dataclasses.replace(make_state(t), position_ned=position, velocity_ned=velocity)
        )
        if sample is not None and sample.fix_type == GpsFixType.FIX_3D:
            assert gps_ned(sample)[0] == pytest.approx(3.0 * (t * 1e-6 - 0.110), abs=1e-6)


def gps_run(gps: Gps, duration_s: float = 6.0) -> list[GpsSample]:
    samples = []
    for t in times(duration_s):
        sample = gps.poll(moving_state(t, (0.0, 0.0, -10.0), (2.0, 1.0, 0.0)))
        if sample is not None:
            samples.append(sample)
    return samples


def test_gps_fix_loss_only_within_window() -> None:
    start_us, duration_us = 2_000_000, 1_000_000
    faulty = Gps(GpsParams(), rng(9), GEO)
    faulty.inject_fix_loss(start_us, duration_us)
    clean = gps_run(Gps(GpsParams(), rng(9), GEO))
    lost = 0
    for good, sample in zip(clean, gps_run(faulty), strict=True):
        if sample.time_us < 200_000:
            continue
        if start_us <= sample.time_us < start_us + duration_us:
            lost += 1
            assert sample.fix_type == GpsFixType.NO_FIX
            assert sample.satellites == 0
            assert sample.eph_m == sample.epv_m == NO_FIX_POSITION_ACCURACY_M
        else:
            assert sample.fix_type == GpsFixType.FIX_3D
            assert values(sample) == values(good)
    assert lost == 5


def test_gps_glitch_offsets_position_within_window_only() -> None:
    start_us, duration_us, offset = 2_000_000, 1_000_000, np.array([10.0, -5.0, 2.0])
    faulty = Gps(QUIET_GPS, rng(9), GEO)
    faulty.inject_glitch(start_us, duration_us, offset)
    clean = gps_run(Gps(QUIET_GPS, rng(9), GEO))
    glitched = 0
    for good, sample in zip(clean, gps_run(faulty), strict=True):
        if sample.time_us < 200_000:
            continue
        assert sample.fix_type == GpsFixType.FIX_3D
        shift = gps_ned(sample) - gps_ned(good)
        if start_us <= sample.time_us < start_us + duration_us:
            glitched += 1
            np.testing.assert_allclose(shift, offset, rtol=0, atol=1e-6)
            assert sample.eph_m == good.eph_m
        else:
            assert np.all(shift == 0.0)
        np.testing.assert_array_equal(sample.vel_ned, good.vel_ned)
    assert glitched == 5


# --- barometer --------------------------------------------------------------------------


def test_isa_standard_values() -> None:
    assert isa_pressure_pa(0.0) == 101325.0
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=0.1)
    assert isa_pressure_pa(5000.0) == pytest.approx(54019.9, abs=0.5)
    assert isa_temperature_c(0.0) == pytest.approx(15.0)
    assert isa_temperature_c(1000.0) == pytest.approx(8.5)
    for altitude in (-100.0, 0.0, 488.0, 3000.0):
        assert isa_pressure_altitude_m(isa_pressure_pa(altitude)) == pytest.approx(altitude)


def baro_run(baro: Barometer, z_m: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Reported altitude and true bias of ``n`` samples at height ``-z_m``."""
    period = round(1e6 / baro.params.rate_hz)
    altitude, bias = np.empty(n), np.empty(n)
    for k in range(n):
        sample = baro.poll(make_state(k * period, position=(0.0, 0.0, z_m)))
        assert sample is not None
        assert isa_pressure_pa(sample.altitude_m) == pytest.approx(sample.pressure_pa, rel=1e-12)
        assert sample.temperature_c == pytest.approx(isa_temperature_c(GEO.alt_m - z_m))
        altitude[k], bias[k] = sample.altitude_m, baro.bias_m
    return altitude, bias


def test_baro_white_noise_sigma_and_unbiased_mean() -> None:
    params = BaroParams(bias_random_walk=0.0)
    altitude, _ = baro_run(Barometer(params, rng(2), GEO), -30.0, N_SAMPLES)
    error = altitude - (GEO.alt_m + 30.0)
    assert relative_error(error.std(), params.altitude_noise_sigma_m) < 0.1
    assert abs(error.mean()) < 4 * params.altitude_noise_sigma_m / math.sqrt(N_SAMPLES)


def test_baro_bias_random_walk() -> None:
    params = BaroParams()
    altitude, bias = baro_run(Barometer(params, rng(4), GEO), -30.0, N_SAMPLES)
    steps = np.diff(bias)
    assert relative_error(steps.std(), params.bias_random_walk / math.sqrt(params.rate_hz)) < 0.1
    noise = altitude - (GEO.alt_m + 30.0) - bias
    assert relative_error(noise.std(), params.altitude_noise_sigma_m) < 0.1


# --- magnetometer -----------------------------------------------------------------------


def mag_run(mag: Magnetometer, quaternions: list[np.ndarray]) -> list[MagSample]:
    period = round(1e6 / mag.params.rate_hz)
    samples = []
    for k, q in enumerate(quaternions):
        sample = mag.poll(make_state(k * period, quaternion=q))
        assert sample is not None
        samples.append(sample)
    return samples


QUIET_MAG = MagParams(noise_density=0.0)
TILTED = quat_from_euler(0.2, -0.1, 1.0)


def test_mag_white_noise_sigma_and_mean() -> None:
    params = MagParams(hard_iron_gauss=(0.05, -0.02, 0.1))
    samples = mag_run(Magnetometer(params, rng(6)), [TILTED] * N_SAMPLES)
    expected = dcm_from_quat(TILTED).T @ params.field_ned_gauss() + params.hard_iron_gauss
    error = np.array([s.field_frd_gauss for s in samples]) - expected
    sigma = params.noise_density * math.sqrt(params.rate_hz)
    for axis in range(3):
        assert relative_error(error[:, axis].std(), sigma) < 0.1
    assert np.all(np.abs(error.mean(axis=0)) < 4 * sigma / math.sqrt(N_SAMPLES))


def test_mag_magnitude_is_intensity_in_any_attitude() -> None:
    attitudes = [quat_from_euler(r, p, y) for r, p, y in rng(1).uniform(-1.5, 1.5, (50, 3))]
    for sample in mag_run(Magnetometer(QUIET_MAG, rng(0)), attitudes):
        assert np.linalg.norm(sample.field_frd_gauss) == pytest.approx(0.48, abs=1e-12)


def test_mag_field_direction() -> None:
    north, east, down = QUIET_MAG.field_ned_gauss()
    assert math.degrees(math.atan2(east, north)) == pytest.approx(3.0)
    assert math.degrees(math.atan2(down, math.hypot(north, east))) == pytest.approx(63.0)
    level, east_facing = mag_run(
        Magnetometer(QUIET_MAG, rng(0)), [np.array(LEVEL), quat_from_euler(0.0, 0.0, math.pi / 2)]
    )
    np.testing.assert_allclose(level.field_frd_gauss, (north, east, down), atol=1e-12)
    # Facing east: forward sees the east component, right (south) minus the north one.
    np.testing.assert_allclose(east_facing.field_frd_gauss, (east, -north, down), atol=1e-12)


def mag_failure_run(mode: MagFailure | str | None, duration_us: int | None) -> list[np.ndarray]:
    """Fields of 3 s of samples while yawing, failed from 1 s unless ``mode`` is None."""
    mag = Magnetometer(MagParams(), rng(8))
    if mode is not None:
        mag.inject_failure(1_000_000, mode, duration_us)
    yawing = [quat_from_euler(0.0, 0.0, 0.02 * k) for k in range(150)]
    return [s.field_frd_gauss for s in mag_run(mag, yawing)]


FAIL_AT = 50  # sample index of 1 s at 50 Hz


def test_mag_stuck_holds_last_value() -> None:
    fields = mag_failure_run("stuck", None)
    for field in fields[FAIL_AT:]:
        np.testing.assert_array_equal(field, fields[FAIL_AT - 1])
    assert not np.array_equal(fields[FAIL_AT - 1], fields[FAIL_AT - 2])


def test_mag_zero_and_offset_failures_then_recovery() -> None:
    healthy = mag_failure_run(None, None)
    zero = mag_failure_run(MagFailure.ZERO, 1_000_000)
    offset = mag_failure_run(MagFailure.OFFSET, 1_000_000)
    failed = range(FAIL_AT, 2 * FAIL_AT)
    for k, field in enumerate(healthy):
        if k in failed:
            assert np.all(zero[k] == 0.0)
            np.testing.assert_allclose(offset[k] - field, MagParams().failure_offset_gauss)
        else:
            np.testing.assert_array_equal(zero[k], field)
            np.testing.assert_array_equal(offset[k], field)


def test_mag_rejects_unknown_failure_mode() -> None:
    with pytest.raises(ValueError):
        Magnetometer(MagParams(), rng(0)).inject_failure(0, "melted")


# --- wheel encoders ---------------------------------------------------------------------


def wheel_run(
    params: WheelEncoderParams, left: np.ndarray, right: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    wheels = WheelEncoders(params, rng(12))
    period = round(1e6 / params.rate_hz)
    out = np.empty((2, len(left)))
    for k, (lt, rt) in enumerate(zip(left, right, strict=True)):
        sample = wheels.poll(k * period, float(lt), float(rt))
        assert sample is not None
        out[:, k] = sample.left_rad, sample.right_rad
    return out[0], out[1]


def test_wheel_encoders_quantise_to_ticks() -> None:
    tick = math.tau / 4096
    truth = np.concatenate([np.linspace(0.0, 20.0, 500), np.linspace(20.0, -15.0, 500)])
    left, right = wheel_run(WheelEncoderParams(), truth, -truth)
    for reading, true in ((left, truth), (right, -truth)):
        ticks = reading / tick
        np.testing.assert_allclose(ticks, np.round(ticks), rtol=0, atol=1e-9)
        assert np.all(true - reading >= -1e-12)
        assert np.all(true - reading < tick)
    one_turn, _ = wheel_run(WheelEncoderParams(), np.array([math.tau, 3 * math.tau]), np.zeros(2))
    assert one_turn.tolist() == [math.tau, 3 * math.tau]


def test_wheel_encoder_scale_error() -> None:
    params = WheelEncoderParams(scale_error_left=0.02, scale_error_right=-0.03)
    truth = np.linspace(0.0, 100.0, 200)
    left, right = wheel_run(params, truth, truth)
    tick = math.tau / params.ticks_per_rev
    assert np.all(np.abs(left - 1.02 * truth) <= tick)
    assert np.all(np.abs(right - 0.97 * truth) <= tick)


def test_wheel_slip_noise_sigma() -> None:
    params = WheelEncoderParams(slip_noise=0.01, ticks_per_rev=2**24)
    step = 0.2  # rad per sample
    truth = step * np.arange(1, N_SAMPLES + 1)
    left, right = wheel_run(params, truth, -truth)
    expected = params.slip_noise * math.sqrt(step)
    assert relative_error(np.diff(left - truth).std(), expected) < 0.1
    assert relative_error(np.diff(right + truth).std(), expected) < 0.1


# --- determinism and parameters ---------------------------------------------------------


def all_samples(seed: int) -> dict[str, list[list[float]]]:
    """Every sample of every sensor over 2 s of a moving, turning vehicle."""
    source = np.random.default_rng(seed)
    imu = Imu(ImuParams(accel_turn_on_bias_sigma=0.1), source.spawn(1)[0])
    gps = Gps(GpsParams(), source.spawn(1)[0], GEO)
    baro = Barometer(BaroParams(), source.spawn(1)[0], GEO)
    mag = Magnetometer(MagParams(), source.spawn(1)[0])
    wheels = WheelEncoders(WheelEncoderParams(slip_noise=0.05), source.spawn(1)[0])
    out: dict[str, list[list[float]]] = {k: [] for k in ("imu", "gps", "baro", "mag", "wheels")}
    for t in times(2.0):
        state = dataclasses.replace(
            moving_state(t, (0.0, 0.0, -5.0), (1.0, 0.5, -0.2)),
            quaternion=quat_from_euler(0.0, 0.0, 0.3 * t * 1e-6),
        )
        for name, sample in (
            ("imu", imu.poll(state)),
            ("gps", gps.poll(state)),
            ("baro", baro.poll(state)),
            ("mag", mag.poll(state)),
            ("wheels", wheels.poll(t, 5e-6 * t, 4e-6 * t)),
        ):
            if sample is not None:
                out[name].append(values(sample))
    return out


def test_same_seed_same_samples_different_seed_different_noise() -> None:
    first, again, other = all_samples(42), all_samples(42), all_samples(43)
    for name in first:
        assert first[name] == again[name], name
        assert first[name] != other[name], name


@pytest.mark.parametrize(
    "make",
    [
        lambda: ImuParams(rate_hz=5000.0),
        lambda: ImuParams(rate_hz=300.0),  # 3333.3 µs: no whole-µs period
        lambda: ImuParams(gyro_noise_density=-1e-4),
        lambda: GpsParams(horizontal_sigma_m=-0.5),
        lambda: GpsParams(delay_s=2.0),
        lambda: GpsParams(satellites=2),
        lambda: BaroParams(rate_hz=3.0),
        lambda: BaroParams(altitude_noise_sigma_m=float("nan")),
        lambda: MagParams(hard_iron_gauss=(0.0, 0.0, 5.0)),
        lambda: MagParams(intensity_gauss=2.0),
        lambda: WheelEncoderParams(ticks_per_rev=0),
        lambda: WheelEncoderParams(scale_error_left=0.9),
    ],
)
def test_out_of_range_parameters_raise(make: Any) -> None:
    with pytest.raises(ParamError):
        make()


def test_accelerometer_fault_offsets_samples_inside_its_window_only() -> None:
    params = ImuParams(
        accel_noise_density=0.0,
        gyro_noise_density=0.0,
        accel_bias_random_walk=0.0,
        gyro_bias_random_walk=0.0,
    )
    imu = Imu(params, np.random.default_rng(0))
    imu.inject_accel_offset(1_000_000, 500_000, (0.0, 0.0, 3.0))
    readings = {}
    for t in range(0, 2_000_000, 4000):
        sample = imu.poll(make_state(t))
        assert sample is not None
        readings[t] = sample.accel_frd[2]
    assert readings[996_000] == pytest.approx(-9.80665, abs=0.01)
    assert readings[1_000_000] == pytest.approx(-9.80665 + 3.0, abs=0.01)
    assert readings[1_496_000] == pytest.approx(-9.80665 + 3.0, abs=0.01)
    assert readings[1_500_000] == pytest.approx(-9.80665, abs=0.01)
