"""A LiPo battery pack (3S by default): charge, voltage sag, energy bookkeeping.

JSBSim has no battery, so the pack is integrated here from the current the
motor draws (AirframeState.motor_current_a), and its terminal voltage is fed
back to the motor (Airframe.set_supply_voltage).

Model (a Thevenin cell without the RC branch):
    V_oc = cells * OCV(SoC)                       open-circuit voltage, V
    V    = V_oc - I * R                           terminal voltage under load, V
    dSoC/dt = -I / (3600 * Q_Ah)                  charge (coulomb) counting
    E_out = integral V * I dt                     energy delivered, J
OCV(SoC) is a typical LiPo discharge curve per cell, 4.20 V full, 3.30 V
empty, flat near 3.7-3.8 V in the middle. The charge capacity Q_Ah is chosen
so that the open-circuit energy Q * integral OCV dSoC equals capacity_wh
(a "24 Wh" pack stores 24 Wh at the open-circuit voltage; what it delivers
is that less the I^2 R loss).

The pack is empty when SoC reaches 0 or the loaded voltage falls below
3.3 V per cell (the usual LiPo cut-off).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from cosim.errors import UserError

# Per-cell open-circuit voltage vs state of charge (typical LiPo shape).
_SOC = (0.00, 0.03, 0.06, 0.10, 0.15, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00)
_OCV = (3.30, 3.45, 3.55, 3.62, 3.67, 3.70, 3.74, 3.77, 3.80, 3.84, 3.90, 3.97, 4.07, 4.20)
CUTOFF_V_PER_CELL = 3.3
MAVLINK_CELLS = 10  # BATTERY_STATUS.voltages has 10 entries; unused ones are UINT16_MAX
UINT16_MAX = 65535
INT16_MAX = 32767


def ocv_per_cell(soc: float) -> float:
    """Open-circuit voltage of one cell (V) at state of charge soc (0..1, clipped)."""
    if soc <= 0.0:
        return _OCV[0]
    if soc >= 1.0:
        return _OCV[-1]
    i = bisect.bisect_right(_SOC, soc)
    s0, s1 = _SOC[i - 1], _SOC[i]
    v0, v1 = _OCV[i - 1], _OCV[i]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)


def mean_ocv_per_cell() -> float:
    """Integral of OCV over SoC in [0, 1] (V): the curve's average voltage (trapezoids are exact)."""
    return sum(0.5 * (_OCV[i] + _OCV[i + 1]) * (_SOC[i + 1] - _SOC[i]) for i in range(len(_SOC) - 1))


def ocv_energy_fraction(soc: float) -> float:
    """Fraction of the open-circuit energy stored between SoC 0 and soc (0..1)."""
    soc = min(1.0, max(0.0, soc))
    e = 0.0
    for i in range(len(_SOC) - 1):
        s0, s1 = _SOC[i], _SOC[i + 1]
        if soc <= s0:
            break
        hi = min(soc, s1)
        e += 0.5 * (_OCV[i] + ocv_per_cell(hi)) * (hi - s0)
    return e / mean_ocv_per_cell()


