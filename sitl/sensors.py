"""Simulated sensors: what the autopilot's hardware interface would deliver, made from truth.

Every sensor is polled at each physics step and answers with a sample when it is due at its
own rate, ``None`` otherwise. Sample instants lie on a grid of whole-microsecond periods
counted from time 0 (:func:`sitl.clock.period_us`), so sensors whose rates divide each other
sample at the same instants, as sensors driven by one crystal do; a sample is taken at the
first physics step at or after its grid instant and stamped with that step's time. A sensor
cannot sample faster than the physics that feeds it.

A sensor is a pure function of the truth stream, its parameters and its
``numpy.random.Generator``: each sample consumes a fixed number of normal draws whatever the
parameters and injected faults, so one seed gives bit-identical samples and a fault window
leaves the noise of every sample outside it unchanged.

Faults are scheduled in simulated time with :class:`FaultWindow`: GPS fix loss and position
glitches, magnetometer failures.

Noise models and where their defaults come from:

* IMU: white noise given as a continuous noise density (discrete σ = density·√rate) and a
  bias random walk given as a density (increment σ = density·√dt), both after PX4's Gazebo
  IMU plugin (``PX4-SITL_gazebo-classic/include/gazebo_imu_plugin.h``: ADIS16448 data-sheet
  figures doubled), the accelerometer bias walk from the data sheet's bias stability (see
  :class:`ImuParams`); an optional turn-on bias drawn once.
* GPS: a receiver's error as it behaves over seconds: a slowly wandering position error
  (first-order Gauss-Markov from zero at power-on, σ 0.25 m north and east, 0.375 m down,
  correlation time 300 s: the ionosphere, orbit and multipath errors a receiver cannot
  average out) plus a
  few centimetres of white noise, and white Doppler-velocity noise of 0.05 m/s per axis, as
  u-blox M8/M9-class receivers deliver; PX4's Gazebo GPS plugin has the same structure
  (white noise plus a Gauss-Markov bias). The receiver reports its total position σ as
  eph/epv and its velocity σ as speed accuracy; EKF2 floors them at its defaults
  (``EKF2_GPS_P_NOISE`` 0.5 m, ``EKF2_GPS_V_NOISE`` 0.3 m/s). :data:`WHITE_GPS` is the
  white-noise model at EKF2's default σ (0.5 m / 0.75 m / 0.3 m/s, every solution
  independent), which a filter's consistency can be checked against. 110 ms latency
  (``EKF2_GPS_DELAY``).
* Barometer: ISA troposphere, white altitude noise ≈ the 1 Pa RMS of PX4's Gazebo barometer
  plugin, plus a slow bias random walk.
* Magnetometer: the World Magnetic Model field at PX4's SITL home (Zürich), white noise with
  the noise density of PX4's Gazebo magnetometer plugin, a body-fixed hard-iron offset.
* Wheel encoders: Dynamixel XL430 resolution (4096 ticks per revolution, Turtlebot3), optional
  scale error and random slip.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.geodesy import GeoReference
from autopilot.hardware import (
    BaroSample,
    GpsFixType,
    GpsSample,
    ImuSample,
    MagSample,
    WheelEncoderSample,
)
from autopilot.params import ParamError, check_params, param
from sitl.clock import SampleSchedule, period_us
from sitl.state import Truth, Vec3

Vector3 = NDArray[np.float64]

# Accuracy a receiver without a fix reports: finite, so that encoders downstream need no
# special case, and far beyond any arena.
NO_FIX_POSITION_ACCURACY_M = 1.0e4
NO_FIX_SPEED_ACCURACY_MPS = 1.0e3

# International Standard Atmosphere, troposphere (valid below 11 km).
ISA_PRESSURE_MSL_PA = 101325.0
ISA_TEMPERATURE_MSL_K = 288.15
ISA_LAPSE_RATE_K_PER_M = 0.0065
ISA_GAS_CONSTANT_J_PER_KG_K = 287.05287
_ISA_EXPONENT = STANDARD_GRAVITY_MPS2 / (ISA_GAS_CONSTANT_J_PER_KG_K * ISA_LAPSE_RATE_K_PER_M)
_KELVIN_AT_0C = 273.15

_T = TypeVar("_T")


# --- shared machinery -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FaultWindow:
    """A span of simulated time, ``start_us <= t < start_us + duration_us``.

    Attributes:
        start_us: first instant inside the window [µs].
        duration_us: length of the window [µs]; ``None`` for a window that never closes.
    """

    start_us: int
    duration_us: int | None = None

    def __post_init__(self) -> None:
        if self.start_us < 0:
            raise ValueError(f"fault window starts before time 0: {self.start_us} µs")
        if self.duration_us is not None and self.duration_us <= 0:
            raise ValueError(f"fault window duration must be positive, got {self.duration_us} µs")

    def contains(self, time_us: int) -> bool:
        """Whether ``time_us`` [µs] lies inside the window."""
        if time_us < self.start_us:
            return False
        return self.duration_us is None or time_us < self.start_us + self.duration_us


class _Faults(Generic[_T]):
    """Injected faults of one kind, each with its effect and window.

    Where windows overlap, the fault injected last wins.
    """

    __slots__ = ("_entries",)

    def __init__(self) -> None:
        self._entries: list[tuple[FaultWindow, _T]] = []

    def inject(self, window: FaultWindow, effect: _T) -> None:
        self._entries.append((window, effect))

    def __bool__(self) -> bool:
        """Whether any fault was ever injected (a quick test before :meth:`active`)."""
        return bool(self._entries)

    def active(self, time_us: int) -> _T | None:
        """The effect of the fault active at ``time_us``, ``None`` when healthy."""
        for window, effect in reversed(self._entries):
            if window.contains(time_us):
                return effect
        return None


def _vec3(values: Sequence[float] | Vector3) -> Vec3:
    """Three plain floats (a copy) of a 3-vector given as a tuple, list or array."""
    if isinstance(values, tuple) and len(values) == 3:
        return values
    x, y, z = values
    return (float(x), float(y), float(z))


def _check_sensor_params(params: object, rate_hz: float) -> None:
    """Check declared limits and that the rate has a whole-µs period."""
    check_params(params)
    try:
        period_us(rate_hz)
    except ValueError as err:
        raise ParamError(f"{type(params).__name__}.rate_hz = {rate_hz!r}: {err}") from None


# --- IMU --------------------------------------------------------------------------------

ACCEL_BIAS_STABILITY_MPS2 = 0.25e-3 * STANDARD_GRAVITY_MPS2
"""The ADIS16448's accelerometer in-run bias stability, 0.25 mg (data sheet) [m/s²]."""
ACCEL_BIAS_CORRELATION_S = 300.0
"""Correlation time of the accelerometer bias in PX4's Gazebo IMU plugin [s]."""
ACCEL_BIAS_RANDOM_WALK = 2.0 * ACCEL_BIAS_STABILITY_MPS2 * math.sqrt(2.0 / ACCEL_BIAS_CORRELATION_S)
"""Accelerometer bias random-walk density [m/s³/√Hz]: a Gauss-Markov bias of twice the
data sheet's stability over the plugin's correlation time (4.0e-4)."""


