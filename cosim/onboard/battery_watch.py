"""What the autopilot's battery telemetry says, for the reserve rule and the planner.

    battery = BatteryWatch(capacity_wh=24.0, report=print)
    for each Battery event: if battery.on_battery(ev): ...the pack changed (battery.capacity_wh)
    battery.power_w, battery.energy_used_wh, battery.remaining_wh, battery.pct, battery.source

Power. The reserve rule wants a mean, not one gust: the electrical power is the
slope of the autopilot's energy counter (BATTERY_STATUS energy_consumed) over
POWER_WINDOW_S (a 1 Hz sample of V * I misses the current's spikes and read
20 % low); without a counter, SYS_STATUS V * I smoothed over POWER_TAU_S.

Energy. Used: the counter, else the scenario's pack less its remaining
percentage; left: the pack less the energy used (or the pack times the
percentage).

Whose pack. The scenario's `capacity_wh` (`source` 'scenario battery') unless
the vehicle's own telemetry shows another: once its remaining percentage has
fallen CAPACITY_MIN_DROP_PCT points, energy used over fraction used gives its
pack's size (`energy.pack_capacity_wh`), and one more than CAPACITY_MISMATCH
off the scenario's replaces it (`source` 'vehicle telemetry'; then left = that
size times the vehicle's percentage). Our simulated aircraft flies the
scenario's pack, so `cosim run` keeps it; ArduPlane SITL's default pack is
about twice the eBee's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from cosim.onboard.energy import CAPACITY_MISMATCH, pack_capacity_wh
from cosim.onboard.mavlink import telemetry as tm

POWER_WINDOW_S = 60.0
POWER_TAU_S = 30.0  # smoothing of V * I when the autopilot reports no energy counter
SCENARIO_BATTERY = "scenario battery"
VEHICLE_TELEMETRY = "vehicle telemetry"


class BatteryWatch:
    """See the module docstring. `report(text)` hears the change of pack."""

    def __init__(self, capacity_wh: float, report: Callable[[str], None]):
        self.scenario_capacity_wh = capacity_wh
        self.capacity_wh = capacity_wh  # the pack in use
        self.source = SCENARIO_BATTERY
        self.report = report
        self.power_w: float | None = None
        self.energy_used_wh = 0.0
        self.remaining_wh = capacity_wh
        self.pct: float | None = None  # the vehicle's remaining percentage, last reported
        self._energy_hist: deque[tuple[float, float]] = deque()  # (t_s, energy consumed J)
        self._t_power_s: float | None = None
        self._pack_first: tuple[float, float] | None = None  # (energy used Wh, remaining %) first seen

    def on_battery(self, ev: tm.Battery) -> bool:
        """Take one SYS_STATUS / BATTERY_STATUS event; True when the vehicle's pack replaced the scenario's."""
        changed = False
        if ev.energy_consumed_j is not None and ev.remaining_pct is not None:
            changed = self._check_pack(ev.energy_consumed_j / 3600.0, ev.remaining_pct)
        if self.source == VEHICLE_TELEMETRY:
            self._on_battery_of_vehicle(ev)
            return changed
        if ev.energy_consumed_j is not None:
            self._power_from_counter(ev)
        elif ev.voltage_v is not None and ev.current_a is not None and ev.source == "SYS_STATUS" \
                and not self._energy_hist:
            p = ev.voltage_v * ev.current_a
            if self.power_w is None:
                self.power_w = p
            else:
                a = min(1.0, max(0.0, ev.t_s - self._t_power_s) / POWER_TAU_S)
                self.power_w += a * (p - self.power_w)
            self._t_power_s = ev.t_s
        if ev.energy_consumed_j is not None:
            self.energy_used_wh = ev.energy_consumed_j / 3600.0
            self.remaining_wh = self.capacity_wh - self.energy_used_wh
        elif ev.remaining_pct is not None and ev.source == "SYS_STATUS":
            self.remaining_wh = self.capacity_wh * ev.remaining_pct / 100.0
            self.energy_used_wh = self.capacity_wh - self.remaining_wh
        if ev.remaining_pct is not None:
            self.pct = ev.remaining_pct
        return changed

    def _power_from_counter(self, ev: tm.Battery) -> None:
        """Power = slope of the energy counter over POWER_WINDOW_S."""
        hist = self._energy_hist
        hist.append((ev.t_s, ev.energy_consumed_j))
        while len(hist) > 2 and hist[1][0] <= ev.t_s - POWER_WINDOW_S:
            hist.popleft()
        span_s = hist[-1][0] - hist[0][0]
        if span_s >= POWER_WINDOW_S / 4:
            self.power_w = (hist[-1][1] - hist[0][1]) / span_s

    def _check_pack(self, used_wh: float, remaining_pct: float) -> bool:
        """Take the vehicle's pack when its telemetry shows one clearly not the scenario's."""
        if self._pack_first is None:
            self._pack_first = (used_wh, remaining_pct)
            return False
        if self.source == VEHICLE_TELEMETRY:
            return False
        cap = pack_capacity_wh(self._pack_first, (used_wh, remaining_pct))
        scenario_wh = self.scenario_capacity_wh
        if cap is None or abs(cap - scenario_wh) <= CAPACITY_MISMATCH * scenario_wh:
            return False
        self.source = VEHICLE_TELEMETRY
        self.capacity_wh = cap
        self.report(f"the vehicle's own battery telemetry says its pack holds {cap:.1f} Wh "
                    f"({used_wh - self._pack_first[0]:.2f} Wh used for {self._pack_first[1] - remaining_pct:g} % "
                    f"of it), not the scenario's {scenario_wh:g} Wh: the reserve rule uses the vehicle's pack")
        return True

    def _on_battery_of_vehicle(self, ev: tm.Battery) -> None:
        """The vehicle's pack: its remaining % of the size its telemetry gave."""
        if ev.energy_consumed_j is not None:
            self.energy_used_wh = ev.energy_consumed_j / 3600.0
            self._power_from_counter(ev)
        if ev.remaining_pct is not None:
            self.remaining_wh = self.capacity_wh * ev.remaining_pct / 100.0
            self.pct = ev.remaining_pct
