"""Machinery shared by the copter and rover estimators.

* :class:`EkfParams`: the EKF2 parameters both filters read (IMU process noise, GPS noise,
  delay and gates, magnetometer checks, aiding timeouts), and :class:`GpsMeasurement`, a GPS
  sample in the local frame with EKF2's noise.
* :class:`AidSource`: PX4-style innovation gating of one measurement source, its last
  innovations and test ratios, and the decision to reset the state to a source that has been
  rejected for long but consistently.
* :class:`FailureMonitor` and :class:`MagnetometerCheck`: latched sensor-failure detection.
* :class:`DelayLine`: measurements waiting for the delayed fusion horizon to reach them;
  :class:`ImuDownSampler`: when enough IMU samples have reached the horizon for one
  prediction (EKF2_PREDICT_US); :class:`UpdateBatch`: the measurement rows accepted at one
  horizon step, fused by sequential scalar updates of the filterpy filter's ``x`` and ``P``.
* :class:`EstimatorFlags` and :class:`EstimatorStatus`: what MAVLink ESTIMATOR_STATUS carries.

The innovation test is EKF2's (``src/modules/ekf2/EKF``): for an innovation ν with
variance S = H P Hᵀ + R and a gate γ in standard deviations, the test ratio is
ν² / (γ² S) and the measurement is rejected above 1. Sources fused as a group (a 3D
velocity, a horizontal position pair) are rejected as a whole when any axis fails, as EKF2
rejects a 2D/3D aid source.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntFlag
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from autopilot.geodesy import GeoReference
from autopilot.hardware import GpsFixType, GpsSample
from autopilot.params import check_params, param

_T = TypeVar("_T")

MICROSECONDS_PER_SECOND = 1_000_000


def to_us(seconds: float) -> int:
    """A duration [s] as whole microseconds."""
    return round(seconds * MICROSECONDS_PER_SECOND)


def all_finite(*values: float) -> bool:
    """Whether every value is finite: one NaN or infinity anywhere makes the sum non-finite."""
    return math.isfinite(sum(values))


def wrap_pi(angle: float) -> float:
    """An angle [rad] wrapped into [−π, π)."""
    return (angle + math.pi) % math.tau - math.pi


def magnetic_heading(
    field_frd: Sequence[float], roll: float, pitch: float, declination: float
) -> float:
    """True heading [rad] from a body-frame field [any unit] and the tilt [rad].

    The field is rotated into the level frame by roll and pitch; the magnetic heading is then
    ``atan2(−m_y, m_x)`` and the declination (east positive) turns it into a true heading.
    """
    mx, my, mz = field_frd
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    level_x = cp * mx + sp * sr * my + sp * cr * mz
    level_y = cr * my - sr * mz
    return wrap_pi(math.atan2(-level_y, level_x) + declination)


# --- parameters -------------------------------------------------------------------------


@dataclass(frozen=True)
class EkfParams:
    """EKF2 parameters common to both filters; defaults are PX4's unless stated.

    PX4's white-noise parameters are kept with their EKF2 meaning: the σ of one IMU sample,
    so one prediction over dt adds (σ·dt)² of angle or velocity variance. A sensor given
    as a noise density N sampled at f Hz has σ = N·√f. EKF2's bias-noise parameters depend
    on its fixed 100 Hz prediction rate; here they are densities, so the defaults are PX4's
    values converted at 100 Hz (σ·√0.01 s).
    """

    gyro_noise: float = param(
        1.5e-2,
        unit="rad/s",
        min=1e-4,
        max=0.1,
        doc="Gyro white noise σ per IMU sample (PX4 EKF2_GYR_NOISE).",
        name="EKF2_GYR_NOISE",
    )
    accel_noise: float = param(
        3.5e-1,
        unit="m/s²",
        min=0.01,
        max=1.0,
        doc="Accelerometer white noise σ per IMU sample (PX4 EKF2_ACC_NOISE).",
        name="EKF2_ACC_NOISE",
    )
    gyro_bias_noise: float = param(
        1.0e-4,
        unit="rad/s²/√Hz",
        min=0.0,
        max=0.01,
        doc="Gyro bias random-walk density (PX4 EKF2_GYR_B_NOISE 1e-3 at 100 Hz).",
        name="EKF2_GYR_B_NOISE",
    )
    accel_bias_noise: float = param(
        3.0e-4,
        unit="m/s³/√Hz",
        min=0.0,
        max=0.1,
        doc="Accelerometer bias random-walk density (PX4 EKF2_ACC_B_NOISE 3e-3 at 100 Hz).",
        name="EKF2_ACC_B_NOISE",
    )
    gps_pos_noise: float = param(
        0.5,
        unit="m",
        min=0.01,
        max=10.0,
        doc="Floor of the GPS horizontal position σ, the receiver's eph used above it; "
        "vertical is 1.5 × (PX4 EKF2_GPS_P_NOISE).",
        name="EKF2_GPS_P_NOISE",
    )
    gps_vel_noise: float = param(
        0.3,
        unit="m/s",
        min=0.01,
        max=5.0,
        doc="Floor of the GPS velocity σ, the receiver's speed accuracy used above it "
        "(PX4 EKF2_GPS_V_NOISE).",
        name="EKF2_GPS_V_NOISE",
    )
    gps_delay_s: float = param(
        0.110,
        unit="s",
        min=0.0,
        max=0.3,
        doc="Age of a GPS solution when it arrives (PX4 EKF2_GPS_DELAY, there in ms).",
        name="EKF2_GPS_DELAY",
    )
    gps_pos_gate: float = param(
        5.0,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="GPS position innovation gate (PX4 EKF2_GPS_P_GATE).",
        name="EKF2_GPS_P_GATE",
    )
    gps_vel_gate: float = param(
        5.0,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="GPS velocity innovation gate (PX4 EKF2_GPS_V_GATE).",
        name="EKF2_GPS_V_GATE",
    )
    mag_delay_s: float = param(
        0.0,
        unit="s",
        min=0.0,
        max=0.3,
        doc="Magnetometer delay (PX4 EKF2_MAG_DELAY, there in ms).",
        name="EKF2_MAG_DELAY",
    )
    mag_declination_rad: float = param(
        math.radians(3.0),
        unit="rad",
        min=-math.pi,
        max=math.pi,
        doc="Magnetic declination, east positive (PX4 EKF2_MAG_DECL, there in deg and "
        "looked up from the WMM; the default is the WMM at PX4's SITL home, Zürich).",
        name="EKF2_MAG_DECL",
    )
    mag_strength_gauss: float = param(
        0.48,
        unit="gauss",
        min=0.2,
        max=0.7,
        doc="Expected field strength (EKF2 looks it up from the WMM; Zürich ≈ 0.48).",
    )
    mag_strength_tolerance: float = param(
        0.2,
        unit="gauss",
        min=0.0,
        max=1.0,
        doc="Largest deviation from the expected strength a usable sample may have "
        "(PX4 EKF2_MAG_CHK_STR).",
        name="EKF2_MAG_CHK_STR",
    )
    mag_fail_time_s: float = param(
        0.5,
        unit="s",
        min=0.02,
        max=10.0,
        doc="A magnetometer failing its checks (strength, stale data, innovation test) "
        "without a break for this long is declared failed and no longer fused.",
    )
    noaid_timeout_s: float = param(
        5.0,
        unit="s",
        min=0.5,
        max=10.0,
        doc="Dead-reckoning time after which the horizontal solution is reported invalid "
        "(PX4 EKF2_NOAID_TOUT, there in µs).",
        name="EKF2_NOAID_TOUT",
    )
    reset_timeout_s: float = param(
        7.0,
        unit="s",
        min=1.0,
        max=60.0,
        doc="A source rejected this long by consistent measurements resets the states it "
        "measures (EKF2's reset_timeout_max, a constant there).",
    )
    predict_interval_s: float = param(
        0.01,
        unit="s",
        min=0.001,
        max=0.02,
        doc="Target interval of the filter's prediction at the fusion horizon: IMU samples "
        "are accumulated into one down-sampled sample of a whole number of IMU intervals "
        "(PX4 EKF2_PREDICT_US, there in µs).",
        name="EKF2_PREDICT_US",
    )
    align_time_s: float = param(
        1.0,
        unit="s",
        min=0.05,
        max=30.0,
        doc="IMU data averaged at rest before the filter initialises.",
    )
    gyro_bias_init: float = param(
        0.1,
        unit="rad/s",
        min=0.0,
        max=0.2,
        doc="1 σ gyro switch-on bias, the prior of the at-rest estimate (PX4 EKF2_GBIAS_INIT).",
        name="EKF2_GBIAS_INIT",
    )
    accel_bias_init: float = param(
        0.2,
        unit="m/s²",
        min=0.0,
        max=0.5,
        doc="1 σ accelerometer switch-on bias (PX4 EKF2_ABIAS_INIT).",
        name="EKF2_ABIAS_INIT",
    )
    attitude_init: float = param(
        0.1,
        unit="rad",
        min=0.0,
        max=0.5,
        doc="1 σ attitude uncertainty given to an explicit initialise() (PX4 EKF2_ANGERR_INIT).",
        name="EKF2_ANGERR_INIT",
    )

    def __post_init__(self) -> None:
        check_params(self)

    def gps_measurement(self, gps: GpsSample, origin: GeoReference) -> GpsMeasurement | None:
        """A 3D-fix GPS sample as a local measurement, ``None`` without a 3D fix.

        Noise is EKF2's: the parameters are floors under the receiver's eph, epv (vertical
        floor 1.5 × EKF2_GPS_P_NOISE) and speed accuracy. Raises :class:`ValueError` for
        NaN or infinite values.
        """
        if gps.fix_type < GpsFixType.FIX_3D:
            return None
        vn, ve, vd = gps.vel_ned.tolist()
        accuracies = (gps.eph_m, gps.epv_m, gps.speed_accuracy_mps)
        if not all_finite(gps.lat_deg, gps.lon_deg, gps.alt_m, vn, ve, vd, *accuracies):
            raise ValueError("GPS sample with NaN or infinite values")
        north, east, down = origin.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m).tolist()
        h = max(gps.eph_m, self.gps_pos_noise)
        v = max(gps.epv_m, 1.5 * self.gps_pos_noise)
        s = max(gps.speed_accuracy_mps, self.gps_vel_noise)
        return GpsMeasurement(
            gps.time_us - to_us(self.gps_delay_s),
            (north, east, down),
            (vn, ve, vd),
            h * h,
            v * v,
            s * s,
        )


@dataclass(frozen=True, slots=True)
class GpsMeasurement:
    """A GPS solution in the local frame.

    Attributes:
        time_us: the time it describes, arrival − EKF2_GPS_DELAY [µs].
        position_ned: [m]; velocity_ned: [m/s].
        var_horizontal, var_vertical: position noise variance per axis [m²].
        var_velocity: velocity noise variance per axis [m²/s²].
    """

    time_us: int
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    var_horizontal: float
    var_vertical: float
    var_velocity: float


# --- gating -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class InnovationRecord:
    """The last test of one measurement source.

    Attributes:
        time_us: time the measurement describes [µs].
        innovation: measurement minus prediction, per axis [measurement unit].
        innovation_variance: H P Hᵀ + R per axis [unit²].
        test_ratio: ν² / (γ² S) per axis; above 1 fails.
        rejected: the measurement was not fused.
    """

    time_us: int
    innovation: tuple[float, ...]
    innovation_variance: tuple[float, ...]
    test_ratio: tuple[float, ...]
    rejected: bool


class AidSource:
    """Gating and bookkeeping of one measurement source (EKF2's estimator_aid_source).

    Reset logic: while a source is rejected, consecutive rejected innovations are compared;
    if each differs from the previous one by no more than the gate allows for two independent
    samples (γ·√(S₁ + S₂) per axis), the measurements are consistent with one another and it
    is the estimate that has left them. Once that has lasted ``reset_timeout_us`` the owner
    should reset its states to the measurement (:meth:`reset_due`). A jumping source never
    builds such a streak and stays rejected.
    """

    __slots__ = (
        "_consistent_since_us",
        "_previous_rejected",
        "gate",
        "last",
        "reset_timeout_us",
        "time_last_fuse_us",
    )

    def __init__(self, gate: float, reset_timeout_us: int) -> None:
        self.gate = gate
        self.reset_timeout_us = reset_timeout_us
        self.last: InnovationRecord | None = None
        self.time_last_fuse_us: int | None = None
        self._consistent_since_us: int | None = None
        self._previous_rejected: InnovationRecord | None = None

    def test(
        self, time_us: int, innovation: Sequence[float], innovation_variance: Sequence[float]
    ) -> bool:
        """Gate one measurement; ``True`` if it may be fused. The caller fuses it and calls
        :meth:`fused`, or resets and calls :meth:`reset`."""
        gate2 = self.gate * self.gate
        pairs = zip(innovation, innovation_variance, strict=True)
        ratios = tuple([nu * nu / (gate2 * s) for nu, s in pairs])
        rejected = max(ratios) > 1.0
        record = InnovationRecord(
            time_us, tuple(innovation), tuple(innovation_variance), ratios, rejected
        )
        self.last = record
        if not rejected:
            self._consistent_since_us = None
            self._previous_rejected = None
            return True
        previous = self._previous_rejected
        if previous is None or not self._agrees(previous, record):
            self._consistent_since_us = time_us
        self._previous_rejected = record
        return False

    def _agrees(self, a: InnovationRecord, b: InnovationRecord) -> bool:
        gate2 = self.gate * self.gate
        return all(
            (x - y) ** 2 <= gate2 * (sx + sy)
            for x, y, sx, sy in zip(
                a.innovation,
                b.innovation,
                a.innovation_variance,
                b.innovation_variance,
                strict=True,
            )
        )

    def fused(self, time_us: int) -> None:
        """Record that the measurement at ``time_us`` [µs] was fused."""
        self.time_last_fuse_us = time_us

    def reset_due(self, time_us: int) -> bool:
        """Whether consistent rejected measurements have lasted the reset timeout."""
        since = self._consistent_since_us
        return since is not None and time_us - since >= self.reset_timeout_us

    def reset(self, time_us: int) -> None:
        """Record that the states were reset to this source at ``time_us`` [µs]."""
        self.time_last_fuse_us = time_us
        self._consistent_since_us = None
        self._previous_rejected = None

    def fused_within(self, time_us: int, timeout_us: int) -> bool:
        """Whether the source was fused (or reset to) in the ``timeout_us`` before ``time_us``."""
        last = self.time_last_fuse_us
        return last is not None and time_us - last <= timeout_us

    @property
    def rejecting(self) -> bool:
        """Whether the latest measurement was rejected."""
        return self.last is not None and self.last.rejected

    @property
    def test_ratio(self) -> float:
        """Largest test ratio of the latest measurement, 0 before any."""
        return max(self.last.test_ratio) if self.last is not None else 0.0


# --- failure detection ------------------------------------------------------------------


class FailureMonitor:
    """Latches a failure once a check has failed without a break for ``timeout_us``."""

    __slots__ = ("_bad_since_us", "failed", "timeout_us")

    def __init__(self, timeout_us: int) -> None:
        self.timeout_us = timeout_us
        self.failed = False
        self._bad_since_us: int | None = None

    def update(self, time_us: int, ok: bool) -> bool:
        """Record one check result at ``time_us`` [µs]; returns whether failed."""
        if ok:
            self._bad_since_us = None
        elif self._bad_since_us is None:
            self._bad_since_us = time_us
        if self._bad_since_us is not None and time_us - self._bad_since_us >= self.timeout_us:
            self.failed = True
        return self.failed


class MagnetometerCheck:
    """Magnetometer data checks and failure latch.

    A sample is unusable when its strength is off the expected field by more than the
    tolerance (EKF2_MAG_CHK_STR) or when it repeats the previous sample exactly: a live
    sensor's noise never repeats all three axes bit for bit, so a repeat is stale data, as
    PX4's sensor DataValidator flags it. A failed innovation test counts as well (reported by
    the filter through :meth:`report`). Failing without a break for the fail time latches
    the magnetometer as failed; a failed magnetometer is not fused again.

    Of the simulator's failure modes, ``zero`` fails the strength and stale checks,
    ``stuck`` the stale check (and the innovation test once the vehicle turns), and
    ``offset`` the innovation test and, in most orientations, the strength check.
    """

    __slots__ = ("_last", "_monitor", "reason", "strength", "tolerance")

    def __init__(self, strength_gauss: float, tolerance_gauss: float, fail_time_us: int) -> None:
        self.strength = strength_gauss
        self.tolerance = tolerance_gauss
        self._monitor = FailureMonitor(fail_time_us)
        self._last: tuple[float, float, float] | None = None
        self.reason: str | None = None

    @property
    def failed(self) -> bool:
        return self._monitor.failed

    def precheck(self, field: tuple[float, float, float]) -> str | None:
        """Why a sample [gauss] is unusable, or ``None`` if it may go to the innovation test."""
        stale = field == self._last
        self._last = field
        strength = math.sqrt(field[0] ** 2 + field[1] ** 2 + field[2] ** 2)
        if abs(strength - self.strength) > self.tolerance:
            return f"field strength {strength:.3f} gauss, expected {self.strength:.3f}"
        if stale:
            return "stale data"
        return None

    def report(self, time_us: int, problem: str | None) -> None:
        """Record the outcome of one sample: ``None`` if it was usable and fused."""
        was_failed = self._monitor.failed
        if self._monitor.update(time_us, problem is None) and not was_failed:
            self.reason = problem


# --- delayed fusion horizon -------------------------------------------------------------


class DelayLine(Generic[_T]):
    """Measurements waiting, in the order of the times they describe, for the fusion
    horizon to reach them (EKF2's per-sensor ring buffers, merged)."""

    __slots__ = ("_heap", "_sequence")

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, _T]] = []
        self._sequence = 0

    def push(self, time_us: int, item: _T, horizon_us: int) -> bool:
        """Queue ``item`` describing ``time_us`` [µs]; equal times keep arrival order. An item
        older than the horizon ``horizon_us`` can no longer be fused: it is dropped and
        ``False`` returned."""
        if time_us < horizon_us:
            return False
        heapq.heappush(self._heap, (time_us, self._sequence, item))
        self._sequence += 1
        return True

    def pop(self, horizon_us: int) -> tuple[int, _T] | None:
        """Remove and return the oldest item if it describes ``horizon_us`` or earlier."""
        heap = self._heap
        if heap and heap[0][0] <= horizon_us:
            time_us, _, item = heapq.heappop(heap)
            return time_us, item
        return None


