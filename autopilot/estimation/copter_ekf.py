"""Multirotor navigation filter after PX4's EKF2: an error-state EKF on filterpy.

State and errors
    The nominal state is position and velocity in NED, the attitude quaternion (body FRD ->
    NED), gyro and accelerometer biases and the barometer's offset from true height. The
    filter (a :class:`filterpy.kalman.ExtendedKalmanFilter`) estimates the 16 errors of that
    state, ``δx = truth − nominal``: δp, δv, the attitude error as a rotation vector in NED
    (``R_true = Exp(δθ)·R``), δb_g, δb_a and δb_baro. Its mean is zero between updates: a
    prediction propagates the nominal state (``predict_x``) and the error covariance; an
    update's mean is injected into the nominal state and zeroed. The baro offset is a state
    because the GPS is the height reference (EKF2_HGT_REF's default) and a barometer drifts;
    EKF2 estimates that offset in a side filter with process noise ``baro_bias_nsd``.

Prediction (:meth:`CopterEkf.predict`)
    As EKF2, the filter does not predict at the IMU rate. Each IMU sample is integrated onto
    the output state (strapdown, trapezoidal rule: the body rate averaged over the sample
    interval rotates the attitude, the NED specific force is averaged between its ends), and
    the samples are down-sampled on arrival into intervals of EKF2_PREDICT_US (a whole number
    of IMU samples, rounded as EKF2's ``ImuDownSampler`` does: three at 250 Hz and 10 ms,
    so 83 predictions a second): the rotation over the interval and the velocity and
    position changes due to specific force, in the body frame at its start, accumulated from
    the same strapdown. The horizon applies one interval per prediction (nominal state and
    covariance, filterpy's ``predict``), correcting it for any bias change since the samples
    arrived; with constant biases that is exactly the IMU-rate integration. The covariance
    uses the first-order transition over the interval (with the second-order position
    couplings) and EKF2's discrete noise summed over its samples (see
    :class:`~autopilot.estimation.common.EkfParams`).

Delayed fusion horizon and output predictor
    As EKF2, the filter runs behind real time by the largest sensor delay (EKF2_GPS_DELAY,
    0.11 s): down-sampled IMU intervals and measurements wait in buffers, and each
    measurement is fused when the horizon reaches the time it describes (arrival − delay),
    against the state at that time, so a 0.11 s old GPS solution is compared with where the
    vehicle was 0.11 s ago. It is fused at the first prediction at or after its time, its
    prediction carried back over the gap (under one EKF2_PREDICT_US): position and height by
    the velocity, velocity by the acceleration, the magnetometer's expected field by the body
    rate (EKF2 fuses at the down-sampled sample without carrying back). An output predictor
    integrates each new IMU sample onto the newest output state and keeps the states over
    the window; whenever the horizon fuses, the difference between the horizon state and the
    output state at the same instant is added to every state in the window (velocity error
    also advancing the positions after it, attitude error rotating every attitude), so the
    output equals the horizon propagated to now. This is EKF2's output predictor with the
    full correction at once instead of EKF2_TAU_VEL/POS smoothing, so the covariance
    describes the output. :meth:`CopterEkf.estimate` reports the output state with the
    horizon covariance propagated over the window by one first-order step.

Measurements
    GPS position and velocity: horizontal position, height and 3D velocity are gated as three
    sources (EKF2_GPS_P_GATE, EKF2_GPS_V_GATE); noise is EKF2's: the parameters are floors
    under the receiver's eph, epv and speed accuracy. Barometer: height plus offset
    (EKF2_BARO_NOISE, EKF2_BARO_GATE). Magnetometer: the 3-axis field against the earth field
    from the declination, inclination and strength parameters (EKF2_MAG_NOISE,
    EKF2_MAG_GATE); no body-field (hard-iron) states. Gated per body axis; fused as its NED
    innovation's two components across the earth field, the same information as the three
    body axes for isotropic noise (the component along the field carries none).
    Everything accepted at one prediction is fused as EKF2 fuses, one scalar row after
    another with its own gain (:class:`~autopilot.estimation.common.UpdateBatch`: Joseph
    form on the filterpy filter's ``x`` and ``P``, no matrix inverse).

Initialisation
    Automatic, with the vehicle at rest: IMU samples are averaged for ``align_time_s``
    (restarting if the specific force is not ≈ g), then roll and pitch come from the mean
    specific force, the gyro bias from the mean rate, yaw from the latest magnetometer sample
    that passes the strength check (tilt-compensated, plus declination), height from the
    latest barometer sample or GPS fix. The attitude covariance carries the correlation of
    the levelling error with the unknown accelerometer bias (EKF2_ABIAS_INIT). With a 3D GPS
    fix the position comes from it; without one the filter starts at the NED origin in
    constant-position mode, fusing the start position with EKF2_NOAID_NOISE every 0.2 s as
    EKF2 does, until the first fix resets position and velocity to GPS.
    :meth:`CopterEkf.initialise` instead starts from a given state.

GPS loss, glitches and resets
    While GPS is rejected or absent the filter dead-reckons on the IMU, barometer and
    magnetometer; the position covariance grows. After EKF2_NOAID_TOUT without horizontal
    aiding the solution is flagged invalid (no position/velocity flags, unhealthy), and the
    next GPS fix resets horizontal position and velocity to it, as EKF2 restarts GPS fusion.
    A source whose measurements have been rejected for ``reset_timeout_s`` (7 s, EKF2's
    reset_timeout_max) while agreeing with one another (see
    :class:`~autopilot.estimation.common.AidSource`) resets the states it measures: a steady
    offset means the estimate, not the GPS, has moved. A glitch shorter than that is ridden
    out on velocity aiding, flagged as GPS_GLITCH while rejected. EKF2 also fuses a fake
    position after EKF2_NOAID_TOUT in flight; this filter does not, since it biases dead
    reckoning, and uses constant-position mode only before the first fix.

Failure detection
    Magnetometer: see :class:`~autopilot.estimation.common.MagnetometerCheck`; a failed
    magnetometer is no longer fused. Accelerometer: as EKF2's bad_acc_vertical, vertical
    velocity and vertical position innovations both failing with the same sign flag
    ACCEL_ERROR for 10 s (EKF2's BADACC_PROBATION), during which the accelerometer process
    noise is raised to EKF2's BADACC_BIAS_PNOISE so that the filter can follow and recover.

Inputs with NaN or infinite values, and IMU samples not newer than the last, are ignored and
counted (:attr:`CopterEkf.rejected_inputs`); they never reach the state.

Reference: PX4-Autopilot ``src/modules/ekf2`` (EKF2), parameters in ``ekf2_params.c``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.estimation.common import (
    AidSource,
    DelayLine,
    EkfParams,
    EstimatorFlags,
    EstimatorStatus,
    GpsMeasurement,
    ImuDownSampler,
    InnovationRecord,
    Kinematics,
    MagnetometerCheck,
    UpdateBatch,
    all_finite,
    innovation_variance,
    magnetic_heading,
    reset_states,
    to_us,
    unhealthy_reason,
)
from autopilot.geodesy import GeoReference
from autopilot.hardware import BaroSample, GpsSample, ImuSample, MagSample
from autopilot.params import param
from autopilot.rotation import dcm_from_quat, quat_from_euler, quat_product

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

# Error-state layout.
POS, VEL, ATT, GYRO_BIAS, ACCEL_BIAS, BARO_BIAS = 0, 3, 6, 9, 12, 15
N_STATES = 16
_ATT_INDICES = (ATT, ATT + 1, ATT + 2)
_VEL_INDICES = (VEL, VEL + 1, VEL + 2)
_BARO_INDICES = (POS + 2, VEL + 2, BARO_BIAS)

_G = STANDARD_GRAVITY_MPS2
_BADACC_PROBATION_US = 10_000_000  # EKF2 BADACC_PROBATION
_BADACC_ACCEL_NOISE = 4.9  # EKF2 BADACC_BIAS_PNOISE [m/s²]
_FAKE_POS_INTERVAL_US = 200_000  # EKF2 fuses its fake position at 5 Hz
_ALIGN_ACCEL_TOLERANCE = 0.1  # levelling restarts if |f| is off g by more than 10 %

_ATTITUDE = EstimatorFlags.ATTITUDE.value
_HORIZONTAL_RELATIVE = (
    EstimatorFlags.VELOCITY_HORIZ | EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.PRED_POS_HORIZ_REL
).value
_HORIZONTAL_ABSOLUTE = (EstimatorFlags.POS_HORIZ_ABS | EstimatorFlags.PRED_POS_HORIZ_ABS).value
_VELOCITY_VERT = EstimatorFlags.VELOCITY_VERT.value
_POS_VERT_ABS = EstimatorFlags.POS_VERT_ABS.value
_CONST_POS_MODE = EstimatorFlags.CONST_POS_MODE.value
_GPS_GLITCH = EstimatorFlags.GPS_GLITCH.value
_ACCEL_ERROR = EstimatorFlags.ACCEL_ERROR.value


@dataclass(frozen=True)
class CopterEkfParams(EkfParams):
    """EKF2 parameters of the multirotor filter; defaults are PX4's unless stated."""

    baro_noise: float = param(
        3.5,
        unit="m",
        min=0.01,
        max=15.0,
        doc="Barometric height noise σ (PX4 EKF2_BARO_NOISE).",
        name="EKF2_BARO_NOISE",
    )
    baro_gate: float = param(
        5.0,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="Barometric height innovation gate (PX4 EKF2_BARO_GATE).",
        name="EKF2_BARO_GATE",
    )
    baro_delay_s: float = param(
        0.0,
        unit="s",
        min=0.0,
        max=0.3,
        doc="Barometer delay (PX4 EKF2_BARO_DELAY, there in ms).",
        name="EKF2_BARO_DELAY",
    )
    baro_bias_noise: float = param(
        0.13,
        unit="m/√s",
        min=0.0,
        max=1.0,
        doc="Random-walk density of the barometer's offset (EKF2's baro_bias_nsd constant).",
    )
    mag_noise: float = param(
        5.0e-2,
        unit="gauss",
        min=1e-3,
        max=1.0,
        doc="Magnetometer noise σ per axis (PX4 EKF2_MAG_NOISE).",
        name="EKF2_MAG_NOISE",
    )
    mag_gate: float = param(
        3.0,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="Magnetometer innovation gate (PX4 EKF2_MAG_GATE).",
        name="EKF2_MAG_GATE",
    )
    mag_inclination_rad: float = param(
        math.radians(63.0),
        unit="rad",
        min=-math.pi / 2,
        max=math.pi / 2,
        doc="Field inclination, down positive (EKF2 looks it up from the WMM; Zürich ≈ 63°).",
    )
    noaid_noise: float = param(
        10.0,
        unit="m",
        min=0.5,
        max=50.0,
        doc="Noise σ of the fake position fused in constant-position mode (PX4 EKF2_NOAID_NOISE).",
        name="EKF2_NOAID_NOISE",
    )

    def field_ned(self) -> tuple[float, float, float]:
        """The expected earth field in NED [gauss]."""
        horizontal = self.mag_strength_gauss * math.cos(self.mag_inclination_rad)
        return (
            horizontal * math.cos(self.mag_declination_rad),
            horizontal * math.sin(self.mag_declination_rad),
            self.mag_strength_gauss * math.sin(self.mag_inclination_rad),
        )


