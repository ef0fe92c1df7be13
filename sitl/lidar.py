"""Planar scanning LIDAR: beam geometry, range clipping and noise, batched over vehicles.

Azimuths are counted from the body's forward axis, positive clockwise seen from above
(the FRD and OBSTACLE_DISTANCE convention); beam k lies at ``first_azimuth_rad +
k·spacing_rad``, so a negative spacing runs the beams counter-clockwise. Beams lie in the
body's x-y plane, so a tilted vehicle tilts its scan and a low beam can hit the ground,
as a real one does.

The layouts:

- :data:`AERIAL_LIDAR` (the paper's text): 20 beams over 270°, beam k at −135° +
  13.5°·(k + ½), clockwise, 0.1–10 m, 5 Hz (the authors' LIDAR ran at 5 Hz);
- :data:`TERRESTRIAL_LIDAR` (the paper's text): 10 beams over 360°, beam k at 36°·k,
  0.12–3.5 m (TurtleBot3's LDS-01);
- :data:`AUTHORS_TERRESTRIAL_LIDAR`: the 10 samples the authors' code takes of the LDS-01's
  360 (indices 0, 39, …, 351 of a scan over 0 to 6.28 rad, so 39·6.28/359 rad apart),
  counter-clockwise from forward as ROS counts them, 0.032 m behind the body centre and
  0.171 m up (raulsteinmetz/ros2-rl@5339794 envs/turtle_env/turtle_env.py; the Burger's
  model.sdf);
- :data:`AUTHORS_AERIAL_LIDAR`: the paper's 13.5° beams over 270° in the order of the
  group's code (index 0 at the right-hand end, behind the vehicle, then counter-clockwise),
  0.5–10 m, no noise (ricardoGrando/hydrone_deep_rl_jint@d224208, the sensor's xacro).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from autopilot.hardware import LidarScan
from autopilot.params import check_params, param
from autopilot.rotation import dcm_from_quat
from autopilot.timing import SampleSchedule
from sitl.geometry import GeometryEngine
from sitl.state import VehicleState


@dataclass(frozen=True)
class LidarParams:
    """A planar LIDAR's layout and error model."""

    beams: int = param(20, unit="", min=1, max=1024, doc="Number of beams.")
    first_azimuth_rad: float = param(
        math.radians(-135 + 13.5 / 2), unit="rad", min=-math.pi, max=math.pi,
        doc="Azimuth of beam 0 from forward, clockwise positive.",
    )  # fmt: skip
    spacing_rad: float = param(
        math.radians(13.5), unit="rad", min=-math.pi, max=math.pi,
        doc="Angle from one beam to the next, clockwise positive (negative: counter-clockwise).",
    )  # fmt: skip
    min_range_m: float = param(0.1, unit="m", min=0.0, max=10.0, doc="Nearest measurable range.")
    max_range_m: float = param(10.0, unit="m", min=0.1, max=100.0, doc="Farthest range.")
    noise_std_m: float = param(
        0.01, unit="m", min=0.0, max=1.0, doc="Gaussian range noise (1 σ) on returns."
    )
    rate_hz: float = param(5.0, unit="Hz", min=0.5, max=100.0, doc="Sweep rate.")
    mount_frd_m: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), unit="m", min=-1.0, max=1.0,
        doc="Sensor position in the body frame FRD (negative z is above the body origin).",
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_params(self)
        if self.min_range_m >= self.max_range_m:
            raise ValueError(f"min_range_m {self.min_range_m} must be below max_range_m")
        if abs(self.spacing_rad) < 1e-4:
            raise ValueError(f"spacing_rad {self.spacing_rad}: beams must be apart")

    @property
    def azimuths_rad(self) -> NDArray[np.float64]:
        """Beam azimuths [rad]."""
        return self.first_azimuth_rad + self.spacing_rad * np.arange(self.beams, dtype=np.float64)


AERIAL_LIDAR = LidarParams()
TERRESTRIAL_LIDAR = LidarParams(
    beams=10,
    first_azimuth_rad=0.0,
    spacing_rad=math.radians(36.0),
    min_range_m=0.12,
    max_range_m=3.5,
    noise_std_m=0.01,
    rate_hz=5.0,
    # TurtleBot3 Burger's LDS-01 sits about 0.17 m above the ground.
    mount_frd_m=(0.0, 0.0, -0.17),
)
AUTHORS_TERRESTRIAL_LIDAR = LidarParams(
    beams=10,
    first_azimuth_rad=0.0,
    spacing_rad=-39 * 6.28 / 359,
    min_range_m=0.12,
    max_range_m=3.5,
    noise_std_m=0.01,
    rate_hz=5.0,
    mount_frd_m=(-0.032, 0.0, -0.171),
)
AUTHORS_AERIAL_LIDAR = LidarParams(
    first_azimuth_rad=math.radians(135 - 13.5 / 2),
    spacing_rad=math.radians(-13.5),
    min_range_m=0.5,
    max_range_m=10.0,
    noise_std_m=0.0,
)

