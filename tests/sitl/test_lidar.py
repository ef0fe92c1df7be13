"""The LIDAR model: the paper's beam layouts, clipping, noise, batching."""

import math

import numpy as np
import pytest

from autopilot.rotation import Quaternion, dcm_from_quat, quat_from_euler
from sitl.geometry import NumpyGeometry
from sitl.lidar import AERIAL_LIDAR, TERRESTRIAL_LIDAR, Lidar, LidarParams
from sitl.state import VehicleState
from sitl.world import load_world

LEVEL = np.eye(3)


def noiseless(params: LidarParams) -> LidarParams:
    return LidarParams(**{**params.__dict__, "noise_std_m": 0.0})


def lidar_in(world: str, params: LidarParams, seed: int = 0) -> Lidar:
    return Lidar(params, NumpyGeometry(load_world(world)), np.random.default_rng(seed))


def test_beam_layouts_are_the_papers() -> None:
    aerial = np.degrees(AERIAL_LIDAR.azimuths_rad)
    np.testing.assert_allclose(aerial, [-135 + 13.5 * (k + 0.5) for k in range(20)])
    assert (AERIAL_LIDAR.min_range_m, AERIAL_LIDAR.max_range_m) == (0.1, 10.0)
    terrestrial = np.degrees(TERRESTRIAL_LIDAR.azimuths_rad)
    np.testing.assert_allclose(terrestrial, [36.0 * k for k in range(10)])
    assert (TERRESTRIAL_LIDAR.min_range_m, TERRESTRIAL_LIDAR.max_range_m) == (0.12, 3.5)


def test_ranges_to_walls_and_cylinder_by_beam_direction() -> None:
    # Rover at (-1.5, 0) facing north in the 5 m arena; cylinder (0, 0.6) r 0.25 is not on
    # the forward beam's line, so forward sees the north wall, backward the south wall.
    lidar = lidar_in("terrestrial-train", noiseless(TERRESTRIAL_LIDAR))
    ranges = lidar.scan(np.array([[-1.5, 0.0, 0.0]]), LEVEL[None])[0]
    assert ranges[0] == pytest.approx(3.5)  # 4 m to the north wall: beyond max range
    assert ranges[5] == pytest.approx(1.0)  # 180°: the south wall at x = −2.5
    # Facing east (yaw +90°), beam 0 points east: the wall at y = +2.5 is 2.5 m away.
    east = dcm_from_quat(quat_from_euler(0, 0, math.pi / 2))
    assert lidar.scan(np.array([[-1.5, 0.0, 0.0]]), east[None])[0, 0] == pytest.approx(2.5)
    # Azimuth is clockwise-positive: facing north at y = 1.5, beam 2 (72°) looks right,
    # towards the east wall 1 m away; beam 8 (288° = −72°) looks left, across the arena
    # to the cylinder at (0.55, −0.35).
    ranges = lidar.scan(np.array([[0.0, 1.5, 0.0]]), LEVEL[None])[0]
    assert ranges[2] == pytest.approx(1.0 / math.sin(math.radians(72)))
    assert ranges[8] > 1.5
    # Facing east from (0, −1.5), the cylinder at (0, 0.6) r 0.25 is dead ahead.
    ranges = lidar.scan(np.array([[0.0, -1.5, 0.0]]), east[None])[0]
    assert ranges[0] == pytest.approx(2.1 - 0.25)


def test_clipping_to_min_and_max_range() -> None:
    lidar = lidar_in("aerial-train", noiseless(AERIAL_LIDAR))
    near_wall = lidar.scan(np.array([[4.95, 0.0, -1.0]]), LEVEL[None])[0]
    forwardmost = np.argmin(np.abs(AERIAL_LIDAR.azimuths_rad))
    assert near_wall[forwardmost] == pytest.approx(AERIAL_LIDAR.min_range_m)
    assert np.all(near_wall >= AERIAL_LIDAR.min_range_m)
    assert np.all(near_wall <= AERIAL_LIDAR.max_range_m)
    high = lidar.scan(np.array([[0.0, 0.0, -6.0]]), LEVEL[None])[0]  # above the walls
    np.testing.assert_array_equal(high, AERIAL_LIDAR.max_range_m)


def test_a_tilted_scan_sees_the_ground() -> None:
    lidar = lidar_in("aerial-unknown", noiseless(AERIAL_LIDAR))
    pitched_down = dcm_from_quat(quat_from_euler(0.0, -0.3, 0.0))  # nose down
    ranges = lidar.scan(np.array([[-4.0, 0.0, -0.5]]), pitched_down[None])[0]
    forwardmost = np.argmin(np.abs(AERIAL_LIDAR.azimuths_rad))
    slant = 0.5 / math.sin(0.3)
    beam_az = AERIAL_LIDAR.azimuths_rad[forwardmost]
    assert ranges[forwardmost] == pytest.approx(slant / math.cos(beam_az), rel=1e-3)


