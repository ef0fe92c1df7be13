"""Zero velocity at rest, fused while the firmware says the vehicle lies still on the
ground.

EKF2 fuses a zero velocity while its land detector reports the vehicle at rest (its
zero-velocity update), which keeps the velocity estimate, and through it the position, from
wandering on the ground. This filter does so only once a crash has left the copter on the
ground (:attr:`CopterEkf.at_rest`, set by the firmware): the impact shakes the estimate (a
vertical velocity of up to 0.9 m/s that GPS and barometer take many seconds to remove), and
nothing else tells it that the vehicle no longer moves. Every 0.2 s, with a noise of
0.05 m/s, tight enough to bring the vertical velocity under 0.1 m/s within two seconds
(tests/sitl/test_crash.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from autopilot.estimation import copter_states as cs

if TYPE_CHECKING:
    from autopilot.estimation.copter_ekf import CopterEkf

INTERVAL_US = 200_000
"""The zero velocity is fused at 5 Hz [µs]."""
NOISE_MPS = 0.05
"""The zero-velocity observation noise (1 σ) [m/s]."""


def fuse_when_due(ekf: CopterEkf, t: int) -> None:
    """While ``ekf.at_rest``, fuse zero velocity on each axis at the horizon ``t`` [µs] once
    :data:`INTERVAL_US` has passed since the last time."""
    if not ekf.at_rest or t - ekf._last_zero_velocity_us < INTERVAL_US:
        return
    velocity = ekf._horizon.velocity
    for axis in range(3):
        ekf._batch.add((cs.VEL + axis,), (1.0,), -velocity[axis], NOISE_MPS**2)
    ekf._last_zero_velocity_us = t
