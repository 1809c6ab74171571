"""The aircraft, hurt: GPS loss and glitch, a failing cell, voltage sag, a gust.

`VehicleFaults` turns the scenario's faults into calls on `VehicleFaultHooks`, the
few things a failure does to the simulated vehicle; `SimVehicleHooks` makes them
through our MAVLink vehicle's own fault hooks (`sim/mavlink/endpoint.py`,
docs/failsafes.md) and the airframe's gust. What the vehicle then does about it
(dead reckoning, its failsafes: FS_LONG_ACTN, BATT_FS_*) is the vehicle's business.

GPS loss: no fix (GPS_RAW_INT NO_FIX), dead reckoning. GPS glitch: fix, estimate and
navigation jump `offset_m` towards `bearing_deg` (the EKF follows the glitched
receiver: the worst case). Capacity loss: `percent` of the charge left is gone
at once. Voltage sag: `sag_v` off the terminal voltage while it lasts.
"""

from __future__ import annotations

import math
from typing import Protocol

from cosim.sim.faults.log import FaultLog, Windows

VEHICLE_KINDS = ("gps_loss", "gps_glitch", "battery_capacity_loss", "voltage_sag", "gust")


class VehicleFaultHooks(Protocol):
    def gps_lost(self, lost: bool) -> None: ...
    def gps_offset(self, east_m: float, north_m: float) -> None: ...
    def lose_charge(self, fraction: float) -> None: ...
    def voltage_sag(self, sag_v: float) -> None: ...
    def gust(self, start_s: float, duration_s: float, amplitude_mps: float, from_deg: float) -> None: ...


class SimVehicleHooks:
    """VehicleFaultHooks on the co-simulation's MavlinkVehicle (`mav`: its fault hooks, see
    docs/failsafes.md) and the airframe (the gust)."""

    def __init__(self, mav):
        self.mav = mav

    def gps_lost(self, lost: bool) -> None:
        self.mav.set_gps_available(not lost)

    def gps_offset(self, east_m: float, north_m: float) -> None:
        self.mav.set_gps_glitch(east_m, north_m)

    def lose_charge(self, fraction: float) -> None:
        self.mav.lose_battery_capacity(fraction)

    def voltage_sag(self, sag_v: float) -> None:
        self.mav.set_battery_sag(sag_v)

    def gust(self, start_s: float, duration_s: float, amplitude_mps: float, from_deg: float) -> None:
        self.mav.vehicle.airframe.set_gust(start_s, duration_s, amplitude_mps, from_deg)


class VehicleFaults:
    """Applies the vehicle faults of a scenario at their times; `tick(t_s)` once per co-simulation tick."""

    def __init__(self, faults, hooks: VehicleFaultHooks, log: FaultLog):
        self._faults = [f for f in faults if f.kind in VEHICLE_KINDS]
        self._windows = Windows(self._faults)
        self._hooks = hooks
        self._log = log
        self._on: set[int] = set()

    def tick(self, t_s: float) -> None:
        active = {id(f) for f in self._windows.active(t_s)}
        for f in self._faults:
            key = id(f)
            if key in active and key not in self._on:
                self._on.add(key)
                self._begin(f, t_s)
            elif key not in active and key in self._on:
                self._on.discard(key)
                self._end(f)

    def _begin(self, f, t_s: float) -> None:
        h = self._hooks
        if f.kind == "gps_loss":
            h.gps_lost(True)
        elif f.kind == "gps_glitch":
            b = math.radians(f.bearing_deg)
            h.gps_offset(f.offset_m * math.sin(b), f.offset_m * math.cos(b))
        elif f.kind == "battery_capacity_loss":
            h.lose_charge(f.percent / 100.0)
        elif f.kind == "voltage_sag":
            h.voltage_sag(f.sag_v)
        elif f.kind == "gust":
            h.gust(t_s, f.duration_s, f.amplitude_mps, f.from_deg)

    def _end(self, f) -> None:
        h = self._hooks
        if f.kind == "gps_loss":
            h.gps_lost(False)
        elif f.kind == "gps_glitch":
            h.gps_offset(0.0, 0.0)
        elif f.kind == "voltage_sag":
            h.voltage_sag(0.0)
