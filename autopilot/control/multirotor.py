"""Multirotor control cascade after PX4's mc_pos_control, mc_att_control and mc_rate_control.

The loops, outermost first:

1. :class:`PositionController` — position P (``MPC_XY_P``, ``MPC_Z_P``) to a velocity
   setpoint with optional feed-forward, limited to ``MPC_XY_VEL_MAX`` horizontally (the
   position part has priority over the feed-forward) and ``MPC_Z_VEL_MAX_UP/DN``
   vertically; velocity PID with acceleration output (``MPC_*_VEL_*_ACC``); acceleration to
   a thrust vector through the hover thrust ``MPC_THR_HOVER``, tilted at most
   ``MPC_TILTMAX_AIR``, vertical thrust before horizontal with the ``MPC_THR_XY_MARG``
   margin, vertical integrator frozen in thrust saturation and tracking anti-windup
   horizontally (PX4 ``PositionControl``).
2. :func:`attitude_from_thrust` — thrust direction and yaw to the attitude setpoint
   quaternion (PX4 ``ControlMath::bodyzToAttitude``).
3. :class:`AttitudeController` — quaternion P on the reduced attitude (thrust direction)
   first, yaw mixed in with weight ``MC_YAW_WEIGHT``, yaw-rate feed-forward about the
   world z axis, rate setpoints limited to ``MC_*RATE_MAX`` (PX4 ``AttitudeControl``).
4. :class:`RateController` — body-rate PID to normalised torque, the integrator limited,
   attenuated at large errors and stopped in the direction the mixer saturates (PX4
   ``RateControl``); the D term acts on the measured angular acceleration, differentiated
   from the rates and low-passed at ``IMU_DGYRO_CUTOFF``.
5. :class:`~autopilot.control.mixer.QuadXMixer` — torque and thrust to motor commands.

:class:`MultirotorController` runs them as one: called at the IMU rate (250 Hz), it runs
the attitude and rate loops and the mixer every call and the position and velocity loops
at ``position_rate_hz`` (50 Hz by default, like PX4's EKF-driven position control it is
several times faster than the velocity loop's bandwidth of about 2 rad/s). Between
position updates the thrust vector is held while the attitude setpoint follows the yaw
setpoint at the full rate.

Everything works on plain floats in SI units (NED local frame, FRD body frame, quaternions
``[w, x, y, z]`` body → NED): at 4 and 3 components numpy's per-call overhead would
exceed the arithmetic many times over. The controllers know the vehicle only through
their parameters; each ``params`` attribute is replaceable at run time, which is how the
:class:`~autopilot.params.ParameterRegistry` installs a changed value.

Unit convention: PX4 gives angles and rates in degrees (``MPC_TILTMAX_AIR``,
``MC_ROLLRATE_MAX`` ...); here, as everywhere in this project, they are in radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.control.mixer import MixerParams, QuadXMixer
from autopilot.hardware import MotorCommands
from autopilot.params import ParamError, ParameterRegistry, check_params, param
from autopilot.rotation import quat_product
from autopilot.setpoints import NAN3, TrajectorySetpoint

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_G = STANDARD_GRAVITY_MPS2


@dataclass(frozen=True)
class PositionControlParams:
    """Position and velocity loops, PX4 ``mc_pos_control`` names and defaults.

    The hover thrust is our vehicle's: 1.5 kg on four rotors of 8.55 N full thrust hover
    at 14.7 / 34.2 = 0.43 of full thrust (PX4's default 0.5 is a generic guess that its
    hover-thrust estimator refines in flight); the vertical velocity integrator takes up
    what is left of a wrong value.
    """

    xy_p: float = param(
        0.95, unit="1/s", min=0.0, max=2.0, doc="Horizontal position gain.", name="MPC_XY_P"
    )
    z_p: float = param(
        1.0, unit="1/s", min=0.0, max=1.5, doc="Vertical position gain.", name="MPC_Z_P"
    )
    xy_vel_p: float = param(
        1.8,
        unit="1/s",
        min=1.2,
        max=5.0,
        doc="Horizontal velocity P gain, acceleration per velocity error.",
        name="MPC_XY_VEL_P_ACC",
    )
    xy_vel_i: float = param(
        0.4,
        unit="1/s^2",
        min=0.0,
        max=60.0,
        doc="Horizontal velocity I gain.",
        name="MPC_XY_VEL_I_ACC",
    )
    xy_vel_d: float = param(
        0.2,
        unit="",
        min=0.0,
        max=2.0,
        doc="Horizontal velocity D gain, acceleration per acceleration.",
        name="MPC_XY_VEL_D_ACC",
    )
    z_vel_p: float = param(
        4.0, unit="1/s", min=2.0, max=15.0, doc="Vertical velocity P gain.", name="MPC_Z_VEL_P_ACC"
    )
    z_vel_i: float = param(
        2.0, unit="1/s^2", min=0.2, max=3.0, doc="Vertical velocity I gain.", name="MPC_Z_VEL_I_ACC"
    )
    z_vel_d: float = param(
        0.0, unit="", min=0.0, max=2.0, doc="Vertical velocity D gain.", name="MPC_Z_VEL_D_ACC"
    )
    xy_vel_max: float = param(
        12.0, unit="m/s", min=0.1, max=20.0, doc="Horizontal speed limit.", name="MPC_XY_VEL_MAX"
    )
    z_vel_max_up: float = param(
        3.0, unit="m/s", min=0.5, max=8.0, doc="Climb rate limit.", name="MPC_Z_VEL_MAX_UP"
    )
    z_vel_max_down: float = param(
        1.5, unit="m/s", min=0.5, max=4.0, doc="Descent rate limit.", name="MPC_Z_VEL_MAX_DN"
    )
    tilt_max: float = param(
        math.radians(45.0),
        unit="rad",
        min=math.radians(20.0),
        max=math.radians(89.0),
        doc="Largest tilt of the thrust vector from vertical.",
        name="MPC_TILTMAX_AIR",
    )
    hover_thrust: float = param(
        0.43,
        unit="",
        min=0.1,
        max=0.8,
        doc="Collective thrust, as a fraction of full thrust, that holds the vehicle up.",
        name="MPC_THR_HOVER",
    )
    thrust_min: float = param(
        0.12,
        unit="",
        min=0.05,
        max=1.0,
        doc="Least collective thrust in flight.",
        name="MPC_THR_MIN",
    )
    thrust_max: float = param(
        1.0, unit="", min=0.0, max=1.0, doc="Most collective thrust.", name="MPC_THR_MAX"
    )
    thrust_xy_margin: float = param(
        0.3,
        unit="",
        min=0.0,
        max=0.5,
        doc="Horizontal thrust kept when vertical thrust has priority.",
        name="MPC_THR_XY_MARG",
    )
    vel_deriv_cutoff_hz: float = param(
        5.0,
        unit="Hz",
        min=0.0,
        max=10.0,
        doc="Low-pass cutoff of the velocity derivative for the D term; 0 disables the filter.",
        name="MPC_VELD_LP",
    )

    def __post_init__(self) -> None:
        check_params(self)
        if self.thrust_min >= self.thrust_max:
            raise ParamError(
                f"PositionControlParams: MPC_THR_MIN {self.thrust_min} must stay below "
                f"MPC_THR_MAX {self.thrust_max}"
            )


@dataclass(frozen=True)
class AttitudeControlParams:
    """Attitude loop, PX4 ``mc_att_control`` names and defaults (angles in radians)."""

    roll_p: float = param(
        6.5, unit="1/s", min=0.0, max=12.0, doc="Roll angle gain.", name="MC_ROLL_P"
    )
    pitch_p: float = param(
        6.5, unit="1/s", min=0.0, max=12.0, doc="Pitch angle gain.", name="MC_PITCH_P"
    )
    yaw_p: float = param(2.8, unit="1/s", min=0.0, max=5.0, doc="Yaw angle gain.", name="MC_YAW_P")
    yaw_weight: float = param(
        0.4,
        unit="",
        min=0.0,
        max=1.0,
        doc="Share of the yaw error corrected together with the thrust direction.",
        name="MC_YAW_WEIGHT",
    )
    rollrate_max: float = param(
        math.radians(220.0),
        unit="rad/s",
        min=0.0,
        max=math.radians(1800.0),
        doc="Roll rate setpoint limit.",
        name="MC_ROLLRATE_MAX",
    )
    pitchrate_max: float = param(
        math.radians(220.0),
        unit="rad/s",
        min=0.0,
        max=math.radians(1800.0),
        doc="Pitch rate setpoint limit.",
        name="MC_PITCHRATE_MAX",
    )
    yawrate_max: float = param(
        math.radians(200.0),
        unit="rad/s",
        min=0.0,
        max=math.radians(1800.0),
        doc="Yaw rate setpoint limit.",
        name="MC_YAWRATE_MAX",
    )
    yaw_response_tau_s: float = param(
        0.15,
        unit="s",
        min=0.0,
        max=1.0,
        doc="Time constant of the heading's response to a yaw-rate command, which an "
        "integrated yaw setpoint follows.",
        name="MC_YAW_TAU",
    )
    yaw_lead_max: float = param(
        0.5,
        unit="rad",
        min=0.0,
        max=math.pi,
        doc="Furthest a yaw setpoint integrated from a yaw-rate command may lead the heading.",
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class RateControlParams:
    """Body-rate loop, PX4 ``mc_rate_control`` names, tuned for our 1.5 kg quad.

    Per unit normalised torque our roll and pitch accelerate at 237 rad/s² (a 0.177 m
    lever on 4·8.55/√2 N over 0.018 kg·m²), about twice PX4's Iris, and yaw at 18 rad/s²
    (0.016 m rotor moment on 4·8.55 N over 0.030 kg·m²); the rotors follow their command
    with a 40 ms lag, which the D term's phase lead has to make up. Measured on the
    simulated quad at hover: a roll-rate step rises (10–90 %) in 60 ms with 10 %
    overshoot, a 0.2 rad roll step through the attitude loop in 0.18 s without
    overshoot, a yaw-rate step in 0.16 s with 4 %; doubling all gains still leaves the
    loops well damped (6 % and 14 % overshoot).
    """

    roll_p: float = param(
        0.15, unit="s", min=0.0, max=0.5, doc="Roll rate P gain.", name="MC_ROLLRATE_P"
    )
    roll_i: float = param(
        0.2, unit="", min=0.0, max=10.0, doc="Roll rate I gain.", name="MC_ROLLRATE_I"
    )
    roll_d: float = param(
        0.003, unit="s^2", min=0.0, max=0.01, doc="Roll rate D gain.", name="MC_ROLLRATE_D"
    )
    roll_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Roll rate integrator limit.", name="MC_RR_INT_LIM"
    )
    pitch_p: float = param(
        0.15, unit="s", min=0.0, max=0.6, doc="Pitch rate P gain.", name="MC_PITCHRATE_P"
    )
    pitch_i: float = param(
        0.2, unit="", min=0.0, max=10.0, doc="Pitch rate I gain.", name="MC_PITCHRATE_I"
    )
    pitch_d: float = param(
        0.003, unit="s^2", min=0.0, max=0.01, doc="Pitch rate D gain.", name="MC_PITCHRATE_D"
    )
    pitch_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Pitch rate integrator limit.", name="MC_PR_INT_LIM"
    )
    yaw_p: float = param(
        0.5, unit="s", min=0.0, max=1.0, doc="Yaw rate P gain.", name="MC_YAWRATE_P"
    )
    yaw_i: float = param(
        0.1, unit="", min=0.0, max=10.0, doc="Yaw rate I gain.", name="MC_YAWRATE_I"
    )
    yaw_d: float = param(
        0.0, unit="s^2", min=0.0, max=0.01, doc="Yaw rate D gain.", name="MC_YAWRATE_D"
    )
    yaw_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Yaw rate integrator limit.", name="MC_YR_INT_LIM"
    )
    accel_cutoff_hz: float = param(
        30.0,
        unit="Hz",
        min=0.0,
        max=1000.0,
        doc="Low-pass cutoff of the angular acceleration for the D term; 0 disables it.",
        name="IMU_DGYRO_CUTOFF",
    )

    def __post_init__(self) -> None:
        check_params(self)


def _low_pass_factor(cutoff_hz: float, dt_s: float) -> float:
    """Weight of a new sample in a first-order low-pass at ``cutoff_hz``; 1 for no filter."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-math.tau * cutoff_hz * dt_s)


