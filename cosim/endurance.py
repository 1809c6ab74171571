"""Pre-flight endurance budget (`cosim check`): can this battery fly this search?

The power comes from the airframe itself: the JSBSim eBee flown by the
autopilot in calm air at the scenario's airspeed, once straight and level and
once on a loiter of the scenario's radius (a banked circle costs more). The
budget then adds, in the scenario's mean wind:

- the scan: the zig-zag waypoints the planner will fly, leg by leg, at the
  ground speed the wind triangle gives each leg;
- the search: the rest of the search budget, at loiter power;
- the way home: from the point of the area that is costliest to come home from,
  straight into whatever the wind does there;
- the reserve: the percentage of the pack that must be left on landing.

The same wind-triangle arithmetic drives the in-flight reserve rule
(`cosim/onboard/energy.py`), which turns the aircraft home when the energy left
reaches the way home plus the reserve.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cosim.onboard.locate.area import Area
from cosim.onboard.energy import leg, leg_energy_wh, wind_to_en
from cosim.onboard.locate.scan import scan_waypoints
from cosim.scenario import Scenario
from cosim.sim.flight.flight_card import fly, make_vehicle
from cosim.sim.flight.modes import Mode

SETTLE_S = 30.0
MEASURE_S = 60.0


@dataclass(frozen=True)
class PowerModel:
    """Electrical power (W) the airframe draws at one airspeed, measured by flying it."""

    airspeed_mps: float
    cruise_w: float
    loiter_w: float
    loiter_radius_m: float


def measure_power(airspeed_mps: float, loiter_radius_m: float, seed: int = 0) -> PowerModel:
    """Fly the eBee (calm air) straight and on a loiter; mean battery power after settling."""
    v = make_vehicle(airspeed_mps=airspeed_mps, seed=seed)
    v.autopilot.set_mission([(0.0, 100_000.0, v.state.up_m)])
    v.autopilot.set_mode(Mode.AUTO)
    fly(v, SETTLE_S)
    cruise = float(fly(v, MEASURE_S).power_w.mean())
    v = make_vehicle(start=(0.0, -loiter_radius_m, 100.0, 90.0), airspeed_mps=airspeed_mps, seed=seed)
    v.autopilot.guided((0.0, 0.0), loiter_radius_m, True, 100.0)
    fly(v, SETTLE_S)
    loiter = float(fly(v, MEASURE_S).power_w.mean())
    return PowerModel(airspeed_mps, cruise, loiter, loiter_radius_m)


@dataclass(frozen=True)
class Budget:
    capacity_wh: float
    reserve_pct: float
    wind_mps: float
    wind_from_deg: float
    cruise_power_w: float
    loiter_power_w: float
    scan_s: float
    scan_wh: float
    search_s: float
    search_wh: float
    home_s: float
    home_wh: float
    reserve_wh: float
    needed_wh: float
    margin_wh: float
    max_search_budget_s: float  # the longest search budget this pack allows
    verdict: str  # "ok" | "insufficient" | "wind_too_strong"

    def as_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def worst_home(area: Area, home_en, airspeed_mps: float, wind_en, power_w: float, n: int = 11) -> tuple[float, float]:
    """(time s, energy Wh) of the costliest straight flight home from a point of the area
    (a grid that includes the corners)."""
    points = [(x, y) for x in np.linspace(0.0, area.width_m, n) for y in np.linspace(0.0, area.height_m, n)]
    p = max(points, key=lambda q: leg_energy_wh(q, home_en, airspeed_mps, wind_en, power_w))
    return leg(p, home_en, airspeed_mps, wind_en)[0], leg_energy_wh(p, home_en, airspeed_mps, wind_en, power_w)


def budget(scenario: Scenario, power: PowerModel | None = None) -> Budget:
    f, w, b = scenario.flight, scenario.wind, scenario.battery
    if power is None:
        power = measure_power(f.airspeed_mps, f.loiter_radius_m)
    wind_en = wind_to_en(w.speed_mps, w.from_deg)
    area = Area(scenario.area.width_m, scenario.area.height_m)
    path = [f.start_en] + scan_waypoints(area, scenario.planner.n_init)
    legs = list(zip(path, path[1:]))
    scan_s = sum(leg(a, c, f.airspeed_mps, wind_en)[0] for a, c in legs)
    scan_wh = sum(leg_energy_wh(a, c, f.airspeed_mps, wind_en, power.cruise_w) for a, c in legs)
    search_s = max(0.0, scenario.budget.search_s - scan_s)
    home_s, home_wh = worst_home(area, f.home_en, f.airspeed_mps, wind_en, power.cruise_w)
    search_wh = max(power.loiter_w, power.cruise_w) * search_s / 3600.0
    reserve_wh = b.capacity_wh * b.reserve_pct / 100.0
    needed = scan_wh + search_wh + home_wh + reserve_wh
    spare_wh = b.capacity_wh - reserve_wh - home_wh - scan_wh
    max_search = scan_s + max(0.0, spare_wh) * 3600.0 / max(power.loiter_w, power.cruise_w)
    if not np.isfinite(scan_s + home_s):
        verdict = "wind_too_strong"
    else:
        verdict = "ok" if needed <= b.capacity_wh else "insufficient"
    return Budget(b.capacity_wh, b.reserve_pct, w.speed_mps, w.from_deg, power.cruise_w, power.loiter_w,
                  scan_s, scan_wh, search_s, search_wh, home_s, home_wh, reserve_wh, needed,
                  b.capacity_wh - needed, max_search if np.isfinite(max_search) else 0.0, verdict)


def describe(bud: Budget, scenario: Scenario) -> str:
    lines = [
        f"endurance budget for {scenario.name}: {bud.capacity_wh:g} Wh pack, wind {bud.wind_mps:g} m/s "
        f"from {bud.wind_from_deg:g} deg, {scenario.flight.airspeed_mps:g} m/s airspeed",
        f"  measured power: cruise {bud.cruise_power_w:.1f} W, loiter {bud.loiter_power_w:.1f} W",
        f"  scan      {bud.scan_s / 60:6.1f} min  {bud.scan_wh:6.2f} Wh",
        f"  search    {bud.search_s / 60:6.1f} min  {bud.search_wh:6.2f} Wh",
        f"  way home  {bud.home_s / 60:6.1f} min  {bud.home_wh:6.2f} Wh  (worst point of the area, into the wind)",
        f"  reserve   {bud.reserve_pct:6.0f} %    {bud.reserve_wh:6.2f} Wh",
        f"  needed {bud.needed_wh:.2f} Wh of {bud.capacity_wh:g} Wh: margin {bud.margin_wh:+.2f} Wh",
    ]
    if bud.verdict == "ok":
        lines.append("verdict: OK - the pack flies the scan, the whole search budget and the way home with its reserve")
    elif bud.verdict == "wind_too_strong":
        lines.append("verdict: NO - the wind is too strong to fly some leg or to come home")
    else:
        lines.append(f"verdict: NO - insufficient; this pack allows a search budget of about "
                     f"{bud.max_search_budget_s / 60:.1f} min (budget.search_s = {bud.max_search_budget_s:.0f}); "
                     f"in flight the mission will turn home on its reserve")
    return "\n".join(lines)
