"""Differential-drive rover navigation filter: a planar EKF on filterpy, EKF2-style.

State
    ``x = [north, east, yaw, speed, gyro_bias_z, accel_bias_x]`` (m, m, rad, m/s, rad/s,
    m/s²) on flat ground: the rover is level, its velocity is along its heading (no side
    slip), height is the ground's, z = 0. The filter is a
    :class:`filterpy.kalman.ExtendedKalmanFilter` over that state itself; ``predict_x``
    carries the nonlinear motion.

Prediction (:meth:`RoverEkf.predict`)
    Every IMU sample: yaw integrates the gyro's z rate, speed the accelerometer's forward
    axis (on level ground the forward specific force is the forward acceleration), both
    bias-corrected and averaged over the interval; position integrates speed along the
    mid-interval heading. Process noise is EKF2's (EKF2_GYR_NOISE, EKF2_ACC_NOISE and the
    bias densities; see :class:`~autopilot.estimation.common.EkfParams`).

Measurements
    * Wheel odometry: over each encoder interval, forward speed ``r(Δθ_L + Δθ_R)/(2Δt)`` and
      yaw rate ``r(Δθ_L − Δθ_R)/(bΔt)`` (FRD: a right turn has the left wheel leading),
      fused at the interval's midpoint as speed and as ``gyro − bias`` (so the wheels
      calibrate the gyro). Wheel radius and track are parameters; wheel slip and scale
      errors are not modelled beyond the noise.
    * GPS: north/east position and velocity ``speed·(cos yaw, sin yaw)``, gated as two
      sources; GPS height is not used.
    * Magnetometer: heading ``atan2(−m_y, m_x)`` plus declination (level), gated with
      EKF2_HDG_GATE; failures detected as the copter's
      (:class:`~autopilot.estimation.common.MagnetometerCheck`).

Delay handling
    As the copter filter and EKF2: the filter runs at a fusion horizon EKF2_GPS_DELAY behind
    the newest IMU sample and each measurement is fused when the horizon reaches the time it
    describes. The rover's state is small, so :meth:`RoverEkf.estimate` carries the horizon
    state to the newest IMU sample by integrating the buffered samples (and the covariance by
    one first-order step) instead of keeping an output predictor.

Aiding, resets and health
    Odometry is relative aiding: it keeps horizontal velocity and relative position valid
    through a GPS outage, so the rover dead-reckons on odometry and the gyro between and
    without fixes and never loses horizontal aiding while the wheels report; returning GPS
    is gated and fused. GPS position flags (POS_HORIZ_ABS) lapse after EKF2_NOAID_TOUT
    without a fused fix. A source rejected for ``reset_timeout_s`` by self-consistent
    measurements resets the states it measures (see
    :class:`~autopilot.estimation.common.AidSource`): GPS position resets north/east, GPS
    velocity resets speed and, when moving, yaw. Vertical flags are always set: the ground
    fixes the height.

Initialisation
    Automatic at rest: the gyro z and accelerometer x means over ``align_time_s`` are the
    initial biases (the rover is level and still), yaw comes from the latest magnetometer
    sample that passes the strength check, position from a 3D GPS fix; the filter waits for
    all three. :meth:`RoverEkf.initialise` starts from a given pose instead.

Inputs with NaN or infinite values, and IMU samples not newer than the last, are ignored and
counted (:attr:`RoverEkf.rejected_inputs`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from autopilot.estimation.common import (
    AidSource,
    DelayLine,
    EkfParams,
    EstimatorFlags,
    EstimatorStatus,
    GpsMeasurement,
    InnovationRecord,
    Kinematics,
    MagnetometerCheck,
    UpdateBatch,
    all_finite,
    innovation_variances,
    magnetic_heading,
    reset_states,
    to_us,
    unhealthy_reason,
    wrap_pi,
)
from autopilot.geodesy import GeoReference
from autopilot.hardware import GpsSample, ImuSample, MagSample, WheelEncoderSample
from autopilot.params import param
from autopilot.rotation import quat_from_euler

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

NORTH, EAST, YAW, SPEED, GYRO_BIAS, ACCEL_BIAS = range(6)
N_STATES = 6

# A fusion at the horizon: (measurement time [µs], its lead on the horizon [s] (≤ 0), data).
_Fusion = Callable[[int, float, Any], None]
# A buffered IMU sample: time [µs], interval [s], gyro z [rad/s], accel x [m/s²].
_ImuEntry = tuple[int, float, float, float]


@dataclass(frozen=True)
class RoverEkfParams(EkfParams):
    """Parameters of the rover filter: EKF2's where it has them (defaults PX4's), wheel
    odometry's otherwise (defaults for the TurtleBot3 Burger)."""

    wheel_radius_m: float = param(
        0.033,
        unit="m",
        min=0.005,
        max=0.5,
        doc="Wheel radius (TurtleBot3 Burger).",
        name="EKF2_WHL_RADIUS",
    )
    track_m: float = param(
        0.16,
        unit="m",
        min=0.05,
        max=2.0,
        doc="Distance between the wheels (TurtleBot3 Burger).",
        name="EKF2_WHL_TRACK",
    )
    odometry_speed_noise: float = param(
        0.02,
        unit="m/s",
        min=1e-4,
        max=1.0,
        doc="Noise σ of the speed over one encoder interval (quantisation, slip).",
        name="EKF2_ODO_V_NOISE",
    )
    odometry_rate_noise: float = param(
        0.05,
        unit="rad/s",
        min=1e-4,
        max=1.0,
        doc="Noise σ of the yaw rate over one encoder interval.",
        name="EKF2_ODO_R_NOISE",
    )
    odometry_gate: float = param(
        5.0,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="Odometry innovation gate.",
        name="EKF2_ODO_GATE",
    )
    heading_noise: float = param(
        0.3,
        unit="rad",
        min=0.001,
        max=1.0,
        doc="Magnetic heading noise σ (PX4 EKF2_HEAD_NOISE).",
        name="EKF2_HEAD_NOISE",
    )
    heading_gate: float = param(
        2.6,
        unit="SD",
        min=1.0,
        max=100.0,
        doc="Magnetic heading innovation gate (PX4 EKF2_HDG_GATE).",
        name="EKF2_HDG_GATE",
    )


