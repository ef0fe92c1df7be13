"""Seeded random worlds: arenas of cylinders and boxes placed apart from each other."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.world.model import Box, Cylinder, Obstacle, Robot, SpawnRules, World, WorldError


@dataclass(frozen=True, slots=True)
class ProceduralSpec:
    """What a procedural world may contain.

    Attributes:
        robot: which task's arena and spawn rules to use.
        obstacle_count: (min, max) number of obstacles.
        box_fraction: probability that an obstacle is a box rather than a cylinder.
        size: (min, max) cylinder radius or box half extent [m].
        min_gap: minimum horizontal gap between obstacles [m].
    """

    robot: Robot
    obstacle_count: tuple[int, int]
    box_fraction: float
    size: tuple[float, float]
    min_gap: float


PROCEDURAL_DEFAULTS: dict[Robot, ProceduralSpec] = {
    "aerial": ProceduralSpec("aerial", (2, 6), 0.5, (0.3, 0.9), 0.8),
    "terrestrial": ProceduralSpec("terrestrial", (2, 6), 0.5, (0.15, 0.35), 0.35),
}

_ARENAS: dict[Robot, tuple[float, float, SpawnRules]] = {
    "aerial": (5.0, 5.0, SpawnRules(1.0, 3.0, (0.5, 4.0))),
    "terrestrial": (2.5, 0.5, SpawnRules(0.4, 1.0, None)),
}


def procedural_world(
    seed: int, robot: Robot = "aerial", spec: ProceduralSpec | None = None
) -> World:
    """A seeded random world: the task's arena with random cylinders and boxes.

    Obstacles keep ``min_gap`` from each other and from the walls; the draw is repeated
    (deterministically, from the same seed) until the world passes
    :meth:`World.check_feasible`, so starts and goals can always be sampled.
    """
    spec = spec or PROCEDURAL_DEFAULTS[robot]
    half_size, height, spawn = _ARENAS[robot]
    rng = np.random.default_rng(seed)
    for _attempt in range(100):
        count = int(rng.integers(spec.obstacle_count[0], spec.obstacle_count[1] + 1))
        obstacles: list[Obstacle] = []
        for _ in range(200 * count):
            if len(obstacles) == count:
                break
            candidate = _random_obstacle(rng, spec, half_size, height)
            if _fits(candidate, obstacles, spec.min_gap, half_size):
                obstacles.append(candidate)
        world = World(
            name=f"procedural-{robot}-{seed}",
            robot=robot,
            description=f"procedural {robot} world, seed {seed}, {len(obstacles)} obstacles",
            half_size=half_size,
            height=height,
            obstacles=tuple(obstacles),
            spawn=spawn,
        )
        try:
            world.check_feasible()
        except WorldError:
            continue
        return world
    raise WorldError(f"no feasible procedural {robot} world for seed {seed}")


def _random_obstacle(
    rng: np.random.Generator, spec: ProceduralSpec, half_size: float, height: float
) -> Obstacle:
    x, y = rng.uniform(-half_size, half_size, size=2)
    if rng.random() < spec.box_fraction:
        hx, hy = rng.uniform(*spec.size, size=2)
        return Box(float(x), float(y), float(hx), float(hy), float(rng.uniform(0, np.pi)), height)
    return Cylinder(float(x), float(y), float(rng.uniform(*spec.size)), height)


def _footprint_radius(o: Obstacle) -> float:
    return o.radius if isinstance(o, Cylinder) else math.hypot(o.half_x, o.half_y)


def _fits(candidate: Obstacle, placed: list[Obstacle], gap: float, half_size: float) -> bool:
    r = _footprint_radius(candidate)
    if max(abs(candidate.x), abs(candidate.y)) + r + gap > half_size:
        return False
    return all(
        math.hypot(candidate.x - o.x, candidate.y - o.y) >= r + _footprint_radius(o) + gap
        for o in placed
    )