@dataclass(frozen=True, slots=True)
class CopterEstimate:
    """The navigation solution at the newest IMU sample.

    Attributes:
        time_us: time of the solution [µs].
        position_ned: [m]; velocity_ned: [m/s].
        quaternion: attitude body FRD -> NED, ``[w, x, y, z]``.
        gyro_bias: [rad/s]; accel_bias: [m/s²], body FRD.
        baro_bias: barometer reading minus true height [m].
        position_covariance, velocity_covariance: 3 × 3 NED blocks [m²], [m²/s²].
        healthy: fit for position control (see :func:`common.unhealthy_reason`).
        unhealthy_reason: why not, ``None`` when healthy.
    """

    time_us: int
    position_ned: Vector
    velocity_ned: Vector
    quaternion: Vector
    gyro_bias: Vector
    accel_bias: Vector
    baro_bias: float
    position_covariance: Matrix
    velocity_covariance: Matrix
    healthy: bool
    unhealthy_reason: str | None


@dataclass(frozen=True, slots=True)
class CopterInnovations:
    """The last test of each measurement source, ``None`` before its first."""

    gps_position_horizontal: InnovationRecord | None
    gps_position_vertical: InnovationRecord | None
    gps_velocity: InnovationRecord | None
    baro: InnovationRecord | None
    mag: InnovationRecord | None


# --- strapdown kernel -------------------------------------------------------------------
# Plain float arithmetic: for 3-vectors it is several times faster than numpy calls.

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Dcm = tuple[float, float, float, float, float, float, float, float, float]
# A fusion at the horizon: (measurement time [µs], its lead on the horizon [s] (≤ 0), data).
_Fusion = Callable[[int, float, Any], None]


def _vec3(values: Sequence[float]) -> Vec3:
    x, y, z = values
    return (float(x), float(y), float(z))


def _quat(values: Sequence[float]) -> Quat:
    w, x, y, z = values
    return (float(w), float(x), float(y), float(z))


def _dcm(q: Quat) -> Dcm:
    w, x, y, z = q
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - w * z),
        2 * (x * z + w * y),
        2 * (x * y + w * z),
        1 - 2 * (x * x + z * z),
        2 * (y * z - w * x),
        2 * (x * z - w * y),
        2 * (y * z + w * x),
        1 - 2 * (x * x + y * y),
    )


def _rotate(r: Dcm, v: Vec3) -> Vec3:
    return (
        r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
        r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
        r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
    )


def _quat_exp(rx: float, ry: float, rz: float) -> Quat:
    """Unit quaternion of a rotation vector [rad]."""
    angle2 = rx * rx + ry * ry + rz * rz
    if angle2 < 1e-12:
        c, s = 1.0 - angle2 / 8.0, 0.5 - angle2 / 48.0
    else:
        angle = math.sqrt(angle2)
        c, s = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
    return (c, s * rx, s * ry, s * rz)


def _normalised(q: Quat) -> Quat:
    n = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] * n, q[1] * n, q[2] * n, q[3] * n)


@dataclass(slots=True)
class _Strapdown:
    """One inertial solution and the corrected IMU sample that ended its last step."""

    position: Vec3
    velocity: Vec3
    quaternion: Quat
    rate: Vec3 | None = None
    accel_ned: Vec3 | None = None


# A down-sampled IMU interval (EKF2's down-sampled IMU sample), as the horizon takes it:
# end time [µs], span [s], IMU samples, the rotation over it (start body frame -> end body
# frame), the velocity and position changes due to specific force in the start body frame,
# the mean gyro and accelerometer biases they were corrected with, and the last corrected
# rate and specific force (body frame).
_Interval = tuple[int, float, int, Quat, Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]

# One output record: time since the predictor's start [s], position, velocity, attitude as
# integrated, and the accumulated corrections (A, B, Q) when it was written.
_Record = tuple[float, Vec3, Vec3, Quat, Vec3, Vec3, Quat]