@dataclass(frozen=True, slots=True)
class RoverEstimate:
    """The rover's solution at the newest IMU sample.

    Attributes:
        time_us: time of the solution [µs].
        position_ned: [m], z = 0; velocity_ned: [m/s], z = 0.
        yaw: heading, east of north positive [rad]; quaternion: level attitude with it.
        speed: forward speed [m/s].
        gyro_bias_z: [rad/s]; accel_bias_x: [m/s²].
        covariance: 6 × 6 covariance of ``[north, east, yaw, speed, gyro_bias_z,
            accel_bias_x]``.
        position_covariance: 2 × 2 north/east block [m²].
        velocity_covariance: 2 × 2 north/east velocity covariance [m²/s²], from speed and yaw.
        healthy: fit for position control; unhealthy_reason: why not, ``None`` when healthy.
    """

    time_us: int
    position_ned: Vector
    velocity_ned: Vector
    yaw: float
    quaternion: Vector
    speed: float
    gyro_bias_z: float
    accel_bias_x: float
    covariance: Matrix
    position_covariance: Matrix
    velocity_covariance: Matrix
    healthy: bool
    unhealthy_reason: str | None


@dataclass(frozen=True, slots=True)
class RoverInnovations:
    """The last test of each measurement source, ``None`` before its first."""

    gps_position: InnovationRecord | None
    gps_velocity: InnovationRecord | None
    odometry: InnovationRecord | None
    heading: InnovationRecord | None


@dataclass(slots=True)
class _Motion:
    """The planar motion and the corrected IMU sample that ended its last step."""

    north: float
    east: float
    yaw: float
    speed: float
    rate: float | None = None
    accel: float | None = None

    def step(self, rate: float, accel: float, dt: float) -> tuple[float, float, float]:
        """Integrate one IMU interval with the bias-corrected yaw rate [rad/s] and forward
        acceleration [m/s²] at its end; returns the mid heading and speed and the step."""
        r0 = rate if self.rate is None else self.rate
        a0 = accel if self.accel is None else self.accel
        turn = 0.5 * (r0 + rate) * dt
        mid_yaw = self.yaw + 0.5 * turn
        speed1 = self.speed + 0.5 * (a0 + accel) * dt
        mid_speed = 0.5 * (self.speed + speed1)
        self.north += mid_speed * math.cos(mid_yaw) * dt
        self.east += mid_speed * math.sin(mid_yaw) * dt
        self.yaw = wrap_pi(self.yaw + turn)
        self.speed = speed1
        self.rate, self.accel = rate, accel
        return mid_yaw, mid_speed, dt

    def copy(self) -> _Motion:
        return _Motion(self.north, self.east, self.yaw, self.speed, self.rate, self.accel)