@dataclass(frozen=True)
class ImuParams:
    """Accelerometer and gyroscope noise; defaults from PX4's Gazebo IMU plugin.

    The plugin's defaults are ADIS16448 data-sheet figures doubled, except its accelerometer
    bias random walk (0.006 m/s³/√Hz), which is not a data-sheet figure: as a Gauss-Markov
    process over the plugin's 300 s correlation time it gives a bias σ of 0.073 m/s² (7 mg),
    thirty times the data sheet's in-run bias stability (0.25 mg), and it walks 0.6 mg a
    √second, twenty times the accelerometer bias noise PX4's EKF2 assumes
    (EKF2_ACC_B_NOISE). Flown on the EKF, that made the copter's vertical velocity estimate
    lag the walking bias by 0.1–0.2 m/s. Here the density is the data sheet's stability
    doubled as the plugin doubles the others, over the same correlation time:
    2 × 0.25 mg × √(2 / 300 s) = 4.0e-4 m/s³/√Hz (see :data:`ACCEL_BIAS_RANDOM_WALK`). The
    plugin models the biases as Gauss-Markov processes (correlation times 1000 s gyro,
    300 s accel); here they are pure random walks, which match it over the first minute or
    two and keep growing after that: after 10 min the accelerometer bias has σ ≈ 0.01 m/s²
    per axis.
    """

    rate_hz: float = param(250.0, unit="Hz", min=50.0, max=1000.0, doc="Sample rate.")
    gyro_noise_density: float = param(
        math.radians(2.0 * 35.0 / 3600.0),
        unit="rad/s/√Hz",
        min=0.0,
        max=0.1,
        doc="Gyro white-noise density (3.394e-4, PX4 Gazebo IMU plugin).",
    )
    gyro_bias_random_walk: float = param(
        math.radians(2.0 * 4.0 / 3600.0),
        unit="rad/s²/√Hz",
        min=0.0,
        max=0.01,
        doc="Gyro bias random-walk density (3.879e-5, PX4 Gazebo IMU plugin).",
    )
    gyro_turn_on_bias_sigma: float = param(
        0.0,
        unit="rad/s",
        min=0.0,
        max=0.1,
        doc="σ of the gyro bias drawn at power-on; PX4's plugin uses 0.5°/s (8.7e-3).",
    )
    accel_noise_density: float = param(
        2.0 * 2.0e-3,
        unit="m/s²/√Hz",
        min=0.0,
        max=1.0,
        doc="Accelerometer white-noise density (0.004, PX4 Gazebo IMU plugin).",
    )
    accel_bias_random_walk: float = param(
        ACCEL_BIAS_RANDOM_WALK,
        unit="m/s³/√Hz",
        min=0.0,
        max=0.1,
        doc="Accelerometer bias random-walk density (4.0e-4: the ADIS16448's 0.25 mg in-run "
        "bias stability over the plugin's 300 s correlation time, doubled; PX4's Gazebo "
        "plugin has 0.006).",
    )
    accel_turn_on_bias_sigma: float = param(
        0.0,
        unit="m/s²",
        min=0.0,
        max=1.0,
        doc="σ of the accelerometer bias drawn at power-on; PX4's plugin uses 0.196.",
    )

    def __post_init__(self) -> None:
        _check_sensor_params(self, self.rate_hz)


