"""Energy to get home, and the in-flight reserve rule.

Pure wind-triangle arithmetic shared by the pre-flight budget (`cosim check`)
and the mission, which commands RTL when the energy left reaches the cost of
the way home plus the reserve.

Into a strong headwind the autopilot does what ArduPlane does with MIN_GNDSPD:
it raises the airspeed (up to ARSPD_FBW_MAX) to keep a minimum ground speed.
That leg then takes longer and costs more power; the power is scaled with the
cube of airspeed (parasitic drag dominates above cruise), an upper bound for
this airframe. A leg that would need more than the maximum airspeed cannot be
flown at all (infinite time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_GROUNDSPEED_MPS = 5.0  # ArduPlane MIN_GNDSPD_CM / 100, as our autopilot flies it
MAX_AIRSPEED_MPS = 25.0  # ARSPD_FBW_MAX


def wind_components(track_rad: float, wind_to_en: tuple[float, float]) -> tuple[float, float]:
    """(along, across) the ground track of bearing track_rad (0 = north, clockwise), m/s."""
    de, dn = math.sin(track_rad), math.cos(track_rad)
    return (wind_to_en[0] * de + wind_to_en[1] * dn, -wind_to_en[0] * dn + wind_to_en[1] * de)


def groundspeed_along(track_rad: float, airspeed_mps: float, wind_to_en: tuple[float, float]) -> float:
    """Ground speed (m/s) on a ground track at `airspeed_mps`: gs = w_along + sqrt(Va^2 - w_cross^2)
    (the heading cancels the cross wind). 0 when the cross wind alone exceeds the airspeed."""
    w_along, w_cross = wind_components(track_rad, wind_to_en)
    if abs(w_cross) >= airspeed_mps:
        return 0.0
    return max(0.0, w_along + math.sqrt(airspeed_mps**2 - w_cross**2))


def wind_to_en(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """Wind given as 'speed from a direction' -> the (east, north) vector it blows along."""
    to = math.radians(from_deg + 180.0)
    return speed_mps * math.sin(to), speed_mps * math.cos(to)


def leg(a_en, b_en, airspeed_mps: float, wind_en, min_groundspeed_mps: float = MIN_GROUNDSPEED_MPS,
        max_airspeed_mps: float = MAX_AIRSPEED_MPS) -> tuple[float, float]:
    """(time s, airspeed flown m/s) of the straight ground leg a -> b; (inf, nan) if unflyable."""
    de, dn = b_en[0] - a_en[0], b_en[1] - a_en[1]
    dist = math.hypot(de, dn)
    if dist == 0.0:
        return 0.0, airspeed_mps
    track = math.atan2(de, dn)
    gs = groundspeed_along(track, airspeed_mps, wind_en)
    if gs >= min_groundspeed_mps:
        return dist / gs, airspeed_mps
    w_along, w_cross = wind_components(track, wind_en)
    needed = math.hypot(min_groundspeed_mps - w_along, w_cross)  # gs(needed) = min_groundspeed
    if needed > max_airspeed_mps:
        return math.inf, math.nan
    return dist / min_groundspeed_mps, needed


def leg_energy_wh(a_en, b_en, airspeed_mps: float, wind_en, power_w: float, **limits) -> float:
    """Energy (Wh) of the leg at `power_w` (drawn at `airspeed_mps`), scaled for any speed-up."""
    t, flown = leg(a_en, b_en, airspeed_mps, wind_en, **limits)
    if not math.isfinite(t):
        return math.inf
    return power_w * (flown / airspeed_mps) ** 3 * t / 3600.0


# The vehicle's pack size is read off its telemetry once its remaining percentage (an integer)
# has fallen this far; it replaces the scenario's pack only when further off than this fraction.
CAPACITY_MIN_DROP_PCT = 10.0
CAPACITY_MISMATCH = 0.2


def pack_capacity_wh(first: tuple[float, float], now: tuple[float, float]) -> float | None:
    """The pack's size (Wh) from two (energy used Wh, remaining %) readings of the autopilot:
    capacity = delta energy used / delta fraction remaining. None until the percentage has
    fallen by CAPACITY_MIN_DROP_PCT (a 1 % step of a 24 Wh pack is 0.24 Wh)."""
    (used0_wh, pct0), (used_wh, pct) = first, now
    drop_pct = pct0 - pct
    if drop_pct < CAPACITY_MIN_DROP_PCT or used_wh <= used0_wh:
        return None
    return (used_wh - used0_wh) / (drop_pct / 100.0)


@dataclass
class ReserveRule:
    """Decides when the battery says 'go home now'.

    capacity_wh: usable pack energy; reserve_pct: what must be left on landing;
    margin_s: extra flight time allowed for the turn home and the approach.
    """

    capacity_wh: float
    reserve_pct: float
    margin_s: float = 60.0
    # The way home costs more than straight-line cruise: the turn onto it, the climb back
    # after a sink in turbulence. In endurance-tight runs it drew up to twice the mean
    # power over its ~45 s; 1.5 x the estimate plus margin_s kept every reserve.
    home_factor: float = 1.5

    @property
    def reserve_wh(self) -> float:
        return self.capacity_wh * self.reserve_pct / 100.0

    def must_return(self, remaining_wh: float, position_en, home_en, airspeed_mps: float,
                    wind_en, power_w: float) -> bool:
        home = leg_energy_wh(position_en, home_en, airspeed_mps, wind_en, power_w)
        if not math.isfinite(home):
            # No way home in this wind at any airspeed: turning now cannot help; keep the
            # pack for when the wind drops, and let the reserve alone decide.
            home = 0.0
        return remaining_wh <= self.reserve_wh + self.home_factor * home + power_w * self.margin_s / 3600.0
