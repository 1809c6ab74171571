"""Battery: OCV curve, sag, energy bookkeeping, endurance, MAVLink values, bad input."""

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.sim.flight.battery import (
    CUTOFF_V_PER_CELL,
    UINT16_MAX,
    Battery,
    mean_ocv_per_cell,
    ocv_energy_fraction,
    ocv_per_cell,
)


def test_ocv_curve_is_monotonic_from_empty_to_full():
    soc = np.linspace(0.0, 1.0, 1001)
    v = np.array([ocv_per_cell(s) for s in soc])
    assert np.all(np.diff(v) > 0.0)
    assert v[0] == pytest.approx(3.30)
    assert v[-1] == pytest.approx(4.20)
    # LiPo plateau: the middle half of the charge sits within 3.70-3.95 V.
    mid = v[(soc >= 0.2) & (soc <= 0.75)]
    assert mid.min() >= 3.69 and mid.max() <= 3.95


def test_pack_voltage_full_and_empty_3s():
    assert Battery(soc=1.0).open_circuit_voltage_v == pytest.approx(12.6)
    assert Battery(soc=0.0).open_circuit_voltage_v == pytest.approx(9.9)


def test_voltage_sags_with_current_through_internal_resistance():
    b = Battery(internal_resistance_ohm=0.06, soc=0.6)
    v0 = b.voltage_at(0.0)
    assert b.voltage_at(10.0) == pytest.approx(v0 - 0.6)
    b.step(10.0, 0.01)
    assert b.voltage_v == pytest.approx(v0 - 0.6, abs=1e-4)
    assert b.voltage_v < b.open_circuit_voltage_v


def test_energy_and_charge_bookkeeping_equal_the_integrals_of_v_i_and_i():
    rng = np.random.default_rng(7)
    b = Battery()
    dt = 1.0 / 60.0
    e_wh = 0.0
    q_ah = 0.0
    for current in rng.uniform(0.0, 12.0, 20000):
        v = b.voltage_at(current)  # terminal voltage for this interval
        b.step(current, dt)
        e_wh += v * current * dt / 3600.0
        q_ah += current * dt / 3600.0
    assert b.consumed_wh == pytest.approx(e_wh, rel=1e-12)
    assert b.consumed_mah == pytest.approx(1000.0 * q_ah, rel=1e-12)
    assert b.soc == pytest.approx(1.0 - q_ah / b.capacity_ah, rel=1e-12)
    # Delivered + remaining open-circuit energy + I^2 R loss account for the full pack.
    loss_bound = 12.0**2 * b.internal_resistance_ohm * 20000 * dt / 3600.0
    assert b.capacity_wh - b.energy_remaining_wh - loss_bound <= b.consumed_wh <= b.capacity_wh - b.energy_remaining_wh


def test_open_circuit_energy_fraction_spans_zero_to_one():
    assert ocv_energy_fraction(0.0) == 0.0
    assert ocv_energy_fraction(1.0) == pytest.approx(1.0)
    assert 3.7 < mean_ocv_per_cell() < 3.85
    assert 0.45 < ocv_energy_fraction(0.5) < 0.5  # the upper half holds more energy (higher voltage)


def _fly_constant_power(b: Battery, power_w: float, dt_s: float = 1.0) -> float:
    t = 0.0
    while not b.empty:
        # Current that delivers power_w at the loaded terminal voltage: P = (Voc - I R) I.
        voc, r = b.open_circuit_voltage_v, b.internal_resistance_ohm
        current = (voc - np.sqrt(voc * voc - 4.0 * r * power_w)) / (2.0 * r)
        b.step(current, dt_s)
        t += dt_s
    return t


def test_24wh_at_30w_lasts_40_to_50_minutes():
    minutes = _fly_constant_power(Battery(capacity_wh=24.0), 30.0) / 60.0
    assert 40.0 <= minutes <= 50.0


def test_empty_when_loaded_voltage_falls_below_cutoff():
    b = Battery(soc=0.02)
    b.step(0.5, 0.1)
    assert not b.empty
    b.step(40.0, 0.1)  # a large current sags the pack under 3.3 V per cell
    assert b.voltage_v < CUTOFF_V_PER_CELL * 3
    assert b.empty


def test_empty_when_charge_is_used_up():
    b = Battery(capacity_wh=0.01)
    for _ in range(100):
        b.step(1.0, 1.0)
    assert b.soc == 0.0 and b.empty


def test_mavlink_values_carry_mavlink_units():
    b = Battery()
    b.step(2.5, 3600.0)  # 2.5 Ah
    r = b.mavlink_values()
    assert r.voltage_battery_mv == round(1000 * b.voltage_v)
    assert r.current_battery_ca == 250
    assert r.current_consumed_mah == 2500 or abs(r.current_consumed_mah - 2500) <= 1
    assert r.energy_consumed_hj == round(36.0 * b.consumed_wh)
    assert r.battery_remaining_pct == round(b.remaining_pct)
    assert len(r.cell_voltages_mv) == 10
    assert r.cell_voltages_mv[:3] == (round(1000 * b.voltage_v / 3),) * 3
    assert r.cell_voltages_mv[3:] == (UINT16_MAX,) * 7


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"capacity_wh": 0.0}, "capacity_wh"),
        ({"capacity_wh": float("nan")}, "capacity_wh"),
        ({"capacity_wh": "lots"}, "capacity_wh"),
        ({"cells": 0}, "cells"),
        ({"soc": 1.5}, "soc"),
        ({"internal_resistance_ohm": -0.1}, "internal_resistance_ohm"),
    ],
)
def test_bad_settings_raise_user_error_naming_them(kwargs, word):
    with pytest.raises(UserError, match=word):
        Battery(**kwargs)
