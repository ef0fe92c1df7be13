"""Worlds as data: the shipped arenas, parsing errors, procedural generation, spawning."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.world import (
    Box,
    Cylinder,
    Robot,
    WorldError,
    load_world,
    parse_world,
    procedural_world,
    world_names,
)
from tests.fuzzing import FUZZ, mutated

VALID = """
name = "t"
robot = "terrestrial"
[arena]
half_size = 2.5
height = 0.5
[spawn]
clearance = 0.4
min_start_goal = 1.0
[[obstacle]]
shape = "box"
center = [1.0, 1.0]
size = [0.5, 0.5]
"""


def test_the_paper_worlds_ship_in_both_protocols() -> None:
    assert world_names() == [
        "aerial-authors-train",
        "aerial-authors-unknown",
        "aerial-train",
        "aerial-unknown",
        "terrestrial-authors-train",
        "terrestrial-authors-train-turning",
        "terrestrial-authors-unknown",
        "terrestrial-train",
        "terrestrial-unknown",
    ]


def test_shipped_worlds_match_the_paper_geometry() -> None:
    train = load_world("aerial-train")
    assert train.half_size == 5.0 and train.robot == "aerial"
    assert sorted((c.x, c.y, c.radius) for c in train.cylinders) == [
        (-2.0, -2.0, 0.6),
        (-2.0, 2.0, 0.6),
        (2.0, -2.0, 0.6),
        (2.0, 2.0, 0.6),
    ]
    assert all(c.height == train.height for c in train.cylinders)
    unknown = load_world("aerial-unknown")
    assert [(c.x, c.y, c.radius) for c in unknown.cylinders] == [(0.0, 0.0, 1.0)]
    ground_train = load_world("terrestrial-train")
    assert ground_train.half_size == 2.5
    assert {(c.x, c.y) for c in ground_train.cylinders} == {(0, 0.6), (-0.55, -0.35), (0.55, -0.35)}
    boxes = load_world("terrestrial-unknown").boxes
    assert {(b.x, b.y, 2 * b.half_x, 2 * b.half_y) for b in boxes} == {
        (sx, sy, 0.5, 0.5) for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)
    }


@pytest.mark.parametrize(
    ("edit", "field", "reason"),
    [
        (('robot = "terrestrial"', 'robot = "boat"'), "robot", "must be one of"),
        (("half_size = 2.5", "half_size = -1"), "arena.half_size", "must be positive"),
        (("height = 0.5", 'height = "tall"'), "arena.height", "expected a number"),
        (('shape = "box"', 'shape = "cone"'), "obstacle[0].shape", "must be 'cylinder' or 'box'"),
        (("center = [1.0, 1.0]", "center = [1.0]"), "obstacle[0].center", "two finite numbers"),
        (("center = [1.0, 1.0]", "center = [9.0, 1.0]"), "obstacle[0].center", "outside the arena"),
        (("size = [0.5, 0.5]", "size = [0.5, 0.5]\nradius = 1"), "obstacle[0].radius", "unknown"),
        (("min_start_goal = 1.0\n", ""), "spawn.min_start_goal", "missing"),
        (("[arena]", "colour = 1\n[arena]"), "colour", "unknown field"),
        (
            ("min_start_goal = 1.0", "min_start_goal = 1.0\ngoals = [[0.0, 0.0]]"),
            "spawn.goals",
            "needs a fixed [spawn.start]",
        ),
        (
            ("min_start_goal = 1.0", "min_start_goal = 1.0\nstart = { position = [3.0, 0.0] }"),
            "spawn.start.position",
            "outside the arena",
        ),
        (
            ("min_start_goal = 1.0", "min_start_goal = 1.0\nstart = { position = [1.0, 1.0] }"),
            "spawn.start.position",
            "inside an obstacle",
        ),
        (
            (
                "min_start_goal = 1.0",
                "min_start_goal = 1.0\nstart = { position = [0.0, 0.0] }\n"
                "goals = [[0.0, 0.5], [0.0, 2.6]]",
            ),
            "spawn.goals[1].goal",
            "outside the arena",
        ),
        (
            (
                "min_start_goal = 1.0",
                "min_start_goal = 1.0\nstart = { position = [0.0, 0.0] }\n"
                "goals = [[0.0, 0.5]]\ngoal_region = [{ north = [0, 1], east = [0, 1] }]",
            ),
            "spawn.goal_region",
            "one goal rule per world",
        ),
        (
            (
                "min_start_goal = 1.0",
                "min_start_goal = 1.0\nstart = { position = [0.0, 0.0] }\n"
                "goal_region = [{ north = [1, 0], east = [0, 1] }]",
            ),
            "spawn.goal_region[0].north",
            "low <= high",
        ),
        (
            (
                "min_start_goal = 1.0",
                "min_start_goal = 1.0\nstart = { position = [0.0, 0.0] }\n"
                "goal_grid = { north = [0, 1], east = [0, 1], altitude = [0.5, 1], step = 0.1, "
                "obstacle_box = 1, start_box = 0.6, previous_goal_box = 1 }",
            ),
            "spawn.goal_grid.altitude",
            "for aerial worlds",
        ),
    ],
)
def test_malformed_world_names_file_field_and_reason(
    edit: tuple[str, str], field: str, reason: str
) -> None:
    text = VALID.replace(*edit)
    with pytest.raises(WorldError) as info:
        parse_world(text, "bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: ")
    assert field in message and reason in message


GRID_WORLD = """
name = "g"
robot = "aerial"
[arena]
half_size = 4.9
height = 5.0
[spawn]
clearance = 1.0
min_start_goal = 1.0
altitude = [0.5, 4.0]
start = { position = [0.0, 0.0], yaw = 0.0, altitude = 2.5 }
[spawn.goal_grid]
north = [0.0, 3.9]
east = [-3.9, 4.0]
altitude = [0.5, 3.9]
step = 0.1
obstacle_box = 1.0
start_box = 0.6
previous_goal_box = 1.0
[[obstacle]]
shape = "cylinder"
center = [2.0, 2.0]
radius = 0.6
"""
LIST_WORLD = VALID.replace(
    "min_start_goal = 1.0", "min_start_goal = 1.0\nstart = { position = [-1.5, -1.5] }"
)


@pytest.mark.parametrize(
    ("text", "edit", "field", "reason"),
    [
        (VALID, ("clearance = 0.4", "clearance = -1"), "spawn.clearance", "at least 0"),
        (VALID, ("half_size = 2.5", "half_size = 1e6"), "arena.half_size", "at most 25"),
        (VALID, ("center = [1.0, 1.0]", "center = [true, 1.0]"), "center", "two finite"),
        (VALID, ("min_start_goal = 1.0", "min_start_goal = 6.5"), "min_start_goal",
         "free space too small"),
        (VALID, ("min_start_goal = 1.0", "min_start_goal = 5.7"), "min_start_goal",
         "none of 1000 drawn start/goal pairs"),
        (VALID, ("clearance = 0.4", "clearance = 2.6"), "spawn.clearance", "no free space"),
        (LIST_WORLD, ("min_start_goal = 1.0", "min_start_goal = 1.0\ngoals = [[1.0, 1.1]]"),
         "spawn.goals[0]", "inside an obstacle"),
        (LIST_WORLD, ("min_start_goal = 1.0", "min_start_goal = 1.0\n"
                      "goal_region = [{ north = [0.9, 1.1], east = [0.9, 1.1] }]"),
         "spawn.goal_region[0]", "inside obstacles"),
        (GRID_WORLD, ("obstacle_box = 1.0", "obstacle_box = -0.5"), "obstacle_box", "at least 0"),
        (GRID_WORLD, ("start_box = 0.6", "start_box = -1"), "start_box", "at least 0"),
        (GRID_WORLD, ("step = 0.1", "step = 1e-9"), "goal_grid.step", "over 10000 values"),
        (GRID_WORLD, ("step = 0.1", "step = 5e-324"), "goal_grid.step", "over 10000 values"),
        (GRID_WORLD, ("start_box = 0.6", "start_box = 9"), "goal_grid", "every point"),
        (GRID_WORLD, ("previous_goal_box = 1.0", "previous_goal_box = 4.5"), "goal_grid",
         "no other lies outside previous_goal_box"),
        (GRID_WORLD, ("altitude = 2.5", "altitude = 7"), "spawn.start.altitude", "below"),
        (GRID_WORLD, ("yaw = 0.0", "yaw = nan"), "spawn.start.yaw", "finite"),
    ],
)  # fmt: skip
def test_world_values_must_mean_what_they_say(
    text: str, edit: tuple[str, str], field: str, reason: str
) -> None:
    assert edit[0] in text
    with pytest.raises(WorldError) as info:
        parse_world(text.replace(*edit, 1), "bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: ") and field in message and reason in message, message
    parse_world(text, "good.toml")  # the file as it was is fine


def test_invalid_toml_and_infeasible_worlds_are_rejected() -> None:
    with pytest.raises(WorldError, match=r"bad\.toml: not valid TOML"):
        parse_world("name = ", "bad.toml")
    crowded = VALID.replace("size = [0.5, 0.5]", "size = [4.9, 4.9]").replace(
        "center = [1.0, 1.0]", "center = [0.0, 0.0]"
    )
    with pytest.raises(WorldError, match="no free space"):
        parse_world(crowded, "crowded.toml")


def test_load_world_by_path_and_unknown_name(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(VALID)
    assert load_world(path).boxes == (Box(1.0, 1.0, 0.25, 0.25, 0.0, 0.5),)
    with pytest.raises(WorldError, match="no world named 'nowhere'"):
        load_world("nowhere")


@pytest.mark.parametrize("name", world_names())
def test_world_file_round_trips(name: str) -> None:
    world = load_world(name)
    assert parse_world(world.to_toml()) == world


@pytest.mark.parametrize("name", world_names())
def test_sampled_starts_and_goals_obey_the_spawn_rules(name: str) -> None:
    world = load_world(name)
    rng = np.random.default_rng(0)
    for _ in range(200):
        start, goal = world.sample_start_goal(rng)
        for point in (start, goal):
            assert world.clearance_xy(point[:2]) >= world.spawn.clearance
            if world.spawn.altitude is None:
                assert point[2] == 0.0
            else:
                low, high = world.spawn.altitude
                assert low <= -point[2] <= high
        assert np.linalg.norm(goal - start) >= world.spawn.min_start_goal


def test_sampling_is_seeded() -> None:
    world = load_world("aerial-train")
    first = [world.sample_start_goal(np.random.default_rng(7)) for _ in range(2)]
    assert np.array_equal(first[0][0], first[1][0]) and np.array_equal(first[0][1], first[1][1])
    other = world.sample_start_goal(np.random.default_rng(8))
    assert not np.array_equal(first[0][0], other[0])


def test_clearance_of_cylinder_box_and_walls() -> None:
    world = parse_world(
        VALID + '[[obstacle]]\nshape = "cylinder"\ncenter = [-1.0, -1.0]\nradius = 0.5\n'
    )
    assert world.clearance_xy(np.array([-1.0, 0.0])) == pytest.approx(0.5)  # cylinder
    assert world.clearance_xy(np.array([1.0, 0.5])) == pytest.approx(0.25)  # box face
    assert world.clearance_xy(np.array([0.0, 2.0])) == pytest.approx(0.5)  # wall
    assert world.clearance_xy(np.array([1.0, 1.0])) == pytest.approx(-0.25)  # inside box


@pytest.mark.parametrize("robot", ["aerial", "terrestrial"])
def test_procedural_worlds_are_seeded_varied_and_feasible(robot: Robot) -> None:
    worlds = [procedural_world(seed, robot) for seed in range(20)]
    assert procedural_world(3, robot) == worlds[3]
    layouts = {w.obstacles for w in worlds}
    assert len(layouts) == 20
    kinds = {type(o) for w in worlds for o in w.obstacles}
    assert kinds == {Cylinder, Box}
    rng = np.random.default_rng(0)
    for world in worlds:
        world.check_feasible()
        start, goal = world.sample_start_goal(rng)
        assert np.linalg.norm(goal - start) >= world.spawn.min_start_goal
        assert parse_world(world.to_toml()) == world


def test_spawn_region_is_one_connected_piece() -> None:
    # A wall of boxes splits the arena; only the larger side may host starts and goals.
    splitter = "".join(
        f'[[obstacle]]\nshape = "box"\ncenter = [0.8, {y}]\nsize = [0.2, 0.6]\n'
        for y in (-2.2, -1.6, -1.0, -0.4, 0.2, 0.8, 1.4, 2.0)
    )
    world = parse_world(VALID.split("[[obstacle]]")[0] + splitter)
    region = world.spawn_region
    assert len(region) > 0
    assert np.all(region[:, 0] < 0.8)


@pytest.mark.parametrize("name", world_names())
def test_is_clear_agrees_with_the_exact_clearance(name: str) -> None:
    world = load_world(name)
    rng = np.random.default_rng(5)
    h = world.half_size
    points = rng.uniform(-h - 0.2, h + 0.2, size=(5000, 2))
    for radius in (0.105, 0.3):
        exact = world.clearance_xy(points) >= radius
        fast = [world.is_clear(float(x), float(y), radius) for x, y in points]
        np.testing.assert_array_equal(fast, exact)


# ---------------------------------------------------------------------------- fuzz

FUZZ_WORLDS = {
    name: load_world(name).to_toml()
    for name in ("terrestrial-train", "terrestrial-authors-train", "aerial-authors-unknown")
}
"""A drawn world, a listed goal rule and a goal grid (the aerial arenas' free-space grids
are four times the terrestrial ones', so one aerial world keeps the budget)."""


@FUZZ
@given(st.data())
def test_fuzz_mutated_world_files_load_or_are_refused(data: st.DataObject) -> None:
    """A mutated world file is refused (WorldError), or it is a world episodes start in."""
    text = data.draw(mutated(data.draw(st.sampled_from(sorted(FUZZ_WORLDS.values())))))
    try:
        world = parse_world(text, "fuzz.toml")
    except WorldError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    start, goal, yaw = world.sample_episode(np.random.default_rng(0))
    assert world.point_problem(*start[:2]) is None and np.isfinite(yaw)
    assert np.all(np.isfinite(goal))
