"""The vehicle's sensors as they last reported: GPS_RAW_INT, BATTERY_STATUS, and the LIDAR
in one of the obstacle layouts of :data:`OBSTACLE_LAYOUTS`:

- ``task``: OBSTACLE_DISTANCE with the task's own beams in its slots, body frame
  (:func:`obstacle_distance_layout`);
- ``px4-72``: OBSTACLE_DISTANCE in the layout of PX4's collision prevention map, 72
  sectors of 5° (the integer ``increment``, ``increment_f`` 0), north-aligned
  (MAV_FRAME_LOCAL_NED, turned with the estimate's heading), each sector the nearest
  return of an all-round scan within it, as a 360° LIDAR's driver bins its points;
- ``distance-sensors``: no OBSTACLE_DISTANCE but one DISTANCE_SENSOR per rangefinder of a
  ring of :data:`RANGEFINDERS` facing MAV_SENSOR_ROTATION_NONE, YAW_45 … YAW_315, each
  the nearest return within its 45° field of view (an ultrasonic ring's reading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from autopilot.hardware import GpsFixType, LidarScan
from autopilot.mavlink import Message, mavlink
from autopilot.mavlink.telemetry.source import MessageGroup
from autopilot.mavlink.telemetry.units import (
    INT16_MAX,
    UINT8_MAX,
    UINT16_MAX,
    UINT32_MAX,
    ca,
    cm,
    deg_e7,
    heading_cdeg,
    mm,
    percent,
    saturate,
)

OBSTACLE_SLOTS: Final = 72
"""Length of OBSTACLE_DISTANCE ``distances``."""
OBSTACLE_LAYOUTS: Final = ("task", "px4-72", "distance-sensors")
"""How a vehicle reports its obstacles (module docstring; ``navstack sitl --obstacle-layout``)."""
PX4_SECTOR_DEG: Final = 5
"""The sector width of PX4's collision prevention map [deg]."""
RANGEFINDERS: Final = 8
"""Rangefinders in the ``distance-sensors`` ring, one per 45° MAV_SENSOR_ORIENTATION."""
RANGEFINDER_FOV_DEG: Final = 360.0 / RANGEFINDERS


def _battery_voltages(volts: float) -> list[int]:
    """BATTERY_STATUS ``voltages`` [mV] of a pack whose cell voltages are unknown.

    The whole pack goes in cell 0, the others UINT16_MAX; above UINT16_MAX − 1 mV, cell 0
    holds UINT16_MAX − 1 and the rest spills into the next cells (MAVLink's rule).
    """
    cells = [UINT16_MAX] * 10
    remaining = max(0, round(volts * 1e3))
    for index in range(len(cells)):
        cells[index] = min(remaining, UINT16_MAX - 1)
        remaining -= cells[index]
        if remaining == 0:
            break
    return cells


@dataclass(frozen=True)
class ObstacleLayout:
    """Where a scan's beams go in OBSTACLE_DISTANCE.

    Attributes:
        offset_deg: ``angle_offset``, the angle of slot 0 [deg].
        increment_deg: ``increment_f``, the angle from one slot to the next [deg].
        beams: the scan's beam in each slot, in slot order.
    """

    offset_deg: float
    increment_deg: float
    beams: tuple[int, ...]


def obstacle_distance_layout(scan: LidarScan) -> ObstacleLayout:
    """OBSTACLE_DISTANCE's layout of a scan's beams.

    Slot ``i`` looks ``angle_offset + i·increment_f`` degrees clockwise from the vehicle's
    forward axis (MAV_FRAME_BODY_FRD, the LidarScan convention), so the slots run
    clockwise: beams that run clockwise go in their order, beams that run counter-clockwise
    (the authors' layouts) in the reverse one, the last beam in slot 0. The aerial LIDAR's
    20 beams give −128.25° and 13.5°, the terrestrial one's 10 beams 0° and 36°; both are
    exact in the float32 fields. Raises ``ValueError`` for a scan one message cannot
    carry: more than 72 beams, or beams not evenly spaced.
    """
    angles = np.degrees(np.asarray(scan.angles_rad, dtype=np.float64))
    if not 0 < len(angles) <= OBSTACLE_SLOTS:
        raise ValueError(f"{len(angles)} beams do not fit OBSTACLE_DISTANCE's 72 slots")
    order = tuple(range(len(angles)))
    if len(angles) == 1:
        return ObstacleLayout(round(float(angles[0]), 6), 360.0, order)
    if angles[1] < angles[0]:  # counter-clockwise: the slots take them backwards
        order = order[::-1]
        angles = angles[::-1]
    steps = np.diff(angles)
    increment = round(float(steps.mean()), 6)
    if not increment > 0 or np.max(np.abs(steps - increment)) > 1e-6:
        raise ValueError("beams are not evenly spaced")
    return ObstacleLayout(round(float(angles[0]), 6), increment, order)


