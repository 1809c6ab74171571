"""The aircraft, hurt: GPS loss and glitch, a failing cell, voltage sag, a gust.

`VehicleFaults` turns the scenario's faults into calls on `VehicleFaultHooks`, the
few things a failure does to the simulated vehicle; `SimVehicleHooks` does them to
our MAVLink vehicle (`sim/mavlink/endpoint.py`) and its battery and airframe. What
the vehicle then does about it (its failsafes) is the vehicle's business.

GPS loss: the receiver has no fix (GPS_RAW_INT fix type NO_FIX, no satellites) and
the autopilot's position (GLOBAL_POSITION_INT) is dead reckoning, drifting away at
DEAD_RECKONING_DRIFT_MPS. GPS glitch: fix and estimate jump `offset_m` towards
`bearing_deg` (the autopilot's EKF follows the glitched receiver: the worst case),
and the receiver's own accuracy claim (h_acc) rises to the size of the jump.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Protocol

from cosim.sim.faults.log import FaultLog, Windows

VEHICLE_KINDS = ("gps_loss", "gps_glitch", "battery_capacity_loss", "voltage_sag", "gust")
DEAD_RECKONING_DRIFT_MPS = 1.0  # position error growth without GPS (wind estimate error, assumed)
DEAD_RECKONING_BEARING_DEG = 135.0
NO_FIX_H_ACC_M = 99.0


class VehicleFaultHooks(Protocol):
    def gps_lost(self, lost: bool) -> None: ...
    def gps_offset(self, east_m: float, north_m: float) -> None: ...
    def lose_charge(self, fraction: float) -> None: ...
    def voltage_sag(self, sag_v: float) -> None: ...
    def gust(self, start_s: float, duration_s: float, amplitude_mps: float, from_deg: float) -> None: ...


class _FaultyGps:
    """The endpoint's GPS receiver (gps.GpsModel) with loss and glitch."""

    def __init__(self, inner):
        self.inner = inner
        self.lost = False
        self.offset_en = (0.0, 0.0)
        self.offset_h_acc_m = 0.0

    def due(self, t_s: float) -> bool:
        return self.inner.due(t_s)

    def fix(self, t_s, east_m, north_m, up_m, vel_ned_mps):
        f = self.inner.fix(t_s, east_m, north_m, up_m, vel_ned_mps)
        if self.lost:
            return replace(f, satellites=0, h_acc_m=NO_FIX_H_ACC_M, v_acc_m=NO_FIX_H_ACC_M)
        if self.offset_en != (0.0, 0.0):
            return replace(f, east_m=f.east_m + self.offset_en[0], north_m=f.north_m + self.offset_en[1],
                           h_acc_m=max(f.h_acc_m, self.offset_h_acc_m))
        return f


class _FaultyEkf:
    """The autopilot's position estimate (gps.EkfPositionModel) dead reckoning or glitched."""

    def __init__(self, inner, gps: _FaultyGps):
        self.inner = inner
        self._gps = gps
        self._t_lost_s: float | None = None

    def estimate(self, t_s, east_m, north_m, up_m):
        e, n, u = self.inner.estimate(t_s, east_m, north_m, up_m)
        if self._gps.lost:
            if self._t_lost_s is None:
                self._t_lost_s = t_s
            d = DEAD_RECKONING_DRIFT_MPS * (t_s - self._t_lost_s)
            b = math.radians(DEAD_RECKONING_BEARING_DEG)
            return e + d * math.sin(b), n + d * math.cos(b), u
        self._t_lost_s = None
        de, dn = self._gps.offset_en
        return e + de, n + dn, u


class SimVehicleHooks:
    """VehicleFaultHooks on the co-simulation's MavlinkVehicle (`mav`) and its Vehicle."""

    def __init__(self, mav):
        self.mav = mav
        self.vehicle = mav.vehicle
        self._gps = _FaultyGps(mav.gps)
        mav.gps = self._gps
        mav.ekf = _FaultyEkf(mav.ekf, self._gps)

    def gps_lost(self, lost: bool) -> None:
        self._gps.lost = bool(lost)

    def gps_offset(self, east_m: float, north_m: float) -> None:
        self._gps.offset_en = (float(east_m), float(north_m))
        self._gps.offset_h_acc_m = math.hypot(east_m, north_m)

    def lose_charge(self, fraction: float) -> None:
        self.vehicle.battery.lose_charge(fraction)

    def voltage_sag(self, sag_v: float) -> None:
        self.vehicle.battery.sag_v = float(sag_v)

    def gust(self, start_s: float, duration_s: float, amplitude_mps: float, from_deg: float) -> None:
        self.vehicle.airframe.set_gust(start_s, duration_s, amplitude_mps, from_deg)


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
