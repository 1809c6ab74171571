"""Defaults and thresholds whose value is a decision, pinned by what they change
(issue 17's mutation check found each of these free to double without a test noticing).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.onboard.locate.planner import Area, Planner, PlannerParams


def _circling_planner():
    params = PlannerParams(max_transit_s=1e6, wait_timeout_s=1e6)
    planner = Planner(Area(1000.0, 1000.0), params, np.random.default_rng(5))
    planner.notify_scan_done(0.0)
    planner.on_measurement(1.0, "aa", -70.0, 100.0, 100.0)
    d = planner.decide(2.0)
    assert d.kind == "circle" and d.radius_m == 60.0
    return planner, d.center_en


@pytest.mark.parametrize("beyond_circle_m, reached", [(15.0, True), (25.0, False)])
def test_a_loiter_point_counts_as_reached_within_its_radius_plus_20_m(beyond_circle_m, reached):
    planner, (ce, cn) = _circling_planner()
    # Approach from the area's middle, stop beyond_circle_m outside the 60 m circle.
    away = np.array([1.0, 1.0]) / math.sqrt(2.0)
    for k, r in enumerate(np.linspace(600.0, 60.0 + beyond_circle_m, 40)):
        planner.on_position(3.0 + k, ce + r * away[0], cn + r * away[1])
    planner.on_measurement(60.0, "aa", -72.0, 120.0, 100.0)
    d = planner.decide(61.0)
    assert (d is not None and d.kind == "circle") == reached, d
