"""The true (ground-truth) state of a simulated vehicle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vector3 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Ground truth, as the simulator knows it and no sensor reports it.

    Attributes:
        time_us: simulated time [µs].
        position_ned: position in the local NED frame of the world [m]; the ground is z = 0.
        velocity_ned: velocity in NED [m/s].
        quaternion: attitude, body FRD -> NED, ``[w, x, y, z]``.
        angular_velocity_frd: body rates [rad/s].
        specific_force_frd: non-gravitational acceleration in body FRD [m/s²], what an
            ideal accelerometer reads; at rest on level ground ≈ (0, 0, −g).
        on_ground: touching the ground.
    """

    time_us: int
    position_ned: Vector3
    velocity_ned: Vector3
    quaternion: NDArray[np.float64]
    angular_velocity_frd: Vector3
    specific_force_frd: Vector3
    on_ground: bool
