"""The obstacle map: OBSTACLE_DISTANCE in any layout and DISTANCE_SENSOR rangefinders as the
task's beams, each case with its expectation worked out by hand from the layout.

A beam reads the reading its ray runs in, or without one the nearest in its sector. Beam
bearings and sectors used below: the aerial task's beam k looks at −128.25° + 13.5°·k and owns
±6.75° around it (beam 9: [−13.5°, 0°), beam 10: [0°, 13.5°), beam 16: [81°, 94.5°),
beam 17: [94.5°, 108°)); the terrestrial task's beam k looks at 36°·k, ±18°; the authors'
terrestrial beam k at −39.09°·k (counter-clockwise), ±18° (360° / 10 beams), less what lies
nearer beam 0 for beam 9 (at 8.2°) and the reverse.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.link import Message, mavlink
from mission.obstacles import ObstacleLayoutError, ObstacleMap
from policy.tasks import AERIAL, AUTHORS_AERIAL, AUTHORS_TERRESTRIAL, TERRESTRIAL

UNKNOWN = 0xFFFF
BODY = mavlink.MAV_FRAME_BODY_FRD


def _wire(msg: Message, component: int = 1) -> Message:
    """Pack and parse a message as the controller receives it."""
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=component)
    return codec.parse_char(msg.pack(codec))


def obstacle_distance(
    slots: dict[int, int],
    *,
    increment: int = 5,
    increment_f: float = 0.0,
    offset: float = 0.0,
    frame: int = BODY,
    fill: int = UNKNOWN,
    max_cm: int = 1000,
    sensor: int = mavlink.MAV_DISTANCE_SENSOR_LASER,
    component: int = 1,
) -> Message:
    distances = [fill] * 72
    for slot, value in slots.items():
        distances[slot] = value
    return _wire(
        mavlink.MAVLink_obstacle_distance_message(
            0, sensor, distances, increment, 10, max_cm, increment_f, offset, frame
        ),
        component,
    )


def distance_sensor(
    reading_cm: int,
    orientation: int,
    fov_rad: float = 0.0,
    *,
    sensor_id: int = 0,
    min_cm: int = 20,
    max_cm: int = 400,
    covariance: int = 255,
    quaternion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    quality: int = 0,
) -> Message:
    return _wire(
        mavlink.MAVLink_distance_sensor_message(
            0, min_cm, max_cm, reading_cm, mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND, sensor_id,
            orientation, covariance, fov_rad, 0.0, list(quaternion), quality,
        )
    )  # fmt: skip


def test_integer_increment_in_the_body_frame() -> None:
    """72 × 5° (PX4's map): slot 18 spans [87.5°, 92.5°) and holds beam 16's ray (87.75°);
    slot 0 spans [−2.5°, 2.5°), between the rays of beams 9 (−6.75°, slot 71) and 10
    (6.75°, slot 1), so with those slots read no beam sees it."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 200, 18: 350}, fill=500), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    expected = np.full(20, 5.0)
    expected[16] = 3.5
    np.testing.assert_allclose(view.ranges_m, expected)
    assert view.known.all() and view.unknown_fraction == 0.0


def test_a_beam_whose_ray_meets_no_reading_reads_its_sector() -> None:
    """Slot 0 alone ([−2.5°, 2.5°)): the rays of beams 9 and 10 meet nothing, so each reads
    the nearest reading in its sector ([−13.5°, 0°) and [0°, 13.5°)), slot 0's 2 m."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 200}), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert np.flatnonzero(view.known).tolist() == [9, 10]
    np.testing.assert_allclose(view.ranges_m[[9, 10]], 2.0)


def test_a_post_beside_a_beam_is_not_on_it() -> None:
    """The terrestrial task's beam 0 looks straight ahead and its sector is ±18°; a post 15°
    to the right, in PX4's slot 3 ([12.5°, 17.5°)), with open space (3.5 m) in every other
    slot, leaves beam 0 reading its own slot's open space: the task's LIDAR ray would pass
    the post by. Beam 1's ray (36°) lies in slot 7, also open."""
    grid = ObstacleMap(TERRESTRIAL.lidar)
    grid.take(obstacle_distance({3: 40}, fill=351, max_cm=350), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    np.testing.assert_allclose(view.ranges_m, 3.5)
    assert view.known.all()


def test_increment_f_overrides_the_integer_increment() -> None:
    """increment_f 2.5 (increment 10 ignored): slot 36 looks at 90°, spans [88.75°,
    91.25°): beam 16 only. The map's 0.5° cells it touches span [88.5°, 91.5°)."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({36: 120}, increment=10, increment_f=2.5), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert view.known.tolist() == [k == 16 for k in range(20)]
    assert view.ranges_m[16] == pytest.approx(1.2)
    # Unknown beams read the nearest known range; 3° of the 270° field of view are known.
    np.testing.assert_allclose(view.ranges_m, 1.2)
    assert view.unknown_fraction == pytest.approx(1 - 3 / 270)


def test_angle_offset() -> None:
    """Offset −45°, increment 15: slot 3 looks at 0°, [−7.5°, 7.5°): beams 9 and 10; slot
    0 at −45°, [−52.5°, −37.5°): beams 6 ([−54°, −40.5°)) and 7 ([−40.5°, −27°))."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 300, 3: 150}, increment=15, offset=-45.0), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert np.flatnonzero(view.known).tolist() == [6, 7, 9, 10]
    np.testing.assert_allclose(view.ranges_m[[6, 7, 9, 10]], [3.0, 3.0, 1.5, 1.5])


@pytest.mark.parametrize("frame", [mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_LOCAL_NED])
def test_earth_aligned_frames_turn_with_the_heading(frame: int) -> None:
    """North-aligned sectors: slot 18 (east, 90°) seen by a vehicle heading east is straight
    ahead (beams 9, 10); heading north it is at 90° (beam 16); heading south-west (225°)
    it is at −135° (beam 0's [−135°, −121.5°))."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({18: 250}, frame=frame), now_ms=0)
    east = grid.view(math.radians(90), now_ms=0)
    assert np.flatnonzero(east.known).tolist() == [9, 10]
    north = grid.view(0.0, now_ms=0)
    assert np.flatnonzero(north.known).tolist() == [16]
    south_west = grid.view(math.radians(225), now_ms=0)
    assert np.flatnonzero(south_west.known).tolist() == [0]
    assert south_west.ranges_m[0] == pytest.approx(2.5)


def test_a_message_without_the_frame_extension_is_north_aligned() -> None:
    """MAVLink 1 framing drops the extensions: increment_f 0, angle_offset 0 and frame 0,
    MAV_FRAME_GLOBAL, which the message's definition names as the default."""
    msg = obstacle_distance({18: 250}, frame=mavlink.MAV_FRAME_GLOBAL)
    assert msg.frame == 0 and msg.increment_f == 0.0
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(msg, now_ms=0)
    assert np.flatnonzero(grid.view(math.radians(90), now_ms=0).known).tolist() == [9, 10]


def test_unknown_keeps_the_sector_and_a_newer_reading_replaces_it() -> None:
    """Within one source: UINT16_MAX leaves what the sector held; a newer reading replaces
    the older one even when it is farther (newest per sector, not nearest)."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 300}), now_ms=0)
    grid.take(obstacle_distance({}), now_ms=100)
    assert grid.view(0.0, now_ms=100).ranges_m[10] == pytest.approx(3.0)
    grid.take(obstacle_distance({0: 450}), now_ms=200)
    assert grid.view(0.0, now_ms=200).ranges_m[10] == pytest.approx(4.5)


def test_out_of_range_and_touching() -> None:
    """max_distance + 1 (and above, but for UINT16_MAX): nothing within max_distance, which
    is what the beam then reads (4 m here, inside the task's 10 m); 0 is a return at the
    sensor, clipped to the task LIDAR's 0.1 m."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 401, 18: 0}, max_cm=400), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert view.ranges_m[10] == pytest.approx(4.0)
    assert view.ranges_m[16] == pytest.approx(AERIAL.lidar.min_range_m)
    assert view.known[[9, 10, 16]].all()


def test_sensors_are_merged_nearest_first() -> None:
    """Two sensors (another sensor_type, another component) over the same sector: the
    nearest reading; each keeps its own newest, so the nearer one's update counts."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance({0: 300}), now_ms=0)
    grid.take(obstacle_distance({0: 180}, sensor=mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND), now_ms=0)
    grid.take(obstacle_distance({0: 250}, component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER), 0)
    assert grid.view(0.0, now_ms=0).ranges_m[10] == pytest.approx(1.8)
    grid.take(obstacle_distance({0: 400}, sensor=mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND), now_ms=50)
    assert grid.view(0.0, now_ms=50).ranges_m[10] == pytest.approx(2.5)


def test_stale_sectors_expire() -> None:
    """A reading stands for stale_s of vehicle time (1 s), then its sector is unknown."""
    grid = ObstacleMap(AERIAL.lidar, stale_s=1.0)
    grid.take(obstacle_distance({}, fill=500), now_ms=0)
    assert grid.view(0.0, now_ms=1000).unknown_fraction == 0.0
    later = grid.view(0.0, now_ms=1001)
    assert later.unknown_fraction == 1.0 and not later.known.any()
    # No reading at all: every beam at the task's minimum range, nothing known.
    np.testing.assert_allclose(later.ranges_m, AERIAL.lidar.min_range_m)
    assert later.nearest_known_m == math.inf


def test_a_message_without_an_increment_or_in_another_frame_is_refused() -> None:
    grid = ObstacleMap(AERIAL.lidar)
    with pytest.raises(ObstacleLayoutError, match="without an increment"):
        grid.take(obstacle_distance({0: 100}, increment=0), now_ms=0)
    with pytest.raises(ObstacleLayoutError, match="frame 8"):
        grid.take(obstacle_distance({0: 100}, frame=mavlink.MAV_FRAME_BODY_NED), now_ms=0)


def test_distance_sensor_orientation_and_field_of_view() -> None:
    """YAW_90 faces right; 0.5 rad (28.65°) spans [75.68°, 104.32°]: beams 15 ([67.5°,
    81°)), 16 and 17."""
    grid = ObstacleMap(AERIAL.lidar)
    assert grid.take(distance_sensor(150, mavlink.MAV_SENSOR_ROTATION_YAW_90, 0.5), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert np.flatnonzero(view.known).tolist() == [15, 16, 17]
    assert view.ranges_m[16] == pytest.approx(1.5)


def test_distance_sensor_limits_and_what_is_left_out() -> None:
    """Below min_distance: discarded (PX4); at max_distance or beyond: nothing within it;
    an invalid signal: discarded; facing down or up: not in the plane; covariance: not
    used."""
    forward = mavlink.MAV_SENSOR_ROTATION_NONE
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(distance_sensor(10, forward, 0.2), now_ms=0)
    assert not grid.view(0.0, now_ms=0).known.any()
    grid.take(distance_sensor(90, forward, 0.2, quality=1), now_ms=0)
    assert not grid.view(0.0, now_ms=0).known.any()
    grid.take(distance_sensor(400, forward, 0.2), now_ms=0)
    assert grid.view(0.0, now_ms=0).ranges_m[10] == pytest.approx(4.0)
    assert not grid.take(distance_sensor(50, mavlink.MAV_SENSOR_ROTATION_PITCH_270), now_ms=0)
    assert not grid.take(distance_sensor(50, mavlink.MAV_SENSOR_ROTATION_PITCH_90), now_ms=0)
    a, b = ObstacleMap(AERIAL.lidar), ObstacleMap(AERIAL.lidar)
    a.take(distance_sensor(120, forward, 0.2, covariance=1), now_ms=0)
    b.take(distance_sensor(120, forward, 0.2, covariance=200), now_ms=0)
    np.testing.assert_array_equal(a.view(0.0, 0).ranges_m, b.view(0.0, 0).ranges_m)


def test_distance_sensor_custom_orientation() -> None:
    """ROTATION_CUSTOM faces its quaternion's heading: yaw 90° (w = x... = cos 45°, z = sin
    45°) is the right-facing sensor; one pitched up 90° is out of the plane."""
    half = math.sqrt(0.5)
    grid = ObstacleMap(AERIAL.lidar)
    custom = mavlink.MAV_SENSOR_ROTATION_CUSTOM
    assert grid.take(distance_sensor(200, custom, 0.1, quaternion=(half, 0, 0, half)), 0)
    assert np.flatnonzero(grid.view(0.0, 0).known).tolist() == [16]
    assert not grid.take(distance_sensor(200, custom, 0.1, quaternion=(half, 0, half, 0)), 0)


def test_counter_clockwise_beams() -> None:
    """The authors' terrestrial beams run counter-clockwise: beam 1 looks at −39.09°
    (320.91°), its sector [−57.09°, −21.09°); an obstacle there is beam 1's."""
    spacing = math.degrees(AUTHORS_TERRESTRIAL.lidar.spacing_rad)
    assert spacing == pytest.approx(-39.09, abs=0.01)
    grid = ObstacleMap(AUTHORS_TERRESTRIAL.lidar)
    # 72 × 5° body frame: slot 64 looks at 320°, [317.5°, 322.5°).
    grid.take(obstacle_distance({64: 80}, fill=300, max_cm=350), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert view.ranges_m[1] == pytest.approx(0.8)
    assert np.all(np.delete(view.ranges_m, 1) == pytest.approx(3.0))


def test_the_task_layout_reads_each_beam_from_its_slot() -> None:
    """The SITL's own layout (the beams in OBSTACLE_DISTANCE's slots, a counter-clockwise
    protocol written backwards): each beam reads exactly its slot, the authors' terrestrial
    beams too, whose ten 39.09° slots overlap where the turn closes (beam 9, at 8.2°, would
    otherwise read beam 0's nearer 0.5 m)."""
    from autopilot.hardware import LidarScan
    from autopilot.mavlink.telemetry.sensors import obstacle_distance_layout

    for spec in (AERIAL, TERRESTRIAL, AUTHORS_AERIAL, AUTHORS_TERRESTRIAL):
        ranges = np.linspace(0.5, 3.0, spec.lidar.beams)
        layout = obstacle_distance_layout(
            LidarScan(0, spec.lidar.azimuths_rad, ranges, spec.lidar.min_range_m, 10.0)
        )
        slots = {slot: round(ranges[beam] * 100) for slot, beam in enumerate(layout.beams)}
        grid = ObstacleMap(spec.lidar)
        grid.take(
            obstacle_distance(slots, increment=0, increment_f=layout.increment_deg,
                              offset=layout.offset_deg),
            now_ms=0,
        )  # fmt: skip
        np.testing.assert_allclose(grid.view(0.0, 0).ranges_m, ranges, atol=0.005)


# --- real layouts ---------------------------------------------------------------------


def test_px4_collision_prevention_map() -> None:
    """PX4's collision prevention keeps (and publishes as obstacle_distance_fused) 72 bins of
    5° in the body frame: a wall 2 m ahead over ±20° (slots 68–71 and 0–4) and open space
    elsewhere (max_distance + 1): beams 8–11 ([−27°, 27°)) read 2 m, the rest the 10 m
    maximum."""
    slots = {s: 200 for s in [68, 69, 70, 71, 0, 1, 2, 3, 4]}
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(obstacle_distance(slots, fill=1001, max_cm=1000), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    expected = np.full(20, 10.0)
    expected[8:12] = 2.0
    np.testing.assert_allclose(view.ranges_m, expected)


def test_six_ultrasonic_sensors_in_one_message() -> None:
    """PX4's forum recipe for six ultrasonic sensors 60° apart: increment 10, angle_offset
    −5, each sensor in every sixth slot, UINT16_MAX between. Slot 6k looks at 60°·k − 5°
    and spans 10°, [60°·k − 10°, 60°·k): the terrestrial task's beams are each 36° wide,
    so only the beams a sensor's 10° fall in know anything, and five sixths of the field
    of view are unknown."""
    grid = ObstacleMap(TERRESTRIAL.lidar)
    grid.take(
        obstacle_distance({6 * k: 100 + 20 * k for k in range(6)}, increment=10, offset=-5.0,
                          max_cm=350),
        now_ms=0,
    )  # fmt: skip
    view = grid.view(0.0, now_ms=0)
    # Beam 0 [−18°, 18°) has sensor 0; sensor 1 at [50°, 60°) is beam 1's [18°, 54°) and
    # beam 2's [54°, 90°); sensors 2, 3, 5 fall in beams 3, 5, 8; sensor 4 [230°, 240°)
    # in beams 6 and 7; beams 4 [126°, 162°) and 9 [306°, 342°) have none.
    assert np.flatnonzero(view.known).tolist() == [0, 1, 2, 3, 5, 6, 7, 8]
    assert view.ranges_m[0] == pytest.approx(1.0) and view.ranges_m[1] == pytest.approx(1.2)
    assert view.unknown_fraction == pytest.approx(1 - 60 / 360)


def test_forward_depth_camera_with_a_fine_increment() -> None:
    """A depth camera's companion script (RealSense D4xx for ArduPilot/PX4): 72 slots of
    increment_f = 87° / 72 across its horizontal field of view from angle_offset −43.5°,
    body frame. The aerial task's beams 6–13 ([−54°, 54°)) see it; the camera's 87° cover
    a third of the 270° field of view."""
    increment = 87.0 / 72
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(
        obstacle_distance({s: 300 for s in range(72)}, increment=0, increment_f=increment,
                          offset=-43.5),
        now_ms=0,
    )  # fmt: skip
    view = grid.view(0.0, now_ms=0)
    assert np.flatnonzero(view.known).tolist() == [6, 7, 8, 9, 10, 11, 12, 13]
    # Slot k is centred on −43.5° + 1.208°·k: slot 0's arc starts at −44.10°, slot 71's
    # ends at 42.90°; the 0.5° cells they touch span [−44.5°, 43°), 87.5°.
    assert view.unknown_fraction == pytest.approx(1 - 87.5 / 270)


def test_ring_of_eight_rangefinders() -> None:
    """Eight DISTANCE_SENSORs facing MAV_SENSOR_ROTATION_NONE, YAW_45 … YAW_315, 45° each
    (a TeraRanger Tower-like ring): the whole circle is known; each task beam reads the
    rangefinder whose cone its ray runs in."""
    grid = ObstacleMap(TERRESTRIAL.lidar)
    for k in range(8):
        grid.take(distance_sensor(100 + 10 * k, k, math.radians(45), sensor_id=k), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert view.unknown_fraction == 0.0
    # Beam 1's ray (36°) runs in sensor 1's cone ([22.5°, 67.5°)), although its sector
    # [18°, 54°) also meets sensor 0's ([−22.5°, 22.5°)) nearer 1.0 m.
    assert view.ranges_m[1] == pytest.approx(1.1)
    # Beam 5's ray (180°) runs in sensor 4's cone ([157.5°, 202.5°)).
    assert view.ranges_m[5] == pytest.approx(1.4)


def test_single_forward_rangefinder_leaves_the_field_of_view_unknown() -> None:
    """PX4's collision prevention page's out-of-the-box sensor is one forward-facing IR
    rangefinder: with an unknown field of view (0) it covers 1°, and nearly all of the
    aerial task's 270° stays unknown."""
    grid = ObstacleMap(AERIAL.lidar)
    grid.take(distance_sensor(300, mavlink.MAV_SENSOR_ROTATION_NONE), now_ms=0)
    view = grid.view(0.0, now_ms=0)
    assert view.unknown_fraction == pytest.approx(1 - 1 / 270)
    assert "beams [0, 1," in view.describe_unknown()