# Flat indices of the transition's time-varying entries, in _transition_values' order.
_F_INDEX = np.array(
    [
        NORTH * N_STATES + YAW,
        NORTH * N_STATES + SPEED,
        NORTH * N_STATES + GYRO_BIAS,
        NORTH * N_STATES + ACCEL_BIAS,
        EAST * N_STATES + YAW,
        EAST * N_STATES + SPEED,
        EAST * N_STATES + GYRO_BIAS,
        EAST * N_STATES + ACCEL_BIAS,
        YAW * N_STATES + GYRO_BIAS,
        SPEED * N_STATES + ACCEL_BIAS,
    ]
)


def _transition_values(mid_yaw: float, mid_speed: float, dt: float) -> list[float]:
    """Jacobian entries of one step: a bias shifts the mid heading and speed by half a step."""
    c, s = math.cos(mid_yaw) * dt, math.sin(mid_yaw) * dt
    half = 0.5 * dt
    return [
        -mid_speed * s,
        c,
        mid_speed * s * half,
        -c * half,
        mid_speed * c,
        s,
        -mid_speed * c * half,
        -s * half,
        -dt,
        -dt,
    ]


class _RoverFilter(ExtendedKalmanFilter):
    """filterpy's EKF whose ``predict_x`` integrates the rover's motion."""

    def __init__(self, propagate: Callable[[Any], None]) -> None:
        super().__init__(dim_x=N_STATES, dim_z=1)
        self.x = np.zeros(N_STATES)
        self._propagate = propagate

    def predict_x(self, u: Any = 0) -> None:
        self._propagate(u)


