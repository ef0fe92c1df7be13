"""Body-rate loop (PX4 ``mc_rate_control``, ``RateControl``).

Body-rate PID to normalised torque, the integrator limited, attenuated at large errors and
stopped in the direction the mixer saturates; the D term acts on the measured angular
acceleration, differentiated from the rates and low-passed at ``IMU_DGYRO_CUTOFF``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.compiled import kernel
from autopilot.control.multirotor.low_pass import low_pass_factor
from autopilot.params import check_params, param
from autopilot.rotation import Vec3

RateGains = tuple[
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
]
"""P, I, D gains and integrator limit of roll, pitch and yaw."""
_I_ATTENUATION_RAD_S = math.radians(400.0)
"""The integrator's rate falls to zero for errors approaching this [rad/s]."""


@dataclass(frozen=True)
class RateControlParams:
    """Body-rate loop, PX4 ``mc_rate_control`` names, tuned for our 1.5 kg quad.

    Per unit normalised torque our roll and pitch accelerate at 237 rad/s² (a 0.177 m
    lever on 4·8.55/√2 N over 0.018 kg·m²), about twice PX4's Iris, and yaw at 18 rad/s²
    (0.016 m rotor moment on 4·8.55 N over 0.030 kg·m²); the rotors follow their command
    with a 40 ms lag, which the D term's phase lead has to make up. Measured on the
    simulated quad at hover: a roll-rate step rises (10–90 %) in 60 ms with 10 %
    overshoot, a 0.2 rad roll step through the attitude loop in 0.18 s without
    overshoot, a yaw-rate step in 0.16 s with 4 %; doubling all gains still leaves the
    loops well damped (6 % and 14 % overshoot).
    """

    roll_p: float = param(
        0.15, unit="s", min=0.0, max=0.5, doc="Roll rate P gain.", name="MC_ROLLRATE_P"
    )
    roll_i: float = param(
        0.2, unit="", min=0.0, max=10.0, doc="Roll rate I gain.", name="MC_ROLLRATE_I"
    )
    roll_d: float = param(
        0.003, unit="s^2", min=0.0, max=0.01, doc="Roll rate D gain.", name="MC_ROLLRATE_D"
    )
    roll_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Roll rate integrator limit.", name="MC_RR_INT_LIM"
    )
    pitch_p: float = param(
        0.15, unit="s", min=0.0, max=0.6, doc="Pitch rate P gain.", name="MC_PITCHRATE_P"
    )
    pitch_i: float = param(
        0.2, unit="", min=0.0, max=10.0, doc="Pitch rate I gain.", name="MC_PITCHRATE_I"
    )
    pitch_d: float = param(
        0.003, unit="s^2", min=0.0, max=0.01, doc="Pitch rate D gain.", name="MC_PITCHRATE_D"
    )
    pitch_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Pitch rate integrator limit.", name="MC_PR_INT_LIM"
    )
    yaw_p: float = param(
        0.5, unit="s", min=0.0, max=1.0, doc="Yaw rate P gain.", name="MC_YAWRATE_P"
    )
    yaw_i: float = param(
        0.1, unit="", min=0.0, max=10.0, doc="Yaw rate I gain.", name="MC_YAWRATE_I"
    )
    yaw_d: float = param(
        0.0, unit="s^2", min=0.0, max=0.01, doc="Yaw rate D gain.", name="MC_YAWRATE_D"
    )
    yaw_i_limit: float = param(
        0.3, unit="", min=0.0, max=1.0, doc="Yaw rate integrator limit.", name="MC_YR_INT_LIM"
    )
    accel_cutoff_hz: float = param(
        30.0,
        unit="Hz",
        min=0.0,
        max=1000.0,
        doc="Low-pass cutoff of the angular acceleration for the D term; 0 disables it.",
        name="IMU_DGYRO_CUTOFF",
    )

    def __post_init__(self) -> None:
        check_params(self)


def _axis(p: float, i: float, d: float, limit: float) -> tuple[float, float, float, float]:
    """One axis's P, I, D gains and integrator limit, as plain floats."""
    return (float(p), float(i), float(d), float(limit))


