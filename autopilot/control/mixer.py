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


def _desaturation_gain(u: list[float], direction: tuple[float, ...], upper: float) -> float:
    """The step along ``direction`` that removes most of the saturation of ``u``."""
    k_min = 0.0
    k_max = 0.0
    for value, d in zip(u, direction, strict=True):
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


def _desaturate(
    u: list[float], direction: tuple[float, ...], upper: float = 1.0, lower_only: bool = False
) -> None:
    """Move ``u`` along ``direction`` to unsaturate it, in place (PX4 desaturateActuators).

    The second, halved step splits the remaining saturation between the upper and lower
    bounds instead of leaving it all on one side. ``lower_only`` allows only negative
    steps, which for the thrust direction means thrust is never raised.
    """
    if min(u) >= 0.0 and max(u) <= upper:
        return  # both gains below would be zero
    gain = _desaturation_gain(u, direction, upper)
    if lower_only and gain > 0.0:
        return
    for i, d in enumerate(direction):
        u[i] += gain * d
    gain = 0.5 * _desaturation_gain(u, direction, upper)
    for i, d in enumerate(direction):
        u[i] += gain * d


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
        f = params.thrust_model_factor
        self._linear = f == 0.0
        if not self._linear:
            self._b_over_2a = (1.0 - f) / (2.0 * f)
            self._inv_a = 1.0 / f

    def allocate(self, roll: float, pitch: float, yaw: float, thrust: float) -> list[float]:
        """Normalised per-motor thrusts in [0, 1] for normalised torques and thrust.

        Args:
            roll, pitch, yaw: normalised body torques (FRD), nominally in [−1, 1].
            thrust: collective thrust as a fraction of the four rotors' full thrust.
        """
        u = [thrust + r * roll + p * pitch for r, p in zip(ROLL_MIX, PITCH_MIX, strict=True)]
        with_yaw = [ui + y * yaw for ui, y in zip(u, YAW_MIX, strict=True)]
        if min(u) >= 0.0 and min(with_yaw) >= 0.0 and max(u) <= 1.0 and max(with_yaw) <= 1.0:
            # Nothing saturates, so every desaturation step below would be zero.
            self.saturation_positive = self.saturation_negative = (False, False, False)
            return with_yaw
        _desaturate(u, _THRUST_MIX, lower_only=True)
        _desaturate(u, ROLL_MIX)
        _desaturate(u, PITCH_MIX)
        for i, y in enumerate(YAW_MIX):
            u[i] += y * yaw
        _desaturate(u, YAW_MIX, upper=1.0 + YAW_HEADROOM)
        _desaturate(u, _THRUST_MIX, lower_only=True)
        u = [min(max(ui, 0.0), 1.0) for ui in u]
        # The columns are orthogonal, so each axis's allocated torque is a projection.
        roll_left = roll - sum(r * ui for r, ui in zip(ROLL_MIX, u, strict=True)) * 0.5
        pitch_left = pitch - sum(p * ui for p, ui in zip(PITCH_MIX, u, strict=True)) * 0.5
        yaw_left = yaw - sum(y * ui for y, ui in zip(YAW_MIX, u, strict=True)) * 0.25
        eps = _UNALLOCATED_EPS
        self.saturation_positive = (roll_left > eps, pitch_left > eps, yaw_left > eps)
        self.saturation_negative = (roll_left < -eps, pitch_left < -eps, yaw_left < -eps)
        return u

    def thrust_to_command(self, thrust: float) -> float:
        """Motor command in [0, 1] that gives a normalised thrust in [0, 1].

        The inverse of ``thrust = f·c² + (1 − f)·c`` (PX4's FunctionMotors thrust curve).
        """
        if thrust <= 0.0:
            return 0.0
        if self._linear:
            return min(thrust, 1.0)
        b = self._b_over_2a
        return min(-b + math.sqrt(b * b + thrust * self._inv_a), 1.0)

    def mix(self, torque: tuple[float, float, float], thrust: float) -> MotorCommands:
        """Motor commands for normalised body torques (roll, pitch, yaw) and thrust."""
        u = self.allocate(torque[0], torque[1], torque[2], thrust)
        to_command = self.thrust_to_command
        return MotorCommands(np.array([to_command(ui) for ui in u]))