class _OutputPredictor:
    """EKF2's output predictor: the horizon's solution carried forward to the newest IMU
    sample, and EKF2's IMU down-sampler feeding the horizon.

    Each IMU sample is integrated onto the newest output state (strapdown, trapezoidal
    rule: the bias-corrected rate averaged over the interval rotates the attitude, the NED
    specific force is averaged between the interval's ends); the states at the horizon's
    future times (the ends of down-sampled intervals) are recorded for the window back to the
    horizon. When the horizon fuses, the difference between its state and the record at the
    same instant is applied to everything after that instant: position and velocity errors
    add (a velocity error also moving each later position by its lead on the horizon), the
    attitude error rotates every later attitude. Records are not rewritten:
    corrections accumulate as A = Σ(δp − t·δv), B = Σ δv and Q = Π δq, and a record is brought
    up to date when read, so a correction costs the same whatever the window's length.

    Down-sampling (as EKF2, on arrival): the samples are grouped into intervals of
    EKF2_PREDICT_US (:class:`~autopilot.estimation.common.ImuDownSampler`); over each, the
    velocity and position changes due to specific force are summed in NED as the strapdown
    integrates them, and at its end expressed in the body frame at its start, with the
    rotation over it: what one prediction of the horizon applies. An attitude correction
    rotates the open interval's sums and start frame with the attitude, and a position or
    velocity correction does not enter them, so an interval carries only IMU data (corrected
    with the biases of the time; the horizon re-corrects for its own). With constant biases
    one application moves the horizon exactly as the IMU-rate steps would.
    """

    __slots__ = (
        "_a",
        "_b",
        "_bias_a",
        "_bias_g",
        "_bias_mark_us",
        "_bias_sum_a",
        "_bias_sum_g",
        "_clock",
        "_epoch_us",
        "_q",
        "_q_start",
        "_sp",
        "_sv",
        "_window",
        "state",
        "time_us",
    )

    def __init__(
        self, time_us: int, state: _Strapdown, gyro_bias: Vec3, predict_interval_s: float
    ) -> None:
        self.state = state
        self.time_us = time_us
        self._epoch_us = time_us
        self._a: Vec3 = (0.0, 0.0, 0.0)
        self._b: Vec3 = (0.0, 0.0, 0.0)
        self._q: Quat = (1.0, 0.0, 0.0, 0.0)
        self._window: deque[_Record] = deque()
        self._window.append(
            (0.0, state.position, state.velocity, state.quaternion, self._a, self._b, self._q)
        )
        self._clock = ImuDownSampler(predict_interval_s)
        self._q_start = state.quaternion
        self._sv: Vec3 = (0.0, 0.0, 0.0)
        self._sp: Vec3 = (0.0, 0.0, 0.0)
        self._bias_g = gyro_bias
        self._bias_a: Vec3 = (0.0, 0.0, 0.0)
        self._bias_sum_g: Vec3 = (0.0, 0.0, 0.0)
        self._bias_sum_a: Vec3 = (0.0, 0.0, 0.0)
        self._bias_mark_us = time_us

    def step(self, time_us: int, rate: Vec3, force: Vec3, dt: float) -> _Interval | None:
        """Integrate one bias-corrected IMU sample onto the newest state; returns the
        down-sampled interval it completes, if it does. (The quaternion kernel is inlined:
        this runs for every IMU sample.)"""
        s = self.state
        rx, ry, rz = rate
        r0 = s.rate or rate
        ax = 0.5 * (r0[0] + rx) * dt
        ay = 0.5 * (r0[1] + ry) * dt
        az = 0.5 * (r0[2] + rz) * dt
        angle2 = ax * ax + ay * ay + az * az
        if angle2 < 1e-12:
            c, sn = 1.0 - angle2 / 8.0, 0.5 - angle2 / 48.0
        else:
            angle = math.sqrt(angle2)
            c, sn = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
        bx, by, bz = sn * ax, sn * ay, sn * az
        w0, x0, y0, z0 = s.quaternion
        w = w0 * c - x0 * bx - y0 * by - z0 * bz
        x = w0 * bx + x0 * c + y0 * bz - z0 * by
        y = w0 * by - x0 * bz + y0 * c + z0 * bx
        z = w0 * bz + x0 * by - y0 * bx + z0 * c
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
        q = (w, x, y, z)
        fx, fy, fz = force
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        a1 = (
            (1 - 2 * (yy + zz)) * fx + 2 * (xy - wz) * fy + 2 * (xz + wy) * fz,
            2 * (xy + wz) * fx + (1 - 2 * (xx + zz)) * fy + 2 * (yz - wx) * fz,
            2 * (xz - wy) * fx + 2 * (yz + wx) * fy + (1 - 2 * (xx + yy)) * fz,
        )
        a0 = s.accel_ned or a1
        # Velocity change due to specific force, trapezoidal; gravity added separately.
        hdt = 0.5 * dt
        dvx, dvy, dvz = (a0[0] + a1[0]) * hdt, (a0[1] + a1[1]) * hdt, (a0[2] + a1[2]) * hdt
        v0, p0 = s.velocity, s.position
        v1 = (v0[0] + dvx, v0[1] + dvy, v0[2] + dvz + _G * dt)
        p1 = (
            p0[0] + (v0[0] + v1[0]) * hdt,
            p0[1] + (v0[1] + v1[1]) * hdt,
            p0[2] + (v0[2] + v1[2]) * hdt,
        )
        s.position, s.velocity, s.quaternion = p1, v1, q
        s.rate, s.accel_ned = rate, a1
        self.time_us = time_us
        # The open down-sampled interval's specific-force sums, NED.
        sv, sp = self._sv, self._sp
        sv1 = (sv[0] + dvx, sv[1] + dvy, sv[2] + dvz)
        self._sp = (
            sp[0] + (sv[0] + sv1[0]) * hdt,
            sp[1] + (sv[1] + sv1[1]) * hdt,
            sp[2] + (sv[2] + sv1[2]) * hdt,
        )
        self._sv = sv1
        if not self._clock.add(dt):
            return None
        # Only the states at the ends of intervals are ever read back: the horizon's times.
        self._window.append(
            ((time_us - self._epoch_us) * 1e-6, p1, v1, q, self._a, self._b, self._q)
        )
        return self._close(rate, force)

    def _close(self, rate: Vec3, force: Vec3) -> _Interval:
        """End the open interval at the newest sample and start the next."""
        clock = self._clock
        span, samples = clock.span, clock.count
        clock.reset()
        self._mark_biases()
        scale = 1.0 / span
        sg, sa = self._bias_sum_g, self._bias_sum_a
        mean_g = (sg[0] * scale, sg[1] * scale, sg[2] * scale)
        mean_a = (sa[0] * scale, sa[1] * scale, sa[2] * scale)
        self._bias_sum_g = self._bias_sum_a = (0.0, 0.0, 0.0)
        q0, q1 = self._q_start, self.state.quaternion
        r0 = _dcm(q0)
        rotation = _normalised(quat_product((q0[0], -q0[1], -q0[2], -q0[3]), q1))
        interval = (
            self.time_us,
            span,
            samples,
            rotation,
            _rotate_back(r0, self._sv),
            _rotate_back(r0, self._sp),
            mean_g,
            mean_a,
            rate,
            force,
        )
        self._q_start = q1
        self._sv = self._sp = (0.0, 0.0, 0.0)
        return interval

    def _mark_biases(self) -> None:
        """Add the biases in force since the last mark to the open interval's sums."""
        elapsed = (self.time_us - self._bias_mark_us) * 1e-6
        self._bias_mark_us = self.time_us
        if elapsed > 0.0:
            g, a, sg, sa = self._bias_g, self._bias_a, self._bias_sum_g, self._bias_sum_a
            self._bias_sum_g = (
                sg[0] + g[0] * elapsed,
                sg[1] + g[1] * elapsed,
                sg[2] + g[2] * elapsed,
            )
            self._bias_sum_a = (
                sa[0] + a[0] * elapsed,
                sa[1] + a[1] * elapsed,
                sa[2] + a[2] * elapsed,
            )

    def set_biases(self, gyro_bias: Vec3, accel_bias: Vec3) -> None:
        """The biases the following samples are corrected with."""
        self._mark_biases()
        self._bias_g, self._bias_a = gyro_bias, accel_bias

    def advance(self) -> None:
        """The horizon moved on by one interval: forget the record it left."""
        self._window.popleft()

    def correct(self, horizon_us: int, horizon: _Strapdown) -> None:
        """Make the record at the horizon equal the horizon state, and move all later ones."""
        t, p, v, q, a, b, q_then = self._window[0]
        A, B = self._a, self._b
        db = (B[0] - b[0], B[1] - b[1], B[2] - b[2])
        p = (
            p[0] + A[0] - a[0] + t * db[0],
            p[1] + A[1] - a[1] + t * db[1],
            p[2] + A[2] - a[2] + t * db[2],
        )
        v = (v[0] + db[0], v[1] + db[1], v[2] + db[2])
        since = quat_product(self._q, (q_then[0], -q_then[1], -q_then[2], -q_then[3]))
        q = quat_product(since, q)
        hp, hv, hq = horizon.position, horizon.velocity, horizon.quaternion
        dp = (hp[0] - p[0], hp[1] - p[1], hp[2] - p[2])
        dv = (hv[0] - v[0], hv[1] - v[1], hv[2] - v[2])
        dq = _normalised(quat_product(hq, (q[0], -q[1], -q[2], -q[3])))
        self._a = (A[0] + dp[0] - t * dv[0], A[1] + dp[1] - t * dv[1], A[2] + dp[2] - t * dv[2])
        self._b = (B[0] + dv[0], B[1] + dv[1], B[2] + dv[2])
        self._q = _normalised(quat_product(dq, self._q))
        s = self.state
        lead = (self.time_us - horizon_us) * 1e-6
        s.position = (
            s.position[0] + dp[0] + lead * dv[0],
            s.position[1] + dp[1] + lead * dv[1],
            s.position[2] + dp[2] + lead * dv[2],
        )
        s.velocity = (s.velocity[0] + dv[0], s.velocity[1] + dv[1], s.velocity[2] + dv[2])
        s.quaternion = _normalised(quat_product(dq, s.quaternion))
        # The attitude error turns everything expressed in NED with the attitude: the last
        # specific force, and the open interval's sums and start frame.
        turn = _dcm(dq)
        if s.accel_ned is not None:
            s.accel_ned = _rotate(turn, s.accel_ned)
        self._sv = _rotate(turn, self._sv)
        self._sp = _rotate(turn, self._sp)
        self._q_start = _normalised(quat_product(dq, self._q_start))


