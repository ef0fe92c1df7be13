"""Copter EKF against kinematically exact truth fed through the simulated sensors.

Most tests use filter parameters matched to the simulated sensors (:func:`matched_params`):
consistency can only be asked of a filter whose noise model is the truth's. The GPS is
therefore the white-noise receiver :data:`sitl.sensors.WHITE_GPS` (σ 0.5 m / 0.75 m /
0.3 m/s, EKF2's default observation noise), the noise model a Kalman filter assumes; the
vehicle's default receiver has a slowly wandering error instead, which no filter fed only
GPS could tell from motion. The fault tests also run with PX4's defaults, which are several
times more conservative.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from autopilot.estimation import (
    CopterEkf,
    CopterEkfParams,
    EkfParams,
    EstimatorFlags,
    EstimatorStatus,
    RoverEkfParams,
)
from autopilot.geodesy import GeoReference
from autopilot.hardware import BaroSample, GpsSample, ImuSample, MagSample
from autopilot.params import ParameterRegistry
from autopilot.rotation import dcm_from_quat, euler_from_quat, quat_multiply
from sitl.sensors import (
    WHITE_GPS,
    Barometer,
    BaroParams,
    Gps,
    Imu,
    ImuParams,
    Magnetometer,
    MagParams,
)
from sitl.trajectory import TruthTrack, copter_flight
from tests.parallel import map_on_cores

GEO = GeoReference()
G = 9.80665
# PX4's Gazebo IMU plugin turn-on biases (0.5 °/s, 0.196 m/s²), so that levelling errs.
IMU = ImuParams(gyro_turn_on_bias_sigma=math.radians(0.5), accel_turn_on_bias_sigma=0.196)
CHI2_BAND_50_RUNS_3DOF = (2.36, 3.72)  # χ²(150)/50 at 2.5 % and 97.5 %
EVAL_US = 200_000  # evaluate at every GPS arrival (5 Hz)
CONVERGED_US = 20_000_000


def imu_noise_params(imu: ImuParams) -> dict[str, float]:
    """EKF2 IMU noise parameters equal to a simulated IMU's: EKF2's white noise is the σ of
    one sample (density·√rate), its bias noise here a density."""
    root_rate = math.sqrt(imu.rate_hz)
    return {
        "gyro_noise": imu.gyro_noise_density * root_rate,
        "accel_noise": imu.accel_noise_density * root_rate,
        "gyro_bias_noise": imu.gyro_bias_random_walk,
        "accel_bias_noise": imu.accel_bias_random_walk,
    }


def matched_params() -> CopterEkfParams:
    """Copter filter parameters equal to the simulated sensors' noise (GPS already is)."""
    baro, mag = BaroParams(), MagParams()
    return CopterEkfParams(
        **imu_noise_params(IMU),
        baro_noise=baro.altitude_noise_sigma_m,
        baro_bias_noise=baro.bias_random_walk,
        mag_noise=mag.noise_density * math.sqrt(mag.rate_hz),
    )


PARAM_SETS = {"matched": matched_params(), "px4-defaults": CopterEkfParams()}


@dataclass(frozen=True)
class Instant:
    """Truth and the filter's answer at one evaluation time."""

    time_us: int
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    estimate: Any
    status: EstimatorStatus

    @property
    def position_error(self) -> np.ndarray:
        return self.position - self.estimate.position_ned

    @property
    def horizontal_error(self) -> float:
        return float(np.linalg.norm(self.position_error[:2]))

    def nees(self) -> tuple[float, float]:
        dp, dv = self.position_error, self.velocity - self.estimate.velocity_ned
        e = self.estimate
        return (
            float(dp @ np.linalg.solve(e.position_covariance, dp)),
            float(dv @ np.linalg.solve(e.velocity_covariance, dv)),
        )


Feed = Callable[[CopterEkf, Any], None]


def feed(ekf: CopterEkf, sample: Any) -> None:
    """Hand a sensor sample to the filter."""
    if isinstance(sample, ImuSample):
        ekf.predict(sample)
    elif isinstance(sample, GpsSample):
        ekf.fuse_gps(sample)
    elif isinstance(sample, BaroSample):
        ekf.fuse_baro(sample)
    elif isinstance(sample, MagSample):
        ekf.fuse_mag(sample)


