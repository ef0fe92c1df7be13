"""Differential-drive rover navigation filter: a planar EKF on filterpy, EKF2-style.

State
    ``x = [north, east, yaw, speed, gyro_bias_z, accel_bias_x]`` (m, m, rad, m/s, rad/s,
    m/s²) on flat ground: the rover is level, its velocity is along its heading (no side
    slip), height is the ground's, z = 0. The filter is a
    :class:`filterpy.kalman.ExtendedKalmanFilter` over that state itself; ``predict_x``
    carries the nonlinear motion.

Prediction (:meth:`RoverEkf.predict`)
    As EKF2, not at the IMU rate. The output predictor integrates every IMU sample: yaw the
    gyro's z rate, speed the accelerometer's forward axis (on level ground the forward
    specific force is the forward acceleration), both bias-corrected and averaged over the
    sample interval; position speed along the mid-interval heading. On arrival the samples
    are down-sampled into intervals of EKF2_PREDICT_US (three at 250 Hz and 10 ms, rounded
    as EKF2's ``ImuDownSampler``): the raw gyro and accelerometer integrated over each, EKF2's
    delta angle and delta velocity. The horizon predicts once per interval: the turn and
    speed change corrected with its biases, position along the interval's mid heading at its
    mid speed (a chord of the path: within nanometres of the IMU-rate integration at rover
    speeds). Process noise is EKF2's (EKF2_GYR_NOISE, EKF2_ACC_NOISE and the bias densities;
    see :class:`~autopilot.estimation.common.EkfParams`), summed over the interval's
    samples.

Measurements
    * Wheel odometry: over each encoder interval, forward speed ``r(Δθ_L + Δθ_R)/(2Δt)`` and
      yaw rate ``r(Δθ_L − Δθ_R)/(bΔt)`` (FRD: a right turn has the left wheel leading),
      fused at the interval's midpoint as speed and as ``gyro − bias`` with the gyro sample
      at or after it (so the wheels calibrate the gyro). Wheel radius and track are
      parameters; wheel slip and scale errors are not modelled beyond the noise.
    * GPS: north/east position and velocity ``speed·(cos yaw, sin yaw)``, gated as two
      sources; GPS height is not used.
    * Magnetometer: heading ``atan2(−m_y, m_x)`` plus declination (level), gated with
      EKF2_HDG_GATE; failures detected as the copter's
      (:class:`~autopilot.estimation.common.MagnetometerCheck`).

    Everything accepted at one prediction is fused one scalar row after another, each with
    its own gain (:class:`~autopilot.estimation.common.UpdateBatch`: Joseph form on the
    filterpy filter's ``x`` and ``P``, no matrix inverse).

Delay handling
    As the copter filter and EKF2: the filter runs at a fusion horizon EKF2_GPS_DELAY behind
    the newest IMU sample and each measurement is fused at the first prediction at or after
    the time it describes, carried back over the gap (under one EKF2_PREDICT_US): position
    by the velocity, speed by the acceleration, heading by the turn rate. An output
    predictor, as the copter's, carries the horizon's solution to the newest IMU sample:
    each sample is integrated onto it, and each correction of the horizon is applied to it
    (position, velocity from speed and heading, yaw, speed). :meth:`RoverEkf.estimate`
    reports it with the horizon covariance carried over the window by one first-order step.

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
_ODOMETRY_INDICES = (SPEED, GYRO_BIAS, ACCEL_BIAS)

_ALWAYS = (
    EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_VERT | EstimatorFlags.POS_VERT_ABS
).value
_HORIZONTAL_RELATIVE = (
    EstimatorFlags.VELOCITY_HORIZ | EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.PRED_POS_HORIZ_REL
).value
_HORIZONTAL_ABSOLUTE = (EstimatorFlags.POS_HORIZ_ABS | EstimatorFlags.PRED_POS_HORIZ_ABS).value
_GPS_GLITCH = EstimatorFlags.GPS_GLITCH.value

# A fusion at the horizon: (measurement time [µs], its lead on the horizon [s] (≤ 0), data).
_Fusion = Callable[[int, float, Any], None]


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

    def step(self, rate: float, accel: float, dt: float) -> None:
        """Integrate one IMU interval with the bias-corrected yaw rate [rad/s] and forward
        acceleration [m/s²] at its end: yaw and speed by the trapezoidal rule, position
        along the mid heading at the mid speed."""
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


# A down-sampled IMU interval (EKF2's down-sampled IMU sample): end time [µs], span [s],
# the raw (uncorrected) gyro z and accelerometer x trapezoids over it [rad], [m/s], and its
# raw samples (time [µs], gyro z, accel x), for the odometry and for carrying measurements
# back from the horizon.
_Interval = tuple[int, float, float, float, list[tuple[int, float, float]]]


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
    """Jacobian entries of one step of ``dt`` [s] along the mid heading at the mid speed:
    a bias shifts the mid heading and speed by half a step."""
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


# One output record: time since the predictor's start [s], north, east, yaw, speed as
# integrated, and the accumulated corrections (A_n, A_e, B_n, B_e, Y, S) when it was written.
_Record = tuple[float, float, float, float, float, float, float, float, float, float, float]


class _OutputPredictor:
    """The horizon's solution carried forward to the newest IMU sample, as the copter's
    (EKF2's output predictor): each IMU sample is integrated onto the newest output motion,
    the motion at the ends of down-sampled intervals (the horizon's future times) recorded;
    when the horizon is corrected, the difference between it and the record
    at the same instant is applied to the output: position and velocity errors (a velocity
    error, from speed and yaw, also moving the position by the output's lead), yaw and speed.
    Corrections accumulate (A = Σ(δp − t·δv), B = Σ δv, Y = Σ δψ, S = Σ δs) so that a
    record is brought up to date when read.
    """

    __slots__ = (
        "_a",
        "_accel",
        "_b",
        "_clock",
        "_epoch_us",
        "_gyro",
        "_s",
        "_samples",
        "_speed_sum",
        "_turn_sum",
        "_window",
        "_y",
        "state",
        "time_us",
    )

    def __init__(self, time_us: int, state: _Motion, predict_interval_s: float) -> None:
        self._clock = ImuDownSampler(predict_interval_s)
        self._turn_sum = self._speed_sum = 0.0
        self._gyro: float | None = None  # the last raw sample
        self._accel = 0.0
        self._samples: list[tuple[int, float, float]] = []
        self.state = state
        self.time_us = time_us
        self._epoch_us = time_us
        self._a = (0.0, 0.0)
        self._b = (0.0, 0.0)
        self._y = 0.0
        self._s = 0.0
        self._window: deque[_Record] = deque()
        self._record()

    def _record(self) -> None:
        m = self.state
        a, b = self._a, self._b
        self._window.append(
            (
                (self.time_us - self._epoch_us) * 1e-6,
                m.north,
                m.east,
                m.yaw,
                m.speed,
                a[0],
                a[1],
                b[0],
                b[1],
                self._y,
                self._s,
            )
        )

    def step(
        self, time_us: int, gyro: float, accel: float, bias_g: float, bias_a: float, dt: float
    ) -> _Interval | None:
        """Integrate one IMU sample (raw yaw rate and forward specific force, and the biases
        to correct them with) onto the newest motion; returns the down-sampled interval it
        completes, if it does.

        Down-sampling (as EKF2, on arrival): over each interval of EKF2_PREDICT_US
        (:class:`~autopilot.estimation.common.ImuDownSampler`) the raw gyro and
        accelerometer are integrated by the trapezoidal rule, the delta angle and delta
        velocity the horizon corrects with its own biases.
        """
        self.state.step(gyro - bias_g, accel - bias_a, dt)
        self.time_us = time_us
        g0 = gyro if self._gyro is None else self._gyro
        a0 = accel if self._gyro is None else self._accel
        self._turn_sum += 0.5 * (g0 + gyro) * dt
        self._speed_sum += 0.5 * (a0 + accel) * dt
        self._gyro, self._accel = gyro, accel
        self._samples.append((time_us, gyro, accel))
        clock = self._clock
        if not clock.add(dt):
            return None
        self._record()  # only the states at the ends of intervals are read back
        interval = (time_us, clock.span, self._turn_sum, self._speed_sum, self._samples)
        clock.reset()
        self._turn_sum = self._speed_sum = 0.0
        self._samples = []
        return interval

    def advance(self) -> None:
        """The horizon moved on by one interval: forget the record it left."""
        self._window.popleft()

    def correct(self, horizon_us: int, north: float, east: float, yaw: float, speed: float) -> None:
        """Make the record at the horizon equal the horizon motion, and move the output."""
        t, n, e, psi, v, an, ae, bn, be, y, s = self._window[0]
        (An, Ae), (Bn, Be) = self._a, self._b
        n += An - an + t * (Bn - bn)
        e += Ae - ae + t * (Be - be)
        psi += self._y - y
        v += self._s - s
        dn, de = north - n, east - e
        dyaw = wrap_pi(yaw - psi)
        dspeed = speed - v
        dvn = speed * math.cos(yaw) - v * math.cos(psi)
        dve = speed * math.sin(yaw) - v * math.sin(psi)
        self._a = (An + dn - t * dvn, Ae + de - t * dve)
        self._b = (Bn + dvn, Be + dve)
        self._y += dyaw
        self._s += dspeed
        m = self.state
        lead = (self.time_us - horizon_us) * 1e-6
        m.north += dn + lead * dvn
        m.east += de + lead * dve
        m.yaw = wrap_pi(m.yaw + dyaw)
        m.speed += dspeed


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
        self._q_cache: dict[tuple[int, int], Matrix] = {}
        self._cov_cache: tuple[tuple[int, int], Matrix] | None = None
        self._flags_cache: tuple[int, EstimatorFlags] | None = None
        self._version = 0  # counts changes of the horizon state and covariance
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
        """Take one IMU sample: align (before initialisation), else extend the output
        predictor and advance the fusion horizon to ``imu.time_us − delay``, one
        down-sampled interval (EKF2_PREDICT_US) at a time."""
        accel = imu.accel_frd.item(0)
        gyro = imu.gyro_frd.item(2)
        t = imu.time_us
        last = self._last_imu_us
        if not math.isfinite(accel + gyro) or (last is not None and t <= last):
            self._rejected["imu"] += 1
            return
        self._last_imu_us = t
        if not self._initialised or last is None:
            self._align(t, gyro, accel)
            return
        dt = (t - last) * 1e-6
        interval = self._output.step(t, gyro, accel, self._bias_g, self._bias_a, dt)
        pending = self._pending
        if interval is not None:
            pending.append(interval)
        due = t - self._horizon_lag_us
        while pending and pending[0][0] <= due:
            self._advance_horizon(pending.popleft())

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
        motion, time_us = self._output.state, self._output.time_us
        P = self._covariance_now()
        reason = unhealthy_reason(self._flags())
        c, s = math.cos(motion.yaw), math.sin(motion.yaw)
        v = motion.speed
        J = np.array([[c, -v * s], [s, v * c]])  # velocity NE with respect to (speed, yaw)
        speed_yaw = np.array([[P[SPEED, SPEED], P[SPEED, YAW]], [P[YAW, SPEED], P[YAW, YAW]]])
        return RoverEstimate(
            time_us=time_us,
            position_ned=np.array([motion.north, motion.east, 0.0]),
            velocity_ned=np.array([v * c, v * s, 0.0]),
            yaw=motion.yaw,
            quaternion=quat_from_euler(0.0, 0.0, motion.yaw),
            speed=v,
            gyro_bias_z=self._bias_g,
            accel_bias_x=self._bias_a,
            covariance=P.copy(),
            position_covariance=P[:2, :2].copy(),
            velocity_covariance=J @ speed_yaw @ J.T,
            healthy=reason is None,
            unhealthy_reason=reason,
        )

    def kinematics(self) -> Kinematics:
        """The solution at the newest IMU sample without covariances (see
        :class:`~autopilot.estimation.common.Kinematics`); level attitude."""
        self._require_initialised()
        motion = self._output.state
        c, s, v = math.cos(motion.yaw), math.sin(motion.yaw), motion.speed
        half = motion.yaw / 2
        return Kinematics(
            self._output.time_us,
            (motion.north, motion.east, 0.0),
            (v * c, v * s, 0.0),
            (math.cos(half), 0.0, 0.0, math.sin(half)),
            motion.yaw,
            (0.0, 0.0, self._bias_g),
        )

    def status(self) -> EstimatorStatus:
        """ESTIMATOR_STATUS contents; raises ``RuntimeError`` before initialisation."""
        self._require_initialised()
        P = self._covariance_now()
        return EstimatorStatus(
            time_us=self._output.time_us,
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
        north, east, yaw, speed, self._bias_g, self._bias_a = kf.x.tolist()
        self._horizon_us = t
        self._last_imu_us = t
        self._imu_dt = 0.0
        self._pending: deque[_Interval] = deque()
        self._output = _OutputPredictor(
            t, _Motion(north, east, yaw, speed), self.params.predict_interval_s
        )
        self._samples: list[tuple[int, float, float]] = []
        self._horizon_gyro = 0.0
        self._horizon_accel = 0.0
        self._line: DelayLine[tuple[_Fusion, Any]] = DelayLine()
        self._batch.clear()
        self._version += 1
        self._corrected = False
        for source in (self._gps_pos, self._gps_vel, self._odometry):
            source.fused(t)
        self._initialised = True

    def _require_initialised(self) -> None:
        if not self._initialised:
            raise RuntimeError("the estimator is not initialised yet (aligning at rest)")

    # --- horizon ------------------------------------------------------------------------

    def _noise_diagonal(self, dt: float, span: float) -> list[float]:
        """Process noise over ``span`` [s] of IMU samples ``dt`` [s] apart."""
        p = self.params
        return [
            0.0,
            0.0,
            p.gyro_noise**2 * dt * span,
            p.accel_noise**2 * dt * span,
            p.gyro_bias_noise**2 * span,
            p.accel_bias_noise**2 * span,
        ]

    def _noise_matrix(self, dt: float, span: float) -> Matrix:
        """:meth:`_noise_diagonal` as a matrix, cached (IMU intervals and spans repeat)."""
        key = (round(dt * 1e6), round(span * 1e6))
        Q = self._q_cache.get(key)
        if Q is None:
            if len(self._q_cache) > 256:  # irregular IMU timing: keep the cache bounded
                self._q_cache.clear()
            Q = np.diag(self._noise_diagonal(dt, span))
            self._q_cache[key] = Q
        return Q

    def _advance_horizon(self, interval: _Interval) -> None:
        """Predict over one down-sampled interval, then fuse what is due at its end."""
        kf = self._kf
        t, span, _, _, samples = interval
        self._interval = interval
        self._imu_dt = span / len(samples)
        kf.Q = self._noise_matrix(self._imu_dt, span)
        kf.predict()
        self._horizon_us = t
        self._version += 1
        self._output.advance()
        # The interval's raw samples stay for the odometry and for carrying measurements
        # back from the horizon.
        self._samples = samples
        _, self._horizon_gyro, self._horizon_accel = samples[-1]
        pop = self._line.pop
        while (due := pop(t)) is not None:
            t_meas, (fuse, data) = due
            fuse(t_meas, (t_meas - t) * 1e-6, data)
        if self._batch:
            self._flush()
        if self._corrected:
            self._corrected = False
            north, east, yaw, speed = self._kf.x[:4].tolist()
            self._output.correct(t, north, east, yaw, speed)

    def _propagate_horizon(self, _u: Any) -> None:
        """filterpy's ``predict_x``: apply the down-sampled interval to the state (turn and
        speed change corrected with the horizon's biases; position along the mid heading at
        the mid speed) and fill F for it."""
        _, span, turn, dspeed, _ = self._interval
        x = self._kf.x
        north, east, yaw, speed, bias_g, bias_a = x.tolist()
        turn -= bias_g * span
        dspeed -= bias_a * span
        mid_yaw = yaw + 0.5 * turn
        mid_speed = speed + 0.5 * dspeed
        x[:4] = (
            north + mid_speed * math.cos(mid_yaw) * span,
            east + mid_speed * math.sin(mid_yaw) * span,
            wrap_pi(yaw + turn),
            speed + dspeed,
        )
        self._kf.F.put(_F_INDEX, _transition_values(mid_yaw, mid_speed, span))

    def _flush(self) -> None:
        if self._batch.flush():
            self._sync_horizon()

    def _sync_horizon(self) -> None:
        """The state was corrected: wrap the yaw, take the biases, correct the output."""
        x = self._kf.x
        x[YAW] = wrap_pi(x.item(YAW))
        self._bias_g, self._bias_a = x.item(GYRO_BIAS), x.item(ACCEL_BIAS)
        self._corrected = True

    def _covariance_now(self) -> Matrix:
        """The horizon covariance carried to the newest IMU sample by one first-order step
        (computed once per IMU sample and horizon state: estimate() and status() share it)."""
        out = self._output
        key = (out.time_us, self._version)
        cached = self._cov_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        P: Matrix = self._kf.P
        lead = (out.time_us - self._horizon_us) * 1e-6
        if lead > 0.0:
            F = np.eye(N_STATES)
            F.put(_F_INDEX, _transition_values(out.state.yaw, out.state.speed, lead))
            P = F @ P @ F.T + self._noise_matrix(self._imu_dt, lead)
        self._cov_cache = (key, P)
        return P

    def _queue(self, t_meas: int, fuse: _Fusion, data: Any) -> None:
        if not self._line.push(t_meas, (fuse, data), self._horizon_us):
            self._late += 1

    # --- updates ------------------------------------------------------------------------

    def _fuse_odometry(self, t: int, lead: float, data: tuple[float, float]) -> None:
        speed, rate = data
        x = self._kf.x
        p = self.params
        # The gyro sample the rate is compared with: the first at or after the measurement
        # (the interval's samples are at most one prediction interval before the horizon).
        gyro = self._horizon_gyro
        for t_sample, g, _ in self._samples:
            if t_sample >= t:
                gyro = g
                break
        accel = self._horizon_accel
        # Both rows over the same three states, so that the batch fuses them as a group.
        speed_row = (_ODOMETRY_INDICES, (1.0, 0.0, -lead))
        rate_row = (_ODOMETRY_INDICES, (0.0, -1.0, 0.0))
        predicted_speed = x.item(SPEED) + (accel - x.item(ACCEL_BIAS)) * lead
        predicted_rate = gyro - x.item(GYRO_BIAS)
        innovation = (speed - predicted_speed, rate - predicted_rate)
        # The gyro sample in the prediction adds its own noise to the rate comparison.
        noise = (p.odometry_speed_noise**2, p.odometry_rate_noise**2 + p.gyro_noise**2)
        P = self._kf.P
        S = (
            noise[0]
            + P.item(SPEED, SPEED)
            + lead * (lead * P.item(ACCEL_BIAS, ACCEL_BIAS) - 2.0 * P.item(SPEED, ACCEL_BIAS)),
            noise[1] + P.item(GYRO_BIAS, GYRO_BIAS),
        )
        if self._odometry.test(t, innovation, S):
            self._odometry.fused(t)
            self._batch.add(*speed_row, innovation[0], noise[0])
            self._batch.add(*rate_row, innovation[1], noise[1])

    def _fuse_gps(self, t: int, lead: float, gps: GpsMeasurement) -> None:
        self._flush()
        x = self._kf.x
        north, east, yaw, speed = x[:4].tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        # The measurement describes ``lead`` (≤ 0, under one prediction interval) before
        # the horizon: position carried back by the velocity, velocity by the acceleration
        # and turn rate.
        rows: list[tuple[tuple[int, ...], tuple[float, ...]]] = [
            ((NORTH, SPEED, YAW), (1.0, c * lead, -speed * s * lead)),
            ((EAST, SPEED, YAW), (1.0, s * lead, speed * c * lead)),
            ((SPEED, YAW), (c, -speed * s)),
            ((SPEED, YAW), (s, speed * c)),
        ]
        speed_then = speed + (self._horizon_accel - x.item(ACCEL_BIAS)) * lead
        yaw_then = yaw + (self._horizon_gyro - x.item(GYRO_BIAS)) * lead
        predicted = [
            north + speed * c * lead,
            east + speed * s * lead,
            speed_then * math.cos(yaw_then),
            speed_then * math.sin(yaw_then),
        ]
        measured = [*gps.position_ned[:2], *gps.velocity_ned[:2]]
        innovation = [m - q for m, q in zip(measured, predicted, strict=True)]
        noise = [gps.var_horizontal] * 2 + [gps.var_velocity] * 2
        P = self._kf.P
        for source, axes in ((self._gps_pos, (0, 1)), (self._gps_vel, (2, 3))):
            S = [innovation_variance(P, *rows[i], noise[i]) for i in axes]
            if source.test(t, [innovation[i] for i in axes], S):
                source.fused(t)
                for i in axes:
                    self._batch.add(*rows[i], innovation[i], noise[i])
            elif source.reset_due(t):
                self._reset_to_gps(t, source, gps)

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
            noise = self.params.heading_noise**2
            S = noise + self._kf.P.item(YAW, YAW)
            # The heading ``lead`` before the horizon, by the turn rate.
            yaw_then = x.item(YAW) + (self._horizon_gyro - x.item(GYRO_BIAS)) * lead
            # The level heading atan2(−m_y, m_x) plus declination (_mag_heading, inlined).
            heading = math.atan2(-field[1], field[0]) + self.params.mag_declination_rad
            innovation = wrap_pi(heading - yaw_then)
            if self._heading.test(t, (innovation,), (S,)):
                self._heading.fused(t)
                self._batch.add((YAW,), (1.0,), innovation, noise)
            else:
                problem = f"heading innovation test ratio {self._heading.test_ratio:.1f}"
        check.report(t, problem)

    # --- health -------------------------------------------------------------------------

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
        t = self._horizon_us
        noaid = self._noaid_us
        flags = _ALWAYS
        relative = self._odometry.fused_within(t, noaid) or self._gps_vel.fused_within(t, noaid)
        absolute = self._gps_pos.fused_within(t, noaid)
        if relative or absolute:
            flags |= _HORIZONTAL_RELATIVE
        if absolute:
            flags |= _HORIZONTAL_ABSOLUTE
        if self._gps_pos.rejecting:
            flags |= _GPS_GLITCH
        result = EstimatorFlags(flags)
        self._flags_cache = (self._version, result)
        return result
