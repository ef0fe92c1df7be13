"""Wind: a steady vector plus Ornstein–Uhlenbeck gusts on each NED axis.

Each gust component is a stationary Ornstein–Uhlenbeck process with time constant τ and
standard deviation σ, ``dg = −g/τ dt + σ √(2/τ) dW``, the wind model of the RotorS
simulator the paper flew in. It is advanced with its exact discretisation (Gillespie,
"Exact numerical simulation of the Ornstein-Uhlenbeck process and its integral",
Phys. Rev. E 54, 1996) rather than Euler's, so the series has exactly the declared σ and
autocorrelation ``exp(−|Δt|/τ)`` whatever the step:

    g[k+1] = φ g[k] + σ √(1 − φ²) n[k],   φ = exp(−Δt/τ),   n[k] ~ N(0, 1).

The gust starts from a draw of the stationary distribution, so the series is stationary
from its first sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.params import check_params, param


@dataclass(frozen=True)
class WindParams:
    """Steady wind and gust statistics; the defaults are still air."""

    steady_ned_mps: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        unit="m/s",
        min=-30.0,
        max=30.0,
        doc="Steady wind velocity in NED (the direction the air moves towards).",
    )
    gust_time_constant_s: float = param(
        2.0, unit="s", min=0.01, max=600.0, doc="Correlation time of the gusts."
    )
    gust_std_ned_mps: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        unit="m/s",
        min=0.0,
        max=15.0,
        doc="Standard deviation of the gusts on each NED axis.",
    )

    def __post_init__(self) -> None:
        check_params(self)


class Wind:
    """The wind velocity at the vehicle, stepped with the simulation.

    Args:
        params: steady wind and gust statistics.
        rng: the only random source; the same seed gives the same series bit for bit.
    """

    def __init__(self, params: WindParams | None = None, *, rng: np.random.Generator) -> None:
        self.params = params or WindParams()
        self._rng = rng
        self._steady = np.array(self.params.steady_ned_mps, dtype=np.float64)
        self._std = np.array(self.params.gust_std_ned_mps, dtype=np.float64)
        self._gust = self._std * rng.standard_normal(3)
        self._dt_s = math.nan
        self._phi = 0.0
        self._gain = np.zeros(3)

    @property
    def velocity_ned(self) -> NDArray[np.float64]:
        """Current wind velocity in NED [m/s]."""
        return self._steady + self._gust

    def step(self, dt_s: float) -> NDArray[np.float64]:
        """Advance the gusts by ``dt_s`` [s] and return the new wind velocity in NED [m/s]."""
        if dt_s != self._dt_s:
            if not dt_s > 0.0:
                raise ValueError(f"wind step must be positive, got {dt_s} s")
            # A fixed-rate simulation steps with one dt; recomputing only on change keeps
            # the exponential out of the per-step cost.
            self._dt_s = dt_s
            self._phi = math.exp(-dt_s / self.params.gust_time_constant_s)
            self._gain = self._std * math.sqrt(1.0 - self._phi * self._phi)
        self._gust = self._phi * self._gust + self._gain * self._rng.standard_normal(3)
        return self._steady + self._gust