class ImuDownSampler:
    """When the IMU samples make one down-sampled interval, one prediction of the filter
    (EKF2's ``ImuDownSampler``, as a clock: each filter accumulates its samples' delta
    angles and velocities itself).

    As EKF2: the number of samples required is the target interval over the low-passed
    IMU interval, rounded half up (with a 250 Hz IMU and the 10 ms default, three samples,
    12 ms); an interval ends with that many samples once it spans more than the interval
    of one sample fewer, or as soon as it spans more than that many nominal samples (late
    IMU data).
    """

    __slots__ = ("_dt_avg", "_min_span", "_required", "_target", "_target_span", "count", "span")

    def __init__(self, target_s: float) -> None:
        self._target = target_s
        self._dt_avg = 0.0
        self._required = 1
        self._target_span = 0.0
        self._min_span = 0.0
        self.count = 0
        self.span = 0.0

    def add(self, dt: float) -> bool:
        """Count one IMU interval [s]; ``True`` when the down-sampled interval is complete
        (then read :attr:`count` and :attr:`span` and call :meth:`reset`)."""
        avg = dt if self._dt_avg == 0.0 else 0.9 * self._dt_avg + 0.1 * dt
        self._dt_avg = avg
        if self.count == 0:
            # The epsilon keeps an exact half (10 ms over 4 ms) from rounding down when the
            # low-passed interval is an ulp above the true one.
            required = max(1, math.floor(self._target / avg + 0.5 + 1e-9))
            self._required = required
            self._target_span = required * avg
            self._min_span = max(avg * (required - 1), 0.5 * avg)
        self.count += 1
        self.span += dt
        return (
            self.count >= self._required and self.span > self._min_span
        ) or self.span > self._target_span

    def reset(self) -> None:
        """Start the next down-sampled interval."""
        self.count = 0
        self.span = 0.0


