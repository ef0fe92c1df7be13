"""The copter's strapdown inertial navigation: the output predictor that integrates every IMU
sample and down-samples them into the horizon's prediction intervals, and the first-order
transition of the error state over an interval.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from autopilot.compiled import kernel
from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.estimation.copter_states import (
    ACCEL_BIAS,
    ATT,
    GYRO_BIAS,
    N_STATES,
    POS,
    VEL,
    Strapdown,
)
from autopilot.estimation.core import ImuDownSampler
from autopilot.rotation import (
    Quat,
    Vec3,
    dcm_from_quat_floats,
    quat_conjugate,
    quat_exp,
    quat_normalised,
    quat_product,
    rotate,
    rotate_transposed,
)

_G = STANDARD_GRAVITY_MPS2

# Compiled twins of the rotation helpers, for the kernel below (a kernel calls only
# kernels); Python callers keep the plain functions, which cost less to call from Python.
_quat_exp = kernel(quat_exp)
_quat_normalised = kernel(quat_normalised)
_dcm_from_quat = kernel(dcm_from_quat_floats)
_rotate = kernel(rotate)


@kernel
def strapdown_step(
    q0: Quat,
    rate0: Vec3,
    accel0_ned: Vec3,
    has_accel0: bool,
    velocity0: Vec3,
    position0: Vec3,
    rate: Vec3,
    force: Vec3,
    dt: float,
) -> tuple[Quat, Vec3, Vec3, Vec3, Vec3]:
    """One IMU sample integrated onto a strapdown solution (trapezoidal, as
    :meth:`CopterOutputPredictor.step` describes), compiled.

    Args:
        q0, rate0, accel0_ned, velocity0, position0: the solution and the corrected rate
            [rad/s] and NED specific force [m/s²] of its last sample (``has_accel0``
            false: none yet, and the new sample's stands in for it).
        rate, force: the new sample's bias-corrected rate [rad/s] and specific force
            [m/s²], body FRD; dt: its interval [s].

    Returns:
        the new attitude, NED specific force, velocity and position, and the velocity
        change due to specific force over the sample [m/s].
    """
    rx, ry, rz = rate
    # The mean rate over the sample interval rotates the attitude.
    turn = _quat_exp(
        0.5 * (rate0[0] + rx) * dt, 0.5 * (rate0[1] + ry) * dt, 0.5 * (rate0[2] + rz) * dt
    )
    q = _quat_normalised(quat_product(q0, turn))
    a1 = _rotate(_dcm_from_quat(q), force)
    a0 = accel0_ned if has_accel0 else a1
    # Velocity change due to specific force, trapezoidal; gravity added separately.
    hdt = 0.5 * dt
    dv = ((a0[0] + a1[0]) * hdt, (a0[1] + a1[1]) * hdt, (a0[2] + a1[2]) * hdt)
    v0, p0 = velocity0, position0
    v1 = (v0[0] + dv[0], v0[1] + dv[1], v0[2] + dv[2] + _G * dt)
    p1 = (
        p0[0] + (v0[0] + v1[0]) * hdt,
        p0[1] + (v0[1] + v1[1]) * hdt,
        p0[2] + (v0[2] + v1[2]) * hdt,
    )
    return q, a1, v1, p1, dv


# A down-sampled IMU interval (EKF2's down-sampled IMU sample), as the horizon takes it:
# end time [µs], span [s], IMU samples, the rotation over it (start body frame -> end body
# frame), the velocity and position changes due to specific force in the start body frame,
# the mean gyro and accelerometer biases they were corrected with, and the last corrected
# rate and specific force (body frame).
Interval = tuple[int, float, int, Quat, Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]

# One output record: time since the predictor's start [s], position, velocity, attitude as
# integrated, and the accumulated corrections (A, B, Q) when it was written.
_Record = tuple[float, Vec3, Vec3, Quat, Vec3, Vec3, Quat]


class CopterOutputPredictor:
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
    EKF2_PREDICT_US (:class:`~autopilot.estimation.core.ImuDownSampler`); over each, the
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
        self, time_us: int, state: Strapdown, gyro_bias: Vec3, predict_interval_s: float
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

    def step(self, time_us: int, rate: Vec3, force: Vec3, dt: float) -> Interval | None:
        """Integrate one bias-corrected IMU sample onto the newest state; returns the
        down-sampled interval it completes, if it does."""
        s = self.state
        q, a1, v1, p1, (dvx, dvy, dvz) = strapdown_step(
            s.quaternion,
            s.rate or rate,
            s.accel_ned or force,
            s.accel_ned is not None,
            s.velocity,
            s.position,
            rate,
            force,
            dt,
        )
        hdt = 0.5 * dt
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

    def _close(self, rate: Vec3, force: Vec3) -> Interval:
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
        r0 = dcm_from_quat_floats(q0)
        rotation = quat_normalised(quat_product(quat_conjugate(q0), q1))
        interval = (
            self.time_us,
            span,
            samples,
            rotation,
            rotate_transposed(r0, self._sv),
            rotate_transposed(r0, self._sp),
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

    def correct(self, horizon_us: int, horizon: Strapdown) -> None:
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
        since = quat_product(self._q, quat_conjugate(q_then))
        q = quat_product(since, q)
        hp, hv, hq = horizon.position, horizon.velocity, horizon.quaternion
        dp = (hp[0] - p[0], hp[1] - p[1], hp[2] - p[2])
        dv = (hv[0] - v[0], hv[1] - v[1], hv[2] - v[2])
        dq = quat_normalised(quat_product(hq, quat_conjugate(q)))
        self._a = (A[0] + dp[0] - t * dv[0], A[1] + dp[1] - t * dv[1], A[2] + dp[2] - t * dv[2])
        self._b = (B[0] + dv[0], B[1] + dv[1], B[2] + dv[2])
        self._q = quat_normalised(quat_product(dq, self._q))
        s = self.state
        lead = (self.time_us - horizon_us) * 1e-6
        s.position = (
            s.position[0] + dp[0] + lead * dv[0],
            s.position[1] + dp[1] + lead * dv[1],
            s.position[2] + dp[2] + lead * dv[2],
        )
        s.velocity = (s.velocity[0] + dv[0], s.velocity[1] + dv[1], s.velocity[2] + dv[2])
        s.quaternion = quat_normalised(quat_product(dq, s.quaternion))
        # The attitude error turns everything expressed in NED with the attitude: the last
        # specific force, and the open interval's sums and start frame.
        turn = dcm_from_quat_floats(dq)
        if s.accel_ned is not None:
            s.accel_ned = rotate(turn, s.accel_ned)
        self._sv = rotate(turn, self._sv)
        self._sp = rotate(turn, self._sp)
        self._q_start = quat_normalised(quat_product(dq, self._q_start))


# Flat indices into the 16 × 16 transition of its time-varying entries, in the order
# transition_values lists them: δv/δθ, δv/δb_a, δθ/δb_g, δp/δv, δp/δθ, δp/δb_a.
TRANSITION_INDEX = np.array(
    [(VEL + i) * N_STATES + ATT + j for i in range(3) for j in range(3)]
    + [(VEL + i) * N_STATES + ACCEL_BIAS + j for i in range(3) for j in range(3)]
    + [(ATT + i) * N_STATES + GYRO_BIAS + j for i in range(3) for j in range(3)]
    + [(POS + i) * N_STATES + VEL + i for i in range(3)]
    + [(POS + i) * N_STATES + ATT + j for i in range(3) for j in range(3)]
    + [(POS + i) * N_STATES + ACCEL_BIAS + j for i in range(3) for j in range(3)]
)


def transition_values(minus_r: list[float], dv: Vec3, dp: Vec3, span: float) -> list[float]:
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