class RoverEkf:
    """EKF2-style rover estimator; see the module documentation.

    Args:
        params: filter parameters; defaults when omitted.
        origin: geodetic origin of the local NED frame the GPS is converted into.
    """

    def __init__(
        self, params: RoverEkfParams | None = None, origin: GeoReference | None = None
    ) -> None:
        self.params = params or RoverEkfParams()
        self.origin = origin or GeoReference()
        p = self.params
        self._kf = _RoverFilter(self._propagate_horizon)
        self._batch = UpdateBatch(self._kf)
        self._gps_delay_us = to_us(p.gps_delay_s)
        self._mag_delay_us = to_us(p.mag_delay_s)
        self._horizon_lag_us = max(self._gps_delay_us, self._mag_delay_us)
        self._noaid_us = to_us(p.noaid_timeout_s)
        reset_us = to_us(p.reset_timeout_s)
        self._gps_pos = AidSource(p.gps_pos_gate, reset_us)
        self._gps_vel = AidSource(p.gps_vel_gate, reset_us)
        self._odometry = AidSource(p.odometry_gate, reset_us)
        self._heading = AidSource(p.heading_gate, reset_us)
        self._mag_check = MagnetometerCheck(
            p.mag_strength_gauss, p.mag_strength_tolerance, to_us(p.mag_fail_time_s)
        )
        self._q_cache: dict[int, Matrix] = {}
        self._rejected = {"imu": 0, "gps": 0, "wheels": 0, "mag": 0}
        self._late = 0
        self._last_imu_us: int | None = None
        self._last_wheels: WheelEncoderSample | None = None
        self._align_start_us: int | None = None
        self._align_count = 0
        self._align_gyro = 0.0
        self._align_accel = 0.0
        self._latest_heading: float | None = None
        self._latest_gps: GpsMeasurement | None = None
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
        north: float,
        east: float,
        yaw: float,
        speed: float = 0.0,
        covariance: Matrix | None = None,
    ) -> None:
        """Start from a given pose at ``time_us`` [µs]: position [m], yaw [rad], speed [m/s];
        biases zero.

        ``covariance`` is the 6 × 6 state covariance; by default it is diagonal with
        EKF2_GPS_P_NOISE, EKF2_ANGERR_INIT, EKF2_GPS_V_NOISE, EKF2_GBIAS_INIT and
        EKF2_ABIAS_INIT as σ. GPS counts as fused at ``time_us``.
        """
        p = self.params
        if covariance is None:
            sigmas = [p.gps_pos_noise, p.gps_pos_noise, p.attitude_init, p.gps_vel_noise]
            covariance = np.diag(np.square([*sigmas, p.gyro_bias_init, p.accel_bias_init]))
        if covariance.shape != (N_STATES, N_STATES) or not np.all(np.isfinite(covariance)):
            raise ValueError(f"covariance must be a finite {N_STATES} × {N_STATES} matrix")
        self._start(time_us, np.array([north, east, wrap_pi(yaw), speed, 0.0, 0.0]), covariance)

    def predict(self, imu: ImuSample) -> None:
        """Take one IMU sample: align (before initialisation), else advance the fusion
        horizon to ``imu.time_us − delay``."""
        accel = float(imu.accel_frd[0])
        gyro = float(imu.gyro_frd[2])
        t = imu.time_us
        last = self._last_imu_us
        if not all_finite(accel, gyro) or (last is not None and t <= last):
            self._rejected["imu"] += 1
            return
        self._last_imu_us = t
        if not self._initialised or last is None:
            self._align(t, gyro, accel)
            return
        self._pending.append((t, (t - last) * 1e-6, gyro, accel))
        due = t - self._horizon_lag_us
        while self._pending and self._pending[0][0] <= due:
            self._advance_horizon(*self._pending.popleft())

    def fuse_wheels(self, wheels: WheelEncoderSample) -> None:
        """Take an encoder sample; the interval since the previous one is queued as an
        odometry measurement at its midpoint."""
        if not all_finite(wheels.left_rad, wheels.right_rad):
            self._rejected["wheels"] += 1
            return
        previous, self._last_wheels = self._last_wheels, wheels
        if previous is None or wheels.time_us <= previous.time_us or not self._initialised:
            return
        p = self.params
        dt = (wheels.time_us - previous.time_us) * 1e-6
        left = wheels.left_rad - previous.left_rad
        right = wheels.right_rad - previous.right_rad
        speed = p.wheel_radius_m * (left + right) / (2.0 * dt)
        rate = p.wheel_radius_m * (left - right) / (p.track_m * dt)
        midpoint = (wheels.time_us + previous.time_us) // 2
        self._queue(midpoint, self._fuse_odometry, (speed, rate))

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

    def fuse_mag(self, mag: MagSample) -> None:
        """Queue a magnetometer sample for heading fusion at the horizon, unless the
        magnetometer has been declared failed."""
        field = mag.field_frd_gauss.tolist()
        if not all_finite(*field):
            self._rejected["mag"] += 1
            return
        mx, my, mz = field
        if not self._initialised:
            if self._mag_check.precheck((mx, my, mz)) is None:
                self._latest_heading = self._mag_heading((mx, my, mz))
            return
        if not self._mag_check.failed:
            self._queue(mag.time_us - self._mag_delay_us, self._fuse_mag, (mx, my, mz))

    def estimate(self) -> RoverEstimate:
        """The solution at the newest IMU sample; raises ``RuntimeError`` before initialisation."""
        self._require_initialised()
        motion, time_us = self._now()
        P = self._covariance_now(motion, time_us)
        reason = unhealthy_reason(self._flags())
        c, s = math.cos(motion.yaw), math.sin(motion.yaw)
        v = motion.speed
        J = np.array([[c, -v * s], [s, v * c]])  # velocity NE with respect to (speed, yaw)
        speed_yaw = P[np.ix_([SPEED, YAW], [SPEED, YAW])]
        x = self._kf.x
        return RoverEstimate(
            time_us=time_us,
            position_ned=np.array([motion.north, motion.east, 0.0]),
            velocity_ned=np.array([v * c, v * s, 0.0]),
            yaw=motion.yaw,
            quaternion=quat_from_euler(0.0, 0.0, motion.yaw),
            speed=v,
            gyro_bias_z=float(x[GYRO_BIAS]),
            accel_bias_x=float(x[ACCEL_BIAS]),
            covariance=P,
            position_covariance=P[:2, :2].copy(),
            velocity_covariance=J @ speed_yaw @ J.T,
            healthy=reason is None,
            unhealthy_reason=reason,
        )

    def kinematics(self) -> Kinematics:
        """The solution at the newest IMU sample without covariances (see
        :class:`~autopilot.estimation.common.Kinematics`); level attitude."""
        self._require_initialised()
        motion, time_us = self._now()
        c, s, v = math.cos(motion.yaw), math.sin(motion.yaw), motion.speed
        half = motion.yaw / 2
        return Kinematics(
            time_us,
            (motion.north, motion.east, 0.0),
            (v * c, v * s, 0.0),
            (math.cos(half), 0.0, 0.0, math.sin(half)),
            motion.yaw,
            (0.0, 0.0, float(self._kf.x[GYRO_BIAS])),
        )

    def status(self) -> EstimatorStatus:
        """ESTIMATOR_STATUS contents; raises ``RuntimeError`` before initialisation."""
        self._require_initialised()
        motion, time_us = self._now()
        P = self._covariance_now(motion, time_us)
        return EstimatorStatus(
            time_us=time_us,
            flags=self._flags(),
            vel_ratio=max(self._gps_vel.test_ratio, self._odometry.test_ratio),
            pos_horiz_ratio=self._gps_pos.test_ratio,
            pos_vert_ratio=0.0,
            mag_ratio=self._heading.test_ratio,
            pos_horiz_accuracy=math.sqrt(P[NORTH, NORTH] + P[EAST, EAST]),
            pos_vert_accuracy=0.0,
            mag_failed=self._mag_check.failed,
            mag_failure_reason=self._mag_check.reason,
        )

    def innovations(self) -> RoverInnovations:
        """The last innovation, variance and test ratio of each source."""
        return RoverInnovations(
            gps_position=self._gps_pos.last,
            gps_velocity=self._gps_vel.last,
            odometry=self._odometry.last,
            heading=self._heading.last,
        )

    # --- alignment and start ------------------------------------------------------------

    def _mag_heading(self, field: tuple[float, float, float]) -> float:
        return magnetic_heading(field, 0.0, 0.0, self.params.mag_declination_rad)

    def _align(self, t: int, gyro: float, accel: float) -> None:
        if self._align_start_us is None:
            self._align_start_us = t
        self._align_gyro += gyro
        self._align_accel += accel
        self._align_count += 1
        ready = t - self._align_start_us >= to_us(self.params.align_time_s)
        heading, gps = self._latest_heading, self._latest_gps
        if not ready or heading is None or gps is None:
            return
        p = self.params
        n = self._align_count
        # At rest and level both sensors read their bias, averaged over n samples.
        var_gyro_bias = 1.0 / (1.0 / p.gyro_bias_init**2 + n / p.gyro_noise**2)
        var_accel_bias = 1.0 / (1.0 / p.accel_bias_init**2 + n / p.accel_noise**2)
        north, east, _ = gps.position_ned
        state = np.array([north, east, heading, 0.0, self._align_gyro / n, self._align_accel / n])
        variances = [gps.var_horizontal, gps.var_horizontal, p.heading_noise**2]
        variances += [gps.var_velocity, var_gyro_bias, var_accel_bias]
        self._start(t, state, np.diag(variances))

    def _start(self, t: int, state: Vector, P: Matrix) -> None:
        kf = self._kf
        kf.x = state.astype(np.float64)
        kf.P = P.astype(np.float64)
        self._horizon = _Motion(*kf.x[:4].tolist())
        self._horizon_us = t
        self._last_imu_us = t
        self._imu_dt = 0.0
        self._horizon_gyro = 0.0
        self._horizon_accel = 0.0
        self._pending: deque[_ImuEntry] = deque()
        self._line: DelayLine[tuple[_Fusion, Any]] = DelayLine()
        self._batch.clear()
        self._now_cache: tuple[tuple[int, int], tuple[_Motion, int]] | None = None
        self._generation = 0
        for source in (self._gps_pos, self._gps_vel, self._odometry):
            source.fused(t)
        self._initialised = True

    def _require_initialised(self) -> None:
        if not self._initialised:
            raise RuntimeError("the estimator is not initialised yet (aligning at rest)")

    # --- horizon ------------------------------------------------------------------------

    def _step_noise(self, dt: float) -> Matrix:
        key = round(dt * 1e6)
        Q = self._q_cache.get(key)
        if Q is None:
            p = self.params
            Q = np.diag(
                [
                    0.0,
                    0.0,
                    (p.gyro_noise * dt) ** 2,
                    (p.accel_noise * dt) ** 2,
                    p.gyro_bias_noise**2 * dt,
                    p.accel_bias_noise**2 * dt,
                ]
            )
            self._q_cache[key] = Q
        return Q

    def _advance_horizon(self, t: int, dt: float, gyro: float, accel: float) -> None:
        kf = self._kf
        kf.Q = self._step_noise(dt)
        kf.predict(u=(dt, gyro, accel))
        self._horizon_us = t
        self._horizon_gyro, self._horizon_accel = gyro, accel
        self._imu_dt = dt
        self._generation += 1
        for t_meas, (fuse, data) in self._line.pop_due(t):
            fuse(t_meas, (t_meas - t) * 1e-6, data)
        self._flush()

    def _propagate_horizon(self, u: tuple[float, float, float]) -> None:
        """filterpy's ``predict_x``: integrate the motion and fill F for the step."""
        dt, gyro, accel = u
        x = self._kf.x
        bias_g, bias_a = float(x[GYRO_BIAS]), float(x[ACCEL_BIAS])
        h = self._horizon
        values = _transition_values(*h.step(gyro - bias_g, accel - bias_a, dt))
        x[:4] = (h.north, h.east, h.yaw, h.speed)
        self._kf.F.put(_F_INDEX, values)

    def _flush(self) -> None:
        if self._batch.flush():
            x = self._kf.x
            x[YAW] = wrap_pi(float(x[YAW]))
            self._sync_horizon()

    def _sync_horizon(self) -> None:
        """Copy the corrected state into the motion integrator."""
        x = self._kf.x
        h = self._horizon
        h.north, h.east, h.yaw, h.speed = x[:4].tolist()
        self._generation += 1

    def _now(self) -> tuple[_Motion, int]:
        """The horizon motion integrated over the buffered IMU samples to the newest one."""
        key = (self._generation, len(self._pending))
        if self._now_cache is not None and self._now_cache[0] == key:
            return self._now_cache[1]
        motion = self._horizon.copy()
        x = self._kf.x
        bias_g, bias_a = float(x[GYRO_BIAS]), float(x[ACCEL_BIAS])
        for _, dt, gyro, accel in self._pending:
            motion.step(gyro - bias_g, accel - bias_a, dt)
        time_us = self._pending[-1][0] if self._pending else self._horizon_us
        self._now_cache = (key, (motion, time_us))
        return motion, time_us

    def _covariance_now(self, motion: _Motion, time_us: int) -> Matrix:
        """The horizon covariance carried to ``time_us`` by one first-order step."""
        P: Matrix = self._kf.P
        lead = (time_us - self._horizon_us) * 1e-6
        if lead <= 0.0:
            return P.copy()
        F = np.eye(N_STATES)
        F.put(_F_INDEX, _transition_values(motion.yaw, motion.speed, lead))
        p = self.params
        dt = self._imu_dt
        Q = np.diag(
            [
                0.0,
                0.0,
                p.gyro_noise**2 * dt * lead,
                p.accel_noise**2 * dt * lead,
                p.gyro_bias_noise**2 * lead,
                p.accel_bias_noise**2 * lead,
            ]
        )
        result: Matrix = F @ P @ F.T + Q
        return result

    def _queue(self, t_meas: int, fuse: _Fusion, data: Any) -> None:
        if not self._line.push(t_meas, (fuse, data), self._horizon_us):
            self._late += 1

    # --- updates ------------------------------------------------------------------------

    def _fuse_odometry(self, t: int, lead: float, data: tuple[float, float]) -> None:
        speed, rate = data
        x = self._kf.x
        p = self.params
        H = np.zeros((2, N_STATES))
        H[0, SPEED] = 1.0
        H[0, ACCEL_BIAS] = -lead
        H[1, GYRO_BIAS] = -1.0
        predicted_speed = float(x[SPEED]) + (self._horizon_accel - float(x[ACCEL_BIAS])) * lead
        predicted_rate = self._horizon_gyro - float(x[GYRO_BIAS])
        innovation = [speed - predicted_speed, rate - predicted_rate]
        # The gyro sample in the prediction adds its own noise to the rate comparison.
        noise = [p.odometry_speed_noise**2, p.odometry_rate_noise**2 + p.gyro_noise**2]
        S = innovation_variances(H, self._kf.P, noise)
        if self._odometry.test(t, innovation, S):
            self._odometry.fused(t)
            self._batch.add(H, innovation, noise)

    def _fuse_gps(self, t: int, lead: float, gps: GpsMeasurement) -> None:
        self._flush()
        x = self._kf.x
        yaw, speed = float(x[YAW]), float(x[SPEED])
        c, s = math.cos(yaw), math.sin(yaw)
        H = np.zeros((4, N_STATES))
        # The measurement describes ``lead`` (≤ 0, under one IMU period) before the horizon.
        H[0, NORTH] = H[1, EAST] = 1.0
        H[0, SPEED], H[0, YAW] = c * lead, -speed * s * lead
        H[1, SPEED], H[1, YAW] = s * lead, speed * c * lead
        H[2, SPEED], H[2, YAW] = c, -speed * s
        H[3, SPEED], H[3, YAW] = s, speed * c
        predicted = [
            float(x[NORTH]) + speed * c * lead,
            float(x[EAST]) + speed * s * lead,
            speed * c,
            speed * s,
        ]
        measured = [*gps.position_ned[:2], *gps.velocity_ned[:2]]
        innovation = [m - q for m, q in zip(measured, predicted, strict=True)]
        noise = [gps.var_horizontal] * 2 + [gps.var_velocity] * 2
        S = innovation_variances(H, self._kf.P, noise)
        rows: list[int] = []
        for source, axes in ((self._gps_pos, [0, 1]), (self._gps_vel, [2, 3])):
            if source.test(t, [innovation[i] for i in axes], [S[i] for i in axes]):
                source.fused(t)
                rows += axes
            elif source.reset_due(t):
                self._reset_to_gps(t, source, gps)
        if rows:
            self._batch.add(H[rows], [innovation[i] for i in rows], [noise[i] for i in rows])

    def _reset_to_gps(self, t: int, source: AidSource, gps: GpsMeasurement) -> None:
        """Reset what a steadily, consistently rejected GPS source measures to it."""
        x, P = self._kf.x, self._kf.P
        if source is self._gps_pos:
            x[NORTH], x[EAST] = gps.position_ned[:2]
            reset_states(P, [NORTH, EAST], [gps.var_horizontal] * 2)
        else:
            vn, ve, _ = gps.velocity_ned
            speed = math.hypot(vn, ve)
            x[SPEED] = speed
            indices, variances = [SPEED], [gps.var_velocity]
            # Heading from the course only when the course is well defined.
            if speed > 3.0 * math.sqrt(gps.var_velocity):
                x[YAW] = math.atan2(ve, vn)
                indices.append(YAW)
                variances.append(gps.var_velocity / speed**2)
            reset_states(P, indices, variances)
        source.reset(t)
        self._sync_horizon()

    def _fuse_mag(self, t: int, lead: float, field: tuple[float, float, float]) -> None:
        check = self._mag_check
        if check.failed:
            return
        problem = check.precheck(field)
        if problem is None:
            x = self._kf.x
            H = np.zeros((1, N_STATES))
            H[0, YAW] = 1.0
            noise = [self.params.heading_noise**2]
            S = innovation_variances(H, self._kf.P, noise)
            innovation = [wrap_pi(self._mag_heading(field) - float(x[YAW]))]
            if self._heading.test(t, innovation, S):
                self._heading.fused(t)
                self._batch.add(H, innovation, noise)
            else:
                problem = f"heading innovation test ratio {self._heading.test_ratio:.1f}"
        check.report(t, problem)

    # --- health -------------------------------------------------------------------------

    def _flags(self) -> EstimatorFlags:
        t = self._horizon_us
        noaid = self._noaid_us
        flags = EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_VERT | EstimatorFlags.POS_VERT_ABS
        relative = self._odometry.fused_within(t, noaid) or self._gps_vel.fused_within(t, noaid)
        if relative or self._gps_pos.fused_within(t, noaid):
            flags |= (
                EstimatorFlags.VELOCITY_HORIZ
                | EstimatorFlags.POS_HORIZ_REL
                | EstimatorFlags.PRED_POS_HORIZ_REL
            )
        if self._gps_pos.fused_within(t, noaid):
            flags |= EstimatorFlags.POS_HORIZ_ABS | EstimatorFlags.PRED_POS_HORIZ_ABS
        if self._gps_pos.rejecting:
            flags |= EstimatorFlags.GPS_GLITCH
        return flags
