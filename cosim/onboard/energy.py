"""Energy to get home, and the in-flight reserve rule.

Pure wind-triangle arithmetic shared by the pre-flight budget (`cosim check`)
and the mission, which commands RTL when the energy left reaches the cost of
the way home plus the reserve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Fly home at least this much faster over the ground than the wind allows; a
# wind that leaves less cannot be flown against at all.
MIN_GROUNDSPEED_MPS = 2.0


def groundspeed_along(track_rad: float, airspeed_mps: float, wind_to_en: tuple[float, float]) -> float:
    """Ground speed (m/s) flying a ground track of bearing `track_rad` (0 = north, clockwise).

    Wind triangle: the heading is chosen to cancel the cross-track wind, so
    gs = w_along + sqrt(Va^2 - w_cross^2). Returns 0 when the wind is too strong.
    wind_to_en: the wind vector (east, north) in m/s, pointing where it blows to.
    """
    de, dn = math.sin(track_rad), math.cos(track_rad)
    w_along = wind_to_en[0] * de + wind_to_en[1] * dn
    w_cross = -wind_to_en[0] * dn + wind_to_en[1] * de
    if abs(w_cross) >= airspeed_mps:
        return 0.0
    return max(0.0, w_along + math.sqrt(airspeed_mps**2 - w_cross**2))


def wind_to_en(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """Wind given as 'speed from a direction' -> the (east, north) vector it blows along."""
    to = math.radians(from_deg + 180.0)
    return speed_mps * math.sin(to), speed_mps * math.cos(to)


def leg_time_s(a_en, b_en, airspeed_mps: float, wind_en: tuple[float, float]) -> float:
    """Time (s) to fly the straight ground leg a -> b; inf if the wind forbids it."""
    de, dn = b_en[0] - a_en[0], b_en[1] - a_en[1]
    dist = math.hypot(de, dn)
    if dist == 0.0:
        return 0.0
    gs = groundspeed_along(math.atan2(de, dn), airspeed_mps, wind_en)
    return dist / gs if gs >= MIN_GROUNDSPEED_MPS else math.inf


def energy_home_wh(position_en, home_en, airspeed_mps: float, wind_en, power_w: float) -> float:
    """Energy (Wh) to fly straight home from `position_en` in this wind at `power_w`."""
    return power_w * leg_time_s(position_en, home_en, airspeed_mps, wind_en) / 3600.0


@dataclass
class ReserveRule:
    """Decides when the battery says 'go home now'.

    capacity_wh: usable pack energy; reserve_pct: what must be left on landing;
    margin_s: extra flight time allowed for the turn home and the approach.
    """

    capacity_wh: float
    reserve_pct: float
    margin_s: float = 60.0

    @property
    def reserve_wh(self) -> float:
        return self.capacity_wh * self.reserve_pct / 100.0

    def must_return(self, remaining_wh: float, position_en, home_en, airspeed_mps: float,
                    wind_en, power_w: float) -> bool:
        home = energy_home_wh(position_en, home_en, airspeed_mps, wind_en, power_w)
        return remaining_wh <= self.reserve_wh + home + power_w * self.margin_s / 3600.0
