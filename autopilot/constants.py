"""Physical constants shared by the firmware and the simulator."""

STANDARD_GRAVITY_MPS2 = 9.80665
"""Standard gravity g₀ (ISO 80000-3) [m/s²]."""
