"""Quad-X control allocation: normalised torque and thrust to four motor commands.

The allocation matrix is the one PX4's control allocator derives for a symmetric quad-X
(``ControlAllocationPseudoInverse`` with ``normalize_rpy``): each motor's normalised
thrust is

    uᵢ = T + rᵢ·τ_roll + pᵢ·τ_pitch + yᵢ·τ_yaw

with roll and pitch coefficients ±1/√2 and yaw ±1, in PX4 motor order (0 front-right
CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW). A positive roll torque raises
the left motors, a positive pitch torque the front ones, and a positive (clockwise seen
from above) yaw torque the CCW ones, whose reaction torque turns the frame clockwise.

Saturation is handled as PX4's ``ControlAllocationSequentialDesaturation`` with airmode
off (``MC_AIRMODE`` 0): roll, pitch and thrust are mixed first, thrust may only be lowered
to unsaturate, then roll and pitch are reduced; yaw is added last and gives way first
(with 15 % headroom above full thrust), after which thrust is lowered again if needed.
The torque that could not be allocated is reported per axis and sign so that the rate
controller stops integrating into a saturated axis.

The normalised thrust uᵢ ∈ [0, 1] is a fraction of the rotor's full thrust; the thrust
curve ``thrust = f·c² + (1 − f)·c`` of the motor command c (PX4's ``THR_MDL_FAC`` = f)
is inverted per motor, so that thrust is linear in the allocation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.compiled import kernel
from autopilot.hardware import MotorCommands
from autopilot.params import check_params, param

_S = math.sqrt(0.5)
ROLL_MIX = (-_S, _S, _S, -_S)
"""Normalised-thrust change per unit roll torque, motor order 0..3."""
PITCH_MIX = (_S, -_S, _S, -_S)
"""Normalised-thrust change per unit pitch torque, motor order 0..3."""
YAW_MIX = (1.0, 1.0, -1.0, -1.0)
"""Normalised-thrust change per unit yaw torque, motor order 0..3."""
_THRUST_MIX = (1.0, 1.0, 1.0, 1.0)

YAW_HEADROOM = 0.15
"""Fraction of the output range yaw may exceed full thrust by before it is reduced
(PX4's ``mixYaw``); the thrust reduction that follows takes the excess back."""

# PX4 never desaturates with an actuator whose effectiveness is this weak.
_WEAK_EFFECTIVENESS = 0.2
# Torque left unallocated below this is not a saturation (PX4 uses FLT_EPSILON on floats).
_UNALLOCATED_EPS = 1e-6


@dataclass(frozen=True)
class MixerParams:
    """Motor thrust model.

    Our motors' thrust goes with the square of the command (rotor speed ∝ command,
    thrust ∝ speed²), hence a factor of 1 where PX4 defaults to 0 (linear ESCs).
    """

    thrust_model_factor: float = param(
        1.0,
        unit="",
        min=0.0,
        max=1.0,
        doc="Thrust curve thrust = f·c² + (1 − f)·c of the motor command c (PX4 THR_MDL_FAC).",
        name="THR_MDL_FAC",
    )

    def __post_init__(self) -> None:
        check_params(self)


Motors = tuple[float, float, float, float]
Saturation = tuple[bool, bool, bool]


@kernel
def _desaturation_gain(u: NDArray[np.float64], direction: Motors, upper: float) -> float:
    """The step along ``direction`` that removes most of the saturation of ``u``."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        value, d = u[i], direction[i]
        if -_WEAK_EFFECTIVENESS < d < _WEAK_EFFECTIVENESS:
            continue
        if value < 0.0:
            k = -value / d
        elif value > upper:
            k = (upper - value) / d
        else:
            continue
        k_min = min(k_min, k)
        k_max = max(k_max, k)
    return k_min + k_max


@kernel
def _desaturate(u: NDArray[np.float64], direction: Motors, upper: float, lower_only: bool) -> None:
    """Move ``u`` along ``direction`` to unsaturate it, in place (PX4 desaturateActuators).

    The second, halved step splits the remaining saturation between the upper and lower
    bounds instead of leaving it all on one side. ``lower_only`` allows only negative
    steps, which for the thrust direction means thrust is never raised.
    """
    if min(u[0], u[1], u[2], u[3]) >= 0.0 and max(u[0], u[1], u[2], u[3]) <= upper:
        return  # both gains below would be zero
    gain = _desaturation_gain(u, direction, upper)
    if lower_only and gain > 0.0:
        return
    for i in range(4):
        u[i] += gain * direction[i]
    gain = 0.5 * _desaturation_gain(u, direction, upper)
    for i in range(4):
        u[i] += gain * direction[i]


@kernel
def allocate(
    roll: float, pitch: float, yaw: float, thrust: float
) -> tuple[Motors, Saturation, Saturation]:
    """:meth:`QuadXMixer.allocate`, compiled: the normalised thrusts, and the saturation
    per axis in the positive and the negative direction."""
    u = np.empty(4)
    for i in range(4):
        u[i] = thrust + ROLL_MIX[i] * roll + PITCH_MIX[i] * pitch
    with_yaw = (
        u[0] + YAW_MIX[0] * yaw,
        u[1] + YAW_MIX[1] * yaw,
        u[2] + YAW_MIX[2] * yaw,
        u[3] + YAW_MIX[3] * yaw,
    )
    if (
        min(u[0], u[1], u[2], u[3]) >= 0.0
        and min(with_yaw) >= 0.0
        and max(u[0], u[1], u[2], u[3]) <= 1.0
        and max(with_yaw) <= 1.0
    ):
        # Nothing saturates, so every desaturation step below would be zero.
        return with_yaw, (False, False, False), (False, False, False)
    _desaturate(u, _THRUST_MIX, 1.0, True)
    _desaturate(u, ROLL_MIX, 1.0, False)
    _desaturate(u, PITCH_MIX, 1.0, False)
    for i in range(4):
        u[i] += YAW_MIX[i] * yaw
    _desaturate(u, YAW_MIX, 1.0 + YAW_HEADROOM, False)
    _desaturate(u, _THRUST_MIX, 1.0, True)
    for i in range(4):
        u[i] = min(max(u[i], 0.0), 1.0)
    # The columns are orthogonal, so each axis's allocated torque is a projection.
    roll_sum = pitch_sum = yaw_sum = 0.0
    for i in range(4):
        roll_sum += ROLL_MIX[i] * u[i]
        pitch_sum += PITCH_MIX[i] * u[i]
        yaw_sum += YAW_MIX[i] * u[i]
    roll_left = roll - roll_sum * 0.5
    pitch_left = pitch - pitch_sum * 0.5
    yaw_left = yaw - yaw_sum * 0.25
    eps = _UNALLOCATED_EPS
    return (
        (u[0], u[1], u[2], u[3]),
        (roll_left > eps, pitch_left > eps, yaw_left > eps),
        (roll_left < -eps, pitch_left < -eps, yaw_left < -eps),
    )


@kernel
def thrust_to_command(thrust: float, thrust_model_factor: float) -> float:
    """:meth:`QuadXMixer.thrust_to_command` for the factor f of the thrust curve."""
    if thrust <= 0.0:
        return 0.0
    if thrust_model_factor == 0.0:
        return min(thrust, 1.0)
    b = (1.0 - thrust_model_factor) / (2.0 * thrust_model_factor)
    return min(-b + math.sqrt(b * b + thrust * (1.0 / thrust_model_factor)), 1.0)


@kernel
def mix(
    roll: float, pitch: float, yaw: float, thrust: float, thrust_model_factor: float
) -> tuple[NDArray[np.float64], Saturation, Saturation]:
    """:meth:`QuadXMixer.mix`, compiled: the motor commands and the saturation."""
    u, positive, negative = allocate(roll, pitch, yaw, thrust)
    commands = np.empty(4)
    for i in range(4):
        commands[i] = thrust_to_command(u[i], thrust_model_factor)
    return commands, positive, negative


class QuadXMixer:
    """Allocates normalised torque and collective thrust to the four motors.

    Torques are normalised as PX4's: a unit roll or pitch torque moves each motor's
    normalised thrust by 1/√2, a unit yaw torque by 1. After each :meth:`allocate`,
    :attr:`saturation_positive` and :attr:`saturation_negative` tell per axis (roll,
    pitch, yaw) whether the torque asked for could not be produced in that direction.
    """

    def __init__(self, params: MixerParams | None = None) -> None:
        self.params = params or MixerParams()
        self.saturation_positive: tuple[bool, bool, bool] = (False, False, False)
        self.saturation_negative: tuple[bool, bool, bool] = (False, False, False)

    @property
    def params(self) -> MixerParams:
        """The thrust model; replaceable at run time (e.g. by the parameter registry)."""
        return self._params

    @params.setter
    def params(self, params: MixerParams) -> None:
        self._params = params
        self._factor = float(params.thrust_model_factor)

    def allocate(self, roll: float, pitch: float, yaw: float, thrust: float) -> list[float]:
        """Normalised per-motor thrusts in [0, 1] for normalised torques and thrust.

        Args:
            roll, pitch, yaw: normalised body torques (FRD), nominally in [−1, 1].
            thrust: collective thrust as a fraction of the four rotors' full thrust.
        """
        u, self.saturation_positive, self.saturation_negative = allocate(
            float(roll), float(pitch), float(yaw), float(thrust)
        )
        return list(u)

    def thrust_to_command(self, thrust: float) -> float:
        """Motor command in [0, 1] that gives a normalised thrust in [0, 1].

        The inverse of ``thrust = f·c² + (1 − f)·c`` (PX4's FunctionMotors thrust curve).
        """
        return thrust_to_command(float(thrust), self._factor)

    def mix(self, torque: tuple[float, float, float], thrust: float) -> MotorCommands:
        """Motor commands for normalised body torques (roll, pitch, yaw) and thrust."""
        commands, self.saturation_positive, self.saturation_negative = mix(
            torque[0], torque[1], torque[2], thrust, self._factor
        )
        return MotorCommands(commands)
