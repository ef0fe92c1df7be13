"""The task's LIDAR beams from whatever obstacle sensors a vehicle reports over MAVLink.

A real PX4 vehicle reports obstacles in the layout its drivers chose. :class:`ObstacleMap`
takes any of them and answers, per task beam, what the paper's LIDAR beam would have seen:

- **OBSTACLE_DISTANCE** (MAVLink common, id 330): ``distances[i]`` [cm] covers the arc of
  width ``increment_f`` (or the integer ``increment`` when ``increment_f`` is 0) centred on
  ``angle_offset + i·increment`` degrees, clockwise from forward in MAV_FRAME_BODY_FRD, from
  north in MAV_FRAME_GLOBAL or MAV_FRAME_LOCAL_NED (the default of a message without the
  ``frame`` extension: MAVLink says it defaults to MAV_FRAME_GLOBAL; such data is turned into
  the body frame with the vehicle's yaw, as PX4's collision prevention does). ``UINT16_MAX``
  is "unknown / not used" and leaves what the sector held; any other value above
  ``max_distance`` (MAVLink's ``max_distance + 1``) is "nothing within ``max_distance``";
  every value up to ``max_distance`` is a return, 0 included ("practically touching");
- **DISTANCE_SENSOR** (id 132): one rangefinder facing ``orientation`` (MAV_SENSOR_ROTATION_
  NONE and YAW_45 … YAW_315, or ROTATION_CUSTOM with its ``quaternion``), covering its
  ``horizontal_fov`` (0, "not known": a 1° beam). As PX4 does, a reading below
  ``min_distance`` is discarded, one at or above ``max_distance`` is "nothing within range",
  upward and downward facing sensors are left out (they see no obstacle in the plane), and
  so is a reading whose ``signal_quality`` is 1 ("invalid"); ``covariance`` is not used.

Every source (sender system and component, message, ``sensor_type`` or rangefinder ``id``,
frame) keeps its own map of :data:`CELL_DEG` cells; a cell holds the newest reading that
covered it and expires :attr:`ObstacleMap.stale_s` after it (vehicle time: the controller's
clock, ``time_boot_ms``). The sources are merged by the nearest reading, as PX4's collision
prevention merges its sensors.

A task beam reads what its ray meets, as the task's LIDAR beam (a ray) would: the nearest
of the readings whose arcs cover the beam's bearing, so in PX4's 72 sectors of 5° the one
sector the ray falls in. Where no reading covers the bearing (a sparse ring, the edge of a
camera's view) the beam reads the smallest range in its sector: its share of the task's
field of view, ``min(|spacing|, 360° / beams)`` wide, centred on the beam (the authors'
counter-clockwise beams included), less what lies nearer another beam (the authors'
terrestrial beams overlap where their turn closes; so do a message's slots that span more
than a turn). Taking the smallest range over the whole sector for every beam would show a
rover's policy a post 18° off a beam as standing on it: through PX4's 72 sectors the
bundled terrestrial policy then timed out in 8 of 50 episodes its own beams finish. The
range is clipped to the task LIDAR's span; a sector with no reading at all reads the
nearest range known anywhere in the field of view (never more free space than is known,
and not an obstacle nobody saw), and is marked unknown: the controller's collision rule
looks only at known beams, and the flight stops when the unknown share of the field of
view passes its threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from autopilot.rotation import euler_from_quat
from sitl.lidar import LidarParams

Array = NDArray[np.float64]
Message = Any

CELL_DEG: Final = 0.5
"""The map's angular resolution [deg]."""
CELLS: Final = round(360 / CELL_DEG)
UINT16_MAX: Final = 0xFFFF
STALE_S: Final = 1.0
"""How long a reading stands for its sector [s of vehicle time]: five 5 Hz sweeps. PX4's
collision prevention drops a sensor's data after 0.5 s (RANGE_STREAM_TIMEOUT_US); over a
radio link that loses packets a little longer spares the flight a stop for two lost
sweeps."""
NARROW_FOV_DEG: Final = 1.0
"""The width given to a rangefinder whose ``horizontal_fov`` is 0 (unknown) [deg]."""

