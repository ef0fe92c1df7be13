"""Attitude conventions shared by the simulator and the estimator.

Quaternions are Hamilton, scalar first ``[w, x, y, z]``, and rotate vectors from the body
frame (FRD) into the local frame (NED): ``v_ned = R(q) @ v_frd``. Euler angles are the
aerospace ZYX sequence (yaw ψ, pitch θ, roll φ).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Quaternion = NDArray[np.float64]
Matrix3 = NDArray[np.float64]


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
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def dcm_from_quat(q: Quaternion) -> Matrix3:
    """Rotation matrix body -> NED of a unit quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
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


def quat_product(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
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


def quat_from_rotation_vector(rotation: NDArray[np.float64]) -> Quaternion:
    """Quaternion of a rotation vector (axis × angle) [rad]."""
    angle = float(np.linalg.norm(rotation))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * rotation)]) / np.sqrt(1.0 + 0.25 * angle * angle)
    axis = rotation / angle
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])
