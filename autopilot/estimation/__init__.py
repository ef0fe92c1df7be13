"""State estimation: EKF2-like navigation filters for the multirotor and the rover.

:mod:`~autopilot.estimation.copter_ekf` and :mod:`~autopilot.estimation.rover_ekf` share the
gating, health and delay machinery of :mod:`~autopilot.estimation.common`.
"""

from autopilot.estimation.common import (
    EkfParams,
    EstimatorFlags,
    EstimatorStatus,
    InnovationRecord,
    Kinematics,
)
from autopilot.estimation.copter_ekf import (
    CopterEkf,
    CopterEkfParams,
    CopterEstimate,
    CopterInnovations,
)
from autopilot.estimation.rover_ekf import (
    RoverEkf,
    RoverEkfParams,
    RoverEstimate,
    RoverInnovations,
)

__all__ = [
    "CopterEkf",
    "CopterEkfParams",
    "CopterEstimate",
    "CopterInnovations",
    "EkfParams",
    "EstimatorFlags",
    "EstimatorStatus",
    "InnovationRecord",
    "Kinematics",
    "RoverEkf",
    "RoverEkfParams",
    "RoverEstimate",
    "RoverInnovations",
]