MAV_FRAME_GLOBAL: Final = 0
MAV_FRAME_LOCAL_NED: Final = 1
MAV_FRAME_BODY_FRD: Final = 12
EARTH_FRAMES: Final = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED})
YAW_ORIENTATIONS: Final = {i: 45.0 * i for i in range(8)}
"""MAV_SENSOR_ROTATION_NONE (0) and YAW_45 … YAW_315 (1–7): the facing [deg], clockwise
from forward (a positive yaw about FRD's down axis turns forward to the right, as PX4's
ROTATION_RIGHT_FACING = YAW_90 says)."""
ROTATION_CUSTOM: Final = 100
INVALID_SIGNAL: Final = 1
"""DISTANCE_SENSOR ``signal_quality`` of an invalid reading (0: unknown, 100: perfect)."""


class ObstacleLayoutError(ValueError):
    """A message that cannot be placed; the text says why."""


def _arc_cells(centre_deg: float, width_deg: float) -> NDArray[np.int64]:
    """The cells an arc of ``width_deg`` centred on ``centre_deg`` touches (at least one)."""
    width = min(max(width_deg, 0.0), 360.0)
    first = math.floor((centre_deg - width / 2) / CELL_DEG + 1e-9)
    last = math.ceil((centre_deg + width / 2) / CELL_DEG - 1e-9)
    count = min(max(last - first, 1), CELLS)
    return np.arange(first, first + count, dtype=np.int64) % CELLS


def _sector_cells(centre_deg: float, width_deg: float) -> NDArray[np.int64]:
    """The cells whose centres lie in a sector (sectors that tile a circle share none)."""
    start = centre_deg - width_deg / 2
    first = math.ceil((start / CELL_DEG) - 0.5 - 1e-9)
    last = math.ceil(((start + width_deg) / CELL_DEG) - 0.5 - 1e-9)
    count = min(max(last - first, 1), CELLS)
    return np.arange(first, first + count, dtype=np.int64) % CELLS


def _nearest_only(
    arcs: list[NDArray[np.int64]], centres_deg: list[float]
) -> list[NDArray[np.int64]]:
    """Each arc's cells less those nearer another arc's centre. Arcs that overlap (a
    layout whose slots or beams span more than a turn, as the authors' terrestrial beams
    do: ten 39.1° steps) split at their midpoints, as the beams themselves would, instead
    of the nearer range spreading over both; arcs that tile the circle keep every cell."""
    centres = np.asarray(centres_deg, dtype=np.float64)
    kept = []
    for i, cells in enumerate(arcs):
        angles = (cells + 0.5) * CELL_DEG
        gaps = np.abs((angles[:, None] - centres[None, :] + 180.0) % 360.0 - 180.0)
        kept.append(cells[gaps[:, i] <= gaps.min(axis=1)])  # a tie keeps the cell for both
    return kept


def _ray_cells(bearing_deg: float) -> NDArray[np.int64]:
    """The cell a ray along ``bearing_deg`` runs in; both cells for a bearing on their
    common edge (an arc that ends there still covers the ray)."""
    position = bearing_deg / CELL_DEG
    cells = {math.floor(position - 1e-9), math.floor(position + 1e-9)}
    return np.array(sorted(cells), dtype=np.int64) % CELLS


@dataclass
class _Source:
    """One sensor's cells: the newest reading of each [m] (NaN: none) and when [ms]."""

    earth_aligned: bool
    ranges_m: Array = field(default_factory=lambda: np.full(CELLS, np.nan))
    stamp_ms: NDArray[np.int64] = field(default_factory=lambda: np.zeros(CELLS, np.int64))

    def write(self, cells: NDArray[np.int64], values_m: Array, now_ms: int) -> None:
        """Each cell's newest reading; several readings of one message in a cell: the
        nearest."""
        fresh = np.full(CELLS, np.nan)
        np.fmin.at(fresh, cells, values_m)
        written = ~np.isnan(fresh)
        self.ranges_m[written] = fresh[written]
        self.stamp_ms[written] = now_ms

    def body_view(self, yaw_deg: float, now_ms: int, stale_ms: float) -> Array:
        """The unexpired readings, cell k at ``k·CELL_DEG`` clockwise from forward."""
        current = np.where(now_ms - self.stamp_ms <= stale_ms, self.ranges_m, np.nan)
        if not self.earth_aligned:
            return current
        # Body angle a looks along bearing a + yaw: body cell k is earth cell k + shift.
        shift = round(yaw_deg / CELL_DEG) % CELLS
        return np.roll(current, -shift)