def _rotate_back(r: Dcm, v: Vec3) -> Vec3:
    """``rᵀ v``."""
    return (
        r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
        r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
        r[2] * v[0] + r[5] * v[1] + r[8] * v[2],
    )


# Flat indices into the 16 × 16 transition of its time-varying entries, in the order
# _transition_values lists them: δv/δθ, δv/δb_a, δθ/δb_g, δp/δv, δp/δθ, δp/δb_a.
_F_INDEX = np.array(
    [(VEL + i) * N_STATES + ATT + j for i in range(3) for j in range(3)]
    + [(VEL + i) * N_STATES + ACCEL_BIAS + j for i in range(3) for j in range(3)]
    + [(ATT + i) * N_STATES + GYRO_BIAS + j for i in range(3) for j in range(3)]
    + [(POS + i) * N_STATES + VEL + i for i in range(3)]
    + [(POS + i) * N_STATES + ATT + j for i in range(3) for j in range(3)]
    + [(POS + i) * N_STATES + ACCEL_BIAS + j for i in range(3) for j in range(3)]
)


def _transition_values(minus_r: list[float], dv: Vec3, dp: Vec3, span: float) -> list[float]:
    """Entries of the transition over ``span`` [s] for δv̇ = −[a]×δθ − R δb_a,
    δθ̇ = −R δb_g, δṗ = δv, given ``minus_r`` = −span × the mean rotation (row-major) and
    the velocity and position changes ``dv``, ``dp`` due to specific force, in NED, over
    the span."""
    vx, vy, vz = dv
    px, py, pz = dp
    half = 0.5 * span
    return [
        0.0,
        vz,
        -vy,
        -vz,
        0.0,
        vx,
        vy,
        -vx,
        0.0,
        *minus_r,
        *minus_r,
        span,
        span,
        span,
        0.0,
        pz,
        -py,
        -pz,
        0.0,
        px,
        py,
        -px,
        0.0,
        *[e * half for e in minus_r],
    ]


def _field_frame_rows(field: Vec3) -> tuple[tuple[Vec3, Vec3], tuple[Vec3, Vec3]]:
    """Two unit vectors u, v across the earth field m (u, v, m̂ right-handed), each with the
    Jacobian row of the field innovation's NED component along it with respect to the
    attitude error: (u × m)ᵀ = −|m| vᵀ and (v × m)ᵀ = |m| uᵀ."""
    strength = math.sqrt(sum(c * c for c in field))
    m = [c / strength for c in field]
    a = (1.0, 0.0, 0.0) if abs(m[0]) < 0.9 else (0.0, 1.0, 0.0)
    along = sum(ai * mi for ai, mi in zip(a, m, strict=True))
    u = [ai - along * mi for ai, mi in zip(a, m, strict=True)]
    norm = math.sqrt(sum(c * c for c in u))
    ux, uy, uz = (c / norm for c in u)
    vx, vy, vz = m[1] * uz - m[2] * uy, m[2] * ux - m[0] * uz, m[0] * uy - m[1] * ux
    return (
        ((ux, uy, uz), (-strength * vx, -strength * vy, -strength * vz)),
        ((vx, vy, vz), (strength * ux, strength * uy, strength * uz)),
    )


class _ErrorStateFilter(ExtendedKalmanFilter):
    """filterpy's EKF over an error state whose mean stays zero between updates:
    ``predict_x`` propagates the nominal state instead of the error."""

    def __init__(self, propagate: Callable[[Any], None]) -> None:
        super().__init__(dim_x=N_STATES, dim_z=1)
        self.x = np.zeros(N_STATES)
        self._propagate = propagate

    def predict_x(self, u: Any = 0) -> None:
        self._propagate(u)


