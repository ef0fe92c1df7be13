"""Local NED <-> WGS-84 geodetic conversion around a reference point.

The arenas are tens of metres across, so the local tangent plane is exact enough; the
radii of curvature come from the WGS-84 ellipsoid at the reference latitude, which keeps
round trips below a millimetre over a few kilometres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

WGS84_A = 6378137.0  # semi-major axis [m]
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


@lru_cache(maxsize=64)
def _radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """Meridian radius and parallel radius (normal radius × cos lat) at a latitude [m]."""
    lat = math.radians(lat_deg)
    s2 = math.sin(lat) ** 2
    meridian = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    normal = WGS84_A / math.sqrt(1 - WGS84_E2 * s2)
    return meridian, normal * math.cos(lat)


@dataclass(frozen=True, slots=True)
class GeoReference:
    """The geodetic origin of a local NED frame.

    PX4 SITL's default home is 47.397742° N, 8.545594° E, 488 m AMSL (Zürich).

    Attributes:
        lat_deg, lon_deg: reference latitude and longitude [deg].
        alt_m: reference altitude above mean sea level [m]; NED z = alt_m − altitude.
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def _radii(self) -> tuple[float, float]:
        return _radii_of_curvature(self.lat_deg)

    def to_geodetic(self, ned: NDArray[np.float64]) -> tuple[float, float, float]:
        """Latitude [deg], longitude [deg] and altitude AMSL [m] of a local NED point [m]."""
        meridian, parallel = self._radii()
        lat = self.lat_deg + np.degrees(ned[0] / meridian)
        lon = self.lon_deg + np.degrees(ned[1] / parallel)
        return float(lat), float(lon), float(self.alt_m - ned[2])

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> NDArray[np.float64]:
        """Local NED point [m] of a geodetic position."""
        return np.array(self.ned_of(lat_deg, lon_deg, alt_m))

    def ned_of(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """:meth:`to_ned` in plain floats, for the simulator's 500 Hz truth."""
        meridian, parallel = _radii_of_curvature(self.lat_deg)
        return (
            math.radians(lat_deg - self.lat_deg) * meridian,
            math.radians(lon_deg - self.lon_deg) * parallel,
            self.alt_m - alt_m,
        )
