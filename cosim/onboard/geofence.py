"""A geofence on the command layer: no loiter or waypoint the onboard side sends leaves the fence.

The fence is the search area grown by `margin_m` (a rectangle in the scenario's
ENU frame) and, once downloaded (`set_vehicle_fence`), the vehicle's own fence:
every inclusion polygon / circle must hold the whole circle, no exclusion zone
may touch it, with VEHICLE_FENCE_CLEARANCE_M to spare (the autopilot's own fence
acts at its edge: a circle flown on it would breach it at every gust).

`check(center_en, radius_m)` returns a FenceVerdict:

- "ok": the circle is inside; sent as proposed.
- "clipped": it is not, and the nearest circle of the same radius that is inside
  is sent instead (the centre clamped into the rectangle, then moved along the
  line towards an anchor that fits - the inclusion zone's centroid, the area's
  centre - to the last point that still fits: a bisection).
- "refused": no circle of that radius fits (a fence smaller than the loiter); nothing
  is sent and the aircraft keeps the circle it flies.

A waypoint is a circle of radius 0 here (the point itself must be inside).
Geometry in metres, pure functions, no MAVLink: the mission logs and counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# MAV_CMD_NAV_FENCE_* (common.xml), as the vehicle's fence items carry them.
POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT = 5001, 5002, 5003, 5004, 5000
VEHICLE_FENCE_CLEARANCE_M = 10.0
_BISECTIONS = 24
_EPS_M = 1e-6

Point = tuple[float, float]


@dataclass(frozen=True)
class FenceVerdict:
    kind: str                 # "ok" | "clipped" | "refused"
    center_en: Point | None   # what to send (None: refused)
    radius_m: float
    reason: str               # which fence the proposal left ("" when ok)


def inside_polygon(p: Point, poly: tuple[Point, ...]) -> bool:
    """Ray crossing; poly: vertices (east_m, north_m), any winding, not closed."""
    e, n = p
    inside = False
    j = len(poly) - 1
    for i in range(len(poly)):
        (ei, ni), (ej, nj) = poly[i], poly[j]
        if (ni > n) != (nj > n) and e < ei + (n - ni) * (ej - ei) / (nj - ni):
            inside = not inside
        j = i
    return inside


def distance_to_edges_m(p: Point, poly: tuple[Point, ...]) -> float:
    """Shortest distance (m) from p to the polygon's boundary."""
    best = math.inf
    for i in range(len(poly)):
        (ax, ay), (bx, by) = poly[i - 1], poly[i]
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
        best = min(best, math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy))
    return best


def centroid(poly: tuple[Point, ...]) -> Point:
    return (sum(e for e, _ in poly) / len(poly), sum(n for _, n in poly) / len(poly))


