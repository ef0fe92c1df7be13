"""Worlds as data: arenas, obstacles and the rules for sampling starts and goals.

A world is a square arena with walls at ±``half_size`` in x (north) and y (east), vertical
extruded obstacles (cylinders and yaw-rotated boxes) standing on the ground (NED z = 0,
so an obstacle of height h spans z ∈ [−h, 0]), and spawn rules. The four worlds of the
paper ship as TOML files in ``sitl/worlds/``; :func:`procedural_world` generates seeded
random ones. :mod:`sitl.world.model` holds :class:`World` and its parts,
:mod:`sitl.world.files` the file format below and the shipped worlds,
:mod:`sitl.world.procedural` the random ones.

The schema of a world file (all lengths in metres)::

    name = "aerial-train"
    robot = "aerial"                 # "aerial" or "terrestrial"
    description = "…"

    [arena]
    half_size = 5.0                  # walls at ±half_size
    height = 5.0                     # wall height

    [spawn]
    clearance = 1.0                  # starts/goals this far from obstacles and walls
    min_start_goal = 3.0             # start-goal distance at least this
    altitude = [0.5, 4.0]            # aerial only: start and goal heights above ground

Starts and goals are drawn in free space (the rules above) unless the spawn table fixes
them, as the paper authors' worlds do (see ``docs/worlds.md``)::

    [spawn.start]                    # every episode starts here
    position = [1.6, -1.6]           # north, east [m]
    yaw = -4.0                       # [rad]
    altitude = 2.5                   # aerial only [m]

    goals = [[0.5, -1.0], [0.0, -0.8]]   # each episode's goal: one of these, uniformly; or
    [[spawn.goal_region]]                # a region, uniformly, then a uniform point in it; or
    north = [-1.9, 1.9]
    east = [1.5, 1.9]
    [spawn.goal_grid]                    # a point of a grid, drawn again while excluded
    north = [0.0, 3.9]
    east = [-3.9, 4.0]
    altitude = [0.5, 3.9]
    step = 0.1
    obstacle_box = 1.0               # not within this box (half-width) of an obstacle centre,
    start_box = 0.6                  # of the start,
    previous_goal_box = 1.0          # or of the previous goal

    [[obstacle]]
    shape = "cylinder"               # or "box"
    center = [2.0, 2.0]              # x (north), y (east)
    radius = 0.6                     # cylinder only
    size = [0.5, 0.5]                # box only: full extent along its own x and y
    yaw = 0.0                        # box only [rad]
    height = 5.0                     # optional; default: the wall height
"""

from sitl.world.files import load_world, parse_world, world_names
from sitl.world.model import (
    MAX_GRID_VALUES,
    MAX_HALF_SIZE_M,
    ROBOTS,
    TRAINING_WORLD,
    VEHICLE_ROBOT,
    WALL_THICKNESS_M,
    Box,
    Cylinder,
    FixedStart,
    GoalGrid,
    GoalRegion,
    Obstacle,
    ObstacleMotion,
    Robot,
    SpawnRules,
    World,
    WorldError,
)
from sitl.world.procedural import PROCEDURAL_DEFAULTS, ProceduralSpec, procedural_world

__all__ = [
    "MAX_GRID_VALUES",
    "MAX_HALF_SIZE_M",
    "PROCEDURAL_DEFAULTS",
    "ROBOTS",
    "TRAINING_WORLD",
    "VEHICLE_ROBOT",
    "WALL_THICKNESS_M",
    "Box",
    "Cylinder",
    "FixedStart",
    "GoalGrid",
    "GoalRegion",
    "Obstacle",
    "ObstacleMotion",
    "ProceduralSpec",
    "Robot",
    "SpawnRules",
    "World",
    "WorldError",
    "load_world",
    "parse_world",
    "procedural_world",
    "world_names",
]
