"""The JSBSim multirotor: thrust, gravity, torques, drag, ground, wind and determinism.

Every figure is measured from the vehicle's motion and compared with the analytic value
of the model's params.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.constants import STANDARD_GRAVITY_MPS2
from autopilot.hardware import MotorCommands
from autopilot.params import ParamError
from autopilot.rotation import dcm_from_quat
from sitl.clock import SimClock
from sitl.multirotor import Multirotor, MultirotorParams
from sitl.state import VehicleState
from sitl.wind import Wind, WindParams

RATE_HZ = 500
PARAMS = MultirotorParams()
SIN45 = math.sqrt(0.5)


def vehicle(params: MultirotorParams = PARAMS, wind: Wind | None = None) -> Multirotor:
    return Multirotor(params, clock=SimClock(), wind=wind, fdm_rate_hz=RATE_HZ)


def fly(multirotor: Multirotor, seconds: float) -> VehicleState:
    for _ in range(round(seconds * RATE_HZ)):
        multirotor.step()
    return multirotor.state()


def command(multirotor: Multirotor, throttle: list[float] | np.ndarray) -> None:
    multirotor.set_motor_commands(MotorCommands(np.asarray(throttle, dtype=np.float64)))


def body_velocity(state: VehicleState) -> np.ndarray:
    return dcm_from_quat(state.quaternion).T @ state.velocity_ned


def test_hover_throttle_carries_the_weight() -> None:
    quad = vehicle()
    quad.reset([0.0, 0.0, -10.0])
    command(quad, [quad.hover_throttle] * 4)
    start = fly(quad, 0.5)  # 12 motor time constants: the rotors are at speed
    end = fly(quad, 1.0)
    climb_accel = -(end.velocity_ned[2] - start.velocity_ned[2]) / 1.0
    thrust_from_motion = PARAMS.mass_kg * (STANDARD_GRAVITY_MPS2 + climb_accel)
    thrust_from_force = PARAMS.mass_kg * float(np.linalg.norm(end.specific_force_frd))
    weight = PARAMS.mass_kg * STANDARD_GRAVITY_MPS2
    assert thrust_from_motion == pytest.approx(weight, rel=0.02)
    assert thrust_from_force == pytest.approx(weight, rel=0.02)
    assert quad.rotor_speeds_rad_s == pytest.approx(
        [quad.hover_throttle * PARAMS.max_rotor_speed_rad_s] * 4, rel=1e-4
    )


def test_free_fall_accelerates_at_g() -> None:
    # Without body drag, which would rightly slow the fall by several % within a second.
    quad = vehicle(replace(PARAMS, drag_area_m2=(0.0, 0.0, 0.0)))
    quad.reset([0.0, 0.0, -200.0])
    start = quad.state()
    end = fly(quad, 1.0)
    assert end.velocity_ned[2] / 1.0 == pytest.approx(STANDARD_GRAVITY_MPS2, rel=0.01)
    assert (end.position_ned[2] - start.position_ned[2]) * 2 / 1.0**2 == pytest.approx(
        STANDARD_GRAVITY_MPS2, rel=0.01
    )
    assert end.specific_force_frd == pytest.approx(np.zeros(3), abs=1e-9)


def test_rotor_speed_follows_the_command_through_the_motor_lag() -> None:
    quad = vehicle()
    quad.reset([0.0, 0.0, -50.0])
    command(quad, [0.5] * 4)
    steps = round(PARAMS.motor_time_constant_s * RATE_HZ)
    fly(quad, steps / RATE_HZ)
    expected = 0.5 * PARAMS.max_rotor_speed_rad_s * (1 - math.exp(-1))
    assert quad.rotor_speeds_rad_s == pytest.approx([expected] * 4, rel=1e-9)


def differential(up: list[int], delta: float) -> np.ndarray:
    """Commands that raise the ``up`` motors and lower the others at equal total thrust."""
    hover_sq = PARAMS.hover_throttle**2
    return np.array([math.sqrt(hover_sq + (delta if i in up else -delta)) for i in range(4)])


def thrusts(throttle: np.ndarray) -> np.ndarray:
    return PARAMS.thrust_coefficient * (throttle * PARAMS.max_rotor_speed_rad_s) ** 2


@pytest.mark.parametrize(
    ("up", "delta", "axis"),
    [
        ([0, 1], 0.05, 2),  # CCW rotors up: +yaw
        ([2, 3], 0.05, 2),  # CW rotors up: −yaw
        ([1, 2], 0.01, 0),  # left rotors up: +roll, right wing down
        ([0, 2], 0.01, 1),  # front rotors up: +pitch, nose up
    ],
)
def test_differential_thrust_gives_torque_of_the_right_sign_and_size(
    up: list[int], delta: float, axis: int
) -> None:
    throttle = differential(up, delta)
    thrust = thrusts(throttle)
    lever = PARAMS.arm_length_m * SIN45
    moments = [
        lever * (thrust[1] + thrust[2] - thrust[0] - thrust[3]),
        lever * (thrust[0] + thrust[2] - thrust[1] - thrust[3]),
        PARAMS.torque_coefficient
        / PARAMS.thrust_coefficient
        * (thrust[0] + thrust[1] - thrust[2] - thrust[3]),
    ]
    expected = np.array(moments) / np.array(PARAMS.inertia_kg_m2)

    quad = vehicle()
    quad.reset([0.0, 0.0, -50.0], throttle=[PARAMS.hover_throttle] * 4)
    command(quad, throttle)
    first = fly(quad, 0.4)  # 10 motor time constants: the rotors are at speed
    second = fly(quad, 0.1)
    measured = (second.angular_velocity_frd - first.angular_velocity_frd) / 0.1
    assert np.sign(measured[axis]) == np.sign(expected[axis]) != 0
    assert measured[axis] == pytest.approx(expected[axis], rel=0.01)
    others = [i for i in range(3) if i != axis]
    assert measured[others] == pytest.approx(np.zeros(2), abs=1e-3 * abs(expected[axis]))


@pytest.mark.parametrize("drag_area_m2", [PARAMS.drag_area_m2, (0.0, 0.0, 0.0)])
def test_drag_bounds_the_speed_at_a_steady_tilt(drag_area_m2: tuple[float, float, float]) -> None:
    # Nose 15° down, equal rotors (no torque, so the attitude holds) whose thrust balances
    # gravity along body z: along body x gravity's m·g·sin15° is left to the drag,
    # k_D·Σω·u + ½ρ·CdA_x·u² = m·g·sin15°.
    params = replace(PARAMS, drag_area_m2=drag_area_m2)
    pitch = math.radians(-15.0)
    throttle = params.hover_throttle * math.sqrt(math.cos(pitch))
    quad = vehicle(params)
    quad.reset([0.0, 0.0, -500.0], pitch_rad=pitch, throttle=[throttle] * 4)
    early = fly(quad, 60.0)  # 8 time constants m / k_D·Σω of the rotor drag alone
    late = fly(quad, 10.0)

    force = params.mass_kg * STANDARD_GRAVITY_MPS2 * math.sin(-pitch)
    linear = params.rotor_drag_coefficient * 4 * throttle * params.max_rotor_speed_rad_s
    quadratic = 0.5 * quad.air_density_kg_m3 * drag_area_m2[0]
    if quadratic > 0:
        terminal = (-linear + math.sqrt(linear**2 + 4 * quadratic * force)) / (2 * quadratic)
    else:
        terminal = force / linear

    def horizontal_speed(state: VehicleState) -> float:
        return float(np.linalg.norm(body_velocity(state)[:2]))

    assert horizontal_speed(late) == pytest.approx(terminal, rel=0.02)
    assert horizontal_speed(late) == pytest.approx(horizontal_speed(early), rel=0.005)
    assert math.asin(-dcm_from_quat(late.quaternion)[2, 0]) == pytest.approx(pitch, abs=1e-3)


def test_rests_on_the_ground_and_lifts_off_above_hover() -> None:
    quad = vehicle()
    initial = quad.state()
    assert initial.position_ned[2] == pytest.approx(-quad.rest_height_m, abs=1e-6)
    assert 0.0 < quad.rest_height_m < 0.06
    resting = fly(quad, 2.0)
    assert resting.on_ground
    assert resting.position_ned == pytest.approx(initial.position_ned, abs=1e-3)
    assert resting.velocity_ned == pytest.approx(np.zeros(3), abs=1e-3)
    assert resting.specific_force_frd == pytest.approx([0.0, 0.0, -STANDARD_GRAVITY_MPS2], abs=0.01)

    command(quad, [1.2 * quad.hover_throttle] * 4)
    climbing = fly(quad, 2.0)
    assert not climbing.on_ground
    assert climbing.position_ned[2] < -2.0
    assert climbing.velocity_ned[2] < -2.0


@pytest.mark.parametrize(
    ("wind_ned", "axis", "low", "high"),
    [
        # Sideways the rotor drag pulls the vehicle towards the wind's speed with a time
        # constant m / k_D·Σω = 7 s: 3·(1 − e^(−10/7)) = 2.3 m/s after 10 s.
        ((0.0, 3.0, 0.0), 1, 1.5, 3.0),
        # Downwards only the small quadratic body drag acts: 0.4 m/s after 10 s.
        ((0.0, 0.0, 2.0), 2, 0.1, 2.0),
    ],
)
def test_steady_wind_drifts_a_hovering_vehicle_downwind(
    wind_ned: tuple[float, float, float], axis: int, low: float, high: float
) -> None:
    wind = Wind(WindParams(steady_ned_mps=wind_ned), rng=np.random.default_rng(0))
    quad = vehicle(wind=wind)
    quad.reset([0.0, 0.0, -50.0], throttle=[PARAMS.hover_throttle] * 4)
    start = quad.state()
    drifting = fly(quad, 10.0)
    assert low < drifting.velocity_ned[axis] < high
    others = [i for i in range(3) if i != axis]
    assert drifting.velocity_ned[others] == pytest.approx(np.zeros(2), abs=0.01)
    assert drifting.position_ned[axis] - start.position_ned[axis] > 5 * low
    # Drag acts at the CG, so the attitude holds, up to the turn of the local level under
    # a vehicle drifting over the Earth's curvature (15 m: 2e-6 rad).
    assert drifting.quaternion == pytest.approx(start.quaternion, abs=1e-5)


def gusty_wind(seed: int) -> Wind:
    params = WindParams(
        steady_ned_mps=(1.0, 2.0, 0.0), gust_time_constant_s=1.0, gust_std_ned_mps=(1, 1, 0.3)
    )
    return Wind(params, rng=np.random.default_rng(seed))


def fly_pattern(quad: Multirotor, seed: int, seconds: float = 2.0) -> list[VehicleState]:
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(round(seconds * 50)):
        command(quad, PARAMS.hover_throttle * (1.0 + 0.1 * rng.standard_normal(4)))
        for _ in range(RATE_HZ // 50):
            quad.step()
        states.append(quad.state())
    return states


def assert_same_trajectory(a: list[VehicleState], b: list[VehicleState]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for field in (
            "position_ned",
            "velocity_ned",
            "quaternion",
            "angular_velocity_frd",
            "specific_force_frd",
        ):
            assert np.array_equal(getattr(x, field), getattr(y, field)), field
        assert x.on_ground == y.on_ground


def test_same_seed_and_commands_give_identical_runs() -> None:
    runs = []
    for _ in range(2):
        quad = vehicle(wind=gusty_wind(3))
        quad.reset([0.0, 0.0, -10.0], throttle=[PARAMS.hover_throttle] * 4)
        runs.append(fly_pattern(quad, seed=11))
    assert_same_trajectory(*runs)
    assert [s.time_us for s in runs[0]] == [s.time_us for s in runs[1]]


def test_reset_replays_a_fresh_vehicle() -> None:
    used = vehicle(wind=gusty_wind(3))
    used.reset([0.0, 0.0, -10.0], throttle=[PARAMS.hover_throttle] * 4)
    fly_pattern(used, seed=5)

    used.wind = gusty_wind(4)
    used.reset(np.zeros(3))
    assert_same_trajectory(fly_pattern(used, seed=6), fly_pattern(vehicle(wind=gusty_wind(4)), 6))

    def place(quad: Multirotor) -> None:
        quad.reset([3.0, -2.0, -15.0], 0.7, roll_rad=0.1, throttle=[0.6, 0.7, 0.65, 0.66])

    used.wind = gusty_wind(5)
    place(used)
    fresh = vehicle(wind=gusty_wind(5))
    place(fresh)
    assert_same_trajectory(fly_pattern(used, seed=7), fly_pattern(fresh, seed=7))


def test_reset_places_the_vehicle_at_the_requested_pose() -> None:
    quad = vehicle()
    quad.reset([5.0, -3.0, -12.0], 1.0, roll_rad=0.2, pitch_rad=-0.1)
    state = quad.state()
    assert state.position_ned == pytest.approx([5.0, -3.0, -12.0], abs=1e-6)
    assert state.velocity_ned == pytest.approx(np.zeros(3), abs=1e-9)
    r = dcm_from_quat(state.quaternion)
    assert math.atan2(r[1, 0], r[0, 0]) == pytest.approx(1.0, abs=1e-6)
    assert math.atan2(r[2, 1], r[2, 2]) == pytest.approx(0.2, abs=1e-6)
    assert math.asin(-r[2, 0]) == pytest.approx(-0.1, abs=1e-6)
    with pytest.raises(ValueError):
        quad.reset(np.zeros(3), roll_rad=0.1)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_motor_command_is_refused(bad: float) -> None:
    quad = vehicle()
    with pytest.raises(ValueError):
        command(quad, [0.5, bad, 0.5, 0.5])


def test_motor_commands_are_clipped_and_need_four_values() -> None:
    quad = vehicle()
    quad.reset([0.0, 0.0, -50.0])
    command(quad, [1.5, -0.5, 1.0, 0.0])
    fly(quad, 1.0)
    speed = PARAMS.max_rotor_speed_rad_s
    assert quad.rotor_speeds_rad_s == pytest.approx([speed, 0.0, speed, 0.0], abs=1e-6)
    with pytest.raises(ValueError):
        command(quad, [0.5, 0.5, 0.5])


def test_inertia_must_be_physical() -> None:
    with pytest.raises(ParamError):
        MultirotorParams(inertia_kg_m2=(0.01, 0.01, 0.05))