class UpdateBatch:
    """The measurement rows accepted at one horizon step, fused when the step ends.

    A row is one scalar measurement: its Jacobian row as the indices and values of its
    non-zero entries, its innovation and its noise variance. The rows have independent
    noise, so fusing them one after another, each with its own gain, gives the same estimate
    as fusing them as one vector, and needs no matrix inverse: :meth:`flush` runs EKF2's
    sequential scalar update on the filterpy filter's ``x`` and ``P`` in place instead of
    calling filterpy's ``update`` (a SciPy inverse, deep copies and full matrix products per
    call). Each row's covariance update is the Joseph form filterpy's ``update`` uses,
    written for one row: ``(I − K h) P (I − K h)ᵀ + K r Kᵀ = P − (K wᵀ + w Kᵀ)`` with
    ``w = P hᵀ − ½ s K``, ``s = h P hᵀ + r``, valid for any gain; P is symmetrised after
    the batch, as after filterpy's update before. Consecutive rows over the same three
    states (the magnetometer's, the odometry's, a GPS velocity) are fused as a group in
    their subspace (:func:`_fuse_in_subspace`), the same arithmetic with fewer numpy calls,
    which dominate the cost at these sizes.

    Innovations are taken at the state the batch started from (the filter's ``Hx`` is the
    caller's), so a later row's innovation is corrected by ``h (x − x₀)`` for what earlier
    rows moved the state; the same batch serves an error-state filter and a filter over
    the state itself.
    """

    __slots__ = ("_kf", "_n", "_rows")

    def __init__(self, kf: Any) -> None:
        self._kf = kf
        self._n = int(kf.dim_x)
        self._rows: list[tuple[tuple[int, ...], tuple[float, ...], float, float]] = []

    def add(
        self, indices: tuple[int, ...], values: tuple[float, ...], innovation: float, noise: float
    ) -> None:
        """Add one scalar row: Jacobian entries ``values`` at ``indices``, innovation and
        noise variance."""
        self._rows.append((indices, values, innovation, noise))

    def flush(self) -> bool:
        """Fuse the rows and symmetrise P; ``False`` if there were none. The state
        correction is added to ``kf.x`` (for an error-state owner to inject)."""
        rows = self._rows
        if not rows:
            return False
        kf = self._kf
        P = kf.P
        dx = np.zeros(self._n)  # what the rows fused so far moved the state
        start, count = 0, len(rows)
        while start < count:
            # Consecutive rows over the same three states go as one group (see
            # _fuse_in_subspace); others one by one.
            indices = rows[start][0]
            end = start + 1
            if len(indices) == 3:
                while end < count and rows[end][0] == indices:
                    end += 1
            if end - start > 1:
                _fuse_in_subspace(P, dx, rows[start:end], indices)
            else:
                _fuse_row(P, dx, *rows[start])
            start = end
        kf.x = kf.x + dx
        kf.P = 0.5 * (P + P.T)
        rows.clear()
        return True

    def __bool__(self) -> bool:
        """Whether rows wait to be fused."""
        return bool(self._rows)

    def clear(self) -> None:
        self._rows.clear()