class Rig:
    """The simulated sensors of one seeded run."""

    def __init__(self, seed: int, imu: ImuParams = IMU) -> None:
        self.imu = Imu(imu, np.random.default_rng([seed, 1]))
        self.gps = Gps(WHITE_GPS, np.random.default_rng([seed, 2]), GEO)
        self.baro = Barometer(BaroParams(), np.random.default_rng([seed, 3]), GEO)
        self.mag = Magnetometer(MagParams(), np.random.default_rng([seed, 4]))

    def samples(self, truth: TruthTrack) -> Any:
        for state in truth:
            for sensor in (self.imu, self.gps, self.baro, self.mag):
                sample = sensor.poll(state)
                if sample is not None:
                    yield state, sample


def fly(
    seed: int,
    duration_s: float = 60.0,
    params: CopterEkfParams | None = None,
    *,
    faults: Callable[[Rig], None] | None = None,
    feeder: Feed = feed,
    every_us: int = EVAL_US,
) -> tuple[CopterEkf, list[Instant]]:
    """Fly a seeded flight through the sensors into a filter; evaluate every ``every_us``."""
    truth = copter_flight(seed, duration_s)
    rig = Rig(seed)
    if faults is not None:
        faults(rig)
    ekf = CopterEkf(params or matched_params(), GEO)
    instants: list[Instant] = []
    for state, sample in rig.samples(truth):
        feeder(ekf, sample)
        # Evaluate after the IMU sample of an evaluation instant, before other sensors.
        if isinstance(sample, ImuSample) and ekf.initialised and state.time_us % every_us == 0:
            instants.append(
                Instant(
                    state.time_us,
                    state.position_ned.copy(),
                    state.velocity_ned.copy(),
                    state.quaternion.copy(),
                    ekf.estimate(),
                    ekf.status(),
                )
            )
    return ekf, instants


def between(instants: list[Instant], start_s: float, end_s: float) -> list[Instant]:
    return [i for i in instants if start_s * 1e6 <= i.time_us < end_s * 1e6]


def attitude_error_rad(a: np.ndarray, b: np.ndarray) -> float:
    delta = quat_multiply(a * np.array([1.0, -1.0, -1.0, -1.0]), b)
    return float(2.0 * math.atan2(np.linalg.norm(delta[1:]), abs(delta[0])))


# --- synthetic truth --------------------------------------------------------------------


def test_truth_derivatives_are_consistent() -> None:
    truth = copter_flight(7, 30.0)
    dt = 0.002
    t = slice(1, -1)
    # Velocity and acceleration by central differences against what the track states.
    velocity = (truth.position_ned[2:] - truth.position_ned[:-2]) / (2 * dt)
    assert np.max(np.abs(velocity - truth.velocity_ned[t])) < 1e-4
    accel = (truth.velocity_ned[2:] - truth.velocity_ned[:-2]) / (2 * dt)
    gravity = np.array([0.0, 0.0, G])
    force_ned = np.einsum(
        "nij,nj->ni",
        np.array([dcm_from_quat(q) for q in truth.quaternion]),
        truth.specific_force_frd,
    )
    assert np.max(np.abs(accel - (force_ned[t] + gravity))) < 1e-3
    # A multirotor's thrust is along body −z: no lateral specific force.
    assert np.max(np.abs(truth.specific_force_frd[:, :2])) < 1e-9
    # Body rates: q(t+dt) ≈ q(t−dt) ⊗ exp(ω·2dt).
    for i in range(100, len(truth) - 1, 997):
        delta = quat_multiply(
            truth.quaternion[i - 1] * np.array([1.0, -1.0, -1.0, -1.0]), truth.quaternion[i + 1]
        )
        rate = 2 * delta[1:] / (2 * dt)
        assert np.allclose(rate, truth.angular_velocity_frd[i], atol=1e-5)
    assert truth.on_ground[0] and not truth.on_ground[-1]
    assert np.all(np.diff(truth.time_us) == 2000)


def test_noise_free_imu_dead_reckons_the_truth() -> None:
    """The filter's strapdown integration of the truth's ideal IMU reproduces the path."""
    truth = copter_flight(3, 60.0)
    ekf = CopterEkf(matched_params(), GEO)
    start = truth.state(0)
    ekf.initialise(
        0, start.position_ned.tolist(), start.velocity_ned.tolist(), start.quaternion.tolist()
    )
    for state in list(truth)[2::2]:  # 250 Hz
        ekf.predict(ImuSample(state.time_us, state.specific_force_frd, state.angular_velocity_frd))
    end = truth.state(len(truth) - 1)
    estimate = ekf.estimate()
    assert estimate.time_us == end.time_us
    assert np.linalg.norm(estimate.position_ned - end.position_ned) < 0.02
    assert np.linalg.norm(estimate.velocity_ned - end.velocity_ned) < 1e-3
    assert attitude_error_rad(estimate.quaternion, end.quaternion) < 1e-5


