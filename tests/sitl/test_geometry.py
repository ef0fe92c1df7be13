"""The numpy and pybullet geometry engines agree on the same worlds."""

from collections.abc import Iterator

import numpy as np
import pytest
from numpy.typing import NDArray

from sitl.geometry import BulletGeometry, NumpyGeometry
from sitl.world import load_world, parse_world, world_names

Engines = tuple[NumpyGeometry, BulletGeometry]

TOLERANCE_M = 1e-3
MAX_RANGE_M = 10.0


def random_free_rays(
    geometry: NumpyGeometry, n: int, seed: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Origins in free space anywhere in and above the arena, directions uniform on the
    sphere (so walls, tops, caps, edges and the ground all get hit)."""
    world, rng = geometry.world, np.random.default_rng(seed)
    h = world.half_size
    candidates = np.column_stack(
        [rng.uniform(-h, h, (4 * n, 2)), -rng.uniform(0.0, 1.2 * world.height, 4 * n)]
    )
    origins = candidates[geometry.clearance(candidates) > 0][:n]
    directions = rng.normal(size=(n, 3))
    return origins, directions / np.linalg.norm(directions, axis=1, keepdims=True)


@pytest.fixture(scope="module", params=world_names())
def engines(request: pytest.FixtureRequest) -> Iterator[Engines]:
    world = load_world(request.param)
    bullet = BulletGeometry(world)
    yield NumpyGeometry(world), bullet
    bullet.close()


def test_ten_thousand_random_rays_agree_to_a_millimetre(engines: Engines) -> None:
    numpy_engine, bullet_engine = engines
    origins, directions = random_free_rays(numpy_engine, 10_000, seed=0)
    ours = numpy_engine.cast_rays(origins, directions, MAX_RANGE_M)
    theirs = bullet_engine.cast_rays(origins, directions, MAX_RANGE_M)
    assert np.isfinite(ours).sum() > 5_000  # most rays hit something

    with np.errstate(invalid="ignore"):  # inf − inf where both miss
        differ = ~((np.isinf(ours) & np.isinf(theirs)) | (np.abs(ours - theirs) <= TOLERANCE_M))
    # The only disagreement allowed is a ray that grazes an edge: Bullet's triangle test
    # counts a touch within its epsilon that the exact test does not. Then Bullet's hit
    # point lies on our surface within the tolerance, and continuing along the ray does
    # not go deeper than the tolerance into our solid.
    for i in np.nonzero(differ)[0]:
        assert theirs[i] < ours[i], f"ray {i}: numpy {ours[i]} before bullet {theirs[i]}"
        touch = origins[i] + theirs[i] * directions[i]
        beyond = touch + 5 * TOLERANCE_M * directions[i]
        assert abs(numpy_engine.clearance(touch[None])[0]) <= TOLERANCE_M, f"ray {i}"
        assert numpy_engine.clearance(beyond[None])[0] >= -TOLERANCE_M, f"ray {i}"
    assert differ.sum() <= 10  # grazes are rare, not a hidden systematic error


def test_clearance_agrees_in_free_space(engines: Engines) -> None:
    numpy_engine, bullet_engine = engines
    points, _ = random_free_rays(numpy_engine, 100, seed=1)
    ours = numpy_engine.clearance(points)
    theirs = bullet_engine.clearance(points, search_radius=20.0)
    np.testing.assert_allclose(ours, theirs, atol=TOLERANCE_M)


def test_known_distances() -> None:
    world = load_world("aerial-unknown")  # one r = 1 m cylinder at the centre
    engine = NumpyGeometry(world)
    origins = np.array([[-3.0, 0.0, -1.0], [-3.0, 0.0, -1.0], [0.0, 0.0, -6.0], [3.0, 3.0, -1.0]])
    directions = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    np.testing.assert_allclose(
        engine.cast_rays(origins, directions, MAX_RANGE_M), [2.0, 2.0, 1.0, 1.0]
    )
    # Out of range is inf; a ray flying up and out over the walls finds nothing.
    far = engine.cast_rays(np.array([[-3.0, 0, -1]]), np.array([[1.0, 0, 0]]), 1.5)
    up = engine.cast_rays(np.array([[0.0, 3.0, -1]]), np.array([[0.0, 0, -1.0]]), 10.0)
    assert np.isinf(far[0]) and np.isinf(up[0])
    assert engine.clearance(np.array([[0.0, 3.0, -1.0]]))[0] == pytest.approx(1.0)  # ground
    assert engine.clearance(np.array([[0.0, 0.0, -1.0]]))[0] == pytest.approx(-1.0)  # inside


def test_rotated_box_is_rotated_the_same_way_in_both_engines() -> None:
    world = parse_world(
        """
        name = "rot"
        robot = "terrestrial"
        [arena]
        half_size = 2.5
        height = 0.5
        [spawn]
        clearance = 0.2
        min_start_goal = 1.0
        [[obstacle]]
        shape = "box"
        center = [0.0, 0.0]
        size = [1.6, 0.2]
        yaw = 0.5
        """
    )
    numpy_engine, bullet_engine = NumpyGeometry(world), BulletGeometry(world)
    try:
        # Along the box's long axis (yaw 0.5 rad from north) the hit is at 0.8 m from the
        # centre; a box mirrored the other way would be hit much nearer the origin.
        axis = np.array([np.cos(0.5), np.sin(0.5), 0.0])
        origin = np.array([[*(2.0 * axis[:2]), -0.25]])
        ours = numpy_engine.cast_rays(origin, -axis[None], 5.0)
        theirs = bullet_engine.cast_rays(origin, -axis[None], 5.0)
        np.testing.assert_allclose(ours, [1.2], atol=1e-9)
        np.testing.assert_allclose(theirs, [1.2], atol=TOLERANCE_M)
    finally:
        bullet_engine.close()


def test_horizontal_fans_agree_with_general_rays_and_bullet(engines: Engines) -> None:
    """The LIDAR fast path (:meth:`NumpyGeometry.cast_fans`): the general caster's answer
    to rounding, and pybullet's to a millimetre, from anywhere in and above the arena,
    including beams exactly parallel to the walls (handed to the general caster)."""
    numpy_engine, bullet_engine = engines
    origins, _ = random_free_rays(numpy_engine, 500, seed=2)
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, (len(origins), 16))
    angles[:50] = np.arange(16) * (np.pi / 2)  # along the walls' axes: cos or sin exactly 0
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=2)
    directions[:50] = np.round(directions[:50])
    fans = numpy_engine.cast_fans(origins, directions, MAX_RANGE_M)
    flat_origins = np.repeat(origins, 16, axis=0)
    flat = np.concatenate([directions, np.zeros((*directions.shape[:2], 1))], axis=2)
    general = numpy_engine.cast_rays(flat_origins, flat.reshape(-1, 3), MAX_RANGE_M)
    theirs = bullet_engine.cast_rays(flat_origins, flat.reshape(-1, 3), MAX_RANGE_M)
    ours = fans.reshape(-1)
    assert np.isfinite(ours).sum() > len(ours) // 2
    np.testing.assert_array_equal(np.isinf(ours), np.isinf(general))
    hit = np.isfinite(ours)
    np.testing.assert_allclose(ours[hit], general[hit], rtol=0, atol=1e-9)
    with np.errstate(invalid="ignore"):
        differ = ~((np.isinf(ours) & np.isinf(theirs)) | (np.abs(ours - theirs) <= TOLERANCE_M))
    assert differ.sum() <= 2  # grazes only, as for the general caster