ALL_ROUND_BEAMS = 360
"""Beams of an all-round scanner (:func:`all_round`): one per degree."""


def all_round(params: LidarParams) -> LidarParams:
    """A 360° scanner with ``params``' span, noise, rate and mount, one beam per degree from
    forward, clockwise: the LIDAR behind the ``px4-72`` and ``distance-sensors`` obstacle
    layouts (``navstack sitl --obstacle-layout``), whose sectors take its nearest returns."""
    return replace(
        params,
        beams=ALL_ROUND_BEAMS,
        first_azimuth_rad=0.0,
        spacing_rad=2 * math.pi / ALL_ROUND_BEAMS,
    )


LAYOUTS: dict[str, dict[str, LidarParams]] = {
    "navstack": {"aerial": AERIAL_LIDAR, "terrestrial": TERRESTRIAL_LIDAR},
    "authors": {"aerial": AUTHORS_AERIAL_LIDAR, "terrestrial": AUTHORS_TERRESTRIAL_LIDAR},
}
"""Each protocol's LIDAR per robot (:mod:`policy.tasks`; ``navstack sitl --protocol``)."""


class Lidar:
    """A LIDAR looking into a world through a geometry engine."""

    def __init__(
        self, params: LidarParams, geometry: GeometryEngine, rng: np.random.Generator
    ) -> None:
        self.params = params
        self.geometry = geometry
        self._rng = rng
        az = params.azimuths_rad
        self._beams_frd = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1)
        self._mount = np.asarray(params.mount_frd_m, dtype=np.float64)
        self._schedule = SampleSchedule(params.rate_hz)

    def scan(
        self, positions_ned: NDArray[np.float64], rotations: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Ranges (N, beams) [m] for N vehicles at positions (N, 3) with body->NED
        rotation matrices (N, 3, 3); clipped, no return reads ``max_range_m``."""
        p = self.params
        positions_ned = np.asarray(positions_ned, dtype=np.float64).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        origins = positions_ned + rotations @ self._mount
        directions = np.einsum("nij,bj->nbi", rotations, self._beams_frd)
        n, beams = len(positions_ned), p.beams
        ranges = self.geometry.cast_rays(
            np.repeat(origins, beams, axis=0), directions.reshape(-1, 3), p.max_range_m
        ).reshape(n, beams)
        return self._measure(ranges)

    def scan_level(
        self, positions_ned: NDArray[np.float64], yaw_rad: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """:meth:`scan` of N level vehicles at positions (N, 3) with headings (N,) [rad].

        The beams are then horizontal, and an engine that casts horizontal fans
        (:meth:`sitl.geometry.NumpyGeometry.cast_fans`) answers several times faster than
        with N·B general rays; the ranges are the same to rounding.
        """
        p = self.params
        positions_ned = np.asarray(positions_ned, dtype=np.float64).reshape(-1, 3)
        yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1, 1)
        c, s = np.cos(yaw), np.sin(yaw)
        mx, my, mz = self._mount.tolist()
        origins = positions_ned + np.column_stack([c * mx - s * my, s * mx + c * my, c * 0 + mz])
        bx, by = self._beams_frd[:, 0], self._beams_frd[:, 1]
        directions = np.stack([c * bx - s * by, s * bx + c * by], axis=2)  # (N, B, 2)
        cast_fans = getattr(self.geometry, "cast_fans", None)
        if cast_fans is not None:
            ranges = cast_fans(origins, directions, p.max_range_m)
        else:
            flat = np.concatenate([directions, np.zeros((*directions.shape[:2], 1))], axis=2)
            ranges = self.geometry.cast_rays(
                np.repeat(origins, p.beams, axis=0), flat.reshape(-1, 3), p.max_range_m
            ).reshape(len(origins), p.beams)
        return self._measure(ranges)

    def _measure(self, ranges: NDArray[np.float64]) -> NDArray[np.float64]:
        """True distances (``inf``: no return) to what the sensor reports: noise on the
        returns, clipped to the measurable span; no return reads ``max_range_m``."""
        p = self.params
        hit = np.isfinite(ranges)
        if p.noise_std_m > 0:
            ranges = ranges + self._rng.normal(0.0, p.noise_std_m, size=ranges.shape)
        measured: NDArray[np.float64] = np.where(
            hit, np.clip(ranges, p.min_range_m, p.max_range_m), p.max_range_m
        )
        return measured

    def poll(self, state: VehicleState) -> LidarScan | None:
        """A sweep when one is due at the sensor rate, else ``None``."""
        if not self._schedule.due(state.time_us):
            return None
        ranges = self.scan(state.position_ned[None], dcm_from_quat(state.quaternion)[None])[0]
        p = self.params
        return LidarScan(state.time_us, p.azimuths_rad, ranges, p.min_range_m, p.max_range_m)
