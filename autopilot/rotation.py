"""Attitude conventions and rotation arithmetic shared by the simulator, the estimators and
the controllers: the one place these helpers live.

Quaternions are Hamilton, scalar first ``[w, x, y, z]``, and rotate vectors from the body
frame (FRD) into the local frame (NED): ``v_ned = R(q) @ v_frd``. Euler angles are the
aerospace ZYX sequence (yaw ψ, pitch θ, roll φ).

Two kinds of helper: numpy ones (arrays, batched where they say so) and plain-float ones
(tuples: :data:`Vec3`, :data:`Quat`, :data:`Dcm`) for the loops that run at the IMU rate,
where numpy's per-call overhead on 3- and 4-vectors would cost more than the arithmetic.
Where both exist they compute with the same operations in the same order, so they agree
bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from autopilot.compiled import kernel

Quaternion = NDArray[np.float64]
Matrix3 = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Dcm = tuple[float, float, float, float, float, float, float, float, float]
"""A rotation matrix in plain floats, row-major."""


def wrap_pi(angle: float) -> float:
    """An angle [rad] wrapped into [−π, π), rounded twice (the sum and the difference).

    The estimators wrap their heading states with it. :func:`wrap_pi_exact` is the other
    wrap in use here, the controllers': the two differ in the last bit for some angles, so
    each caller keeps the one its numbers were computed with.
    """
    return (angle + math.pi) % math.tau - math.pi


def wrap_pi_exact(angle: float) -> float:
    """An angle [rad] wrapped into [−π, π] without rounding (IEEE remainder by 2π; ±π
    both occur): the controllers' heading errors (see :func:`wrap_pi`)."""
    return math.remainder(angle, math.tau)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Quaternion of the ZYX Euler angles [rad]."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_from_euler_floats(
    roll: float, pitch: float, yaw: float
) -> tuple[float, float, float, float]:
    """:func:`quat_from_euler` for one attitude in plain floats (the simulator's 500 Hz
    truth), bit-identical to it."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Sequence[float] | Quaternion) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a unit quaternion."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    return roll, pitch, yaw_from_quat((w, x, y, z))


def yaw_from_quat(q: Sequence[float]) -> float:
    """Heading ψ [rad] of a unit quaternion (the yaw of :func:`euler_from_quat`)."""
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def dcm_from_quat(q: Quaternion) -> Matrix3:
    """Rotation matrix body -> NED of a unit quaternion."""
    return np.array(dcm_from_quat_floats(q)).reshape(3, 3)


def dcm_from_quat_floats(q: Sequence[float] | Quaternion) -> Dcm:
    """:func:`dcm_from_quat` in plain floats, row-major."""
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


def rotate(r: Dcm, v: Vec3) -> Vec3:
    """``r v``: a body vector into NED for ``r`` = :func:`dcm_from_quat_floats`."""
    return (
        r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
        r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
        r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
    )


def rotate_transposed(r: Dcm, v: Vec3) -> Vec3:
    """``rᵀ v``: an NED vector into the body frame."""
    return (
        r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
        r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
        r[2] * v[0] + r[5] * v[1] + r[8] * v[2],
    )


def quat_multiply(a: NDArray[np.float64], b: NDArray[np.float64]) -> Quaternion:
    """Hamilton product ``a ⊗ b`` (apply b first, then a), batched over leading axes."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


@kernel
def quat_product(a: Sequence[float], b: Sequence[float]) -> Quat:
    """``a ⊗ b`` for one pair, in plain floats: what the 250 Hz loops call, where numpy's
    per-call overhead on 4-vectors would cost more than the arithmetic."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@kernel
def quat_conjugate(q: Sequence[float]) -> Quat:
    """``q⁻¹`` of a unit quaternion, in plain floats."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalised(q: Quat) -> Quat:
    """``q / |q|``, in plain floats."""
    n = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] * n, q[1] * n, q[2] * n, q[3] * n)


def quat_exp(rx: float, ry: float, rz: float) -> Quat:
    """Unit quaternion of a rotation vector (axis × angle) [rad], in plain floats; below
    1e-6 rad its series, exact to rounding."""
    angle2 = rx * rx + ry * ry + rz * rz
    if angle2 < 1e-12:
        c, s = 1.0 - angle2 / 8.0, 0.5 - angle2 / 48.0
    else:
        angle = math.sqrt(angle2)
        c, s = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
    return (c, s * rx, s * ry, s * rz)