# --- consistency and accuracy -----------------------------------------------------------


def converged_errors(seed: int) -> tuple[np.ndarray, list[float]]:
    """One seeded 60 s flight: the (position, velocity) NEES and the horizontal error at
    every GPS arrival from 20 s."""
    _, instants = fly(seed)
    converged = between(instants, CONVERGED_US / 1e6, 61.0)
    return np.array([i.nees() for i in converged]), [i.horizontal_error for i in converged]


@pytest.fixture(scope="module")
def monte_carlo() -> dict[str, np.ndarray]:
    """50 seeded 60 s flights (on every core); NEES and horizontal error at every GPS
    arrival from 20 s."""
    nees_pos, nees_vel, horizontal = [], [], []
    for nees, errors in map_on_cores(converged_errors, range(50)):
        nees_pos.append(nees[:, 0])
        nees_vel.append(nees[:, 1])
        horizontal.append(errors)
    return {
        "pos": np.array(nees_pos),
        "vel": np.array(nees_vel),
        "horizontal": np.array(horizontal),
    }


@pytest.mark.slow
@pytest.mark.parametrize("block", ["pos", "vel"])
def test_nees_is_consistent_over_50_runs(monte_carlo: dict[str, np.ndarray], block: str) -> None:
    """(a) At each GPS arrival instant from 20 s to 60 s, the NEES of the estimate against
    truth is averaged over the 50 runs. Asserted: the time average of that 50-run mean lies in
    the χ² 95 % band for 50 runs of 3 degrees of freedom, [2.36, 3.72], and at least 90 % of
    the instants have their 50-run mean inside the band (expected 95 % if consistent)."""
    run_mean = monte_carlo[block].mean(axis=0)
    low, high = CHI2_BAND_50_RUNS_3DOF
    inside = float(np.mean((run_mean >= low) & (run_mean <= high)))
    print(f"{block} NEES: time-averaged 50-run mean {run_mean.mean():.2f}, {inside:.1%} inside")
    assert low <= run_mean.mean() <= high
    assert inside >= 0.90


@pytest.mark.slow
def test_horizontal_rmse_is_below_gps_sigma(monte_carlo: dict[str, np.ndarray]) -> None:
    """(b) Horizontal position RMSE over all runs and instants from 20 s: below the GPS's
    0.5 m per-axis σ (the raw GPS horizontal RMSE is 0.71 m)."""
    rmse = float(np.sqrt(np.mean(monte_carlo["horizontal"] ** 2)))
    print(f"horizontal RMSE {rmse:.3f} m")
    assert rmse < WHITE_GPS.horizontal_sigma_m


# --- GPS faults -------------------------------------------------------------------------

GLITCH_START_S, GLITCH_S = 30.0, 5.0
DELAY_S = 0.11


@pytest.mark.parametrize("name", PARAM_SETS)
def test_gps_glitch_is_rejected_and_flagged(name: str) -> None:
    """(c) A 50 m glitch for 5 s: rejected throughout, flagged, the estimate within 2 m."""

    def glitch(rig: Rig) -> None:
        rig.gps.inject_glitch(round(GLITCH_START_S * 1e6), round(GLITCH_S * 1e6), (50.0, 0.0, 0.0))

    _, instants = fly(11, 45.0, PARAM_SETS[name], faults=glitch)
    errors = [i.horizontal_error for i in between(instants, 10.0, 45.0)]
    assert max(errors) < 2.0
    # Flagged from the first glitched solution's fusion (arrival + delay) to the last one.
    flagged = between(instants, GLITCH_START_S + DELAY_S + 0.1, GLITCH_START_S + GLITCH_S)
    assert all(i.status.flags & EstimatorFlags.GPS_GLITCH for i in flagged)
    assert all(i.status.pos_horiz_ratio > 1.0 for i in flagged)
    after = between(instants, GLITCH_START_S + GLITCH_S + 0.5, 45.0)
    assert not any(i.status.flags & EstimatorFlags.GPS_GLITCH for i in after)
    assert all(i.estimate.healthy for i in after)


