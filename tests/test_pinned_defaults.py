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


def test_after_a_silent_wait_the_next_point_is_beyond_two_loiter_radii():
    # Strong frames round (700, 200): EI's best point is there. After a wait timeout at that
    # loiter point (silence: information the GP cannot take), the choice must leave it.
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(2))
    rng = np.random.default_rng(3)
    for k, (e, n) in enumerate(rng.uniform(0, 1000, (25, 2))):
        planner.on_measurement(float(k), "aa", -88.0, float(e), float(n))
    for k in range(10):
        planner.on_measurement(30.0 + k, "aa", -60.0 + rng.normal(), 700.0 + rng.normal(0, 20), 200.0 + rng.normal(0, 20))
    dev = planner._devices["aa"]
    ge, gn = np.meshgrid(np.arange(10.0, 1000.0, 20.0), np.arange(10.0, 1000.0, 20.0))
    cands = np.column_stack([ge.ravel(), gn.ravel()])
    posts = {"aa": dev.gp.posterior(cands)}
    planner._center = (700.0, 200.0)
    near = planner._ei_choice(["aa"], posts, cands, timeout=False)
    assert math.hypot(near[0] - 700.0, near[1] - 200.0) < 120.0
    away = planner._ei_choice(["aa"], posts, cands, timeout=True)
    assert math.hypot(away[0] - 700.0, away[1] - 200.0) > 2 * 60.0
    # and of the points beyond, the best one: EI's argmax over them
    far = np.hypot(cands[:, 0] - 700.0, cands[:, 1] - 200.0) > 120.0
    ei_away = planner._ei_choice(["aa"], {"aa": (posts["aa"][0][far], posts["aa"][1][far])}, cands[far], timeout=False)
    assert tuple(away) == tuple(ei_away)


@pytest.mark.parametrize("centre_en", [(512.3, 301.7), (955.0, 962.0)])   # mid-area; near the far corner
def test_bayes_view_of_a_gaussian_posterior_is_centred_with_the_gaussian_90_percent_area(centre_en):
    # A log posterior exactly Gaussian (sd 40 m) round a point between cell centres: the
    # fine grid must sit on the coarse cells (estimate within a metre, not a cell off) and
    # the 90 % region must be the Gaussian's, 2 pi sd^2 ln 10 = 23 150 m^2.
    from cosim.onboard.locate.area import Area as LocArea
    from cosim.onboard.locate.bayes import DevicePosterior, Grid
    from cosim.onboard.locate.radio_model import RadioModel

    area = LocArea(1000.0, 1000.0)
    grid = Grid.covering(area, 100.0)
    post = DevicePosterior(area, RadioModel(), grid)
    centre = np.array(centre_en)
    xy = grid.centres.reshape(grid.ny, grid.nx, 2)
    lp = -((xy - centre) ** 2).sum(-1) / (2 * 40.0**2)
    view = post._view(lp)
    assert view.estimate_en == pytest.approx(tuple(centre), abs=1.0)
    assert view.weights.sum() == pytest.approx(1.0)
    assert (view.points * view.weights[:, None]).sum(0) == pytest.approx(centre, abs=0.5)
    assert view.region90.area_m2 == pytest.approx(2 * math.pi * 40.0**2 * math.log(10.0), rel=0.05)
    # log_norm: log of the fine points' summed exp(log posterior), i.e. of 2 pi sd^2 / fine cell^2
    assert view.log_norm == pytest.approx(math.log(2 * math.pi * 40.0**2 / view.fine_cell_m**2), abs=0.05)