def _fuse_row(
    P: NDArray[np.float64],
    dx: NDArray[np.float64],
    indices: tuple[int, ...],
    values: tuple[float, ...],
    innovation: float,
    noise: float,
) -> None:
    """One scalar Joseph update of P and the state correction ``dx``, in place."""
    if len(indices) == 1:
        i, v = indices[0], values[0]
        Ph = P[i] * v  # P is symmetric: its row is its column
        s = noise + v * Ph.item(i)
        nu = innovation - v * dx.item(i)
    else:
        h = np.zeros(len(dx))
        for i, v in zip(indices, values, strict=True):
            h[i] = v
        Ph = P.dot(h)
        s, nu = noise, innovation
        for i, v in zip(indices, values, strict=True):
            s += v * Ph.item(i)
            nu -= v * dx.item(i)
    if not s > 0.0:
        return  # a degenerate row; never for a positive noise variance
    K = Ph * (1.0 / s)
    dx += K * nu
    w = Ph - K * (0.5 * s)
    m = np.multiply.outer(K, w)
    P -= m
    P -= m.T


def _fuse_in_subspace(
    P: NDArray[np.float64],
    dx: NDArray[np.float64],
    rows: list[tuple[tuple[int, ...], tuple[float, ...], float, float]],
    support: tuple[int, ...],
) -> None:
    """The scalar Joseph updates of ``rows``, one after another, when all are over the same
    three states ``support`` = I (ascending).

    Every gain then lies in the span of C = P[:, I], so the rows' updates add up to
    P − C G Cᵀ and dx + C d for a symmetric 3 × 3 G and a 3-vector d. The recursion runs on
    those and B = P[I, I] in plain floats: for a row h (h̃ on I), P hᵀ = C g with
    g = h̃ − G B h̃, s = h̃ᵀB g + r, gain K = C k with k = g / s, and the Joseph term
    K wᵀ + w Kᵀ (w = P hᵀ − ½ s K) is C (k w̃ᵀ + w̃ kᵀ) Cᵀ with w̃ = g − ½ s k. P and dx are
    then written once: the same arithmetic as updating P row by row, in a fraction of the
    numpy calls, which dominate at these sizes.
    """
    i0, i1, i2 = support
    if i2 == i0 + 2:
        C = P[:, i0 : i0 + 3]  # a view: read before P is written below
        block = P[i0 : i0 + 3, i0 : i0 + 3]
    else:
        C = P[:, list(support)]
        block = C[list(support)]
    (b00, b01, b02), (_, b11, b12), (_, _, b22) = block.tolist()  # B = P[I, I]
    m0, m1, m2 = dx.item(i0), dx.item(i1), dx.item(i2)  # earlier rows' correction on I
    g00 = g01 = g02 = g11 = g12 = g22 = 0.0
    d0 = d1 = d2 = 0.0
    for _, (v0, v1, v2), innovation, noise in rows:
        h0 = b00 * v0 + b01 * v1 + b02 * v2  # B h̃
        h1 = b01 * v0 + b11 * v1 + b12 * v2
        h2 = b02 * v0 + b12 * v1 + b22 * v2
        c0 = v0 - (g00 * h0 + g01 * h1 + g02 * h2)  # g
        c1 = v1 - (g01 * h0 + g11 * h1 + g12 * h2)
        c2 = v2 - (g02 * h0 + g12 * h1 + g22 * h2)
        s = noise + h0 * c0 + h1 * c1 + h2 * c2
        if not s > 0.0:
            continue  # a degenerate row; never for a positive noise variance
        nu = innovation - (v0 * m0 + v1 * m1 + v2 * m2) - (h0 * d0 + h1 * d1 + h2 * d2)
        k0, k1, k2 = c0 / s, c1 / s, c2 / s
        half = 0.5 * s
        w0, w1, w2 = c0 - half * k0, c1 - half * k1, c2 - half * k2
        g00 += 2.0 * k0 * w0
        g11 += 2.0 * k1 * w1
        g22 += 2.0 * k2 * w2
        g01 += k0 * w1 + w0 * k1
        g02 += k0 * w2 + w0 * k2
        g12 += k1 * w2 + w1 * k2
        d0 += k0 * nu
        d1 += k1 * nu
        d2 += k2 * nu
    G = np.array([[g00, g01, g02], [g01, g11, g12], [g02, g12, g22]])
    M = C @ G @ C.T
    dx += C.dot((d0, d1, d2))
    P -= M


