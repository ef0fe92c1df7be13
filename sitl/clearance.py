"""The collision test a vehicle runs every physics step, asking the world rarely.

A vehicle's footprint is clear when the world's horizontal clearance at its centre is at
least its radius. That clearance is a distance, so it changes by no more than the centre
moves: from a point whose clearance ``c`` is known exactly, every point closer than
``c − radius`` is clear as well. :class:`ClearanceTracker` keeps the last exact answer
and asks the world again only when the vehicle has moved out of that disc, which in open
space is once in hundreds of steps; its answers are those of ``World.is_clear``.
"""

from __future__ import annotations

import numpy as np

from sitl.world import World

# Taken off the known margin so that rounding in the distance test can never call a
# point clear that the exact test would not.
_ROUNDING_M = 1e-9


class ClearanceTracker:
    """Whether a disc of ``radius`` [m] at a point touches nothing in ``world``."""

    __slots__ = ("_east", "_margin_sq", "_north", "radius", "world")

    def __init__(self, world: World, radius: float) -> None:
        self.world = world
        self.radius = radius
        self._north = self._east = 0.0
        self._margin_sq = -1.0  # nothing known yet

    def is_clear(self, north: float, east: float) -> bool:
        """``world.is_clear(north, east, radius)``."""
        dn, de = north - self._north, east - self._east
        if dn * dn + de * de < self._margin_sq:
            return True
        clearance = float(self.world.clearance_xy(np.array([north, east])))
        margin = clearance - self.radius - _ROUNDING_M
        self._north, self._east = north, east
        self._margin_sq = margin * margin if margin > 0.0 else -1.0
        return clearance >= self.radius