class CopterEkf:
    """EKF2-like multirotor estimator; see the module documentation.

    Args:
        params: filter parameters; PX4 defaults when omitted.
        origin: geodetic origin of the local NED frame the GPS is converted into.
    """

    def __init__(
        self, params: CopterEkfParams | None = None, origin: GeoReference | None = None
    ) -> None:
        self.params = params or CopterEkfParams()
        self.origin = origin or GeoReference()
        p = self.params
        self._kf = _ErrorStateFilter(self._propagate_horizon)
        self._gps_delay_us = to_us(p.gps_delay_s)
        self._baro_delay_us = to_us(p.baro_delay_s)
        self._mag_delay_us = to_us(p.mag_delay_s)
        self._horizon_lag_us = max(self._gps_delay_us, self._baro_delay_us, self._mag_delay_us)
        self._noaid_us = to_us(p.noaid_timeout_s)
        reset_us = to_us(p.reset_timeout_s)
        self._gps_pos_h = AidSource(p.gps_pos_gate, reset_us)
        self._gps_pos_v = AidSource(p.gps_pos_gate, reset_us)
        self._gps_vel = AidSource(p.gps_vel_gate, reset_us)
        self._baro = AidSource(p.baro_gate, reset_us)
        self._mag = AidSource(p.mag_gate, reset_us)
        self._mag_check = MagnetometerCheck(
            p.mag_strength_gauss, p.mag_strength_tolerance, to_us(p.mag_fail_time_s)
        )
        self._field_ned = p.field_ned()
        self._mag_rows = _field_frame_rows(self._field_ned)
        self._q_cache: dict[tuple[int, int, bool], Matrix] = {}
        self._flags_cache: tuple[int, EstimatorFlags] | None = None
        self._batch = UpdateBatch(self._kf)
        self._cov_cache: tuple[tuple[int, int], Matrix] | None = None
        self._version = 0  # counts changes of the horizon state and covariance
        self._rejected = {"imu": 0, "gps": 0, "baro": 0, "mag": 0}
        self._late = 0
        # Alignment (before initialisation).
        self._align_start_us: int | None = None
        self._align_count = 0
        self._align_accel = [0.0, 0.0, 0.0]
        self._align_gyro = [0.0, 0.0, 0.0]
        self._latest_mag: tuple[float, float, float] | None = None
        self._latest_baro_m: float | None = None
        self._latest_gps: GpsMeasurement | None = None
        self._last_imu_us: int | None = None
        self._initialised = False

    # --- public interface ---------------------------------------------------------------

    @property
    def initialised(self) -> bool:
        """Whether the filter has a state (automatic alignment done or :meth:`initialise`)."""
        return self._initialised

    @property
    def rejected_inputs(self) -> dict[str, int]:
        """Samples ignored, by sensor: NaN or infinite values, or IMU samples not newer than
        the last."""
        return dict(self._rejected)

    @property
    def late_measurements(self) -> int:
        """Measurements dropped because they describe a time the horizon had already passed."""
        return self._late

    def initialise(
        self,
        time_us: int,
        position_ned: Sequence[float],
        velocity_ned: Sequence[float],
        quaternion: Sequence[float],
        covariance: Matrix | None = None,
    ) -> None:
        """Start from a given state at ``time_us`` [µs]: position [m] and velocity [m/s] in
        NED, attitude ``[w, x, y, z]``; biases and baro offset zero.

        ``covariance`` is the 16 × 16 error covariance (layout: position, velocity,
        attitude error, gyro bias, accel bias, baro offset); by default it is diagonal with
        EKF2_GPS_P_NOISE, EKF2_GPS_V_NOISE, EKF2_ANGERR_INIT, EKF2_GBIAS_INIT,
        EKF2_ABIAS_INIT and EKF2_BARO_NOISE as σ. GPS counts as fused at ``time_us``.
        """
        p = self.params
        if covariance is None:
            sigmas = (
                [p.gps_pos_noise] * 3
                + [p.gps_vel_noise] * 3
                + [p.attitude_init] * 3
                + [p.gyro_bias_init] * 3
                + [p.accel_bias_init] * 3
                + [p.baro_noise]
            )
            covariance = np.diag(np.square(sigmas))
        if covariance.shape != (N_STATES, N_STATES) or not np.all(np.isfinite(covariance)):
            raise ValueError(f"covariance must be a finite {N_STATES} × {N_STATES} matrix")
        q = np.asarray(quaternion, dtype=np.float64)
        q = q / np.linalg.norm(q)
        self._start(
            time_us,
            _Strapdown(_vec3(position_ned), _vec3(velocity_ned), _quat(q.tolist())),
            (0.0, 0.0, 0.0),
            covariance,
            gps_aided=True,
        )

    def predict(self, imu: ImuSample) -> None:
        """Take one IMU sample: align (before initialisation), else extend the output
        predictor and advance the fusion horizon to ``imu.time_us − delay``, one
        down-sampled interval (EKF2_PREDICT_US) at a time."""
        fx, fy, fz = imu.accel_frd.tolist()
        gx, gy, gz = imu.gyro_frd.tolist()
        t = imu.time_us
        last = self._last_imu_us
        if not math.isfinite(fx + fy + fz + gx + gy + gz) or (last is not None and t <= last):
            self._rejected["imu"] += 1
            return
        self._last_imu_us = t
        if not self._initialised or last is None:
            self._align(t, (fx, fy, fz), (gx, gy, gz))
            return
        dt = (t - last) * 1e-6
        self._imu_dt = dt
        bg, ba = self._gyro_bias, self._accel_bias
        interval = self._output.step(
            t,
            (gx - bg[0], gy - bg[1], gz - bg[2]),
            (fx - ba[0], fy - ba[1], fz - ba[2]),
            dt,
        )
        pending = self._pending
        if interval is not None:
            pending.append(interval)
        due = t - self._horizon_lag_us
        while pending and pending[0][0] <= due:
            self._advance_horizon(pending.popleft())

    def fuse_gps(self, gps: GpsSample) -> None:
        """Queue a GPS solution for fusion when the horizon reaches ``time_us − EKF2_GPS_DELAY``;
        solutions without a 3D fix carry no data and are skipped."""
        try:
            measurement = self.params.gps_measurement(gps, self.origin)
        except ValueError:
            self._rejected["gps"] += 1
            return
        if measurement is None:
            return
        if not self._initialised:
            self._latest_gps = measurement
            return
        self._queue(measurement.time_us, self._fuse_gps, measurement)

    def fuse_baro(self, baro: BaroSample) -> None:
        """Queue a barometer sample (its pressure altitude) for fusion at the horizon."""
        if not all_finite(baro.altitude_m):
            self._rejected["baro"] += 1
            return
        height = baro.altitude_m - self.origin.alt_m
        if not self._initialised:
            self._latest_baro_m = height
            return
        self._queue(baro.time_us - self._baro_delay_us, self._fuse_baro, height)

    def fuse_mag(self, mag: MagSample) -> None:
        """Queue a magnetometer sample for fusion at the horizon, unless the magnetometer
        has been declared failed."""
        field = mag.field_frd_gauss.tolist()
        if not all_finite(*field):
            self._rejected["mag"] += 1
            return
        mx, my, mz = field
        if not self._initialised:
            if self._mag_check.precheck((mx, my, mz)) is None:
                self._latest_mag = (mx, my, mz)
            return
        if not self._mag_check.failed:
            self._queue(mag.time_us - self._mag_delay_us, self._fuse_mag, (mx, my, mz))

    def estimate(self) -> CopterEstimate:
        """The solution at the newest IMU sample; raises ``RuntimeError`` before initialisation."""
        self._require_initialised()
        out = self._output
        P = self._covariance_now()
        reason = unhealthy_reason(self._flags())
        return CopterEstimate(
            time_us=out.time_us,
            position_ned=np.array(out.state.position),
            velocity_ned=np.array(out.state.velocity),
            quaternion=np.array(out.state.quaternion),
            gyro_bias=np.array(self._gyro_bias),
            accel_bias=np.array(self._accel_bias),
            baro_bias=self._baro_bias,
            position_covariance=P[POS : POS + 3, POS : POS + 3].copy(),
            velocity_covariance=P[VEL : VEL + 3, VEL : VEL + 3].copy(),
            healthy=reason is None,
            unhealthy_reason=reason,
        )

    def kinematics(self) -> Kinematics:
        """The solution at the newest IMU sample without covariances (see
        :class:`~autopilot.estimation.common.Kinematics`)."""
        self._require_initialised()
        out = self._output
        state = out.state
        w, x, y, z = state.quaternion
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        bias = self._gyro_bias
        return Kinematics(
            out.time_us,
            state.position,
            state.velocity,
            state.quaternion,
            yaw,
            (float(bias[0]), float(bias[1]), float(bias[2])),
        )

    def status(self) -> EstimatorStatus:
        """ESTIMATOR_STATUS contents; raises ``RuntimeError`` before initialisation."""
        self._require_initialised()
        P = self._covariance_now()
        horizontal = math.sqrt(P[0, 0] + P[1, 1])
        # EKF2: dead reckoning while GPS data keeps arriving (and is rejected) means the
        # covariance is likely optimistic, so the GPS innovation bounds the accuracy.
        t, last_h = self._horizon_us, self._gps_pos_h.last
        if (
            last_h is not None
            and t - last_h.time_us <= self._noaid_us
            and not self._horizontal_aiding(t)
        ):
            horizontal = max(horizontal, math.hypot(*last_h.innovation))
        return EstimatorStatus(
            time_us=self._output.time_us,
            flags=self._flags(),
            vel_ratio=self._gps_vel.test_ratio,
            pos_horiz_ratio=self._gps_pos_h.test_ratio,
            pos_vert_ratio=max(self._baro.test_ratio, self._gps_pos_v.test_ratio),
            mag_ratio=self._mag.test_ratio,
            pos_horiz_accuracy=horizontal,
            pos_vert_accuracy=math.sqrt(P[2, 2]),
            mag_failed=self._mag_check.failed,
            mag_failure_reason=self._mag_check.reason,
        )

    def innovations(self) -> CopterInnovations:
        """The last innovation, variance and test ratio of each source."""
        return CopterInnovations(
            gps_position_horizontal=self._gps_pos_h.last,
            gps_position_vertical=self._gps_pos_v.last,
            gps_velocity=self._gps_vel.last,
            baro=self._baro.last,
            mag=self._mag.last,
        )

    # --- alignment and start ------------------------------------------------------------

    def _align(self, t: int, accel: Vec3, gyro: Vec3) -> None:
        norm = math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2)
        if abs(norm - _G) > _ALIGN_ACCEL_TOLERANCE * _G or self._align_start_us is None:
            self._align_start_us = t
            self._align_count = 0
            self._align_accel = [0.0, 0.0, 0.0]
            self._align_gyro = [0.0, 0.0, 0.0]
        for i in range(3):
            self._align_accel[i] += accel[i]
            self._align_gyro[i] += gyro[i]
        self._align_count += 1
        aligned = t - self._align_start_us >= to_us(self.params.align_time_s)
        if aligned and self._latest_mag is not None and self._latest_baro_m is not None:
            self._start_aligned(t)

    def _start_aligned(self, t: int) -> None:
        """Initialise from the levelling, the latest magnetometer, barometer and GPS data."""
        p = self.params
        n = self._align_count
        fx, fy, fz = (a / n for a in self._align_accel)
        gyro_bias = tuple(g / n for g in self._align_gyro)
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        assert self._latest_mag is not None and self._latest_baro_m is not None
        mag = self._latest_mag
        yaw = magnetic_heading(mag, roll, pitch, p.mag_declination_rad)
        q = quat_from_euler(roll, pitch, yaw)
        P = np.zeros((N_STATES, N_STATES))
        # Levelling assumes zero accelerometer bias, so the tilt error is the bias seen
        # against gravity (δθ_N = (R b_a)_E / g, δθ_E = −(R b_a)_N / g), and the heading
        # computed from that tilt inherits it through the tilt compensation.
        eps = 1e-6
        d_roll = (
            magnetic_heading(mag, roll + eps, pitch, p.mag_declination_rad)
            - magnetic_heading(mag, roll - eps, pitch, p.mag_declination_rad)
        ) / (2 * eps)
        d_pitch = (
            magnetic_heading(mag, roll, pitch + eps, p.mag_declination_rad)
            - magnetic_heading(mag, roll, pitch - eps, p.mag_declination_rad)
        ) / (2 * eps)
        tilt = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) @ dcm_from_quat(q) / _G
        cy, sy = math.cos(yaw), math.sin(yaw)
        euler_tilt = np.array([[cy, sy], [-sy, cy]]) @ tilt
        heading = np.array([d_roll, d_pitch]) @ euler_tilt
        J = np.vstack([tilt, heading])
        var_ab = p.accel_bias_init**2
        var_level = p.accel_noise**2 / (n * _G * _G)
        horizontal_field = math.hypot(self._field_ned[0], self._field_ned[1])
        var_yaw = (p.mag_noise / horizontal_field) ** 2 + (d_roll**2 + d_pitch**2) * var_level
        P[ATT : ATT + 3, ATT : ATT + 3] = var_ab * J @ J.T + np.diag(
            [var_level, var_level, var_yaw]
        )
        P[ATT : ATT + 3, ACCEL_BIAS : ACCEL_BIAS + 3] = var_ab * J
        P[ACCEL_BIAS : ACCEL_BIAS + 3, ATT : ATT + 3] = var_ab * J.T
        P[ACCEL_BIAS : ACCEL_BIAS + 3, ACCEL_BIAS : ACCEL_BIAS + 3] = var_ab * np.eye(3)
        P[GYRO_BIAS : GYRO_BIAS + 3, GYRO_BIAS : GYRO_BIAS + 3] = np.eye(3) / (
            1.0 / p.gyro_bias_init**2 + n / p.gyro_noise**2
        )
        P[VEL : VEL + 3, VEL : VEL + 3] = p.gps_vel_noise**2 * np.eye(3)
        baro_height = self._latest_baro_m
        var_baro = p.baro_noise**2
        gps = self._latest_gps
        if gps is not None:
            position = gps.position_ned
            var_h, var_v = gps.var_horizontal, gps.var_vertical
            # The offset is what makes the barometer agree with the GPS height.
            baro_bias = baro_height + position[2]
            P[POS, POS] = P[POS + 1, POS + 1] = var_h
            P[POS + 2, POS + 2] = var_v
            P[BARO_BIAS, BARO_BIAS] = var_v + var_baro
            P[POS + 2, BARO_BIAS] = P[BARO_BIAS, POS + 2] = var_v
        else:
            # Offset prior zero with σ = EKF2_BARO_NOISE; height taken from the barometer.
            position = (0.0, 0.0, -baro_height)
            baro_bias = 0.0
            P[POS, POS] = P[POS + 1, POS + 1] = p.noaid_noise**2
            P[POS + 2, POS + 2] = 2 * var_baro
            P[BARO_BIAS, BARO_BIAS] = var_baro
            P[POS + 2, BARO_BIAS] = P[BARO_BIAS, POS + 2] = var_baro
        self._start(
            t,
            _Strapdown(position, (0.0, 0.0, 0.0), _quat(q.tolist())),
            _vec3(gyro_bias),
            P,
            gps_aided=gps is not None,
            baro_bias=baro_bias,
        )

    def _start(
        self,
        t: int,
        state: _Strapdown,
        gyro_bias: Vec3,
        P: Matrix,
        *,
        gps_aided: bool,
        baro_bias: float = 0.0,
    ) -> None:
        self._horizon = state
        self._gyro_bias = gyro_bias
        self._accel_bias: Vec3 = (0.0, 0.0, 0.0)
        self._baro_bias = baro_bias
        self._kf.P = P.copy()
        self._kf.x = np.zeros(N_STATES)
        self._horizon_us = t
        self._last_imu_us = t
        self._imu_dt = 0.0
        self._pending: deque[_Interval] = deque()
        self._horizon_rate: Vec3 = (0.0, 0.0, 0.0)
        self._horizon_force: Vec3 = (0.0, 0.0, -_G)
        self._version += 1
        self._line: DelayLine[tuple[_Fusion, Any]] = DelayLine()
        self._output = _OutputPredictor(
            t,
            _Strapdown(state.position, state.velocity, state.quaternion),
            gyro_bias,
            self.params.predict_interval_s,
        )
        self._batch.clear()
        self._const_pos = not gps_aided
        self._fake_position = state.position[:2]
        self._last_fake_us = t
        self._accel_error_until_us: int | None = None
        self._corrected = False
        if gps_aided:
            self._gps_pos_h.fused(t)
            self._gps_vel.fused(t)
            self._gps_pos_v.fused(t)
        self._baro.fused(t)
        self._initialised = True

    def _require_initialised(self) -> None:
        if not self._initialised:
            raise RuntimeError("the estimator is not initialised yet (aligning at rest)")

    # --- horizon: prediction ------------------------------------------------------------

    def _process_noise(self, dt: float, span: float) -> Vector:
        """Diagonal process noise over ``span`` [s] of IMU samples ``dt`` [s] apart."""
        p = self.params
        bad_accel = self._accel_error_until_us is not None
        accel_noise = _BADACC_ACCEL_NOISE if bad_accel else p.accel_noise
        q = np.zeros(N_STATES)
        q[VEL : VEL + 3] = accel_noise**2 * dt * span
        q[ATT : ATT + 3] = p.gyro_noise**2 * dt * span
        q[GYRO_BIAS : GYRO_BIAS + 3] = p.gyro_bias_noise**2 * span
        q[ACCEL_BIAS : ACCEL_BIAS + 3] = p.accel_bias_noise**2 * span
        q[BARO_BIAS] = p.baro_bias_noise**2 * span
        return q

    def _noise_matrix(self, dt: float, span: float) -> Matrix:
        """:meth:`_process_noise` as a matrix, cached (IMU intervals and spans repeat)."""
        key = (round(dt * 1e6), round(span * 1e6), self._accel_error_until_us is not None)
        Q = self._q_cache.get(key)
        if Q is None:
            if len(self._q_cache) > 256:  # irregular IMU timing: keep the cache bounded
                self._q_cache.clear()
            Q = np.diag(self._process_noise(dt, span))
            self._q_cache[key] = Q
        return Q

    def _advance_horizon(self, interval: _Interval) -> None:
        """Predict over one down-sampled interval, then fuse what is due at its end."""
        kf = self._kf
        t, span, samples = interval[0], interval[1], interval[2]
        self._interval = interval
        kf.Q = self._noise_matrix(span / samples, span)
        kf.predict()
        self._horizon_us = t
        self._version += 1
        self._output.advance()
        if self._accel_error_until_us is not None and t >= self._accel_error_until_us:
            self._accel_error_until_us = None
        pop = self._line.pop
        while (due := pop(t)) is not None:
            t_meas, (fuse, data) = due
            fuse(t_meas, (t_meas - t) * 1e-6, data)
        if self._const_pos and t - self._last_fake_us >= _FAKE_POS_INTERVAL_US:
            self._fuse_fake_position(t)
        if self._batch:
            self._flush()
        if self._corrected:
            self._corrected = False
            self._output.correct(t, self._horizon)

    def _propagate_horizon(self, _u: Any) -> None:
        """filterpy's ``predict_x``: apply the down-sampled interval to the nominal state and
        fill F for it."""
        _, span, _, rotation, sv, sp, mean_g, mean_a, rate, force = self._interval
        bg, ba = self._gyro_bias, self._accel_bias
        # The interval was corrected with the biases of its arrival; correct it for the
        # change since (to first order: the change is a fraction of the bias noise).
        egx, egy, egz = bg[0] - mean_g[0], bg[1] - mean_g[1], bg[2] - mean_g[2]
        eax, eay, eaz = ba[0] - mean_a[0], ba[1] - mean_a[1], ba[2] - mean_a[2]
        half = 0.5 * span
        hh = half * span
        # Right-multiplied by Exp(−e_g·span) to first order (normalised below).
        rotation = quat_product(rotation, (1.0, -egx * half, -egy * half, -egz * half))
        svx, svy, svz = sv[0] - eax * span, sv[1] - eay * span, sv[2] - eaz * span
        spx, spy, spz = sp[0] - eax * hh, sp[1] - eay * hh, sp[2] - eaz * hh
        h = self._horizon
        q0 = h.quaternion
        r0 = _dcm(q0)
        dv = (
            r0[0] * svx + r0[1] * svy + r0[2] * svz,
            r0[3] * svx + r0[4] * svy + r0[5] * svz,
            r0[6] * svx + r0[7] * svy + r0[8] * svz,
        )
        dp = (
            r0[0] * spx + r0[1] * spy + r0[2] * spz,
            r0[3] * spx + r0[4] * spy + r0[5] * spz,
            r0[6] * spx + r0[7] * spy + r0[8] * spz,
        )
        p0, v0 = h.position, h.velocity
        g_span = _G * span
        h.position = (
            p0[0] + v0[0] * span + dp[0],
            p0[1] + v0[1] * span + dp[1],
            p0[2] + v0[2] * span + dp[2] + g_span * half,
        )
        h.velocity = (v0[0] + dv[0], v0[1] + dv[1], v0[2] + dv[2] + g_span)
        q1 = _normalised(quat_product(q0, rotation))
        h.quaternion = q1
        r1 = _dcm(q1)
        # For carrying measurements back from the horizon: the last rate and specific force.
        self._horizon_rate = (rate[0] - egx, rate[1] - egy, rate[2] - egz)
        self._horizon_force = (force[0] - eax, force[1] - eay, force[2] - eaz)
        # −span × the interval's mean rotation.
        minus_r = [-half * (e0 + e1) for e0, e1 in zip(r0, r1, strict=True)]
        self._kf.F.put(_F_INDEX, _transition_values(minus_r, dv, dp, span))

    def _covariance_now(self) -> Matrix:
        """The horizon covariance carried over the output window by one first-order step
        (computed once per IMU sample and horizon state: estimate() and status() share it)."""
        key = (self._output.time_us, self._version)
        cached = self._cov_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        P: Matrix = self._kf.P
        out = self._output.state
        lead = (self._output.time_us - self._horizon_us) * 1e-6
        if lead > 0.0:
            a = out.accel_ned or (0.0, 0.0, -_G)
            half = 0.5 * lead * lead
            F = np.eye(N_STATES)
            F.put(
                _F_INDEX,
                _transition_values(
                    [-lead * e for e in _dcm(out.quaternion)],
                    (a[0] * lead, a[1] * lead, a[2] * lead),
                    (a[0] * half, a[1] * half, a[2] * half),
                    lead,
                ),
            )
            P = F @ P @ F.T + self._noise_matrix(self._imu_dt, lead)
        self._cov_cache = (key, P)
        return P

    # --- horizon: updates ---------------------------------------------------------------

    def _queue(self, t_meas: int, fuse: _Fusion, data: Any) -> None:
        if not self._line.push(t_meas, (fuse, data), self._horizon_us):
            self._late += 1

    def _flush(self) -> None:
        """Fuse the rows accepted so far at this horizon step; inject the error estimate into
        the nominal state and zero it."""
        if self._batch.flush():
            self._inject(self._kf.x)
            self._kf.x = np.zeros(N_STATES)

    def _inject(self, dx: Vector) -> None:
        d = dx.tolist()
        h = self._horizon
        h.position = (h.position[0] + d[0], h.position[1] + d[1], h.position[2] + d[2])
        h.velocity = (h.velocity[0] + d[3], h.velocity[1] + d[4], h.velocity[2] + d[5])
        h.quaternion = _normalised(quat_product(_quat_exp(d[6], d[7], d[8]), h.quaternion))
        bg, ba = self._gyro_bias, self._accel_bias
        self._gyro_bias = (bg[0] + d[9], bg[1] + d[10], bg[2] + d[11])
        self._accel_bias = (ba[0] + d[12], ba[1] + d[13], ba[2] + d[14])
        self._output.set_biases(self._gyro_bias, self._accel_bias)
        self._baro_bias += d[15]
        self._corrected = True

    def _fuse_gps(self, t: int, lead: float, gps: GpsMeasurement) -> None:
        # Fuse what this step has accepted so far: a reset below must not be overwritten by
        # rows computed before it, and GPS innovations are then taken at the posterior.
        self._flush()
        h = self._horizon
        P = self._kf.P
        sources: list[tuple[AidSource, tuple[int, ...]]] = [(self._gps_pos_v, (2,))]
        if self._horizontal_aiding(t):
            sources += [(self._gps_pos_h, (0, 1)), (self._gps_vel, (3, 4, 5))]
        else:
            # As EKF2 (re)starting GPS fusion; the reset uses this sample's horizontal data.
            pn, pe, _ = gps.position_ned
            h.position = (pn, pe, h.position[2])
            h.velocity = gps.velocity_ned
            variances = [gps.var_horizontal] * 2 + [gps.var_velocity] * 3
            reset_states(P, [POS, POS + 1, VEL, VEL + 1, VEL + 2], variances)
            self._gps_pos_h.reset(t)
            self._gps_vel.reset(t)
            self._const_pos = False
            self._corrected = True
        # The measurement describes ``lead`` (≤ 0, under one prediction interval) before the
        # horizon: position carried back by the velocity, velocity by the acceleration.
        v = h.velocity
        f = _rotate(_dcm(h.quaternion), self._horizon_force)
        a = (f[0], f[1], f[2] + _G)
        carry = [v[0] * lead, v[1] * lead, v[2] * lead, a[0] * lead, a[1] * lead, a[2] * lead]
        predicted = [h.position[i] + carry[i] for i in range(3)] + [
            v[i] + carry[3 + i] for i in range(3)
        ]
        rows: list[tuple[tuple[int, ...], tuple[float, ...]]] = [
            ((POS + i, VEL + i), (1.0, lead)) for i in range(3)
        ]
        # Velocity rows over the three velocity states: the batch fuses them as a group.
        rows += [(_VEL_INDICES, (1.0, 0.0, 0.0)), (_VEL_INDICES, (0.0, 1.0, 0.0))]
        rows.append((_VEL_INDICES, (0.0, 0.0, 1.0)))
        measured = gps.position_ned + gps.velocity_ned
        innovation = [measured[i] - predicted[i] for i in range(6)]
        noise = [gps.var_horizontal] * 2 + [gps.var_vertical] + [gps.var_velocity] * 3
        for source, axes in sources:
            S = [innovation_variance(P, *rows[i], noise[i]) for i in axes]
            if source.test(t, [innovation[i] for i in axes], S):
                source.fused(t)
                for i in axes:
                    self._batch.add(*rows[i], innovation[i], noise[i])
            elif source.reset_due(t):
                # Steadily rejected but self-consistent: the estimate left the GPS, not the
                # other way round.
                for i in axes:
                    self._reset_gps_axis(i, measured[i] - carry[i], noise[i])
                source.reset(t)
        self._check_vertical_accel(t)

    def _reset_gps_axis(self, axis: int, value: float, variance: float) -> None:
        """Set one position (0–2) or velocity (3–5) component at the horizon, uncorrelated."""
        h = self._horizon
        if axis < 3:
            position = list(h.position)
            position[axis] = value
            h.position = _vec3(position)
        else:
            velocity = list(h.velocity)
            velocity[axis - 3] = value
            h.velocity = _vec3(velocity)
        reset_states(self._kf.P, [POS + axis], [variance])
        self._corrected = True

    def _fuse_baro(self, t: int, lead: float, height: float) -> None:
        h = self._horizon
        predicted = -(h.position[2] + h.velocity[2] * lead) + self._baro_bias
        values = (-1.0, -lead, 1.0)
        noise = self.params.baro_noise**2
        item = self._kf.P.item
        # h P hᵀ for h = (−1 at height, −lead at down velocity, 1 at the offset).
        S = (
            noise
            + item(POS + 2, POS + 2)
            + item(BARO_BIAS, BARO_BIAS)
            - 2.0 * item(POS + 2, BARO_BIAS)
            + lead
            * (
                lead * item(VEL + 2, VEL + 2)
                + 2.0 * item(POS + 2, VEL + 2)
                - 2.0 * item(VEL + 2, BARO_BIAS)
            )
        )
        innovation = height - predicted
        if self._baro.test(t, (innovation,), (S,)):
            self._baro.fused(t)
            self._batch.add(_BARO_INDICES, values, innovation, noise)
        elif self._baro.reset_due(t):
            # The barometer disagrees steadily with the height estimate: re-learn its offset.
            self._flush()
            self._baro_bias = height + h.position[2] + h.velocity[2] * lead
            reset_states(self._kf.P, [BARO_BIAS], [noise + self._kf.P[POS + 2, POS + 2]])
            self._baro.reset(t)

    def _fuse_mag(self, t: int, lead: float, field: Vec3) -> None:
        check = self._mag_check
        if check.failed:
            return
        problem = check.precheck(field)
        if problem is None:
            r = _dcm(self._horizon.quaternion)
            mx, my, mz = self._field_ned
            # The expected body field R̂ᵀ m_e, carried back over ``lead`` by the body rate
            # (Exp(−ω·lead) m ≈ m − ω·lead × m). Jacobian rows R̂ᵀ[m_e]×: row i is
            # (column i of R̂) × m_e.
            w = self._horizon_rate
            wx, wy, wz = w[0] * lead, w[1] * lead, w[2] * lead
            (b00, b01, b02), (_, b11, b12), (_, _, b22) = self._kf.P[
                ATT : ATT + 3, ATT : ATT + 3
            ].tolist()
            noise = self.params.mag_noise**2
            bx = r[0] * mx + r[3] * my + r[6] * mz
            by = r[1] * mx + r[4] * my + r[7] * mz
            bz = r[2] * mx + r[5] * my + r[8] * mz
            nx = field[0] - (bx - (wy * bz - wz * by))
            ny = field[1] - (by - (wz * bx - wx * bz))
            nz = field[2] - (bz - (wx * by - wy * bx))
            S = []
            for cx, cy, cz in ((r[0], r[3], r[6]), (r[1], r[4], r[7]), (r[2], r[5], r[8])):
                h0, h1, h2 = cy * mz - cz * my, cz * mx - cx * mz, cx * my - cy * mx
                S.append(
                    noise
                    + h0 * h0 * b00
                    + h1 * h1 * b11
                    + h2 * h2 * b22
                    + 2.0 * (h0 * h1 * b01 + h0 * h2 * b02 + h1 * h2 * b12)
                )
            if self._mag.test(t, (nx, ny, nz), S):
                self._mag.fused(t)
                # Fused in NED about the field: the noise is isotropic, so the rotated
                # innovation R̂ν carries the same information, and its component along the
                # field none (m_e × δθ ⟂ m_e); the other two have constant Jacobian rows.
                # The same update as the three body axes one after another, in two rows.
                en = r[0] * nx + r[1] * ny + r[2] * nz
                ee = r[3] * nx + r[4] * ny + r[5] * nz
                ed = r[6] * nx + r[7] * ny + r[8] * nz
                (u, row_u), (v, row_v) = self._mag_rows
                add = self._batch.add
                add(_ATT_INDICES, row_u, u[0] * en + u[1] * ee + u[2] * ed, noise)
                add(_ATT_INDICES, row_v, v[0] * en + v[1] * ee + v[2] * ed, noise)
            else:
                problem = f"innovation test ratio {self._mag.test_ratio:.1f}"
        check.report(t, problem)

    def _fuse_fake_position(self, t: int) -> None:
        """Constant-position mode: the start position as a measurement (EKF2 fake position)."""
        h = self._horizon
        noise = self.params.noaid_noise**2
        self._batch.add((POS,), (1.0,), self._fake_position[0] - h.position[0], noise)
        self._batch.add((POS + 1,), (1.0,), self._fake_position[1] - h.position[1], noise)
        self._last_fake_us = t

    def _check_vertical_accel(self, t: int) -> None:
        """EKF2 bad_acc_vertical: vertical velocity and position innovations both failing
        their tests with the same sign point at the accelerometer, not the sensors."""
        vel = self._gps_vel.last
        if vel is None or vel.time_us != t or vel.test_ratio[2] <= 1.0:
            return
        down_innovations = []
        pos_v = self._gps_pos_v.last
        if pos_v is not None and pos_v.time_us == t and pos_v.test_ratio[0] > 1.0:
            down_innovations.append(pos_v.innovation[0])
        baro = self._baro.last
        if baro is not None and t - baro.time_us <= self._noaid_us and baro.test_ratio[0] > 1.0:
            down_innovations.append(-baro.innovation[0])
        if any(d * vel.innovation[2] > 0.0 for d in down_innovations):
            self._accel_error_until_us = t + _BADACC_PROBATION_US

    # --- health -------------------------------------------------------------------------

    def _horizontal_aiding(self, t: int) -> bool:
        return self._gps_pos_h.fused_within(t, self._noaid_us) or self._gps_vel.fused_within(
            t, self._noaid_us
        )

    def flags(self) -> EstimatorFlags:
        """The solution's ESTIMATOR_STATUS flags, without building the rest of
        :meth:`status` (what a commander checks every step)."""
        self._require_initialised()
        return self._flags()

    def _flags(self) -> EstimatorFlags:
        cached = self._flags_cache
        if cached is not None and cached[0] == self._version:
            return cached[1]
        # Composed as a plain int: IntFlag operators cost a microsecond each.
        t, noaid = self._horizon_us, self._noaid_us
        flags = _ATTITUDE
        if self._horizontal_aiding(t):
            flags |= _HORIZONTAL_RELATIVE
        if self._gps_pos_h.fused_within(t, noaid):
            flags |= _HORIZONTAL_ABSOLUTE
        vertical = self._baro.fused_within(t, noaid) or self._gps_pos_v.fused_within(t, noaid)
        if vertical or self._gps_vel.fused_within(t, noaid):
            flags |= _VELOCITY_VERT
        if vertical:
            flags |= _POS_VERT_ABS
        if self._const_pos:
            flags |= _CONST_POS_MODE
        if self._gps_pos_h.rejecting:
            flags |= _GPS_GLITCH
        if self._accel_error_until_us is not None:
            flags |= _ACCEL_ERROR
        result = EstimatorFlags(flags)
        self._flags_cache = (self._version, result)
        return result
