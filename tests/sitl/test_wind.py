"""The wind model: stationary OU gusts with the declared statistics, reproducible by seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.params import ParamError
from sitl.wind import Wind, WindParams

GUSTY = WindParams(
    steady_ned_mps=(3.0, -1.0, 0.2),
    gust_time_constant_s=0.5,
    gust_std_ned_mps=(1.0, 2.0, 0.5),
)


def series(wind: Wind, dt_s: float, steps: int) -> np.ndarray:
    return np.array([wind.step(dt_s) for _ in range(steps)])


def test_gusts_have_the_declared_std_and_correlation_at_a_coarse_step() -> None:
    # dt = τ/2: an Euler step would inflate σ by 15 % here; the exact update must not.
    dt_s = 0.25
    samples = series(Wind(GUSTY, rng=np.random.default_rng(1)), dt_s, 100_000)
    gust = samples - np.array(GUSTY.steady_ned_mps)
    std = np.array(GUSTY.gust_std_ned_mps)
    assert gust.std(axis=0) == pytest.approx(std, rel=0.03)
    assert gust.mean(axis=0) == pytest.approx(np.zeros(3), abs=0.05 * std.max())
    lag1 = [np.corrcoef(gust[:-1, i], gust[1:, i])[0, 1] for i in range(3)]
    assert lag1 == pytest.approx([math.exp(-dt_s / GUSTY.gust_time_constant_s)] * 3, abs=0.02)


def test_gusts_are_stationary_from_the_first_sample() -> None:
    first = np.array(
        [Wind(GUSTY, rng=np.random.default_rng(seed)).velocity_ned for seed in range(4000)]
    )
    gust = first - np.array(GUSTY.steady_ned_mps)
    assert gust.std(axis=0) == pytest.approx(np.array(GUSTY.gust_std_ned_mps), rel=0.1)


def test_same_seed_gives_the_same_series_and_another_seed_does_not() -> None:
    a = series(Wind(GUSTY, rng=np.random.default_rng(7)), 0.002, 1000)
    b = series(Wind(GUSTY, rng=np.random.default_rng(7)), 0.002, 1000)
    c = series(Wind(GUSTY, rng=np.random.default_rng(8)), 0.002, 1000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_without_gusts_the_wind_is_the_steady_vector() -> None:
    wind = Wind(WindParams(steady_ned_mps=(0.0, 4.0, 0.0)), rng=np.random.default_rng(0))
    assert np.array_equal(series(wind, 0.01, 10), np.tile([0.0, 4.0, 0.0], (10, 1)))


def test_default_wind_is_still_air() -> None:
    wind = Wind(rng=np.random.default_rng(0))
    assert np.array_equal(wind.step(0.002), np.zeros(3))


@pytest.mark.parametrize("dt_s", [0.0, -0.1, math.nan])
def test_a_step_must_be_positive(dt_s: float) -> None:
    with pytest.raises(ValueError):
        Wind(GUSTY, rng=np.random.default_rng(0)).step(dt_s)


def test_negative_gust_std_is_refused() -> None:
    with pytest.raises(ParamError):
        WindParams(gust_std_ned_mps=(1.0, -1.0, 0.0))
