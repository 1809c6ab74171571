"""The paper's initial scan ("Practical Issues"): from the upper-left (north-west)
corner to the opposite one, bouncing between the west and east edges n_init times.

n_init bounces make n_init + 1 diagonal legs, each descending height / (n_init + 1).
For even n_init the last leg ends at the south-east corner (the opposite corner);
for odd n_init it ends at the south-west corner (a zig-zag cannot do otherwise).
At 15.8 m/s over 1000 x 1000 m, n_init = 2 gives 3 legs, about 3.2 km, 3.3 min:
the paper's "around 3 minutes".
"""

from __future__ import annotations

from cosim.onboard.locate.area import Area


def scan_waypoints(area: Area, n_init: int) -> list[tuple[float, float]]:
    """Waypoints (east_m, north_m) of the zig-zag scan, NW corner first; n_init + 2 points."""
    legs = n_init + 1
    pts = [(0.0, float(area.height_m))]
    for k in range(1, legs + 1):
        east = float(area.width_m) if k % 2 == 1 else 0.0
        north = float(area.height_m) * (1.0 - k / legs)
        pts.append((east, north))
    return pts


def path_length_m(waypoints: list[tuple[float, float]]) -> float:
    """Length of the polyline through the waypoints, m."""
    return float(sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in zip(waypoints, waypoints[1:])))