class RateController:
    """Body-rate PID to normalised torque (PX4 ``RateControl``).

    The integrator is not advanced in a direction the mixer reports saturated (see
    :meth:`set_saturation`), its rate is attenuated for errors approaching 400 °/s so
    that it does not wind up during flips, and it is clamped to ``MC_*_INT_LIM``.
    """

    def __init__(self, params: RateControlParams | None = None) -> None:
        self.params = params or RateControlParams()
        self.reset()

    @property
    def params(self) -> RateControlParams:
        """Gains and limits; replaceable at run time."""
        return self._params

    @params.setter
    def params(self, params: RateControlParams) -> None:
        self._params = params
        # Plain floats throughout: the kernel indexes the axes, which needs one element type.
        self._gains: RateGains = (
            _axis(params.roll_p, params.roll_i, params.roll_d, params.roll_i_limit),
            _axis(params.pitch_p, params.pitch_i, params.pitch_d, params.pitch_i_limit),
            _axis(params.yaw_p, params.yaw_i, params.yaw_d, params.yaw_i_limit),
        )

    def reset(self) -> None:
        """Forget integrators, derivative and saturation."""
        self._integral: Vec3 = (0.0, 0.0, 0.0)
        self._accel: Vec3 = (0.0, 0.0, 0.0)
        self._rates_prev: Vec3 | None = None
        self._saturated_positive = (False, False, False)
        self._saturated_negative = (False, False, False)

    def set_saturation(
        self, positive: tuple[bool, bool, bool], negative: tuple[bool, bool, bool]
    ) -> None:
        """Which torque directions the mixer could not produce in its last allocation."""
        self._saturated_positive = positive
        self._saturated_negative = negative

    def update(
        self, dt_s: float, rates_frd: Sequence[float], rates_sp: Vec3, landed: bool = False
    ) -> Vec3:
        """Normalised torque (roll, pitch, yaw) for a rate setpoint.

        Args:
            dt_s: time since the last update [s].
            rates_frd: measured body rates [rad/s].
            rates_sp: body-rate setpoint [rad/s].
            landed: on the ground, where the integrators would only wind up.
        """
        rates: Vec3 = (float(rates_frd[0]), float(rates_frd[1]), float(rates_frd[2]))
        previous = self._rates_prev
        torque, self._integral, self._accel = rate_pid(
            self._gains,
            self._params.accel_cutoff_hz,
            self._integral,
            self._accel,
            rates if previous is None else previous,
            previous is not None,
            dt_s,
            rates,
            rates_sp,
            landed,
            self._saturated_positive,
            self._saturated_negative,
        )
        self._rates_prev = rates
        return torque


@kernel
def rate_pid(
    gains: RateGains,
    accel_cutoff_hz: float,
    integral: Vec3,
    accel: Vec3,
    rates_prev: Vec3,
    differentiate: bool,
    dt_s: float,
    rates: Vec3,
    rates_sp: Vec3,
    landed: bool,
    saturated_positive: tuple[bool, bool, bool],
    saturated_negative: tuple[bool, bool, bool],
) -> tuple[Vec3, Vec3, Vec3]:
    """:meth:`RateController.update` on its state, compiled: the torque, the new integrals
    and the new angular acceleration (``differentiate``: ``rates_prev`` holds the last
    rates)."""
    a = [accel[0], accel[1], accel[2]]
    if differentiate and dt_s > 0.0:
        k = low_pass_factor(accel_cutoff_hz, dt_s)
        for i in range(3):
            a[i] += k * ((rates[i] - rates_prev[i]) / dt_s - a[i])
    state = [integral[0], integral[1], integral[2]]
    torque = [0.0, 0.0, 0.0]
    for i in range(3):
        kp, ki, kd, limit = gains[i]
        error = rates_sp[i] - rates[i]
        torque[i] = kp * error + state[i] - kd * a[i]
        if landed:
            continue
        if saturated_positive[i]:
            error = min(error, 0.0)
        if saturated_negative[i]:
            error = max(error, 0.0)
        attenuation = error / _I_ATTENUATION_RAD_S
        factor = max(0.0, 1.0 - attenuation * attenuation)
        state[i] = min(max(state[i] + factor * ki * error * dt_s, -limit), limit)
    return (
        (torque[0], torque[1], torque[2]),
        (state[0], state[1], state[2]),
        (a[0], a[1], a[2]),
    )