class CommandFence:
    """The fence the onboard side holds its commands to. See the module docstring.

    area_wh_m: (width_m, height_m) of the search area, its corner at the ENU origin.
    margin_m:  how far outside the area a circle may reach.
    """

    def __init__(self, area_wh_m: tuple[float, float], margin_m: float):
        w, h = area_wh_m
        if not (margin_m >= 0.0 and math.isfinite(margin_m)):
            raise ValueError(f"geofence margin_m = {margin_m!r} must be a finite number >= 0")
        self.margin_m = float(margin_m)
        self.box = (-margin_m, -margin_m, w + margin_m, h + margin_m)
        self.inclusion_polygons: tuple[tuple[Point, ...], ...] = ()
        self.exclusion_polygons: tuple[tuple[Point, ...], ...] = ()
        self.inclusion_circles: tuple[tuple[float, float, float], ...] = ()
        self.exclusion_circles: tuple[tuple[float, float, float], ...] = ()
        self.vehicle_fence_items = 0   # items of the vehicle's fence in force (0: none)

    def set_vehicle_fence(self, items, to_en) -> None:
        """The vehicle's fence items [(command, lat_deg, lon_deg, param1), ...]; to_en(lat, lon) -> (e, n).
        Polygons are runs of vertices with the same command (param1 = their count)."""
        inc_p, exc_p, inc_c, exc_c = [], [], [], []

        def point(lat, lon):
            """ENU of a valid location, else None (the items come from outside: never trust them)."""
            if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
                return None
            e, n = to_en(lat, lon)
            return (e, n) if math.isfinite(e) and math.isfinite(n) else None

        i = 0
        while i < len(items):
            cmd, lat, lon, p1 = items[i]
            if cmd in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
                count = int(p1) if math.isfinite(p1) and p1 >= 3 else 0
                verts = tuple(point(la, lo) for _, la, lo, _ in items[i:i + count])
                if count and len(verts) == count and None not in verts:
                    (inc_p if cmd == POLYGON_INCLUSION else exc_p).append(verts)
                i += max(count, 1)
                continue
            if cmd in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) and math.isfinite(p1) and p1 > 0 and point(lat, lon):
                e, n = point(lat, lon)
                (inc_c if cmd == CIRCLE_INCLUSION else exc_c).append((e, n, float(p1)))
            i += 1
        self.inclusion_polygons, self.exclusion_polygons = tuple(inc_p), tuple(exc_p)
        self.inclusion_circles, self.exclusion_circles = tuple(inc_c), tuple(exc_c)
        self.vehicle_fence_items = len(items)

    # ------------------------------------------------------------ the test
    def why_not(self, c: Point, r: float) -> str:
        """"" if the circle (centre c, radius r m) is inside every fence, else the first it leaves."""
        x0, y0, x1, y1 = self.box
        if not (x0 + r - _EPS_M <= c[0] <= x1 - r + _EPS_M and y0 + r - _EPS_M <= c[1] <= y1 - r + _EPS_M):
            return f"the search area + {self.margin_m:g} m"
        k = r + VEHICLE_FENCE_CLEARANCE_M
        for poly in self.inclusion_polygons:
            if not inside_polygon(c, poly) or distance_to_edges_m(c, poly) < k - _EPS_M:
                return "the vehicle's inclusion polygon"
        for poly in self.exclusion_polygons:
            if inside_polygon(c, poly) or distance_to_edges_m(c, poly) < k - _EPS_M:
                return "the vehicle's exclusion polygon"
        for e, n, rr in self.inclusion_circles:
            if math.hypot(c[0] - e, c[1] - n) + k > rr + _EPS_M:
                return "the vehicle's inclusion circle"
        for e, n, rr in self.exclusion_circles:
            if math.hypot(c[0] - e, c[1] - n) < rr + k - _EPS_M:
                return "the vehicle's exclusion circle"
        return ""

    def check(self, center_en: Point, radius_m: float) -> FenceVerdict:
        """The circle to send for a proposed one (see the module docstring)."""
        c = (float(center_en[0]), float(center_en[1]))
        r = abs(float(radius_m))
        if not (math.isfinite(c[0]) and math.isfinite(c[1]) and math.isfinite(r)):
            return FenceVerdict("refused", None, r, "a proposal that is not a finite circle")
        reason = self.why_not(c, r)
        if not reason:
            return FenceVerdict("ok", c, r, "")
        x0, y0, x1, y1 = self.box
        if x1 - x0 < 2 * r or y1 - y0 < 2 * r:
            return FenceVerdict("refused", None, r, reason)
        clamped = (min(max(c[0], x0 + r), x1 - r), min(max(c[1], y0 + r), y1 - r))
        if not self.why_not(clamped, r):
            return FenceVerdict("clipped", clamped, r, reason)
        for anchor in self._anchors():
            if self.why_not(anchor, r):
                continue
            bad, good = clamped, anchor      # bisect towards the anchor: keep the fitting end
            for _ in range(_BISECTIONS):
                mid = (0.5 * (bad[0] + good[0]), 0.5 * (bad[1] + good[1]))
                if self.why_not(mid, r):
                    bad = mid
                else:
                    good = mid
            return FenceVerdict("clipped", good, r, reason)
        return FenceVerdict("refused", None, r, reason)

    def _anchors(self) -> list[Point]:
        x0, y0, x1, y1 = self.box
        out = [centroid(p) for p in self.inclusion_polygons]
        out += [(e, n) for e, n, _ in self.inclusion_circles]
        out.append((0.5 * (x0 + x1), 0.5 * (y0 + y1)))
        return out
