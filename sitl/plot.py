"""Top-down pictures of worlds (and, later, of trajectories flown in them).

Drawn in the map view a pilot expects: north up, east to the right. Figures are made
without pyplot, so nothing ever looks for a display.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from sitl.world import Box, World

OBSTACLE_COLOUR = "#5b6770"
WALL_COLOUR = "#2b2f33"


def _box_corners_east_north(box: Box) -> list[tuple[float, float]]:
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    corners = []
    for lx, ly in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        north = box.x + c * lx * box.half_x - s * ly * box.half_y
        east = box.y + s * lx * box.half_x + c * ly * box.half_y
        corners.append((east, north))
    return corners


def draw_world(ax: Axes, world: World) -> None:
    """Draw walls and obstacles on ``ax`` with east on the horizontal axis, north up."""
    h = world.half_size
    ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=3, ec=WALL_COLOUR))
    for cylinder in world.cylinders:
        ax.add_patch(Circle((cylinder.y, cylinder.x), cylinder.radius, color=OBSTACLE_COLOUR))
    for box in world.boxes:
        ax.add_patch(Polygon(_box_corners_east_north(box), closed=True, color=OBSTACLE_COLOUR))
    margin = 0.05 * h
    ax.set_xlim(-h - margin, h + margin)
    ax.set_ylim(-h - margin, h + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")


def world_picture(world: World, path: Path, pairs: int = 12, seed: int = 0) -> None:
    """Write a PNG of the world with ``pairs`` sampled start/goal pairs drawn on it."""
    fig = Figure(figsize=(6, 6), dpi=120)
    ax = fig.subplots()
    draw_world(ax, world)
    rng = np.random.default_rng(seed)
    for i in range(pairs):
        start, goal = world.sample_start_goal(rng)
        ax.plot([start[1], goal[1]], [start[0], goal[0]], color="#9aa5ad", lw=0.8, zorder=1)
        ax.scatter(start[1], start[0], marker="o", color="#1f77b4", s=25, zorder=2,
                   label="start" if i == 0 else None)  # fmt: skip
        ax.scatter(goal[1], goal[0], marker="*", color="#d62728", s=70, zorder=2,
                   label="goal" if i == 0 else None)  # fmt: skip
    ax.set_title(f"{world.name}: {world.description}", fontsize=8)
    if pairs:
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