def test_a_steady_offset_outlasting_the_reset_timeout_is_taken() -> None:
    """A glitch that outlasts EKF2's reset timeout (7 s) with self-consistent solutions means
    the estimate, not the GPS, is off: the filter resets to the GPS."""
    offset = np.array([50.0, 0.0, 0.0])

    def glitch(rig: Rig) -> None:
        rig.gps.inject_glitch(30_000_000, 30_000_000, offset)

    _, instants = fly(11, 50.0, faults=glitch)
    before = between(instants, 30.0, 37.0)
    assert all(i.horizontal_error < 2.0 for i in before)
    taken = between(instants, 38.0, 50.0)
    assert all(np.linalg.norm((i.position_error + offset)[:2]) < 2.0 for i in taken)
    assert not any(i.status.flags & EstimatorFlags.GPS_GLITCH for i in taken)


OUTAGE_START_S, OUTAGE_S = 30.0, 10.0


@pytest.mark.parametrize("name", PARAM_SETS)
def test_gps_outage_dead_reckons_with_growing_uncertainty(name: str) -> None:
    """(d) 10 s without a fix: dead reckoning on the IMU, barometer and magnetometer.
    Asserted: the reported horizontal accuracy √(P_NN + P_EE) at least triples and bounds the
    actual horizontal error within 3×; the solution is flagged invalid after EKF2_NOAID_TOUT;
    within 5 s of the fix returning the error is below 1 m and the accuracy back within 1.5×
    of what it was before the outage."""

    def outage(rig: Rig) -> None:
        rig.gps.inject_fix_loss(round(OUTAGE_START_S * 1e6), round(OUTAGE_S * 1e6))

    params = PARAM_SETS[name]
    _, instants = fly(13, 50.0, params, faults=outage)
    steady = between(instants, 25.0, OUTAGE_START_S)
    steady_accuracy = float(np.mean([i.status.pos_horiz_accuracy for i in steady]))
    # The last fused solution arrived just before the outage and was fused at arrival + delay.
    dead = between(instants, OUTAGE_START_S, OUTAGE_START_S + OUTAGE_S)
    accuracy = np.array([i.status.pos_horiz_accuracy for i in dead])
    errors = np.array([i.horizontal_error for i in dead])
    print(
        f"{name}: accuracy {accuracy[0]:.2f} -> {accuracy[-1]:.2f} m, "
        f"error {errors[0]:.2f} -> {errors[-1]:.2f} m (max {errors.max():.2f})"
    )
    assert accuracy[-1] > 3 * accuracy[0]
    assert np.all(np.diff(accuracy) > 0)
    assert np.all(errors <= 3 * accuracy)
    timeout_s = params.noaid_timeout_s
    early = between(instants, OUTAGE_START_S, OUTAGE_START_S + timeout_s - 0.5)
    late = between(instants, OUTAGE_START_S + timeout_s, OUTAGE_START_S + OUTAGE_S)
    assert all(i.status.flags & EstimatorFlags.POS_HORIZ_ABS for i in early)
    assert not any(i.status.flags & EstimatorFlags.POS_HORIZ_ABS for i in late)
    assert not any(i.estimate.healthy for i in late)
    back = OUTAGE_START_S + OUTAGE_S + DELAY_S
    recovered = between(instants, back + 1.0, back + 5.0)
    assert all(i.horizontal_error < 1.0 for i in recovered)
    assert all(i.estimate.healthy for i in recovered)
    assert recovered[-1].status.pos_horiz_accuracy < 1.5 * steady_accuracy


def test_constant_position_mode_until_the_first_fix() -> None:
    """Without GPS the filter still initialises at rest, at the origin in constant-position
    mode; the first fix resets position and velocity to it."""

    def no_fix(rig: Rig) -> None:
        rig.gps.inject_fix_loss(0, 5_000_000)

    _, instants = fly(17, 20.0, faults=no_fix)
    waiting = between(instants, 0.0, 5.0)
    assert waiting and waiting[0].time_us == 1_000_000  # aligned after EKF2-like 1 s at rest
    for i in waiting:
        assert i.status.flags & EstimatorFlags.CONST_POS_MODE
        assert not i.estimate.healthy
        assert "constant position" in str(i.estimate.unhealthy_reason)
    fixed = between(instants, 5.5, 20.0)
    assert all(not i.status.flags & EstimatorFlags.CONST_POS_MODE for i in fixed)
    assert all(i.estimate.healthy and i.horizontal_error < 1.0 for i in fixed)


# --- sensor failures --------------------------------------------------------------------