def _number(name: str, value, positive: bool) -> float:
    """A finite float >= 0 (> 0 if positive), else UserError naming the battery setting."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"battery {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (positive and v == 0.0):
        kind = "positive" if positive else "non-negative"
        raise UserError(f"battery {name} must be a {kind} finite number, got {value!r}")
    return v


@dataclass(frozen=True, slots=True)
class BatteryReport:
    """What SYS_STATUS and BATTERY_STATUS carry, in their MAVLink units.

    SYS_STATUS: voltage_battery (mV), current_battery (cA), battery_remaining (%).
    BATTERY_STATUS: voltages[10] (mV per cell, UINT16_MAX = unused),
    current_battery (cA), current_consumed (mAh), energy_consumed (hJ),
    battery_remaining (%), temperature (cdegC, INT16_MAX = unknown).
    """

    voltage_battery_mv: int
    current_battery_ca: int
    battery_remaining_pct: int
    cell_voltages_mv: tuple[int, ...]
    current_consumed_mah: int
    energy_consumed_hj: int
    temperature_cdegc: int = INT16_MAX


class Battery:
    """LiPo pack, stepped with the current drawn; see module docstring."""

    def __init__(self, capacity_wh: float = 24.0, cells: int = 3, internal_resistance_ohm: float = 0.06,
                 soc: float = 1.0):
        capacity_wh = _number("capacity_wh", capacity_wh, positive=True)
        internal_resistance_ohm = _number("internal_resistance_ohm", internal_resistance_ohm, positive=False)
        soc = _number("soc", soc, positive=False)
        if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
            raise UserError(f"battery cells must be a positive integer, got {cells!r}")
        if soc > 1.0:
            raise UserError(f"battery soc must be in 0..1, got {soc!r}")
        self.capacity_wh = float(capacity_wh)
        self.cells = int(cells)
        self.internal_resistance_ohm = float(internal_resistance_ohm)
        # Charge capacity such that cells * Q * mean OCV = capacity_wh.
        self.capacity_ah = self.capacity_wh / (self.cells * mean_ocv_per_cell())
        self._soc = float(soc)
        self._current_a = 0.0
        self._consumed_ah = 0.0
        self._consumed_wh = 0.0
        self._sag_v = 0.0
        self._voltage_v = self.open_circuit_voltage_v

    # -------------------------------------------------------------- dynamics

    def step(self, current_a: float, dt_s: float) -> None:
        """Draw current_a (A, > 0 discharges) for dt_s seconds.

        The terminal voltage for the interval is the one at its start under this
        current (left-point rule); energy and charge are accumulated with it.
        """
        i = float(current_a)
        soc = self._soc
        v = self.cells * ocv_per_cell(soc) - i * self.internal_resistance_ohm - self._sag_v
        self._current_a = i
        self._voltage_v = v
        dq_ah = i * dt_s / 3600.0
        self._consumed_ah += dq_ah
        self._consumed_wh += v * dq_ah
        soc -= dq_ah / self.capacity_ah
        self._soc = soc if soc > 0.0 else 0.0  # max(0.0, soc), NaN included, without the call

    # -------------------------------------------------------------- faults (for a fault injector)

    def lose_capacity(self, fraction: float) -> None:
        """A failing cell: `fraction` (0..1) of the charge left is gone at once.

        The state of charge drops, so the voltage drops with it; the coulomb count
        (consumed_mah) does not see it, as a real current sensor would not, so only a
        voltage failsafe (BATT_LOW_VOLT / BATT_CRT_VOLT) can notice.
        """
        f = _number("lose_capacity fraction", fraction, positive=False)
        if f > 1.0:
            raise UserError(f"battery lose_capacity fraction must be in 0..1, got {fraction!r}")
        self._soc *= 1.0 - f

    def set_voltage_sag(self, sag_v: float) -> None:
        """An extra drop of the terminal voltage by sag_v volts (>= 0; 0 ends it) from the next
        step on: a failing cell's or connector's resistance. Counted in voltage_v, in the supply
        the motor sees and in the energy delivered."""
        self._sag_v = _number("voltage sag_v", sag_v, positive=False)

    @property
    def voltage_sag_v(self) -> float:
        return self._sag_v

    # -------------------------------------------------------------- readings

    @property
    def soc(self) -> float:
        """State of charge, 0..1."""
        return self._soc

    @property
    def open_circuit_voltage_v(self) -> float:
        return self.cells * ocv_per_cell(self._soc)

    @property
    def voltage_v(self) -> float:
        """Terminal voltage under the last current drawn, V."""
        return self._voltage_v

    def voltage_at(self, current_a: float) -> float:
        """Terminal voltage now if current_a were drawn, V."""
        return self.open_circuit_voltage_v - current_a * self.internal_resistance_ohm - self._sag_v

    @property
    def current_a(self) -> float:
        return self._current_a

    @property
    def remaining_pct(self) -> float:
        """Remaining charge, percent of full."""
        return 100.0 * self._soc

    @property
    def consumed_mah(self) -> float:
        return 1000.0 * self._consumed_ah

    @property
    def consumed_wh(self) -> float:
        """Energy delivered at the terminals so far (integral of V * I), Wh."""
        return self._consumed_wh

    @property
    def energy_remaining_wh(self) -> float:
        """Open-circuit energy left in the pack, Wh (what a zero-current discharge would give)."""
        return self.capacity_wh * ocv_energy_fraction(self._soc)

    @property
    def empty(self) -> bool:
        """SoC at 0, or loaded voltage below the 3.3 V/cell cut-off."""
        return self._soc <= 0.0 or self._voltage_v < CUTOFF_V_PER_CELL * self.cells

    def mavlink_values(self) -> BatteryReport:
        """The pack in SYS_STATUS / BATTERY_STATUS units (ints, clipped to the fields' ranges)."""
        v_mv = int(round(1000.0 * self._voltage_v))
        cell_mv = int(round(1000.0 * self._voltage_v / self.cells))
        n = min(self.cells, MAVLINK_CELLS)
        cells = tuple([min(UINT16_MAX - 1, max(0, cell_mv))] * n + [UINT16_MAX] * (MAVLINK_CELLS - n))
        return BatteryReport(
            voltage_battery_mv=min(UINT16_MAX - 1, max(0, v_mv)),
            current_battery_ca=min(INT16_MAX, max(-INT16_MAX, int(round(100.0 * self._current_a)))),
            battery_remaining_pct=int(round(self.remaining_pct)),
            cell_voltages_mv=cells,
            current_consumed_mah=int(round(self.consumed_mah)),
            energy_consumed_hj=int(round(self._consumed_wh * 36.0)),  # 1 Wh = 3600 J = 36 hJ
        )