class Imu:
    """Accelerometer + gyroscope: truth + bias + white noise, in body FRD.

    The biases start at the turn-on bias and take one random-walk step before each sample.
    """

    def __init__(self, params: ImuParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._schedule = SampleSchedule(params.rate_hz)
        root_rate = math.sqrt(params.rate_hz)
        # The σ of each group of three in one draw per sample: accel noise, gyro noise,
        # accel walk, gyro walk.
        self._scale = (
            params.accel_noise_density * root_rate,
            params.gyro_noise_density * root_rate,
            params.accel_bias_random_walk / root_rate,
            params.gyro_bias_random_walk / root_rate,
        )
        # Plain floats from here on: this runs at 250 Hz on 3-vectors.
        self._accel_bias = _vec3(params.accel_turn_on_bias_sigma * rng.standard_normal(3))
        self._gyro_bias = _vec3(params.gyro_turn_on_bias_sigma * rng.standard_normal(3))
        self._accel_faults: _Faults[Vec3] = _Faults()

    def inject_accel_offset(
        self, start_us: int, duration_us: int | None, offset_frd: tuple[float, float, float]
    ) -> None:
        """Add ``offset_frd`` [m/s²] to the accelerometer in the window (``None``: for
        good): a failing or clipping accelerometer, as EKF2's accel-error check sees it."""
        offset = np.array(offset_frd, dtype=np.float64)
        if offset.shape != (3,):
            raise ValueError(f"accel offset must be a 3-vector, got shape {offset.shape}")
        self._accel_faults.inject(FaultWindow(start_us, duration_us), _vec3(offset))

    @property
    def accel_bias(self) -> Vector3:
        """True accelerometer bias in the latest sample (the turn-on bias before any) [m/s²]."""
        return np.array(self._accel_bias)

    @property
    def gyro_bias(self) -> Vector3:
        """True gyro bias in the latest sample (the turn-on bias before any) [rad/s]."""
        return np.array(self._gyro_bias)

    def poll(self, state: Truth) -> ImuSample | None:
        """The sample due at ``state.time_us``, or ``None``."""
        if not self._schedule.due(state.time_us):
            return None
        # One draw of 12 per sample, in groups of three: accel noise, gyro noise, accel
        # walk, gyro walk.
        d = self._rng.standard_normal(12).tolist()
        s_accel, s_gyro, s_accel_walk, s_gyro_walk = self._scale
        ba, bg = self._accel_bias, self._gyro_bias
        ba = (ba[0] + d[6] * s_accel_walk, ba[1] + d[7] * s_accel_walk, ba[2] + d[8] * s_accel_walk)
        bg = (bg[0] + d[9] * s_gyro_walk, bg[1] + d[10] * s_gyro_walk, bg[2] + d[11] * s_gyro_walk)
        self._accel_bias, self._gyro_bias = ba, bg
        fx, fy, fz = state.specific_force_frd
        accel = [
            fx + ba[0] + d[0] * s_accel,
            fy + ba[1] + d[1] * s_accel,
            fz + ba[2] + d[2] * s_accel,
        ]
        if self._accel_faults:
            fault = self._accel_faults.active(state.time_us)
            if fault is not None:
                accel = [accel[0] + fault[0], accel[1] + fault[1], accel[2] + fault[2]]
        wx, wy, wz = state.angular_velocity_frd
        gyro = [wx + bg[0] + d[3] * s_gyro, wy + bg[1] + d[4] * s_gyro, wz + bg[2] + d[5] * s_gyro]
        return ImuSample(time_us=state.time_us, accel_frd=np.array(accel), gyro_frd=np.array(gyro))


# --- GPS --------------------------------------------------------------------------------


@dataclass(frozen=True)
class GpsParams:
    """GNSS receiver error: white noise plus a slowly wandering (Gauss-Markov) position error.

    σ are per axis (north and east each, and down), as EKF2 reads both its
    ``EKF2_GPS_P_NOISE`` and the receiver's ``eph``. The receiver reports as its accuracy
    the total σ of its position error (white and wandering together) and the velocity σ.

    The wandering error follows ``e' = −e/τ + w`` exactly discretised at the solution rate.
    It starts at zero at power-on, as in PX4's Gazebo GPS plugin: the world's coordinates
    are taken to be where this receiver put them when it started, so what errs is how far it
    has wandered since, ``σ·√(1 − exp(−2t/τ))`` after a time ``t`` (6 cm per horizontal
    axis after 10 s, 14 cm after a minute, the full σ after many minutes). Over seconds the
    position is smooth and consistent with the Doppler velocity, as real receivers' is.
    """

    rate_hz: float = param(5.0, unit="Hz", min=1.0, max=20.0, doc="Solution rate.")
    delay_s: float = param(
        0.110,
        unit="s",
        min=0.0,
        max=0.5,
        doc="Latency: a solution describes the vehicle this long before it arrives "
        "(PX4 EKF2_GPS_DELAY default).",
    )
    horizontal_sigma_m: float = param(
        0.03,
        unit="m",
        min=0.0,
        max=20.0,
        doc="White position noise σ, north and east each (a receiver's solution-to-solution "
        "scatter: centimetres).",
    )
    vertical_sigma_m: float = param(
        0.05,
        unit="m",
        min=0.0,
        max=50.0,
        doc="White position noise σ, down.",
    )
    velocity_sigma_mps: float = param(
        0.05,
        unit="m/s",
        min=0.0,
        max=5.0,
        doc="White velocity noise σ per axis (u-blox M8/M9 class Doppler velocity: 0.05 m/s).",
    )
    horizontal_drift_sigma_m: float = param(
        0.25,
        unit="m",
        min=0.0,
        max=20.0,
        doc="Stationary σ of the wandering position error, north and east each (a project "
        "choice: a good receiver in open sky, half EKF2_GPS_P_NOISE; a standalone receiver's "
        "specification is about 1 m, RTK's 1 cm).",
    )
    vertical_drift_sigma_m: float = param(
        0.375,
        unit="m",
        min=0.0,
        max=50.0,
        doc="Stationary σ of the wandering position error, down: 1.5 × horizontal, EKF2's "
        "assumed VDOP/HDOP.",
    )
    drift_correlation_s: float = param(
        300.0,
        unit="s",
        min=1.0,
        max=36_000.0,
        doc="Correlation time of the wandering error (PX4's Gazebo GPS plugin: 60 s; "
        "standalone receivers' errors are correlated over minutes).",
    )
    satellites: int = param(
        10, unit="", min=4, max=64, doc="Satellites reported while the receiver has a fix."
    )

    def __post_init__(self) -> None:
        _check_sensor_params(self, self.rate_hz)

    @property
    def horizontal_accuracy_m(self) -> float:
        """Total σ of the horizontal position error per axis, reported as ``eph`` [m]."""
        return math.hypot(self.horizontal_sigma_m, self.horizontal_drift_sigma_m)

    @property
    def vertical_accuracy_m(self) -> float:
        """Total σ of the vertical position error, reported as ``epv`` [m]."""
        return math.hypot(self.vertical_sigma_m, self.vertical_drift_sigma_m)


WHITE_GPS = GpsParams(
    horizontal_sigma_m=0.5,
    vertical_sigma_m=0.75,
    velocity_sigma_mps=0.3,
    horizontal_drift_sigma_m=0.0,
    vertical_drift_sigma_m=0.0,
)
"""A receiver with white noise only, at PX4 EKF2's default observation σ (EKF2_GPS_P_NOISE
0.5 m, 1.5 × vertically, EKF2_GPS_V_NOISE 0.3 m/s): every solution's error independent, the
noise model a Kalman filter assumes, for consistency tests."""


class _TruthHistory:
    """Recent position and velocity truth, for a receiver that reports late.

    Rows are copied in as tuples, so a simulator that updates its arrays in place cannot
    rewrite the past; rows older than any later lookup can ask for are dropped as new ones
    arrive, so the record spans the delay (55 rows at 500 Hz and 110 ms).
    """

    def __init__(self, span_us: int) -> None:
        self._span_us = span_us
        self._rows: deque[tuple[int, Vec3, Vec3]] = deque()

    def record(self, state: Truth) -> None:
        rows = self._rows
        rows.append((state.time_us, _vec3(state.position_ned), _vec3(state.velocity_ned)))
        # Lookups from now on ask for now − span or later, so rows before the last one at or
        # before that instant are never needed again.
        oldest_needed = state.time_us - self._span_us
        while len(rows) > 1 and rows[1][0] <= oldest_needed:
            rows.popleft()

    def at(self, time_us: int) -> tuple[Vec3, Vec3] | None:
        """Position [m] and velocity [m/s] at ``time_us``, linearly interpolated between the
        recorded states around it; ``None`` if it precedes the record.

        ``time_us`` must not be later than the newest recorded state.
        """
        rows = self._rows
        if not rows or rows[0][0] > time_us:
            return None
        # The instant asked for lies at the old end of the record: search from there.
        before = rows[0]
        for row in itertools.islice(rows, 1, None):
            if row[0] > time_us:
                after = row
                break
            before = row
        else:
            return before[1], before[2]
        t0, p0, v0 = before
        if t0 == time_us:
            return p0, v0
        t1, p1, v1 = after
        w = (time_us - t0) / (t1 - t0)
        pos = (
            p0[0] + w * (p1[0] - p0[0]),
            p0[1] + w * (p1[1] - p0[1]),
            p0[2] + w * (p1[2] - p0[2]),
        )
        vel = (
            v0[0] + w * (v1[0] - v0[0]),
            v0[1] + w * (v1[1] - v0[1]),
            v0[2] + w * (v1[2] - v0[2]),
        )
        return pos, vel


class Gps:
    """GNSS receiver: delayed truth + wandering error + white noise, with injectable fix
    loss and glitches.

    A solution arriving at ``t`` describes the vehicle at ``t − delay``, interpolated from the
    truth history. Until the history reaches back that far (the first ``delay`` of a run),
    the receiver reports ``NO_FIX``, as a receiver still acquiring does. A ``NO_FIX`` sample
    carries zero position and velocity, zero satellites and accuracies of
    :data:`NO_FIX_POSITION_ACCURACY_M` and :data:`NO_FIX_SPEED_ACCURACY_MPS`. The wandering
    error keeps evolving through fix losses and glitches.
    """

    def __init__(self, params: GpsParams, rng: np.random.Generator, geo: GeoReference) -> None:
        self.params = params
        self._rng = rng
        self._geo = geo
        self._schedule = SampleSchedule(params.rate_hz)
        self._delay_us = round(params.delay_s * 1e6)
        self._history = _TruthHistory(self._delay_us)
        self._fix_faults: _Faults[GpsFixType] = _Faults()
        self._glitches: _Faults[Vec3] = _Faults()
        # The wandering error: zero at power-on, as in PX4's Gazebo plugin (the world's
        # coordinates are where this receiver put them when it started), then one exact
        # Gauss-Markov step per solution (the rate is fixed, so the step is too).
        phi = math.exp(-1.0 / (params.rate_hz * params.drift_correlation_s))
        root = math.sqrt(1.0 - phi * phi)
        h, v = params.horizontal_drift_sigma_m, params.vertical_drift_sigma_m
        self._drift_step = (phi, h * root, v * root)
        self._drift: Vec3 = (0.0, 0.0, 0.0)

    @property
    def drift_m(self) -> Vector3:
        """The wandering position error in the latest solution [m], NED."""
        return np.array(self._drift)

    def inject_fix_loss(self, start_us: int, duration_us: int) -> None:
        """Report ``NO_FIX`` for solutions arriving in ``[start_us, start_us + duration_us)``."""
        self._fix_faults.inject(FaultWindow(start_us, duration_us), GpsFixType.NO_FIX)

    def inject_glitch(
        self, start_us: int, duration_us: int, offset_ned: tuple[float, float, float] | Vector3
    ) -> None:
        """Shift the reported position by ``offset_ned`` [m] for solutions arriving in
        ``[start_us, start_us + duration_us)``, still reporting a 3D fix and the nominal
        accuracy; velocity is unaffected.
        """
        offset = np.array(offset_ned, dtype=np.float64)
        if offset.shape != (3,):
            raise ValueError(f"glitch offset must be a NED 3-vector, got shape {offset.shape}")
        self._glitches.inject(FaultWindow(start_us, duration_us), _vec3(offset))

    def poll(self, state: Truth) -> GpsSample | None:
        """Record the truth; return the solution arriving at ``state.time_us``, or ``None``."""
        self._history.record(state)
        if not self._schedule.due(state.time_us):
            return None
        now = state.time_us
        # Drawn even when unused, so that a fault leaves the noise of later samples unchanged:
        # white position and velocity noise, then the wandering error's steps.
        noise = self._rng.standard_normal(9).tolist()
        phi, step_h, step_v = self._drift_step
        dn, de, dd = self._drift
        self._drift = (
            phi * dn + step_h * noise[6],
            phi * de + step_h * noise[7],
            phi * dd + step_v * noise[8],
        )
        truth = self._history.at(now - self._delay_us)
        if truth is None or self._fix_faults.active(now) is not None:
            return GpsSample(
                time_us=now,
                fix_type=GpsFixType.NO_FIX,
                lat_deg=0.0,
                lon_deg=0.0,
                alt_m=0.0,
                vel_ned=np.zeros(3),
                eph_m=NO_FIX_POSITION_ACCURACY_M,
                epv_m=NO_FIX_POSITION_ACCURACY_M,
                speed_accuracy_mps=NO_FIX_SPEED_ACCURACY_MPS,
                satellites=0,
            )
        (pn, pe, pd), (vn, ve, vd) = truth
        p = self.params
        h, v, sv = p.horizontal_sigma_m, p.vertical_sigma_m, p.velocity_sigma_mps
        dn, de, dd = self._drift
        pos = np.array([pn + dn + h * noise[0], pe + de + h * noise[1], pd + dd + v * noise[2]])
        glitch = self._glitches.active(now)
        if glitch is not None:
            pos += glitch
        lat, lon, alt = self._geo.to_geodetic(pos)
        return GpsSample(
            time_us=now,
            fix_type=GpsFixType.FIX_3D,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            vel_ned=np.array([vn + sv * noise[3], ve + sv * noise[4], vd + sv * noise[5]]),
            eph_m=p.horizontal_accuracy_m,
            epv_m=p.vertical_accuracy_m,
            speed_accuracy_mps=sv,
            satellites=p.satellites,
        )


# --- barometer --------------------------------------------------------------------------


def isa_pressure_pa(altitude_m: float) -> float:
    """Static pressure [Pa] of the ISA troposphere at an altitude AMSL [m]."""
    ratio = 1.0 - ISA_LAPSE_RATE_K_PER_M * altitude_m / ISA_TEMPERATURE_MSL_K
    return ISA_PRESSURE_MSL_PA * ratio**_ISA_EXPONENT


def isa_pressure_altitude_m(pressure_pa: float) -> float:
    """Pressure altitude [m] of a static pressure [Pa]: the inverse of :func:`isa_pressure_pa`."""
    ratio = (pressure_pa / ISA_PRESSURE_MSL_PA) ** (1.0 / _ISA_EXPONENT)
    return ISA_TEMPERATURE_MSL_K * (1.0 - ratio) / ISA_LAPSE_RATE_K_PER_M


def isa_temperature_c(altitude_m: float) -> float:
    """Air temperature [°C] of the ISA troposphere at an altitude AMSL [m]."""
    return ISA_TEMPERATURE_MSL_K - ISA_LAPSE_RATE_K_PER_M * altitude_m - _KELVIN_AT_0C


@dataclass(frozen=True)
class BaroParams:
    """Barometer noise, expressed as altitude error."""

    rate_hz: float = param(
        50.0, unit="Hz", min=1.0, max=200.0, doc="Sample rate (PX4 Gazebo barometer plugin)."
    )
    altitude_noise_sigma_m: float = param(
        0.1,
        unit="m",
        min=0.0,
        max=10.0,
        doc="White altitude noise σ; ≈ 1.1 Pa at 488 m, near the 1 Pa RMS of PX4's Gazebo "
        "barometer plugin.",
    )
    bias_random_walk: float = param(
        0.01,
        unit="m/√s",
        min=0.0,
        max=1.0,
        doc="Altitude bias random-walk density (thermal drift; 0.25 m σ after 10 min). "
        "A project choice: PX4's plugin has no drift by default.",
    )

    def __post_init__(self) -> None:
        _check_sensor_params(self, self.rate_hz)


class Barometer:
    """Static pressure of the ISA atmosphere at the noisy altitude.

    Noise and bias are added to the altitude AMSL (``geo.alt_m − z``) before conversion to
    pressure; the reported pressure altitude is the ISA inverse of the reported pressure, so
    the two always agree. Temperature is the ISA air temperature at the true altitude.
    """

    def __init__(self, params: BaroParams, rng: np.random.Generator, geo: GeoReference) -> None:
        self.params = params
        self._rng = rng
        self._geo = geo
        self._schedule = SampleSchedule(params.rate_hz)
        self._walk_sigma = params.bias_random_walk / math.sqrt(params.rate_hz)
        self._bias_m = 0.0

    @property
    def bias_m(self) -> float:
        """True altitude bias in the latest sample [m]."""
        return self._bias_m

    @property
    def next_sample_us(self) -> int:
        """No sample is due before this time [µs] (a poll before it returns ``None``)."""
        return self._schedule.next_us

    def poll(self, state: Truth) -> BaroSample | None:
        """The sample due at ``state.time_us``, or ``None``."""
        if not self._schedule.due(state.time_us):
            return None
        noise, walk = self._rng.standard_normal(2).tolist()
        self._bias_m += self._walk_sigma * walk
        altitude = self._geo.alt_m - float(state.position_ned[2])
        measured = altitude + self._bias_m + self.params.altitude_noise_sigma_m * noise
        pressure = isa_pressure_pa(measured)
        return BaroSample(
            time_us=state.time_us,
            pressure_pa=pressure,
            altitude_m=isa_pressure_altitude_m(pressure),
            temperature_c=isa_temperature_c(altitude),
        )


# --- magnetometer -----------------------------------------------------------------------


class MagFailure(StrEnum):
    """How a failed magnetometer misbehaves."""

    STUCK = "stuck"
    """Output frozen at the last sample before the failure."""
    ZERO = "zero"
    """Reads exactly zero, as a dead sensor on a bus that returns zeros."""
    OFFSET = "offset"
    """A large constant bias (``MagParams.failure_offset_gauss``), e.g. a magnetised part."""


@dataclass(frozen=True)
class MagParams:
    """Magnetometer; the earth field defaults to the WMM at PX4's SITL home, Zürich."""

    rate_hz: float = param(50.0, unit="Hz", min=1.0, max=200.0, doc="Sample rate.")
    declination_rad: float = param(
        math.radians(3.0),
        unit="rad",
        min=-math.pi,
        max=math.pi,
        doc="Declination, east of true north positive (WMM at Zürich ≈ 3°).",
    )
    inclination_rad: float = param(
        math.radians(63.0),
        unit="rad",
        min=-math.pi / 2,
        max=math.pi / 2,
        doc="Inclination, down positive (WMM at Zürich ≈ 63°).",
    )
    intensity_gauss: float = param(
        0.48, unit="gauss", min=0.2, max=0.7, doc="Total intensity (WMM at Zürich ≈ 0.48)."
    )
    noise_density: float = param(
        0.4e-3,
        unit="gauss/√Hz",
        min=0.0,
        max=0.1,
        doc="White-noise density, σ = density·√rate (PX4 Gazebo magnetometer plugin).",
    )
    hard_iron_gauss: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        unit="gauss",
        min=-2.0,
        max=2.0,
        doc="Fixed offset in body FRD from magnetised parts of the vehicle.",
    )
    failure_offset_gauss: tuple[float, float, float] = param(
        (0.5, 0.0, 0.0),
        unit="gauss",
        min=-2.0,
        max=2.0,
        doc="Bias added in body FRD while an OFFSET failure is active.",
    )

    def __post_init__(self) -> None:
        _check_sensor_params(self, self.rate_hz)

    def field_ned_gauss(self) -> Vector3:
        """The earth field in NED [gauss]."""
        horizontal = self.intensity_gauss * math.cos(self.inclination_rad)
        return np.array(
            [
                horizontal * math.cos(self.declination_rad),
                horizontal * math.sin(self.declination_rad),
                self.intensity_gauss * math.sin(self.inclination_rad),
            ]
        )


