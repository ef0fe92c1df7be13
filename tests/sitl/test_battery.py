"""The simulated battery."""

import numpy as np
import pytest

from sitl.battery import Battery, BatteryParams


def test_charge_falls_with_the_integrated_current() -> None:
    battery = Battery(BatteryParams(capacity_ah=2.0, idle_current_a=0.0))
    power = 10.0 * battery.voltage_v  # ~10 A at the starting voltage
    for _ in range(360):
        battery.drain(1.0, power)  # six minutes
    # ~10 A for 0.1 h out of 2 Ah: about half used (more as the voltage sags).
    assert 1 - battery.remaining == pytest.approx(0.5, rel=0.1)


def test_voltage_sags_with_charge_and_load() -> None:
    battery = Battery()
    full = battery.voltage_v
    assert full == pytest.approx(4 * 4.2 - 0.5 * 0.02)
    battery.drain(600.0, 200.0)
    assert battery.voltage_v < full
    loaded = battery.voltage_v
    battery.drain(0.001, 0.0)
    assert battery.voltage_v > loaded  # less current, less drop


def test_rotor_power_follows_momentum_theory() -> None:
    battery = Battery()
    hover = battery.rotor_power_w(np.full(4, 1.5 * 9.81 / 4).tolist(), 1.225)
    double = battery.rotor_power_w(np.full(4, 2 * 1.5 * 9.81 / 4).tolist(), 1.225)
    assert double / hover == pytest.approx(2**1.5)
    assert 100 < hover < 250  # a 1.5 kg quad hovers on 100-250 W


def test_reports_at_its_rate() -> None:
    battery = Battery()
    samples = [battery.poll(t) for t in range(0, 1_000_000, 2000)]
    assert sum(s is not None for s in samples) == 10