def innovation_variance(
    P: NDArray[np.float64], indices: tuple[int, ...], values: tuple[float, ...], noise: float
) -> float:
    """``h P hᵀ + r`` for a Jacobian row ``h`` with ``values`` at ``indices``."""
    item = P.item
    if len(indices) == 1:
        return noise + values[0] * values[0] * item(indices[0], indices[0])
    s = noise
    for k, (i, a) in enumerate(zip(indices, values, strict=True)):
        s += a * a * item(i, i)
        for j, b in zip(indices[k + 1 :], values[k + 1 :], strict=True):
            s += 2.0 * a * b * item(i, j)
    return s


# --- status -----------------------------------------------------------------------------


class EstimatorFlags(IntFlag):
    """MAVLink ``ESTIMATOR_STATUS_FLAGS``, bit for bit."""

    ATTITUDE = 1
    VELOCITY_HORIZ = 2
    VELOCITY_VERT = 4
    POS_HORIZ_REL = 8
    POS_HORIZ_ABS = 16
    POS_VERT_ABS = 32
    POS_VERT_AGL = 64
    CONST_POS_MODE = 128
    PRED_POS_HORIZ_REL = 256
    PRED_POS_HORIZ_ABS = 512
    GPS_GLITCH = 1024
    ACCEL_ERROR = 2048


