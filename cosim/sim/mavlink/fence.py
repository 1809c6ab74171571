"""The vehicle's geofence: the fence items uploaded with MAV_MISSION_TYPE_FENCE and the breach test.

Items are kept as the mission protocol carries them (command, frame, lat_e7,
lon_e7, z, param1..param4), so a download gives back what was uploaded, and
read as ArduPilot's AC_PolyFence_loader reads them:

    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001)  param1 = vertices in this polygon
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION (5002)  param1 = vertices in this polygon
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003)          param1 = radius m
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION (5004)          param1 = radius m
    MAV_CMD_NAV_FENCE_RETURN_POINT (5000)              where FENCE_ACTION GUIDED flies

The polygon / circle fence (FENCE_TYPE bit 4) is breached outside any
inclusion zone or inside any exclusion zone; the circle fence (bit 2) beyond
FENCE_RADIUS from home; the altitude fences (bits 1, 8) above FENCE_ALT_MAX or
below FENCE_ALT_MIN (m above home). Breach bits are FENCE_TYPE's bits, as
AC_Fence reports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError

ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8
FENCE_NAMES = {ALT_MAX: "Max Alt", CIRCLE: "Circle", POLYGON: "Polygon", ALT_MIN: "Min Alt"}

_POLY_IN = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
_POLY_OUT = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
_CIRCLE_IN = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
_CIRCLE_OUT = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
_RETURN = mavlink2.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = (_POLY_IN, _POLY_OUT, _CIRCLE_IN, _CIRCLE_OUT, _RETURN)


def fence_names(bits: int) -> str:
    """AC_Fence::get_fence_names: "Polygon fence", "Max Alt and Polygon fences"."""
    names = [FENCE_NAMES[b] for b in (ALT_MAX, CIRCLE, POLYGON, ALT_MIN) if bits & b]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


def inside_polygon(e: float, n: float, poly: tuple[tuple[float, float], ...]) -> bool:
    """Point-in-polygon by ray crossing; poly: ((east_m, north_m), ...) vertices, any winding."""
    inside = False
    j = len(poly) - 1
    for i in range(len(poly)):
        ei, ni = poly[i]
        ej, nj = poly[j]
        if (ni > n) != (nj > n) and e < ei + (n - ni) * (ej - ei) / (nj - ni):
            inside = not inside
        j = i
    return inside


@dataclass(frozen=True, slots=True)
class FenceZones:
    """The uploaded fence in local ENU metres."""

    inclusion_polygons: tuple[tuple[tuple[float, float], ...], ...] = ()
    exclusion_polygons: tuple[tuple[tuple[float, float], ...], ...] = ()
    inclusion_circles: tuple[tuple[float, float, float], ...] = ()   # (east_m, north_m, radius_m)
    exclusion_circles: tuple[tuple[float, float, float], ...] = ()
    return_point_en: tuple[float, float] | None = None

    @property
    def empty(self) -> bool:
        return not (self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
                    or self.exclusion_circles)

    def breached(self, e: float, n: float) -> bool:
        """Outside an inclusion zone or inside an exclusion zone (AC_PolyFence_loader::breached)."""
        for poly in self.inclusion_polygons:
            if not inside_polygon(e, n, poly):
                return True
        for poly in self.exclusion_polygons:
            if inside_polygon(e, n, poly):
                return True
        for ce, cn, r in self.inclusion_circles:
            if math.hypot(e - ce, n - cn) > r:
                return True
        for ce, cn, r in self.exclusion_circles:
            if math.hypot(e - ce, n - cn) < r:
                return True
        return False


def zones_from_items(items: list[tuple], to_en) -> FenceZones:
    """Fence mission items -> FenceZones; UserError naming the item if they do not make a fence.

    items: (command, frame, lat_e7, lon_e7, z, p1, p2, p3, p4) in upload order.
    to_en: (lat_deg, lon_deg) -> (east_m, north_m).
    """
    inc_p, exc_p, inc_c, exc_c = [], [], [], []
    ret = None
    i = 0
    while i < len(items):
        cmd, _frame, lat_e7, lon_e7, _z, p1, *_ = items[i]
        point = to_en(lat_e7 * 1e-7, lon_e7 * 1e-7)
        if cmd in (_POLY_IN, _POLY_OUT):
            count = int(p1) if math.isfinite(p1) else 0
            if count < 3 or i + count > len(items):
                raise UserError(f"fence item {i}: a polygon of {p1!r} vertices (needs >= 3, all uploaded)")
            verts = []
            for k in range(i, i + count):
                c2, _, la, lo, _, q1, *_ = items[k]
                if c2 != cmd or q1 != p1:
                    raise UserError(f"fence item {k}: polygon vertex {k - i} of {count} has command {c2} / count {q1!r}")
                verts.append(to_en(la * 1e-7, lo * 1e-7))
            (inc_p if cmd == _POLY_IN else exc_p).append(tuple(verts))
            i += count
            continue
        if cmd in (_CIRCLE_IN, _CIRCLE_OUT):
            if not (math.isfinite(p1) and p1 > 0):
                raise UserError(f"fence item {i}: circle radius {p1!r} must be > 0")
            (inc_c if cmd == _CIRCLE_IN else exc_c).append((point[0], point[1], float(p1)))
        elif cmd == _RETURN:
            ret = point
        else:
            raise UserError(f"fence item {i}: command {cmd} is not a fence item")
        i += 1
    return FenceZones(tuple(inc_p), tuple(exc_p), tuple(inc_c), tuple(exc_c), ret)


def breaches(params, zones: FenceZones, e: float, n: float, up_above_home_m: float,
             home_en: tuple[float, float], alt_min_armed: bool) -> int:
    """The FENCE_TYPE bits breached at (e, n, up above home); 0 when FENCE_ENABLE is 0.

    params: FailsafeParams. alt_min_armed: the minimum-altitude fence only counts once the
    aircraft has been above it (AC_Fence enables it on reaching that height).
    """
    if not params["FENCE_ENABLE"]:
        return 0
    kinds = int(params["FENCE_TYPE"])
    out = 0
    if kinds & ALT_MAX and up_above_home_m > params["FENCE_ALT_MAX"]:
        out |= ALT_MAX
    if kinds & ALT_MIN and alt_min_armed and up_above_home_m < params["FENCE_ALT_MIN"]:
        out |= ALT_MIN
    if kinds & CIRCLE and math.hypot(e - home_en[0], n - home_en[1]) > params["FENCE_RADIUS"]:
        out |= CIRCLE
    if kinds & POLYGON and zones.breached(e, n):
        out |= POLYGON
    return out
