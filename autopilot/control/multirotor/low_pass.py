"""The first-order low-pass the position and rate loops' derivative terms share."""

from __future__ import annotations

import math

from autopilot.compiled import kernel


@kernel
def low_pass_factor(cutoff_hz: float, dt_s: float) -> float:
    """Weight of a new sample in a first-order low-pass at ``cutoff_hz``; 1 for no filter."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-math.tau * cutoff_hz * dt_s)
