"""The standard flight card: what the eBee model and its autopilot do, measured by flying.

Each test point flies a `Vehicle` (JSBSim airframe + autopilot + battery) in
simulated time and samples its state at SAMPLE_HZ:

- cruise: AUTO along a straight leg at TRIM_ARSPD, calm air: airspeed, height
  and electrical power (battery terminal V * I).
- endurance: cruise from a full pack until the battery reports 0 % (flown), or
  the usable energy divided by the cruise power (extrapolated).
- stall: wings level, height held, the airspeed demand ramped down at 1 kt/s:
  the slowest speed seen before the height can no longer be held.
- max level speed: wings level, full throttle, height held.
- min turn radius: GUIDED about a 1 m circle so the bank sits on LIM_ROLL_CD;
  a least-squares circle fitted to the ground track.
- loiter: GUIDED circle in a steady wind (and optional turbulence), captured
  from outside, settled, then measured.

`run_card` returns the JSON-ready dict tools/flight_report.py prints. Speed
figures use the wall clock, and only there (they are benchmarks, not logic).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.sim.flight.airframe import Airframe
from cosim.sim.flight.autopilot import AutopilotParams, Mode
from cosim.sim.flight.vehicle import Vehicle

SAMPLE_HZ = 10
_STEPS_PER_SAMPLE = Airframe.RATE_HZ // SAMPLE_HZ
CARD_ORIGIN = GeoOrigin(46.52, 6.57, 400.0)   # near Lausanne (EPFL), ground 400 m above the ellipsoid
CARD_UP_M = 100.0
CRUISE_AIRSPEED_MPS = 15.8


@dataclass(frozen=True, slots=True)
class Track:
    """State samples at SAMPLE_HZ. Arrays (N,): t_s, east_m, north_m, up_m, airspeed_mps, power_w, ..."""

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    up_m: np.ndarray
    airspeed_mps: np.ndarray
    power_w: np.ndarray
    roll_rad: np.ndarray
    up_dem_m: np.ndarray

    def after(self, t_s: float) -> "Track":
        """The samples at or after t_s."""
        k = self.t_s >= t_s
        return Track(*(getattr(self, f.name)[k] for f in dataclasses.fields(self)))


def fly(vehicle: Vehicle, duration_s: float, until=None) -> Track:
    """Step the vehicle for duration_s (or until `until(vehicle)` is true), sampling at SAMPLE_HZ."""
    n = int(round(duration_s * SAMPLE_HZ))
    rows = np.empty((n + 1, 8))
    k = 0
    for k in range(n + 1):
        s = vehicle.state
        b = vehicle.battery
        rows[k] = (s.t_s, s.east_m, s.north_m, s.up_m, s.airspeed_mps, b.voltage_v * b.current_a,
                   s.roll_rad, vehicle.autopilot.up_dem_m)
        if k == n or (until is not None and until(vehicle)):
            break
        vehicle.step(_STEPS_PER_SAMPLE)
    rows = rows[: k + 1]
    return Track(*rows.T.copy())


def make_vehicle(start=(0.0, 0.0, CARD_UP_M, 0.0), airspeed_mps=CRUISE_AIRSPEED_MPS, wind_mps=0.0,
                 wind_from_deg=0.0, turbulence="none", seed=0, params: AutopilotParams | None = None,
                 battery_capacity_wh=24.0, mode=Mode.LOITER) -> Vehicle:
    return Vehicle(CARD_ORIGIN, start, airspeed_mps, wind_speed_mps=wind_mps, wind_from_deg=wind_from_deg,
                   turbulence=turbulence, battery_capacity_wh=battery_capacity_wh, seed=seed, params=params,
                   mode=mode)


# ---------------------------------------------------------------------------- cruise / endurance
@dataclass(frozen=True, slots=True)
class CruiseResult:
    airspeed_mean_mps: float
    airspeed_max_err_mps: float    # max |V - V_dem| after settling
    alt_max_err_m: float           # max |h - h_dem| after settling
    power_mean_w: float            # battery terminal V * I
    power_min_w: float
    power_max_w: float
    energy_wh: float               # drawn over the measured span
    duration_s: float


def fly_cruise(duration_s: float = 300.0, settle_s: float = 10.0, seed: int = 0,
               airspeed_mps: float = CRUISE_AIRSPEED_MPS) -> CruiseResult:
    """AUTO along a straight leg north, calm air; measured after settle_s."""
    v = make_vehicle(airspeed_mps=airspeed_mps, seed=seed)
    v.autopilot.set_mission([(0.0, 100_000.0, CARD_UP_M)])
    v.autopilot.set_mode(Mode.AUTO)
    fly(v, settle_s)
    wh0 = v.battery.consumed_wh
    tr = fly(v, duration_s)
    return CruiseResult(
        airspeed_mean_mps=float(tr.airspeed_mps.mean()),
        airspeed_max_err_mps=float(np.max(np.abs(tr.airspeed_mps - airspeed_mps))),
        alt_max_err_m=float(np.max(np.abs(tr.up_m - CARD_UP_M))),
        power_mean_w=float(tr.power_w.mean()), power_min_w=float(tr.power_w.min()),
        power_max_w=float(tr.power_w.max()),
        energy_wh=float(v.battery.consumed_wh - wh0), duration_s=duration_s)


@dataclass(frozen=True, slots=True)
class EnduranceResult:
    endurance_min: float
    method: str          # "flown" or "extrapolated"


def endurance_flown(capacity_wh: float = 24.0, seed: int = 0, limit_s: float = 4.0 * 3600) -> EnduranceResult:
    """Cruise (AUTO, calm) from a full pack until the battery reports 0 % remaining."""
    v = make_vehicle(seed=seed, battery_capacity_wh=capacity_wh)
    v.autopilot.set_mission([(0.0, 1_000_000.0, CARD_UP_M)])
    v.autopilot.set_mode(Mode.AUTO)
    chunk = 60 * Airframe.RATE_HZ
    while v.battery.remaining_pct > 0.0 and v.t_s < limit_s:
        v.step(chunk)
    return EnduranceResult(v.t_s / 60.0, "flown")


def endurance_extrapolated(cruise: CruiseResult, capacity_wh: float = 24.0) -> EnduranceResult:
    """Usable energy over the measured cruise power (ignores the voltage sag near empty)."""
    return EnduranceResult(capacity_wh / (cruise.energy_wh / cruise.duration_s * 3600.0) * 60.0, "extrapolated")


# ---------------------------------------------------------------------------- envelope
STALL_ENTRY_RATE_MPS2 = 0.514    # 1 kt/s: the stall entry rate of the certification rules (CS/FAR 23)


def fly_stall(seed: int = 0, duration_s: float = 60.0, height_band_m: float = 2.0) -> float:
    """Stall speed (m/s): wings level, height held, speed demand ramped down at 1 kt/s.

    The stall is where the height can no longer be held: the slowest airspeed
    seen before the height first drops height_band_m below the entry height.
    """
    params = AutopilotParams(airspeed_min_mps=4.0, pitch_max_deg=35.0)
    v = make_vehicle(seed=seed, params=params, mode=Mode.FBWA)
    slowest = math.inf
    for k in range(int(duration_s * SAMPLE_HZ)):
        v.autopilot.set_airspeed(max(4.0, CRUISE_AIRSPEED_MPS - STALL_ENTRY_RATE_MPS2 * k / SAMPLE_HZ))
        v.step(_STEPS_PER_SAMPLE)
        s = v.state
        if s.up_m < CARD_UP_M - height_band_m:
            break
        slowest = min(slowest, s.airspeed_mps)
    return float(slowest)


def fly_max_level_speed(seed: int = 0, duration_s: float = 90.0) -> float:
    """Steady airspeed (m/s) at full throttle, wings level, height held."""
    params = AutopilotParams(airspeed_max_mps=60.0, tecs_spd_weight=0.0)
    v = make_vehicle(seed=seed, params=params, mode=Mode.FBWA)
    v.autopilot.set_airspeed(60.0)
    tr = fly(v, duration_s).after(duration_s - 10.0)
    return float(tr.airspeed_mps.mean())


def fit_circle(east_m: np.ndarray, north_m: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa fit) through points (N,): (centre_e, centre_n, radius), m."""
    a = np.column_stack([2.0 * east_m, 2.0 * north_m, np.ones_like(east_m)])
    b = east_m ** 2 + north_m ** 2
    (ce, cn, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(ce), float(cn), float(math.sqrt(c + ce * ce + cn * cn))


def fly_min_turn(seed: int = 0, duration_s: float = 90.0) -> float:
    """Ground radius (m) of the tightest circle at cruise speed in calm air (bank on its limit)."""
    v = make_vehicle(seed=seed)
    v.autopilot.guided((0.0, 0.0), 1.0, True, CARD_UP_M)
    tr = fly(v, duration_s).after(duration_s - 40.0)
    return fit_circle(tr.east_m, tr.north_m)[2]


# ---------------------------------------------------------------------------- loiter
@dataclass(frozen=True, slots=True)
class LoiterResult:
    wind_mps: float
    wind_from_deg: float
    radius_m: float
    ground_radius_mean_m: float
    ground_radius_rms_err_m: float
    alt_rms_err_m: float
    min_airspeed_mps: float       # over the whole flight, capture included
    max_radius_err_m: float       # after settling
    max_alt_err_m: float          # after settling
    turbulence: str

    def report(self) -> dict:
        """The keys issue 2 lists for each loiter case."""
        return {k: round(getattr(self, k), 3) for k in (
            "wind_mps", "wind_from_deg", "radius_m", "ground_radius_mean_m", "ground_radius_rms_err_m",
            "alt_rms_err_m", "min_airspeed_mps")}


def fly_loiter(wind_mps: float, wind_from_deg: float, radius_m: float, settle_s: float = 120.0,
               measure_s: float = 300.0, turbulence: str = "none", seed: int = 0,
               clockwise: bool = True) -> LoiterResult:
    """GUIDED circle of radius_m about (0, 0) at CARD_UP_M, entered from 2 radii south, nose into wind."""
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise UserError(f"loiter radius_m = {radius_m!r} must be > 0")
    heading = wind_from_deg if wind_mps > 0.0 else 90.0
    v = make_vehicle(start=(0.0, -2.0 * radius_m, CARD_UP_M, heading), wind_mps=wind_mps,
                     wind_from_deg=wind_from_deg, turbulence=turbulence, seed=seed)
    v.autopilot.guided((0.0, 0.0), radius_m, clockwise, CARD_UP_M)
    tr = fly(v, settle_s + measure_s)
    m = tr.after(settle_s)
    r = np.hypot(m.east_m, m.north_m)
    return LoiterResult(
        wind_mps=float(wind_mps), wind_from_deg=float(wind_from_deg), radius_m=float(radius_m),
        ground_radius_mean_m=float(r.mean()),
        ground_radius_rms_err_m=float(np.sqrt(np.mean((r - radius_m) ** 2))),
        alt_rms_err_m=float(np.sqrt(np.mean((m.up_m - CARD_UP_M) ** 2))),
        min_airspeed_mps=float(tr.airspeed_mps.min()),
        max_radius_err_m=float(np.max(np.abs(r - radius_m))),
        max_alt_err_m=float(np.max(np.abs(m.up_m - CARD_UP_M))),
        turbulence=str(turbulence))


# ---------------------------------------------------------------------------- speed
def realtime_factors(sim_s: float = 120.0, seed: int = 0, rounds: int = 6) -> tuple[float, float]:
    """(closed loop, bare JSBSim run()) simulated seconds per wall second, same model and process.

    Closed loop: Vehicle.step (airframe + autopilot + battery) loitering in a
    12 m/s wind. Bare: the same model's FGFDMExec.run() alone, no I/O. The
    two are interleaved in `rounds` rounds of sim_s / rounds each and the best
    round of each is kept (on a shared machine the slow rounds time the neighbours).
    """
    n = int(sim_s / rounds * Airframe.RATE_HZ)
    v = make_vehicle(wind_mps=12.0, seed=seed)
    v.autopilot.guided((0.0, 300.0), 100.0)
    af = Airframe(CARD_ORIGIN)
    af.reset(0.0, 0.0, CARD_UP_M, 0.0, CRUISE_AIRSPEED_MPS)
    run = af.fdm.run
    closed_s, bare_s = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        v.step(n)
        closed_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(n):
            run()
        bare_s.append(time.perf_counter() - t0)
    round_s = n / Airframe.RATE_HZ
    return round_s / min(closed_s), round_s / min(bare_s)


# ---------------------------------------------------------------------------- the card
FULL_LOITER_CASES = [(0.0, 0.0, 60.0)] + [(6.0, d, 100.0) for d in (0, 90, 180, 270)] + \
    [(12.0, d, 100.0) for d in (0, 45, 90, 135, 180, 225, 270, 315)]
QUICK_LOITER_CASES = [(0.0, 0.0, 60.0), (12.0, 0.0, 100.0), (12.0, 135.0, 100.0)]


def run_card(quick: bool = False, winds: list[float] | None = None, radius_m: float | None = None,
             seed: int = 0) -> dict:
    """Fly the card; returns the dict of issue 2 (flight_report.py prints it as JSON).

    winds: replaces the wind speeds of the loiter cases (each flown from 8
    directions, or 2 in quick mode; 0 once); radius_m: replaces every loiter radius.
    """
    cases = QUICK_LOITER_CASES if quick else FULL_LOITER_CASES
    if winds is not None:
        dirs = (0.0, 135.0) if quick else tuple(range(0, 360, 45))
        cases = []
        for w in winds:
            if not (math.isfinite(w) and 0.0 <= w <= 25.0):
                raise UserError(f"--wind {w!r} must be between 0 and 25 m/s")
            cases += [(w, 0.0, 60.0)] if w == 0.0 else [(w, float(d), 100.0) for d in dirs]
    if radius_m is not None:
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise UserError(f"--radius {radius_m!r} must be > 0 m")
        cases = [(w, d, radius_m) for w, d, _ in cases]
    cruise = fly_cruise(seed=seed)
    endurance = endurance_extrapolated(cruise) if quick else endurance_flown(seed=seed)
    settle_s, measure_s = (90.0, 180.0) if quick else (120.0, 300.0)
    loiters = [fly_loiter(w, d, r, settle_s, measure_s, seed=seed) for w, d, r in cases]
    closed_rtf, bare_rtf = realtime_factors(60.0 if quick else 120.0, seed, 3 if quick else 6)
    return {
        "cruise_airspeed_mps": round(cruise.airspeed_mean_mps, 3),
        "cruise_power_w": round(cruise.power_mean_w, 2),
        "endurance_min": round(endurance.endurance_min, 1),
        "endurance_method": endurance.method,
        "stall_speed_mps": round(fly_stall(seed), 2),
        "max_level_speed_mps": round(fly_max_level_speed(seed), 2),
        "min_turn_radius_m": round(fly_min_turn(seed), 1),
        "loiter": [lo.report() for lo in loiters],
        "realtime_factor": round(closed_rtf, 1),
        "bare_fdm_realtime_factor": round(bare_rtf, 1),
    }