def nearest_per_sector(
    angles_deg: NDArray[np.float64], ranges_m: NDArray[np.float64], sectors: int
) -> NDArray[np.float64]:
    """The nearest range [m] in each of ``sectors`` equal sectors, sector ``i`` centred on
    ``i·360/sectors`` degrees; NaN where no beam falls."""
    width = 360.0 / sectors
    index = np.round(np.asarray(angles_deg) / width).astype(np.int64) % sectors
    nearest = np.full(sectors, np.inf)
    np.minimum.at(nearest, index, np.asarray(ranges_m, dtype=np.float64))
    result: NDArray[np.float64] = np.where(np.isinf(nearest), np.nan, nearest)
    return result


class SensorMessages(MessageGroup):
    """GPS_RAW_INT, BATTERY_STATUS, OBSTACLE_DISTANCE, DISTANCE_SENSOR.

    Attributes:
        obstacle_layout: one of :data:`OBSTACLE_LAYOUTS`.
    """

    obstacle_layout: str = "task"

    def gps_raw_int(self) -> Message | None:
        """GPS_RAW_INT of the last GPS sample, as PX4 fills it.

        ``time_usec`` its arrival, ``fix_type`` (GPS_FIX_TYPE), ``lat``/``lon`` [degE7],
        ``alt`` AMSL [mm], ``vel`` ground speed [cm/s] and ``cog`` [cdeg] (UINT16_MAX
        without a 3D fix), ``satellites_visible``; ``eph``/``epv`` are dilutions of
        precision, which the receiver does not report: UINT16_MAX. Its accuracies go in
        ``h_acc``/``v_acc`` [mm] and ``vel_acc`` [mm/s]. ``alt_ellipsoid`` 0 (no geoid
        model), ``yaw`` 0 (no GPS heading).
        """
        gps = self._firmware.last_gps
        if gps is None:
            return None
        vel, cog = UINT16_MAX, UINT16_MAX
        if gps.fix_type >= GpsFixType.FIX_3D:
            north, east = float(gps.vel_ned[0]), float(gps.vel_ned[1])
            vel = saturate(math.hypot(north, east) * 100.0, 0, UINT16_MAX - 1)
            cog = heading_cdeg(math.atan2(east, north))
        return mavlink.MAVLink_gps_raw_int_message(
            gps.time_us,
            int(gps.fix_type),
            deg_e7(gps.lat_deg),
            deg_e7(gps.lon_deg),
            mm(gps.alt_m),
            UINT16_MAX,
            UINT16_MAX,
            vel,
            cog,
            saturate(gps.satellites, 0, UINT8_MAX - 1),
            0,
            saturate(gps.eph_m * 1e3, 0, UINT32_MAX),
            saturate(gps.epv_m * 1e3, 0, UINT32_MAX),
            saturate(gps.speed_accuracy_mps * 1e3, 0, UINT32_MAX),
            0,
            0,
        )

    def battery_status(self) -> Message | None:
        """BATTERY_STATUS of the last battery sample: pack ``voltages`` [mV] (see
        :func:`_battery_voltages`), ``current_battery`` [cA], ``battery_remaining`` [%],
        ``charge_state`` OK / CRITICAL (BAT_CRIT_THR) / EMERGENCY (BAT_EMERGEN_THR).
        MAV_BATTERY_FUNCTION_ALL and MAV_BATTERY_TYPE_LIPO as PX4 sends; temperature
        unknown (INT16_MAX), consumed charge and energy not estimated (−1), remaining time
        not estimated (0)."""
        battery = self._firmware.last_battery
        if battery is None:
            return None
        params = self._firmware.commander.params
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_OK
        if battery.remaining <= params.battery_emergency:
            charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif battery.remaining <= params.battery_critical:
            charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        return mavlink.MAVLink_battery_status_message(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            INT16_MAX,
            _battery_voltages(battery.voltage_v),
            ca(battery.current_a),
            -1,
            -1,
            percent(battery.remaining),
            0,
            charge_state,
        )

    def obstacle_distance(self) -> Message | None:
        """OBSTACLE_DISTANCE of the last LIDAR sweep, MAV_DISTANCE_SENSOR_LASER.

        ``distances`` [cm], the beams in the slots of :func:`obstacle_distance_layout` (with
        ``angle_offset``, ``increment_f`` and the frame, MAV_FRAME_BODY_FRD);
        ``increment`` is ``increment_f`` rounded, for receivers that read only the integer.
        A beam without a return (its range at the sensor's maximum) reads
        ``max_distance + 1``, MAVLink's "no obstacle"; slots past the last beam are
        UINT16_MAX, "not used". ``min_distance``/``max_distance`` [cm] are the sensor's.
        In the ``px4-72`` layout, :meth:`_px4_obstacle_distance`; none in
        ``distance-sensors``.
        """
        scan = self._firmware.last_scan
        if scan is None or self.obstacle_layout == "distance-sensors":
            return None
        if self.obstacle_layout == "px4-72":
            return self._px4_obstacle_distance(scan)
        layout = obstacle_distance_layout(scan)
        offset, increment = layout.offset_deg, layout.increment_deg
        max_cm = cm(scan.max_range_m)
        distances = [UINT16_MAX] * OBSTACLE_SLOTS
        ranges = np.asarray(scan.ranges_m, dtype=np.float64).tolist()
        for slot, beam in enumerate(layout.beams):
            metres = ranges[beam]
            distances[slot] = max_cm + 1 if metres >= scan.max_range_m else cm(metres)
        return mavlink.MAVLink_obstacle_distance_message(
            scan.time_us,
            mavlink.MAV_DISTANCE_SENSOR_LASER,
            distances,
            saturate(increment, 0, UINT8_MAX),
            cm(scan.min_range_m),
            max_cm,
            increment,
            offset,
            mavlink.MAV_FRAME_BODY_FRD,
        )

    def _px4_obstacle_distance(self, scan: LidarScan) -> Message | None:
        """The ``px4-72`` layout: 72 north-aligned sectors of 5° (MAV_FRAME_LOCAL_NED), the
        scan's beams turned by the estimate's heading (``None`` before there is one); a
        sector whose nearest beam has no return reads ``max_distance + 1``, one no beam
        falls in UINT16_MAX."""
        estimate = self._estimate()
        if estimate is None:
            return None
        bearings = np.degrees(np.asarray(scan.angles_rad, dtype=np.float64) + estimate.yaw)
        nearest = nearest_per_sector(bearings, np.asarray(scan.ranges_m), OBSTACLE_SLOTS)
        max_cm = cm(scan.max_range_m)
        distances = [
            UINT16_MAX if math.isnan(r) else (max_cm + 1 if r >= scan.max_range_m else cm(r))
            for r in nearest.tolist()
        ]
        return mavlink.MAVLink_obstacle_distance_message(
            scan.time_us,
            mavlink.MAV_DISTANCE_SENSOR_LASER,
            distances,
            PX4_SECTOR_DEG,
            cm(scan.min_range_m),
            max_cm,
            0.0,
            0.0,
            mavlink.MAV_FRAME_LOCAL_NED,
        )

    def distance_sensors(self) -> list[Message] | None:
        """The ``distance-sensors`` layout: one DISTANCE_SENSOR per rangefinder of the ring
        (``id`` and ``orientation`` 0–7: MAV_SENSOR_ROTATION_NONE, YAW_45 … YAW_315),
        ``current_distance`` [cm] the nearest beam of the last sweep within its
        ``horizontal_fov`` of 45°, ``max_distance`` when none returns; ``covariance``
        UINT8_MAX (unknown), ``quaternion`` zeros (not a custom orientation),
        ``signal_quality`` 0 (unknown). ``None`` in the other layouts."""
        scan = self._firmware.last_scan
        if scan is None or self.obstacle_layout != "distance-sensors":
            return None
        angles = np.degrees(np.asarray(scan.angles_rad, dtype=np.float64))
        nearest = nearest_per_sector(angles, np.asarray(scan.ranges_m), RANGEFINDERS)
        low, high = cm(scan.min_range_m), cm(scan.max_range_m)
        time_ms = scan.time_us // 1000
        messages = []
        for sensor, metres in enumerate(nearest.tolist()):
            reading = high if math.isnan(metres) or metres >= scan.max_range_m else cm(metres)
            messages.append(
                mavlink.MAVLink_distance_sensor_message(
                    time_ms,
                    low,
                    high,
                    reading,
                    mavlink.MAV_DISTANCE_SENSOR_LASER,
                    sensor,
                    sensor,
                    UINT8_MAX,
                    math.radians(RANGEFINDER_FOV_DEG),
                    0.0,
                    [0.0, 0.0, 0.0, 0.0],
                    0,
                )
            )
        return messages