MAG_FAIL_S = 30.0


@pytest.mark.parametrize("mode", ["stuck", "zero", "offset"])
def test_magnetometer_failure_is_detected(mode: str) -> None:
    """(e) Each simulated failure mode is physically detectable: ``zero`` by the strength
    check, ``stuck`` by the stale-data check (no live sensor repeats a sample bit for bit),
    ``offset`` by the innovation test. Detected within 0.75 s: the fail time (0.5 s) plus the
    fusion horizon's lag (0.11 s) and sample spacing. Fusion stops; yaw is then held by the
    GPS velocity."""

    def fail(rig: Rig) -> None:
        rig.mag.inject_failure(round(MAG_FAIL_S * 1e6), mode)

    ekf, instants = fly(19, 45.0, faults=fail, every_us=20_000)
    assert not any(i.status.mag_failed for i in between(instants, 0.0, MAG_FAIL_S))
    detected = next(i.time_us for i in instants if i.status.mag_failed) * 1e-6
    print(f"{mode}: detected {detected - MAG_FAIL_S:.2f} s after the failure")
    assert detected - MAG_FAIL_S <= 0.75
    last_mag = ekf.innovations().mag
    assert last_mag is not None and last_mag.time_us < round((MAG_FAIL_S + 0.75) * 1e6)
    assert ekf.status().mag_failure_reason is not None
    final = instants[-1]
    yaw_error = abs(
        euler_from_quat(final.quaternion)[2] - euler_from_quat(final.estimate.quaternion)[2]
    )
    assert math.degrees(min(yaw_error, math.tau - yaw_error)) < 3.0
    assert final.estimate.healthy


def test_vertical_accelerometer_error_is_flagged() -> None:
    """A 1.5 m/s² step on the accelerometer's z axis makes vertical velocity and position
    innovations fail together: ACCEL_ERROR within 3 s, reported unhealthy."""
    onset_us = 30_000_000
    step = np.array([0.0, 0.0, 1.5])

    def biased(ekf: CopterEkf, sample: Any) -> None:
        if isinstance(sample, ImuSample) and sample.time_us >= onset_us:
            sample = dataclasses.replace(sample, accel_frd=sample.accel_frd + step)
        feed(ekf, sample)

    _, instants = fly(3, 40.0, feeder=biased)
    assert not any(i.status.flags & EstimatorFlags.ACCEL_ERROR for i in between(instants, 0, 30))
    flagged = next(i for i in instants if i.status.flags & EstimatorFlags.ACCEL_ERROR)
    assert flagged.time_us - onset_us <= 3_000_000
    assert "accelerometer" in str(flagged.estimate.unhealthy_reason)


# --- determinism and bad input ----------------------------------------------------------


def estimates_of(instants: list[Instant]) -> list[list[float]]:
    return [
        [
            *i.estimate.position_ned,
            *i.estimate.velocity_ned,
            *i.estimate.quaternion,
            *i.estimate.position_covariance.ravel(),
        ]
        for i in instants
    ]


def test_same_seeds_give_identical_estimates() -> None:
    _, first = fly(23, 20.0)
    _, second = fly(23, 20.0)
    assert estimates_of(first) == estimates_of(second)


def test_bad_samples_are_ignored_and_counted() -> None:
    """NaN samples of every sensor, and an IMU sample repeating a timestamp, leave every
    estimate bit-identical to the run without them."""
    nan3 = np.array([math.nan, 0.0, 0.0])
    injected = {"imu": 0, "gps": 0, "baro": 0, "mag": 0}

    def with_bad_samples(ekf: CopterEkf, sample: Any) -> None:
        feed(ekf, sample)
        if sample.time_us % 1_000_000 != 0:
            return
        if isinstance(sample, ImuSample):
            feed(ekf, dataclasses.replace(sample, time_us=sample.time_us + 1, gyro_frd=nan3))
            feed(ekf, sample)  # same timestamp again
            injected["imu"] += 2
        elif isinstance(sample, GpsSample) and sample.fix_type == 3:
            feed(ekf, dataclasses.replace(sample, lat_deg=math.nan))
            feed(ekf, dataclasses.replace(sample, vel_ned=np.array([0.0, math.inf, 0.0])))
            injected["gps"] += 2
        elif isinstance(sample, BaroSample):
            feed(ekf, dataclasses.replace(sample, altitude_m=math.nan))
            injected["baro"] += 1
        elif isinstance(sample, MagSample):
            feed(ekf, dataclasses.replace(sample, field_frd_gauss=nan3))
            injected["mag"] += 1

    _, clean = fly(29, 20.0)
    ekf, dirty = fly(29, 20.0, feeder=with_bad_samples)
    assert ekf.rejected_inputs == injected
    assert estimates_of(dirty) == estimates_of(clean)
    assert all(np.all(np.isfinite(row)) for row in estimates_of(dirty))


