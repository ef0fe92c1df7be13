"""The true (ground-truth) state of a simulated vehicle.

Two shapes of the same truth: :class:`VehicleState`, with numpy vectors, for whoever
analyses it (tests, the LIDAR, the training environments); and :class:`TruthSample`, in
plain floats, which the vehicle's own 500 Hz loop reads, because building numpy arrays of
three elements costs more than everything the sensors then compute from them. Sensors
take either (:class:`Truth`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

Vector3 = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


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


class TruthSample(NamedTuple):
    """:class:`VehicleState` in plain floats (same fields, same meaning)."""

    time_us: int
    position_ned: Vec3
    velocity_ned: Vec3
    quaternion: Quat
    angular_velocity_frd: Vec3
    specific_force_frd: Vec3
    on_ground: bool

    def to_state(self) -> VehicleState:
        """The same truth with numpy vectors."""
        return VehicleState(
            time_us=self.time_us,
            position_ned=np.array(self.position_ned),
            velocity_ned=np.array(self.velocity_ned),
            quaternion=np.array(self.quaternion),
            angular_velocity_frd=np.array(self.angular_velocity_frd),
            specific_force_frd=np.array(self.specific_force_frd),
            on_ground=self.on_ground,
        )


class Truth(Protocol):
    """What a sensor reads of the truth: a :class:`VehicleState` or a :class:`TruthSample`
    (each vector indexes and unpacks as three floats, the quaternion as four)."""

    @property
    def time_us(self) -> int: ...
    @property
    def position_ned(self) -> Vec3 | Vector3: ...
    @property
    def velocity_ned(self) -> Vec3 | Vector3: ...
    @property
    def quaternion(self) -> Quat | NDArray[np.float64]: ...
    @property
    def angular_velocity_frd(self) -> Vec3 | Vector3: ...
    @property
    def specific_force_frd(self) -> Vec3 | Vector3: ...