_FLAG_PROBLEMS = {
    EstimatorFlags.ATTITUDE: "attitude not aligned",
    EstimatorFlags.VELOCITY_HORIZ: "no horizontal velocity aiding within EKF2_NOAID_TOUT",
    EstimatorFlags.VELOCITY_VERT: "no vertical aiding within EKF2_NOAID_TOUT",
    EstimatorFlags.POS_HORIZ_ABS: "no GPS position within EKF2_NOAID_TOUT",
    EstimatorFlags.POS_VERT_ABS: "no height measurement within EKF2_NOAID_TOUT",
}


_ACCEL_ERROR = EstimatorFlags.ACCEL_ERROR.value
_CONST_POS_MODE = EstimatorFlags.CONST_POS_MODE.value
_REQUIRED = [(flag.value, problem) for flag, problem in _FLAG_PROBLEMS.items()]


def unhealthy_reason(flags: EstimatorFlags) -> str | None:
    """Why a solution with ``flags`` is unfit for position control, ``None`` if it is fit."""
    bits = int(flags)  # plain int arithmetic: IntFlag operators are slow
    if bits & _ACCEL_ERROR:
        return "accelerometer error: vertical innovations fail together"
    if bits & _CONST_POS_MODE:
        return "constant position mode: no GPS yet"
    for flag, problem in _REQUIRED:
        if not bits & flag:
            return problem
    return None