@dataclass(frozen=True)
class BeamView:
    """The task's beams as the sensors show them now.

    Attributes:
        ranges_m: one range per task beam [m], clipped to the task LIDAR's span; a beam
            with no reading holds the nearest known range (module docstring).
        known: which beams had a reading in their sector.
        unknown_fraction: the share of the task's field of view without any reading.
    """

    ranges_m: Array
    known: NDArray[np.bool_]
    unknown_fraction: float

    @property
    def nearest_known_m(self) -> float:
        """The smallest range among the known beams [m]; ``inf`` without any."""
        return float(self.ranges_m[self.known].min()) if self.known.any() else math.inf

    def describe_unknown(self) -> str:
        """Which beams have no reading, for a message."""
        missing = np.flatnonzero(~self.known).tolist()
        return f"{self.unknown_fraction:.0%} of the field of view (beams {missing})"


class ObstacleMap:
    """Obstacle readings of any layout, merged, as the task's beams (module docstring).

    Args:
        lidar: the task's LIDAR (:attr:`policy.tasks.TaskSpec.lidar`): its beams' azimuths
            and its span.
        stale_s: how long a reading stands [s of vehicle time].
    """

    def __init__(self, lidar: LidarParams, stale_s: float = STALE_S) -> None:
        if not stale_s > 0:
            raise ValueError(f"the staleness limit must be positive, got {stale_s}")
        self.lidar = lidar
        self.stale_s = stale_s
        self._sources: dict[tuple[Any, ...], _Source] = {}
        azimuths = np.degrees(lidar.azimuths_rad)
        width = min(abs(math.degrees(lidar.spacing_rad)), 360.0 / lidar.beams)
        centres = [float(a) for a in azimuths]
        self._sectors = _nearest_only([_sector_cells(a, width) for a in centres], centres)
        self._rays = [_ray_cells(a) for a in centres]
        self._fov_cells = np.unique(np.concatenate(self._sectors))

    def clear(self) -> None:
        """Forget every reading (a new episode)."""
        self._sources.clear()

    def take(self, msg: Message, now_ms: int) -> bool:
        """File an OBSTACLE_DISTANCE or DISTANCE_SENSOR received at vehicle time ``now_ms``;
        false for any other message (or a rangefinder out of the plane)."""
        kind = msg.get_type()
        if kind == "OBSTACLE_DISTANCE":
            self.take_obstacle_distance(msg, now_ms)
            return True
        if kind == "DISTANCE_SENSOR":
            return self.take_distance_sensor(msg, now_ms)
        return False

    def _source(self, key: tuple[Any, ...], earth_aligned: bool) -> _Source:
        source = self._sources.get(key)
        if source is None:
            source = self._sources[key] = _Source(earth_aligned)
        return source

    def take_obstacle_distance(self, msg: Message, now_ms: int) -> None:
        """File an OBSTACLE_DISTANCE (module docstring); raises
        :class:`ObstacleLayoutError` for a message without an increment or of another
        frame."""
        increment = float(msg.increment_f) or float(msg.increment)
        if not (math.isfinite(increment) and increment > 0):
            raise ObstacleLayoutError("OBSTACLE_DISTANCE without an increment")
        frame = int(msg.frame)
        if frame not in EARTH_FRAMES and frame != MAV_FRAME_BODY_FRD:
            raise ObstacleLayoutError(f"OBSTACLE_DISTANCE in frame {frame}, not one of "
                                      "MAV_FRAME_BODY_FRD, GLOBAL or LOCAL_NED")  # fmt: skip
        offset = float(msg.angle_offset)
        if not math.isfinite(offset):
            raise ObstacleLayoutError("OBSTACLE_DISTANCE with a non-finite angle_offset")
        distances = np.asarray(msg.distances, dtype=np.int64)
        max_cm = int(msg.max_distance)
        slots = np.flatnonzero(distances != UINT16_MAX).tolist()
        centres = [offset + slot * increment for slot in slots]
        arcs = [_arc_cells(c, increment) for c in centres]
        if slots and (slots[-1] - slots[0] + 1) * increment > 360.0:
            # Only slots that span more than a turn overlap; the per-message cost stays off
            # the common layouts.
            arcs = _nearest_only(arcs, centres)
        cells, values = [], []
        for slot, arc in zip(slots, arcs, strict=True):
            raw = int(distances[slot])
            metres = max_cm / 100.0 if raw > max_cm else raw / 100.0
            cells.append(arc)
            values.append(np.full(len(arc), metres))
        key = ("OBSTACLE_DISTANCE", msg.get_srcSystem(), msg.get_srcComponent(),
               int(msg.sensor_type), frame in EARTH_FRAMES)  # fmt: skip
        source = self._source(key, earth_aligned=frame in EARTH_FRAMES)
        if cells:
            source.write(np.concatenate(cells), np.concatenate(values), now_ms)

    def take_distance_sensor(self, msg: Message, now_ms: int) -> bool:
        """File a DISTANCE_SENSOR (module docstring); false for one that faces up, down or
        out of the plane."""
        facing = YAW_ORIENTATIONS.get(int(msg.orientation))
        if facing is None and int(msg.orientation) == ROTATION_CUSTOM:
            facing = _custom_facing_deg(msg.quaternion)
        if facing is None:
            return False
        key = ("DISTANCE_SENSOR", msg.get_srcSystem(), msg.get_srcComponent(), int(msg.id),
               int(msg.orientation))  # fmt: skip
        source = self._source(key, earth_aligned=False)
        reading, low, high = int(msg.current_distance), int(msg.min_distance), int(msg.max_distance)
        if reading == UINT16_MAX or reading < low or int(msg.signal_quality) == INVALID_SIGNAL:
            return True  # no reading: the sector keeps what it had until it expires
        metres = min(reading, high) / 100.0
        fov = math.degrees(float(msg.horizontal_fov))
        width = fov if math.isfinite(fov) and fov > 0 else NARROW_FOV_DEG
        arc = _arc_cells(facing, width)
        source.write(arc, np.full(len(arc), metres), now_ms)
        return True

    def view(self, yaw_rad: float, now_ms: int) -> BeamView:
        """The task's beams now, the vehicle heading ``yaw_rad`` (for earth-aligned data)."""
        lidar = self.lidar
        merged = np.full(CELLS, np.nan)
        stale_ms = self.stale_s * 1e3
        yaw_deg = math.degrees(yaw_rad)
        for source in self._sources.values():
            merged = np.fmin(merged, source.body_view(yaw_deg, now_ms, stale_ms))
        ranges = np.full(lidar.beams, np.nan)
        for beam, (ray, sector) in enumerate(zip(self._rays, self._sectors, strict=True)):
            for cells in (ray, sector):
                seen = merged[cells]
                if not np.all(np.isnan(seen)):
                    ranges[beam] = np.nanmin(seen)
                    break
        known = ~np.isnan(ranges)
        fill = float(np.min(ranges[known])) if known.any() else lidar.min_range_m
        ranges[~known] = fill
        clipped: Array = np.clip(ranges, lidar.min_range_m, lidar.max_range_m)
        unknown = float(np.mean(np.isnan(merged[self._fov_cells])))
        return BeamView(clipped, known, unknown)


def _custom_facing_deg(quaternion: Any) -> float | None:
    """The heading [deg] of a ROTATION_CUSTOM rangefinder's axis (its body-frame quaternion
    ``w, x, y, z``); ``None`` when it points more up or down than level."""
    q = np.asarray(quaternion, dtype=np.float64)
    if not (np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5):
        return None
    _, pitch, yaw = euler_from_quat(q / np.linalg.norm(q))
    if abs(pitch) > math.radians(45):
        return None
    return math.degrees(yaw)