# --- interface --------------------------------------------------------------------------


def test_estimate_before_initialisation_is_refused() -> None:
    ekf = CopterEkf()
    assert not ekf.initialised
    with pytest.raises(RuntimeError, match="not initialised"):
        ekf.estimate()
    with pytest.raises(ValueError, match="covariance"):
        ekf.initialise(0, (0, 0, 0), (0, 0, 0), (1, 0, 0, 0), covariance=np.eye(3))


def test_explicit_initialisation_in_flight_converges() -> None:
    truth = copter_flight(31, 40.0)
    index = truth.index_at(20_000_000)
    state = truth.state(index)
    rig = Rig(31)
    ekf = CopterEkf(matched_params(), GEO)
    # A deliberately wrong start, within the default covariance's reach.
    ekf.initialise(
        state.time_us,
        (state.position_ned + np.array([0.3, -0.3, 0.2])).tolist(),
        (state.velocity_ned + np.array([0.2, 0.0, 0.0])).tolist(),
        state.quaternion.tolist(),
    )
    for truth_state, sample in rig.samples(truth):
        if truth_state.time_us > state.time_us:
            feed(ekf, sample)
    estimate = ekf.estimate()
    end = truth.state(len(truth) - 1)
    assert np.linalg.norm(estimate.position_ned - end.position_ned) < 1.0
    assert estimate.healthy


def test_parameters_are_ekf2_vehicle_parameters() -> None:
    registry = ParameterRegistry()
    copter = registry.add(CopterEkfParams())
    assert copter.gps_pos_noise == 0.5 and copter.gps_delay_s == 0.11
    names = set(registry.names())
    assert {"EKF2_GPS_P_NOISE", "EKF2_GPS_V_NOISE", "EKF2_GPS_DELAY", "EKF2_GPS_P_GATE"} <= names
    assert {"EKF2_BARO_NOISE", "EKF2_MAG_NOISE", "EKF2_GYR_NOISE", "EKF2_ACC_NOISE"} <= names
    assert registry.value("EKF2_ACC_NOISE") == 0.35
    # The rover's group shares the EKF2 base and registers on its own vehicle.
    rover = ParameterRegistry()
    rover.add(RoverEkfParams())
    assert {f.name for f in dataclasses.fields(EkfParams)} <= {
        f.name for f in dataclasses.fields(RoverEkfParams)
    }
    assert "EKF2_WHL_TRACK" in rover.names()


# --- cost structure ---------------------------------------------------------------------


def count_predictions(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count filterpy predictions (the covariance prediction) from now on."""
    calls = [0]
    predict = ExtendedKalmanFilter.predict

    def counting(self: ExtendedKalmanFilter, u: Any = 0) -> None:
        calls[0] += 1
        predict(self, u)

    monkeypatch.setattr(ExtendedKalmanFilter, "predict", counting)
    return calls


@pytest.mark.parametrize(("interval_s", "rate_hz"), [(0.01, 250 / 3), (0.004, 250.0)])
def test_prediction_runs_at_ekf2_predict_us(
    monkeypatch: pytest.MonkeyPatch, interval_s: float, rate_hz: float
) -> None:
    """As EKF2 the filter predicts once per EKF2_PREDICT_US, a whole number of IMU samples
    (rounded as EKF2 does: three 4 ms samples for the 10 ms default), while the output
    still moves with every IMU sample."""
    registry = ParameterRegistry()
    registry.add(CopterEkfParams())
    assert registry.value("EKF2_PREDICT_US") == 0.01
    calls = count_predictions(monkeypatch)
    params = dataclasses.replace(matched_params(), predict_interval_s=interval_s)
    _, instants = fly(37, 11.0, params, every_us=4000)
    seconds = (instants[-1].time_us - instants[0].time_us) * 1e-6
    assert calls[0] / seconds == pytest.approx(rate_hz, rel=0.02)
    times = [i.estimate.time_us for i in instants]
    assert np.all(np.diff(times) == 4000)
    assert max(i.horizontal_error for i in between(instants, 5.0, 11.0)) < 1.0