class Magnetometer:
    """Earth field rotated into body FRD, plus hard-iron offset and white noise."""

    def __init__(self, params: MagParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._schedule = SampleSchedule(params.rate_hz)
        self._field_ned = _vec3(params.field_ned_gauss())
        self._hard_iron = _vec3(params.hard_iron_gauss)
        self._failure_offset = _vec3(params.failure_offset_gauss)
        self._sigma = params.noise_density * math.sqrt(params.rate_hz)
        self._failures: _Faults[MagFailure] = _Faults()
        self._last: Vec3 | None = None

    def inject_failure(
        self, start_us: int, mode: MagFailure | str, duration_us: int | None = None
    ) -> None:
        """Fail in ``mode`` (a :class:`MagFailure` or its value, e.g. ``"stuck"``) from
        ``start_us`` [µs] for ``duration_us`` [µs], or for good when ``None``.
        """
        self._failures.inject(FaultWindow(start_us, duration_us), MagFailure(mode))

    @property
    def next_sample_us(self) -> int:
        """No sample is due before this time [µs] (a poll before it returns ``None``)."""
        return self._schedule.next_us

    def poll(self, state: Truth) -> MagSample | None:
        """The sample due at ``state.time_us``, or ``None``."""
        if not self._schedule.due(state.time_us):
            return None
        nx, ny, nz = self._rng.standard_normal(3).tolist()
        failure = self._failures.active(state.time_us) if self._failures else None
        field: Vec3
        if failure is MagFailure.STUCK and self._last is not None:
            field = self._last
        elif failure is MagFailure.ZERO:
            field = (0.0, 0.0, 0.0)
        else:
            # The earth field in the body frame, R(q)ᵀ m, written out (50 Hz, 3-vectors).
            w, x, y, z = state.quaternion
            mx, my, mz = self._field_ned
            bx = (
                (1 - 2 * (y * y + z * z)) * mx + 2 * (x * y + w * z) * my + 2 * (x * z - w * y) * mz
            )
            by = (
                2 * (x * y - w * z) * mx + (1 - 2 * (x * x + z * z)) * my + 2 * (y * z + w * x) * mz
            )
            bz = (
                2 * (x * z + w * y) * mx + 2 * (y * z - w * x) * my + (1 - 2 * (x * x + y * y)) * mz
            )
            hx, hy, hz = self._hard_iron
            sigma = self._sigma
            field = (bx + hx + sigma * nx, by + hy + sigma * ny, bz + hz + sigma * nz)
            if failure is MagFailure.OFFSET:
                ox, oy, oz = self._failure_offset
                field = (field[0] + ox, field[1] + oy, field[2] + oz)
        self._last = field
        return MagSample(time_us=state.time_us, field_frd_gauss=np.array(field))


# --- wheel encoders ---------------------------------------------------------------------


@dataclass(frozen=True)
class WheelEncoderParams:
    """Incremental wheel encoders of a differential-drive rover.

    Defaults are ideal encoders at the Turtlebot3's resolution (Dynamixel XL430, 4096 ticks
    per revolution); the scale errors and slip are there to make odometry drift on purpose.
    """

    rate_hz: float = param(50.0, unit="Hz", min=1.0, max=1000.0, doc="Sample rate.")
    ticks_per_rev: int = param(
        4096,
        unit="",
        min=1,
        max=2**24,
        doc="Encoder resolution (Dynamixel XL430 on the Turtlebot3: 4096).",
    )
    scale_error_left: float = param(
        0.0,
        unit="",
        min=-0.5,
        max=0.5,
        doc="Relative scale error of the left wheel: reads (1 + e) × true angle.",
    )
    scale_error_right: float = param(
        0.0,
        unit="",
        min=-0.5,
        max=0.5,
        doc="Relative scale error of the right wheel: reads (1 + e) × true angle.",
    )
    slip_noise: float = param(
        0.0,
        unit="√rad",
        min=0.0,
        max=1.0,
        doc="Random slip: σ of the accumulated angle error grows as slip_noise·√(wheel "
        "travel), the usual odometry error model.",
    )

    def __post_init__(self) -> None:
        _check_sensor_params(self, self.rate_hz)


class _Wheel:
    """One encoder: scale error and accumulated random slip, then quantisation."""

    __slots__ = ("_last_true_rad", "_scale", "_slip_noise", "_slip_rad", "_ticks_per_rev")

    def __init__(self, scale_error: float, slip_noise: float, ticks_per_rev: int) -> None:
        self._scale = 1.0 + scale_error
        self._slip_noise = slip_noise
        self._ticks_per_rev = ticks_per_rev
        self._slip_rad = 0.0
        self._last_true_rad = 0.0

    def read(self, true_rad: float, draw: float) -> float:
        """Reported angle [rad] for the true accumulated angle [rad] and a standard normal."""
        travel = abs(true_rad - self._last_true_rad)
        self._slip_rad += self._slip_noise * math.sqrt(travel) * draw
        self._last_true_rad = true_rad
        measured = self._scale * true_rad + self._slip_rad
        # Multiplying by ticks before dividing by 2π keeps whole revolutions exact.
        ticks = math.floor(measured * self._ticks_per_rev / math.tau)
        return ticks * math.tau / self._ticks_per_rev


class WheelEncoders:
    """Left and right wheel encoders, fed the rover model's true accumulated wheel angles.

    The angles passed in are the true angles accumulated since power-on, when both were 0; a
    reading is the whole number of ticks below the measured angle, as an incremental encoder
    counts.
    """

    def __init__(self, params: WheelEncoderParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._schedule = SampleSchedule(params.rate_hz)
        self._left = _Wheel(params.scale_error_left, params.slip_noise, params.ticks_per_rev)
        self._right = _Wheel(params.scale_error_right, params.slip_noise, params.ticks_per_rev)

    @property
    def next_sample_us(self) -> int:
        """No sample is due before this time [µs] (a poll before it returns ``None``)."""
        return self._schedule.next_us

    def poll(self, time_us: int, left_rad: float, right_rad: float) -> WheelEncoderSample | None:
        """The sample due at ``time_us`` [µs] for true wheel angles [rad], or ``None``."""
        if not self._schedule.due(time_us):
            return None
        left_draw, right_draw = self._rng.standard_normal(2)
        return WheelEncoderSample(
            time_us=time_us,
            left_rad=self._left.read(left_rad, float(left_draw)),
            right_rad=self._right.read(right_rad, float(right_draw)),
        )
