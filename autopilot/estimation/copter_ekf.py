"""Multirotor navigation filter after PX4's EKF2: an error-state EKF on filterpy.

State and errors
    The nominal state is position and velocity in NED, the attitude quaternion (body FRD ->
    NED), gyro and accelerometer biases and the barometer's offset from true height. The
    filter (filterpy's EKF, :class:`~autopilot.estimation.core.HorizonKalmanFilter`)
    estimates the 16 errors of that state, ``δx = truth − nominal``
    (:mod:`~autopilot.estimation.copter_states`): δp, δv, the attitude error as a rotation
    vector in NED (``R_true = Exp(δθ)·R``), δb_g, δb_a and δb_baro. Its mean is zero between
    updates: a prediction propagates the nominal state (``predict_x``) and the error
    covariance; an update's mean is injected into the nominal state and zeroed.

Prediction (:meth:`CopterEkf.predict`)
    On the delayed horizon of :mod:`~autopilot.estimation.core`, with the strapdown of
    :mod:`~autopilot.estimation.copter_strapdown`. Each IMU sample is integrated onto the
    output state (strapdown, trapezoidal rule: the body rate averaged over the sample
    interval rotates the attitude, the NED specific force is averaged between its ends), and
    the samples are down-sampled on arrival into intervals of EKF2_PREDICT_US (three at
    250 Hz and 10 ms, so 83 predictions a second): the rotation over the interval and the
    velocity and position changes due to specific force, in the body frame at its start,
    accumulated from the same strapdown. The horizon applies one interval per prediction
    (nominal state and covariance, filterpy's ``predict``), correcting it for any bias
    change since the samples arrived; with constant biases that is exactly the IMU-rate
    integration. The covariance uses the first-order transition over the interval (with the
    second-order position couplings) and EKF2's discrete noise summed over its samples (see
    :class:`~autopilot.estimation.params.EkfParams`).

Output predictor
    The states over the window back to the horizon are kept; a correction of the horizon is
    added to every state in the window (velocity error also advancing the positions after
    it, attitude error rotating every attitude). :meth:`CopterEkf.estimate` reports the
    output state with the horizon covariance propagated over the window by one first-order
    step.

Measurements (:mod:`autopilot.estimation.aid_sources`)
    GPS position and velocity (:mod:`~autopilot.estimation.aid_sources.gps`), barometric
    height plus offset (:mod:`~autopilot.estimation.aid_sources.baro`), the 3-axis
    magnetometer (:mod:`~autopilot.estimation.aid_sources.mag`) and, before the first fix,
    the fake position of constant-position mode
    (:mod:`~autopilot.estimation.aid_sources.fake_position`).

Initialisation
    Automatic, with the vehicle at rest: IMU samples are averaged for ``align_time_s``
    (restarting if the specific force is not ≈ g), then roll and pitch come from the mean
    specific force, the gyro bias from the mean rate, yaw from the latest magnetometer sample
    that passes the strength check (tilt-compensated, plus declination), height from the
    latest barometer sample or GPS fix. The attitude covariance carries the correlation of
    the levelling error with the unknown accelerometer bias (EKF2_ABIAS_INIT). With a 3D GPS
    fix the position comes from it; without one the filter starts at the NED origin in
    constant-position mode until the first fix resets position and velocity to GPS.
    :meth:`CopterEkf.initialise` instead starts from a given state.

GPS loss, glitches and resets
    While GPS is rejected or absent the filter dead-reckons on the IMU, barometer and
    magnetometer; the position covariance grows. After EKF2_NOAID_TOUT without horizontal
    aiding the solution is flagged invalid (no position/velocity flags, unhealthy), and the
    next GPS fix resets horizontal position and velocity to it, as EKF2 restarts GPS fusion.
    A source whose measurements have been rejected for ``reset_timeout_s`` (7 s, EKF2's
    reset_timeout_max) while agreeing with one another (see
    :class:`~autopilot.estimation.gating.AidSource`) resets the states it measures: a steady
    offset means the estimate, not the GPS, has moved. A glitch shorter than that is ridden
    out on velocity aiding, flagged as GPS_GLITCH while rejected.

Failure detection
    Magnetometer: see :class:`~autopilot.estimation.aid_sources.mag.MagnetometerCheck`; a
    failed magnetometer is no longer fused. Accelerometer: as EKF2's bad_acc_vertical,
    vertical velocity and vertical position innovations both failing with the same sign flag
    ACCEL_ERROR for 10 s (EKF2's BADACC_PROBATION), during which the accelerometer process
    noise is raised to EKF2's BADACC_BIAS_PNOISE so that the filter can follow and recover.

Inputs with NaN or infinite values, and IMU samples not newer than the last, are ignored and
counted (:attr:`CopterEkf.rejected_inputs`); they never reach the state.

Reference: PX4-Autopilot ``src/modules/ekf2`` (EKF2), parameters in ``ekf2_params.c``.

(Somewhat over 700 lines: the filter's state machine, with its parameters declared beside
it as PX4 declares EKF2's; the strapdown, the state layout and each fused sensor are
modules of their own already.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.estimation.aid_sources import fake_position, gps, mag, zero_velocity
from autopilot.estimation.aid_sources.baro import fuse_height
from autopilot.estimation.copter_states import (
    ACCEL_BIAS,
    ATT,
    BARO_BIAS,
    GYRO_BIAS,
    N_STATES,
    POS,
    VEL,
    Strapdown,
    quat,
    vec3,
)
from autopilot.estimation.copter_strapdown import (
    TRANSITION_INDEX,
    CopterOutputPredictor,
    Interval,
    transition_values,
)
from autopilot.estimation.core import DelayedHorizonFilter, RestAverage
from autopilot.estimation.gating import AidSource, InnovationRecord, all_finite
from autopilot.estimation.params import EkfParams, to_us
from autopilot.estimation.status import (
    EstimatorFlags,
    EstimatorStatus,
    Kinematics,
    unhealthy_reason,
)
from autopilot.geodesy import GeoReference
from autopilot.hardware import BaroSample, ImuSample
from autopilot.params import param
from autopilot.rotation import (
    Vec3,
    dcm_from_quat,
    dcm_from_quat_floats,
    quat_exp,
    quat_from_euler,
    quat_normalised,
    quat_product,
    rotate,
    yaw_from_quat,
)

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

_G = STANDARD_GRAVITY_MPS2
_BADACC_PROBATION_US = 10_000_000  # EKF2 BADACC_PROBATION
_BADACC_ACCEL_NOISE = 4.9  # EKF2 BADACC_BIAS_PNOISE [m/s²]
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
        healthy: fit for position control (see :func:`status.unhealthy_reason`).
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


class CopterEkf(DelayedHorizonFilter[CopterEkfParams, Interval, CopterOutputPredictor]):
    """EKF2-like multirotor estimator; see the module documentation.

    Args:
        params: filter parameters; PX4 defaults when omitted.
        origin: geodetic origin of the local NED frame the GPS is converted into.

    Attributes:
        at_rest: the vehicle lies still on the ground: zero velocity is fused
            (:mod:`~autopilot.estimation.aid_sources.zero_velocity`); the firmware sets it.
    """

    _n_states = N_STATES
    _transition_index = TRANSITION_INDEX

    def __init__(
        self, params: CopterEkfParams | None = None, origin: GeoReference | None = None
    ) -> None:
        p = params or CopterEkfParams()
        self._baro_delay_us = to_us(p.baro_delay_s)
        super().__init__(
            p,
            origin,
            inputs=("imu", "gps", "baro", "mag"),
            gps_fusion=gps.fuse_copter,
            mag_fusion=mag.fuse_field,
            other_delays_us=(self._baro_delay_us,),
        )
        reset_us = self._reset_us
        self._gps_pos_h = AidSource(p.gps_pos_gate, reset_us)
        self._gps_pos_v = AidSource(p.gps_pos_gate, reset_us)
        self._gps_vel = AidSource(p.gps_vel_gate, reset_us)
        self._baro = AidSource(p.baro_gate, reset_us)
        self._mag = AidSource(p.mag_gate, reset_us)
        self._field_ned = p.field_ned()
        self._mag_rows = mag.field_frame_rows(self._field_ned)
        # Alignment (before initialisation): accelerometer and gyro sums.
        self._rest = RestAverage(6)
        self.at_rest = False
        self._latest_baro_m: float | None = None

    # --- public interface ---------------------------------------------------------------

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
            Strapdown(vec3(position_ned), vec3(velocity_ned), quat(q.tolist())),
            (0.0, 0.0, 0.0),
            covariance,
            gps_aided=True,
        )

    def fuse_baro(self, baro: BaroSample) -> None:
        """Queue a barometer sample (its pressure altitude) for fusion at the horizon."""
        if not all_finite(baro.altitude_m):
            self._rejected["baro"] += 1
            return
        height = baro.altitude_m - self.origin.alt_m
        if not self._initialised:
            self._latest_baro_m = height
            return
        self._queue(baro.time_us - self._baro_delay_us, fuse_height, height)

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
        :class:`~autopilot.estimation.status.Kinematics`)."""
        self._require_initialised()
        out = self._output
        state = out.state
        bias = self._gyro_bias
        return Kinematics(
            out.time_us,
            state.position,
            state.velocity,
            state.quaternion,
            yaw_from_quat(state.quaternion),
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

    def _imu_values(self, imu: ImuSample) -> tuple[float, ...] | None:
        """Specific force and body rate (FRD), ``None`` if any is not finite."""
        fx, fy, fz = imu.accel_frd.tolist()
        gx, gy, gz = imu.gyro_frd.tolist()
        if not math.isfinite(fx + fy + fz + gx + gy + gz):
            return None
        return (fx, fy, fz, gx, gy, gz)

    def _align(self, t: int, values: tuple[float, ...]) -> None:
        fx, fy, fz = values[:3]
        norm = math.sqrt(fx**2 + fy**2 + fz**2)
        rest = self._rest
        if abs(norm - _G) > _ALIGN_ACCEL_TOLERANCE * _G or rest.start_us is None:
            rest.restart(t)
        rest.add(t, values)
        aligned = rest.lasted(t, self._align_us)
        if aligned and self._latest_mag is not None and self._latest_baro_m is not None:
            self._start_aligned(t)

    def _start_aligned(self, t: int) -> None:
        """Initialise from the levelling, the latest magnetometer, barometer and GPS data."""
        p = self.params
        n = self._rest.count
        sums = self._rest.sums
        fx, fy, fz = (a / n for a in sums[:3])
        gyro_bias = tuple(g / n for g in sums[3:])
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        assert self._latest_mag is not None and self._latest_baro_m is not None
        field = self._latest_mag
        yaw = mag.magnetic_heading(field, roll, pitch, p.mag_declination_rad)
        q = quat_from_euler(roll, pitch, yaw)
        P = np.zeros((N_STATES, N_STATES))
        # Levelling assumes zero accelerometer bias, so the tilt error is the bias seen
        # against gravity (δθ_N = (R b_a)_E / g, δθ_E = −(R b_a)_N / g), and the heading
        # computed from that tilt inherits it through the tilt compensation.
        eps = 1e-6
        d_roll = (
            mag.magnetic_heading(field, roll + eps, pitch, p.mag_declination_rad)
            - mag.magnetic_heading(field, roll - eps, pitch, p.mag_declination_rad)
        ) / (2 * eps)
        d_pitch = (
            mag.magnetic_heading(field, roll, pitch + eps, p.mag_declination_rad)
            - mag.magnetic_heading(field, roll, pitch - eps, p.mag_declination_rad)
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
        fix = self._latest_gps
        if fix is not None:
            position = fix.position_ned
            var_h, var_v = fix.var_horizontal, fix.var_vertical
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
            Strapdown(position, (0.0, 0.0, 0.0), quat(q.tolist())),
            vec3(gyro_bias),
            P,
            gps_aided=fix is not None,
            baro_bias=baro_bias,
        )

    def _start(
        self,
        t: int,
        state: Strapdown,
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
        self._horizon_rate: Vec3 = (0.0, 0.0, 0.0)
        self._horizon_force: Vec3 = (0.0, 0.0, -_G)
        self._const_pos = not gps_aided
        self._fake_position = state.position[:2]
        self._last_fake_us = t
        self.at_rest = False
        self._last_zero_velocity_us = t
        self._accel_error_until_us: int | None = None
        self._start_horizon(
            t,
            CopterOutputPredictor(
                t,
                Strapdown(state.position, state.velocity, state.quaternion),
                gyro_bias,
                self.params.predict_interval_s,
            ),
        )
        if gps_aided:
            self._gps_pos_h.fused(t)
            self._gps_vel.fused(t)
            self._gps_pos_v.fused(t)
        self._baro.fused(t)

    # --- horizon: prediction ------------------------------------------------------------

    def _step_output(self, t: int, values: tuple[float, ...], dt: float) -> Interval | None:
        fx, fy, fz, gx, gy, gz = values
        self._imu_dt = dt
        bg, ba = self._gyro_bias, self._accel_bias
        return self._output.step(
            t,
            (gx - bg[0], gy - bg[1], gz - bg[2]),
            (fx - ba[0], fy - ba[1], fz - ba[2]),
            dt,
        )

    def _process_noise(self, dt: float, span: float) -> Vector:
        """Diagonal process noise over ``span`` [s] of IMU samples ``dt`` [s] apart."""
        p = self.params
        accel_noise = _BADACC_ACCEL_NOISE if self._noise_raised() else p.accel_noise
        q = np.zeros(N_STATES)
        q[VEL : VEL + 3] = accel_noise**2 * dt * span
        q[ATT : ATT + 3] = p.gyro_noise**2 * dt * span
        q[GYRO_BIAS : GYRO_BIAS + 3] = p.gyro_bias_noise**2 * span
        q[ACCEL_BIAS : ACCEL_BIAS + 3] = p.accel_bias_noise**2 * span
        q[BARO_BIAS] = p.baro_bias_noise**2 * span
        return q

    def _noise_raised(self) -> bool:
        """During the accelerometer-error probation (EKF2 BADACC_BIAS_PNOISE)."""
        return self._accel_error_until_us is not None

    def _interval_noise(self, interval: Interval) -> Matrix:
        span, samples = interval[1], interval[2]
        return self._noise_matrix(span / samples, span)

    def _predicted(self, t: int, interval: Interval) -> None:
        if self._accel_error_until_us is not None and t >= self._accel_error_until_us:
            self._accel_error_until_us = None

    def _propagate_horizon(self, _u: object) -> None:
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
        h = self._horizon
        q0 = h.quaternion
        r0 = dcm_from_quat_floats(q0)
        dv = rotate(r0, (sv[0] - eax * span, sv[1] - eay * span, sv[2] - eaz * span))
        dp = rotate(r0, (sp[0] - eax * hh, sp[1] - eay * hh, sp[2] - eaz * hh))
        p0, v0 = h.position, h.velocity
        g_span = _G * span
        h.position = (
            p0[0] + v0[0] * span + dp[0],
            p0[1] + v0[1] * span + dp[1],
            p0[2] + v0[2] * span + dp[2] + g_span * half,
        )
        h.velocity = (v0[0] + dv[0], v0[1] + dv[1], v0[2] + dv[2] + g_span)
        q1 = quat_normalised(quat_product(q0, rotation))
        h.quaternion = q1
        r1 = dcm_from_quat_floats(q1)
        # For carrying measurements back from the horizon: the last rate and specific force.
        self._horizon_rate = (rate[0] - egx, rate[1] - egy, rate[2] - egz)
        self._horizon_force = (force[0] - eax, force[1] - eay, force[2] - eaz)
        # −span × the interval's mean rotation.
        minus_r = [-half * (e0 + e1) for e0, e1 in zip(r0, r1, strict=True)]
        self._kf.F.put(TRANSITION_INDEX, transition_values(minus_r, dv, dp, span))

    def _output_transition(self, lead: float) -> list[float]:
        """The transition over the output window from the newest attitude and specific
        force."""
        out = self._output.state
        a = out.accel_ned or (0.0, 0.0, -_G)
        half = 0.5 * lead * lead
        return transition_values(
            [-lead * e for e in dcm_from_quat_floats(out.quaternion)],
            (a[0] * lead, a[1] * lead, a[2] * lead),
            (a[0] * half, a[1] * half, a[2] * half),
            lead,
        )

    # --- horizon: updates ---------------------------------------------------------------

    def _fuse_generated(self, t: int) -> None:
        fake_position.fuse_when_due(self, t)
        zero_velocity.fuse_when_due(self, t)

    def _apply_correction(self) -> None:
        """Inject the fused error estimate into the nominal state and zero it."""
        self._inject(self._kf.x)
        self._kf.x = np.zeros(N_STATES)

    def _inject(self, dx: Vector) -> None:
        d = dx.tolist()
        h = self._horizon
        h.position = (h.position[0] + d[0], h.position[1] + d[1], h.position[2] + d[2])
        h.velocity = (h.velocity[0] + d[3], h.velocity[1] + d[4], h.velocity[2] + d[5])
        h.quaternion = quat_normalised(quat_product(quat_exp(d[6], d[7], d[8]), h.quaternion))
        bg, ba = self._gyro_bias, self._accel_bias
        self._gyro_bias = (bg[0] + d[9], bg[1] + d[10], bg[2] + d[11])
        self._accel_bias = (ba[0] + d[12], ba[1] + d[13], ba[2] + d[14])
        self._output.set_biases(self._gyro_bias, self._accel_bias)
        self._baro_bias += d[15]
        self._corrected = True

    def _correct_output(self, t: int) -> None:
        self._output.correct(t, self._horizon)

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
        last_baro = self._baro.last
        if (
            last_baro is not None
            and t - last_baro.time_us <= self._noaid_us
            and last_baro.test_ratio[0] > 1.0
        ):
            down_innovations.append(-last_baro.innovation[0])
        if any(d * vel.innovation[2] > 0.0 for d in down_innovations):
            self._accel_error_until_us = t + _BADACC_PROBATION_US

    # --- health -------------------------------------------------------------------------

    def _horizontal_aiding(self, t: int) -> bool:
        return self._gps_pos_h.fused_within(t, self._noaid_us) or self._gps_vel.fused_within(
            t, self._noaid_us
        )

    def _flag_bits(self, t: int) -> int:
        # Composed as a plain int: IntFlag operators cost a microsecond each.
        noaid = self._noaid_us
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
        return flags