def _constrain_xy(x0: float, y0: float, x1: float, y1: float, limit: float) -> tuple[float, float]:
    """``v0 + v1`` limited to ``limit`` in length, giving up ``v1`` before ``v0``.

    PX4 ``ControlMath::constrainXY``: ``v0`` is the position loop's demand, ``v1`` the
    feed-forward; past the limit the result keeps all of ``v0`` and as much of ``v1``'s
    direction as fits.
    """
    sx, sy = x0 + x1, y0 + y1
    if math.hypot(sx, sy) <= limit:
        return sx, sy
    n0 = math.hypot(x0, y0)
    if n0 >= limit:
        return x0 / n0 * limit, y0 / n0 * limit
    if math.hypot(x1 - x0, y1 - y0) < 0.001:
        return x0 / n0 * limit, y0 / n0 * limit
    n1 = math.hypot(x1, y1)
    ux, uy = x1 / n1, y1 / n1
    if n0 < 0.001:
        return ux * limit, uy * limit
    m = ux * x0 + uy * y0
    s = -m + math.sqrt(m * m + limit * limit - n0 * n0)
    return x0 + ux * s, y0 + uy * s


class PositionController:
    """Position P and velocity PID to a thrust vector (PX4 ``PositionControl``).

    The thrust vector is in NED as a fraction of full thrust: ``(0, 0, −MPC_THR_HOVER)``
    holds a hover.
    """

    def __init__(self, params: PositionControlParams | None = None) -> None:
        self._params = params or PositionControlParams()
        self.reset()

    @property
    def params(self) -> PositionControlParams:
        """Gains and limits; replaceable at run time."""
        return self._params

    @params.setter
    def params(self, params: PositionControlParams) -> None:
        old, new = self._params.hover_thrust, params.hover_thrust
        if new != old:
            # PX4 updateHoverThrust: T = a·Th/g − Th must not jump, so the vertical
            # integrator absorbs the change of Th.
            a = self._acc_sp_z
            self._vel_int[2] += (a - _G) * old / new + _G - a
        self._params = params

    @property
    def thrust_setpoint_ned(self) -> Vec3:
        """The last thrust vector, NED, as a fraction of full thrust."""
        return self._thrust

    def reset(self) -> None:
        """Forget integrators, derivative and history, e.g. on arming."""
        self._vel_int = [0.0, 0.0, 0.0]
        self._vel_dot = [0.0, 0.0, 0.0]
        self._vel_prev: Vec3 | None = None
        self._acc_sp_z = 0.0
        self._thrust: Vec3 = (0.0, 0.0, -self._params.hover_thrust)

    def update(
        self,
        dt_s: float,
        position_ned: Sequence[float],
        velocity_ned: Sequence[float],
        yaw_rad: float,
        yaw_rate_rad_s: float,
        setpoint: TrajectorySetpoint,
        landed: bool = False,
    ) -> Vec3:
        """One position and velocity control step; returns the thrust vector (NED).

        Args:
            dt_s: time since the last update [s].
            position_ned: estimated position [m].
            velocity_ned: estimated velocity [m/s].
            yaw_rad: estimated heading, for body-frame velocity setpoints [rad].
            yaw_rate_rad_s: rate the heading is steered at, for body-frame velocity
                setpoints [rad/s].
            setpoint: what to track.
            landed: on the ground, where the integrators would only wind up.
        """
        p = self._params
        px, py, pz = position_ned
        vx, vy, vz = velocity_ned

        # Position P, feed-forward and limits (PX4 _positionControl).
        fx, fy, fz = setpoint.velocity or NAN3
        if setpoint.frame == "body":
            c, s = math.cos(yaw_rad), math.sin(yaw_rad)
            fx, fy = c * fx - s * fy, s * fx + c * fy
            # A velocity fixed in the turning heading frame turns with it: its rate of
            # change ψ̇ × v is fed forward as an acceleration, as PX4 adds acceleration
            # setpoints to the velocity loop's output.
            afx, afy = -yaw_rate_rad_s * fy, yaw_rate_rad_s * fx
        else:
            afx = afy = 0.0
        sx, sy, sz = setpoint.position_ned or NAN3
        if sx == sx:  # not NaN
            ox, oy = p.xy_p * (sx - px), p.xy_p * (sy - py)
            if fx != fx:
                fx = fy = 0.0
        else:
            ox = oy = 0.0
        if sz == sz:
            oz = p.z_p * (sz - pz)
            if fz != fz:
                fz = 0.0
        else:
            oz = 0.0
        vsx, vsy = _constrain_xy(ox, oy, fx, fy, p.xy_vel_max)
        vsz = min(max(oz + fz, -p.z_vel_max_up), p.z_vel_max_down)

        # Velocity derivative for the D term.
        vd = self._vel_dot
        if self._vel_prev is not None and dt_s > 0.0:
            k = _low_pass_factor(p.vel_deriv_cutoff_hz, dt_s)
            qx, qy, qz = self._vel_prev
            vd[0] += k * ((vx - qx) / dt_s - vd[0])
            vd[1] += k * ((vy - qy) / dt_s - vd[1])
            vd[2] += k * ((vz - qz) / dt_s - vd[2])
        self._vel_prev = (vx, vy, vz)

        # Velocity PID to acceleration (PX4 _velocityControl).
        ex, ey, ez = vsx - vx, vsy - vy, vsz - vz
        vi = self._vel_int
        ax = afx + p.xy_vel_p * ex + vi[0] - p.xy_vel_d * vd[0]
        ay = afy + p.xy_vel_p * ey + vi[1] - p.xy_vel_d * vd[1]
        az = p.z_vel_p * ez + vi[2] - p.z_vel_d * vd[2]
        self._acc_sp_z = az

        # Acceleration to thrust (PX4 _accelerationControl): the direction assumes level
        # flight at 1 g, the magnitude follows from the hover thrust.
        n = math.sqrt(ax * ax + ay * ay + _G * _G)
        bx, by, bz = -ax / n, -ay / n, _G / n
        if bz < math.cos(p.tilt_max):
            rejection = math.hypot(bx, by)
            scale = math.sin(p.tilt_max) / rejection
            bx, by, bz = bx * scale, by * scale, math.cos(p.tilt_max)
        hover = p.hover_thrust
        collective = min((az * hover / _G - hover) / bz, -p.thrust_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # Vertical integrator stops pushing into thrust saturation.
        if (tz >= -p.thrust_min and ez >= 0.0) or (tz <= -p.thrust_max and ez <= 0.0):
            ez = 0.0

        # Vertical thrust first, keeping a horizontal margin, then what is left horizontally.
        txy = math.hypot(tx, ty)
        max_sq = p.thrust_max * p.thrust_max
        margin = min(txy, p.thrust_xy_margin)
        tz = max(tz, -math.sqrt(max_sq - margin * margin))
        left_sq = max_sq - tz * tz
        txy_max = math.sqrt(left_sq) if left_sq > 0.0 else 0.0
        if txy > txy_max:
            tx, ty = tx / txy * txy_max, ty / txy * txy_max
        self._thrust = (tx, ty, tz)

        if landed:
            return self._thrust
        # Tracking anti-windup horizontally (Rundqwist 1990): when the thrust could not
        # give the acceleration asked for, the integrator is driven to unsaturate it.
        produced = _G / hover
        prx, pry = tx * produced, ty * produced
        if ax * ax + ay * ay > prx * prx + pry * pry:
            arw = 2.0 / p.xy_vel_p
            ex -= arw * (ax - prx)
            ey -= arw * (ay - pry)
        vi[0] += p.xy_vel_i * ex * dt_s
        vi[1] += p.xy_vel_i * ey * dt_s
        vi[2] = min(max(vi[2] + p.z_vel_i * ez * dt_s, -_G), _G)
        return self._thrust


def _quat_conjugate_multiply(a: Quat, b: Quat) -> Quat:
    """``a⁻¹ ⊗ b`` for a unit quaternion ``a``."""
    aw, ax, ay, az = a
    return quat_product((aw, -ax, -ay, -az), b)


def attitude_from_thrust(thrust_ned: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose body z axis opposes the thrust and whose heading is ``yaw_rad``.

    PX4 ``ControlMath::bodyzToAttitude``: the body x axis is the heading direction made
    orthogonal to body z (the nose stays forward when inverted); a zero thrust vector
    gives a level attitude.

    Returns:
        quaternion ``[w, x, y, z]``, body FRD → NED.
    """
    tx, ty, tz = thrust_ned
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    if n < 1e-6:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = -tx / n, -ty / n, -tz / n
    # body x = y_C × body z, with y_C the heading's right-hand horizontal direction.
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    if zz < 0.0:
        xx, xy, xz = -xx, -xy, -xz
    if abs(zz) < 1e-6:
        xx, xy, xz = 0.0, 0.0, 1.0
    nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    # Rotation matrix with columns x, y, z to quaternion (Shepperd's method).
    trace = xx + yy + zz
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return (0.25 * s, (yz - zy) / s, (zx - xz) / s, (xy - yx) / s)
    if xx >= yy and xx >= zz:
        s = 2.0 * math.sqrt(1.0 + xx - yy - zz)
        return ((yz - zy) / s, 0.25 * s, (yx + xy) / s, (zx + xz) / s)
    if yy >= zz:
        s = 2.0 * math.sqrt(1.0 + yy - xx - zz)
        return ((zx - xz) / s, (yx + xy) / s, 0.25 * s, (zy + yz) / s)
    s = 2.0 * math.sqrt(1.0 + zz - xx - yy)
    return ((xy - yx) / s, (zx + xz) / s, (zy + yz) / s, 0.25 * s)


class AttitudeController:
    """Quaternion attitude P to a body-rate setpoint (PX4 ``AttitudeControl``).

    The thrust direction (the reduced attitude) is corrected with full weight; the
    remaining yaw error only with ``MC_YAW_WEIGHT``, because yaw authority is the
    weakest on a multirotor and must not cost tilt. ``MC_YAW_P`` is divided by the weight
    so that it is still the gain on the yaw error.
    """

    def __init__(self, params: AttitudeControlParams | None = None) -> None:
        self.params = params or AttitudeControlParams()

    @property
    def params(self) -> AttitudeControlParams:
        """Gains and limits; replaceable at run time."""
        return self._params

    @params.setter
    def params(self, params: AttitudeControlParams) -> None:
        self._params = params
        weight = params.yaw_weight
        self._yaw_gain = params.yaw_p / weight if weight > 1e-4 else params.yaw_p

    def update(self, q: Quat, q_sp: Quat, yaw_rate_rad_s: float) -> Vec3:
        """Body-rate setpoint (FRD) [rad/s] that turns attitude ``q`` towards ``q_sp``.

        Args:
            q: estimated attitude, body → NED.
            q_sp: attitude setpoint, body → NED.
            yaw_rate_rad_s: feed-forward rate about the NED z axis [rad/s].
        """
        p = self._params
        w, x, y, z = q
        dw, dx, dy, dz = q_sp
        # Body z axes in NED of the estimate and the setpoint.
        ex, ey, ez = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z
        fx, fy, fz = (
            2.0 * (dx * dz + dw * dy),
            2.0 * (dy * dz - dw * dx),
            dw * dw - dx * dx - dy * dy + dz * dz,
        )
        # Shortest rotation (in NED) from the current to the desired thrust direction.
        cx, cy, cz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
        dot = ex * fx + ey * fy + ez * fz
        if dot < 0.0 and cx * cx + cy * cy + cz * cz < 1e-10:
            # Thrust exactly reversed: rotate about the axis least aligned with e_z.
            ax, ay, az = abs(ex), abs(ey), abs(ez)
            if ax < ay:
                ux, uy, uz = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
            else:
                ux, uy, uz = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
            red: Quat = (0.0, ey * uz - ez * uy, ez * ux - ex * uz, ex * uy - ey * ux)
        else:
            red = (1.0 + dot, cx, cy, cz)
        n = math.sqrt(red[0] ** 2 + red[1] ** 2 + red[2] ** 2 + red[3] ** 2)
        red = (red[0] / n, red[1] / n, red[2] / n, red[3] / n)
        if abs(red[1]) > 1.0 - 1e-5 or abs(red[2]) > 1.0 - 1e-5:
            # Thrust reversed: full attitude control yields no yaw input anyway.
            red = q_sp
        else:
            red = quat_product(red, q)
        # The yaw between reduced and full setpoint, scaled by the yaw weight.
        mw, _, _, mz = _quat_conjugate_multiply(red, q_sp)
        if mw < 0.0:
            mw, mz = -mw, -mz
        mw, mz = min(max(mw, -1.0), 1.0), min(max(mz, -1.0), 1.0)
        yaw_weight = p.yaw_weight
        mixed = quat_product(
            red,
            (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))),
        )
        # Error rotation from q to the mixed setpoint; 2·sin(α/2)·axis ≈ α·axis.
        qe = _quat_conjugate_multiply(q, mixed)
        two = 2.0 if qe[0] >= 0.0 else -2.0
        rx, ry, rz = two * qe[1] * p.roll_p, two * qe[2] * p.pitch_p, two * qe[3] * self._yaw_gain
        # Yaw-rate feed-forward about NED z, expressed in the body frame (R(q)ᵀ·e_z).
        rx += yaw_rate_rad_s * 2.0 * (x * z - w * y)
        ry += yaw_rate_rad_s * 2.0 * (y * z + w * x)
        rz += yaw_rate_rad_s * (w * w - x * x - y * y + z * z)
        return (
            min(max(rx, -p.rollrate_max), p.rollrate_max),
            min(max(ry, -p.pitchrate_max), p.pitchrate_max),
            min(max(rz, -p.yawrate_max), p.yawrate_max),
        )


class RateController:
    """Body-rate PID to normalised torque (PX4 ``RateControl``).

    The integrator is not advanced in a direction the mixer reports saturated (see
    :meth:`set_saturation`), its rate is attenuated for errors approaching 400 °/s so
    that it does not wind up during flips, and it is clamped to ``MC_*_INT_LIM``.
    """

    _I_ATTENUATION_RAD_S = math.radians(400.0)

    def __init__(self, params: RateControlParams | None = None) -> None:
        self.params = params or RateControlParams()
        self.reset()

    @property
    def params(self) -> RateControlParams:
        """Gains and limits; replaceable at run time."""
        return self._params

    @params.setter
    def params(self, params: RateControlParams) -> None:
        self._params = params
        self._gains = (
            (params.roll_p, params.roll_i, params.roll_d, params.roll_i_limit),
            (params.pitch_p, params.pitch_i, params.pitch_d, params.pitch_i_limit),
            (params.yaw_p, params.yaw_i, params.yaw_d, params.yaw_i_limit),
        )

    def reset(self) -> None:
        """Forget integrators, derivative and saturation."""
        self._integral = [0.0, 0.0, 0.0]
        self._accel = [0.0, 0.0, 0.0]
        self._rates_prev: Vec3 | None = None
        self._saturated_positive = (False, False, False)
        self._saturated_negative = (False, False, False)

    def set_saturation(
        self, positive: tuple[bool, bool, bool], negative: tuple[bool, bool, bool]
    ) -> None:
        """Which torque directions the mixer could not produce in its last allocation."""
        self._saturated_positive = positive
        self._saturated_negative = negative

    def update(
        self, dt_s: float, rates_frd: Sequence[float], rates_sp: Vec3, landed: bool = False
    ) -> Vec3:
        """Normalised torque (roll, pitch, yaw) for a rate setpoint.

        Args:
            dt_s: time since the last update [s].
            rates_frd: measured body rates [rad/s].
            rates_sp: body-rate setpoint [rad/s].
            landed: on the ground, where the integrators would only wind up.
        """
        accel = self._accel
        if self._rates_prev is not None and dt_s > 0.0:
            k = _low_pass_factor(self._params.accel_cutoff_hz, dt_s)
            for i in range(3):
                accel[i] += k * ((rates_frd[i] - self._rates_prev[i]) / dt_s - accel[i])
        self._rates_prev = (rates_frd[0], rates_frd[1], rates_frd[2])
        integral = self._integral
        torque = [0.0, 0.0, 0.0]
        for i, (kp, ki, kd, limit) in enumerate(self._gains):
            error = rates_sp[i] - rates_frd[i]
            torque[i] = kp * error + integral[i] - kd * accel[i]
            if landed:
                continue
            if self._saturated_positive[i]:
                error = min(error, 0.0)
            if self._saturated_negative[i]:
                error = max(error, 0.0)
            attenuation = error / self._I_ATTENUATION_RAD_S
            factor = max(0.0, 1.0 - attenuation * attenuation)
            integral[i] = min(max(integral[i] + factor * ki * error * dt_s, -limit), limit)
        return (torque[0], torque[1], torque[2])


def _yaw_of(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrap_pi(angle: float) -> float:
    return math.remainder(angle, math.tau)


class MultirotorController:
    """The whole cascade: state and setpoint in, motor commands out.

    Args:
        position, attitude, rate, mixer: parameters of each loop.
        position_rate_hz: rate of the position and velocity loops [Hz]; the attitude and
            rate loops run at every :meth:`update`.

    Attributes:
        position, attitude, rate, mixer: the loops, each with its replaceable ``params``.
    """

    def __init__(
        self,
        position: PositionControlParams | None = None,
        attitude: AttitudeControlParams | None = None,
        rate: RateControlParams | None = None,
        mixer: MixerParams | None = None,
        *,
        position_rate_hz: float = 50.0,
    ) -> None:
        if not position_rate_hz > 0.0:
            raise ValueError(f"position loop rate must be positive, got {position_rate_hz} Hz")
        self.position = PositionController(position)
        self.attitude = AttitudeController(attitude)
        self.rate = RateController(rate)
        self.mixer = QuadXMixer(mixer)
        # Half a microsecond of slack absorbs the rounding of summed periods.
        self._position_period_s = 1.0 / position_rate_hz - 5e-7
        self.reset()

    def reset(self) -> None:
        """Forget every loop's state; the next update starts from the current heading."""
        self.position.reset()
        self.rate.reset()
        self._since_position_s = math.inf
        self._yaw_sp: float | None = None
        self._heading_rate = 0.0

    def register_params(self, registry: ParameterRegistry) -> None:
        """Expose every loop's parameters through ``registry``; stored values are applied."""
        for loop in (self.position, self.attitude, self.rate, self.mixer):
            loop.params = registry.add(loop.params, partial(setattr, loop, "params"))

    def update(
        self,
        dt_s: float,
        position_ned: Sequence[float],
        velocity_ned: Sequence[float],
        quaternion: Sequence[float],
        rates_frd: Sequence[float],
        setpoint: TrajectorySetpoint,
        landed: bool = False,
    ) -> MotorCommands:
        """One control step at the IMU rate.

        Args:
            dt_s: time since the last call [s].
            position_ned: estimated position [m].
            velocity_ned: estimated velocity [m/s].
            quaternion: estimated attitude ``[w, x, y, z]``, body → NED.
            rates_frd: body rates [rad/s].
            setpoint: what to track.
            landed: on the ground, from the land detector; the integrators are held.
        """
        w, x, y, z = quaternion
        q = (float(w), float(x), float(y), float(z))
        yaw = _yaw_of(q)

        yaw_rate = setpoint.yaw_rate_rad_s
        if setpoint.yaw_rad is not None:
            yaw_sp = setpoint.yaw_rad
            self._heading_rate = yaw_rate
        else:
            # The yaw setpoint integrates the heading's expected response to the rate
            # command, not the command itself: tracking the command's own integral would
            # make the yaw loop overshoot the rate to catch up with the lag of the rate
            # loop. The lead over the heading is bounded, so a yaw the vehicle cannot
            # follow does not wind up.
            ap = self.attitude.params
            tau = ap.yaw_response_tau_s
            k = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt_s / tau)
            self._heading_rate += k * (yaw_rate - self._heading_rate)
            previous = yaw if self._yaw_sp is None else self._yaw_sp
            lead = _wrap_pi(previous + self._heading_rate * dt_s - yaw)
            lead = min(max(lead, -ap.yaw_lead_max), ap.yaw_lead_max)
            yaw_sp = _wrap_pi(yaw + lead)
        self._yaw_sp = yaw_sp

        self._since_position_s += dt_s
        if self._since_position_s >= self._position_period_s:
            outer_dt = self._since_position_s if math.isfinite(self._since_position_s) else dt_s
            self.position.update(
                outer_dt,
                position_ned,
                velocity_ned,
                yaw,
                self._heading_rate,
                setpoint,
                landed,
            )
            self._since_position_s = 0.0
        thrust = self.position.thrust_setpoint_ned

        q_sp = attitude_from_thrust(thrust, yaw_sp)
        rates_sp = self.attitude.update(q, q_sp, yaw_rate)
        torque = self.rate.update(dt_s, rates_frd, rates_sp, landed)
        collective = math.sqrt(thrust[0] ** 2 + thrust[1] ** 2 + thrust[2] ** 2)
        commands = self.mixer.mix(torque, collective)
        self.rate.set_saturation(self.mixer.saturation_positive, self.mixer.saturation_negative)
        return commands
