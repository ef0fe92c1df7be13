"""The autopilot's hardware interface: what its sensors deliver and what its actuators take.

These types are the boundary between the firmware (``autopilot``) and whatever stands in
for the hardware (``sitl`` in simulation). The simulator imports them; the autopilot never
imports the simulator.

Frames and units follow the project convention: SI units, radians, microsecond
timestamps on the vehicle's own (simulated) clock, local frame NED, body frame FRD.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

Vector3 = NDArray[np.float64]


class GpsFixType(IntEnum):
    """GPS fix quality, numbered as MAVLink's ``GPS_FIX_TYPE``."""

    NO_GPS = 0
    NO_FIX = 1
    FIX_2D = 2
    FIX_3D = 3


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One accelerometer + gyroscope sample.

    Attributes:
        time_us: sample time on the vehicle clock [µs].
        accel_frd: specific force in body FRD [m/s²]; at rest on level ground ≈ (0, 0, −g).
        gyro_frd: angular rate in body FRD [rad/s].
    """

    time_us: int
    accel_frd: Vector3
    gyro_frd: Vector3


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One GNSS receiver solution, delivered when the receiver outputs it.

    The solution describes the vehicle at ``time_us − delay`` (the receiver's latency,
    110 ms by default); the autopilot knows the nominal delay as a parameter, as PX4's
    EKF2_GPS_DELAY, and the sample carries only its arrival time as real hardware does.

    Attributes:
        time_us: arrival time on the vehicle clock [µs].
        fix_type: fix quality; position and velocity are meaningless below ``FIX_3D``.
        lat_deg, lon_deg: WGS-84 geodetic latitude and longitude [deg].
        alt_m: altitude above mean sea level [m].
        vel_ned: velocity in the local NED frame [m/s].
        eph_m, epv_m: reported horizontal and vertical position accuracy (1 σ) [m].
        speed_accuracy_mps: reported velocity accuracy (1 σ) [m/s].
        satellites: satellites used in the solution.
    """

    time_us: int
    fix_type: GpsFixType
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned: Vector3
    eph_m: float
    epv_m: float
    speed_accuracy_mps: float
    satellites: int


@dataclass(frozen=True, slots=True)
class BaroSample:
    """One barometer sample.

    Attributes:
        time_us: sample time [µs].
        pressure_pa: static pressure [Pa].
        altitude_m: pressure altitude from the ISA model [m].
        temperature_c: sensor temperature [°C].
    """

    time_us: int
    pressure_pa: float
    altitude_m: float
    temperature_c: float


@dataclass(frozen=True, slots=True)
class MagSample:
    """One magnetometer sample.

    Attributes:
        time_us: sample time [µs].
        field_frd_gauss: magnetic field in body FRD [gauss].
    """

    time_us: int
    field_frd_gauss: Vector3


@dataclass(frozen=True, slots=True)
class WheelEncoderSample:
    """Accumulated wheel angles of a differential-drive rover.

    Attributes:
        time_us: sample time [µs].
        left_rad, right_rad: accumulated wheel angle since power-on, quantised to the
            encoder resolution [rad]; positive drives the rover forward.
    """

    time_us: int
    left_rad: float
    right_rad: float


@dataclass(frozen=True, slots=True)
class MotorCommands:
    """Normalised multirotor motor commands, quad-X in PX4 order.

    PX4's quad-X numbering: 1 front-right (CCW), 2 rear-left (CCW), 3 front-left (CW),
    4 rear-right (CW), seen from above. Index 0..3 here is motor 1..4.

    Attributes:
        throttle: per-motor command in [0, 1]; 0 is stopped, 1 full speed.
    """

    throttle: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class WheelCommands:
    """Differential-drive wheel speed commands.

    Attributes:
        left_rad_s, right_rad_s: commanded wheel angular speed [rad/s]; positive drives
            forward.
    """

    left_rad_s: float
    right_rad_s: float


@dataclass(frozen=True, slots=True)
class LidarScan:
    """One planar LIDAR sweep, the source of MAVLink OBSTACLE_DISTANCE.

    Attributes:
        time_us: time of the sweep [µs].
        angles_rad: beam azimuths in the sensor plane, measured from the body's forward
            axis, positive clockwise seen from above (towards the right, as FRD and
            OBSTACLE_DISTANCE count them) [rad].
        ranges_m: distance along each beam, clipped to [min_range_m, max_range_m];
            ``max_range_m`` means no return [m].
        min_range_m, max_range_m: the sensor's measurable interval [m].
    """

    time_us: int
    angles_rad: NDArray[np.float64]
    ranges_m: NDArray[np.float64]
    min_range_m: float
    max_range_m: float


@dataclass(frozen=True, slots=True)
class BatterySample:
    """One smart-battery reading.

    Attributes:
        time_us: sample time [µs].
        voltage_v: terminal voltage [V].
        current_a: current drawn [A].
        remaining: state of charge, 1 full to 0 empty.
    """

    time_us: int
    voltage_v: float
    current_a: float
    remaining: float