def test_noise_sigma_and_seeding() -> None:
    lidar = lidar_in("terrestrial-train", TERRESTRIAL_LIDAR, seed=1)
    exact = lidar_in("terrestrial-train", noiseless(TERRESTRIAL_LIDAR))
    pose = np.array([[-1.5, 0.0, 0.0]])
    truth = exact.scan(pose, LEVEL[None])[0]
    samples = lidar.scan(np.repeat(pose, 10_000, axis=0), np.repeat(LEVEL[None], 10_000, axis=0))
    returns = truth < TERRESTRIAL_LIDAR.max_range_m
    errors = samples[:, returns] - truth[returns]
    assert np.std(errors) == pytest.approx(TERRESTRIAL_LIDAR.noise_std_m, rel=0.1)
    assert abs(np.mean(errors)) < 1e-3
    np.testing.assert_array_equal(samples[:, ~returns], TERRESTRIAL_LIDAR.max_range_m)
    again = lidar_in("terrestrial-train", TERRESTRIAL_LIDAR, seed=1).scan(pose, LEVEL[None])
    other = lidar_in("terrestrial-train", TERRESTRIAL_LIDAR, seed=2).scan(pose, LEVEL[None])
    np.testing.assert_array_equal(again[0], samples[0])
    assert not np.array_equal(other[0], samples[0])


def random_attitude(rng: np.random.Generator) -> Quaternion:
    """Roll and pitch within ±0.2 rad, any yaw within ±3 rad (drawn in that order)."""
    roll, pitch = rng.uniform(-0.2, 0.2, 2)
    return quat_from_euler(roll, pitch, rng.uniform(-3, 3))


def test_batched_scan_equals_one_at_a_time() -> None:
    lidar = lidar_in("aerial-train", noiseless(AERIAL_LIDAR))
    rng = np.random.default_rng(3)
    positions = np.column_stack([rng.uniform(-4, 4, (32, 2)), -rng.uniform(0.5, 4, 32)])
    rotations = np.stack([dcm_from_quat(random_attitude(rng)) for _ in range(32)])
    batched = lidar.scan(positions, rotations)
    singles = np.stack(
        [lidar.scan(positions[i : i + 1], rotations[i : i + 1])[0] for i in range(32)]
    )
    np.testing.assert_array_equal(batched, singles)


def test_poll_runs_at_the_sensor_rate() -> None:
    lidar = lidar_in("aerial-train", AERIAL_LIDAR)
    scans = 0
    for step in range(500 * 4):  # 4 s at 500 Hz
        state = VehicleState(
            time_us=step * 2000,
            position_ned=np.array([0.0, 0.0, -1.0]),
            velocity_ned=np.zeros(3),
            quaternion=np.array([1.0, 0, 0, 0]),
            angular_velocity_frd=np.zeros(3),
            specific_force_frd=np.array([0, 0, -9.81]),
            on_ground=False,
        )
        scan = lidar.poll(state)
        if scan is not None:
            scans += 1
            assert scan.ranges_m.shape == (20,) and scan.time_us == state.time_us
    assert scans == 20  # 5 Hz


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="min_range_m"):
        LidarParams(min_range_m=5.0, max_range_m=3.0)
    with pytest.raises(ValueError, match="beams"):
        LidarParams(beams=0)


@pytest.mark.parametrize(
    ("world", "params"),
    [("aerial-train", AERIAL_LIDAR), ("terrestrial-unknown", TERRESTRIAL_LIDAR)],
)
def test_level_scan_equals_general_scan(world: str, params: LidarParams) -> None:
    lidar = lidar_in(world, noiseless(params))
    rng = np.random.default_rng(4)
    h = load_world(world).half_size
    positions = np.column_stack([rng.uniform(-h, h, (64, 2)), -rng.uniform(0.0, 4.0, 64)])
    yaws = rng.uniform(-np.pi, np.pi, 64)
    yaws[:4] = [0.0, np.pi / 2, np.pi, -np.pi / 2]
    rotations = np.stack([dcm_from_quat(quat_from_euler(0.0, 0.0, y)) for y in yaws])
    np.testing.assert_allclose(
        lidar.scan_level(positions, yaws), lidar.scan(positions, rotations), rtol=0, atol=1e-9
    )
    noisy = lidar_in(world, params, seed=5).scan_level(positions, yaws)
    again = lidar_in(world, params, seed=5).scan_level(positions, yaws)
    np.testing.assert_array_equal(noisy, again)