@dataclass(frozen=True, slots=True)
class Kinematics:
    """The motion state at the newest IMU sample, without covariances: what a controller
    reads every control step (``estimate()`` also carries the covariance forward, which a
    controller does not need and which costs several times more).

    Attributes:
        time_us: time of the solution [µs].
        position_ned: [m]; velocity_ned: [m/s].
        quaternion: attitude ``[w, x, y, z]``, body FRD -> NED.
        yaw: heading [rad].
        gyro_bias: estimated gyro bias, body FRD [rad/s].
    """

    time_us: int
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    yaw: float
    gyro_bias: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class EstimatorStatus:
    """What MAVLink ESTIMATOR_STATUS reports (PX4 fills it from EKF2 the same way).

    Attributes:
        time_us: time of the solution [µs].
        flags: solution status.
        vel_ratio: largest velocity test ratio of the latest GPS velocity.
        pos_horiz_ratio: largest horizontal position test ratio of the latest GPS position.
        pos_vert_ratio: largest latest vertical position test ratio (baro or GPS height).
        mag_ratio: largest test ratio of the latest magnetometer sample.
        pos_horiz_accuracy: 1 σ horizontal position accuracy, √(P_NN + P_EE) [m]; after
            EKF2_NOAID_TOUT of dead reckoning with GPS data present, at least the GPS
            position innovation, as EKF2 reports it.
        pos_vert_accuracy: 1 σ vertical position accuracy [m].
        mag_failed: the magnetometer was declared failed and is not fused.
        mag_failure_reason: the check that failed it, ``None`` while healthy.
    """

    time_us: int
    flags: EstimatorFlags
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float
    pos_horiz_accuracy: float
    pos_vert_accuracy: float
    mag_failed: bool
    mag_failure_reason: str | None


def reset_states(
    P: NDArray[np.float64], indices: Sequence[int], variances: Sequence[float]
) -> None:
    """Reset states of covariance ``P`` in place: no correlation with the others, the given
    variances on the diagonal (EKF2's state resets)."""
    P[indices, :] = 0.0
    P[:, indices] = 0.0
    P[indices, indices] = variances
