"""Thrust and yaw to an attitude setpoint, and the attitude loop (PX4 ``mc_att_control``).

:func:`attitude_from_thrust` is PX4's ``ControlMath::bodyzToAttitude``;
:class:`AttitudeController` PX4's ``AttitudeControl``: quaternion P on the reduced attitude
(thrust direction) first, yaw mixed in with weight ``MC_YAW_WEIGHT``, yaw-rate feed-forward
about the world z axis, rate setpoints limited to ``MC_*RATE_MAX``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.compiled import kernel
from autopilot.params import check_params, param
from autopilot.rotation import Quat, Vec3, quat_conjugate, quat_product

AttitudeGains = tuple[float, float, float, float, float, float, float]
"""MC_ROLL_P, MC_PITCH_P, the yaw error gain (MC_YAW_P over MC_YAW_WEIGHT), MC_YAW_WEIGHT,
MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX."""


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


@kernel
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
        yaw_gain = params.yaw_p / weight if weight > 1e-4 else params.yaw_p
        self._gains = (
            float(params.roll_p),
            float(params.pitch_p),
            float(yaw_gain),
            float(weight),
            float(params.rollrate_max),
            float(params.pitchrate_max),
            float(params.yawrate_max),
        )

    def update(self, q: Quat, q_sp: Quat, yaw_rate_rad_s: float) -> Vec3:
        """Body-rate setpoint (FRD) [rad/s] that turns attitude ``q`` towards ``q_sp``.

        Args:
            q: estimated attitude, body → NED.
            q_sp: attitude setpoint, body → NED.
            yaw_rate_rad_s: feed-forward rate about the NED z axis [rad/s].
        """
        return attitude_rates(q, q_sp, yaw_rate_rad_s, self._gains)


@kernel
def attitude_rates(q: Quat, q_sp: Quat, yaw_rate_rad_s: float, gains: AttitudeGains) -> Vec3:
    """:meth:`AttitudeController.update` with its gains (:data:`AttitudeGains`), compiled."""
    roll_p, pitch_p, yaw_gain, yaw_weight, rollrate_max, pitchrate_max, yawrate_max = gains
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
        red = (0.0, ey * uz - ez * uy, ez * ux - ex * uz, ex * uy - ey * ux)
    else:
        red = (1.0 + dot, cx, cy, cz)
    # Squares as products: a compiled x ** 2 is x * x, which libm's pow is not always.
    n = math.sqrt(red[0] * red[0] + red[1] * red[1] + red[2] * red[2] + red[3] * red[3])
    red = (red[0] / n, red[1] / n, red[2] / n, red[3] / n)
    if abs(red[1]) > 1.0 - 1e-5 or abs(red[2]) > 1.0 - 1e-5:
        # Thrust reversed: full attitude control yields no yaw input anyway.
        red = (dw, dx, dy, dz)
    else:
        red = quat_product(red, q)
    # The yaw between reduced and full setpoint, scaled by the yaw weight.
    mw, _, _, mz = quat_product(quat_conjugate(red), q_sp)
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw, mz = min(max(mw, -1.0), 1.0), min(max(mz, -1.0), 1.0)
    mixed = quat_product(
        red,
        (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))),
    )
    # Error rotation from q to the mixed setpoint; 2·sin(α/2)·axis ≈ α·axis.
    qe = quat_product(quat_conjugate(q), mixed)
    two = 2.0 if qe[0] >= 0.0 else -2.0
    rx, ry, rz = two * qe[1] * roll_p, two * qe[2] * pitch_p, two * qe[3] * yaw_gain
    # Yaw-rate feed-forward about NED z, expressed in the body frame (R(q)ᵀ·e_z).
    rx += yaw_rate_rad_s * 2.0 * (x * z - w * y)
    ry += yaw_rate_rad_s * 2.0 * (y * z + w * x)
    rz += yaw_rate_rad_s * (w * w - x * x - y * y + z * z)
    return (
        min(max(rx, -rollrate_max), rollrate_max),
        min(max(ry, -pitchrate_max), pitchrate_max),
        min(max(rz, -yawrate_max), yawrate_max),
    )
