import math

import pytest

from cosim.onboard.energy import (MIN_GROUNDSPEED_MPS, ReserveRule, groundspeed_along, leg, leg_energy_wh,
                                  wind_to_en)


def test_wind_from_the_west_blows_east():
    e, n = wind_to_en(10.0, 270.0)
    assert e == pytest.approx(10.0) and n == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("track_deg, expected", [(90.0, 25.8), (270.0, 5.8), (0.0, math.sqrt(15.8**2 - 100))])
def test_wind_triangle_ground_speed(track_deg, expected):
    # 10 m/s from the west: downwind east, upwind west, crab north.
    gs = groundspeed_along(math.radians(track_deg), 15.8, wind_to_en(10.0, 270.0))
    assert gs == pytest.approx(expected, rel=1e-9)


def test_headwind_leg_speeds_up_to_the_minimum_ground_speed():
    wind = wind_to_en(12.0, 270.0)  # flying west into 12 m/s: 3.8 m/s at cruise
    t, flown = leg((1000.0, 0.0), (0.0, 0.0), 15.8, wind)
    assert t == pytest.approx(1000.0 / MIN_GROUNDSPEED_MPS)
    assert flown == pytest.approx(12.0 + MIN_GROUNDSPEED_MPS)
    # The same leg downwind at cruise airspeed.
    t_down, flown_down = leg((0.0, 0.0), (1000.0, 0.0), 15.8, wind)
    assert flown_down == 15.8 and t_down == pytest.approx(1000.0 / 27.8)
    # Speeding up costs power with the cube of airspeed.
    e = leg_energy_wh((1000.0, 0.0), (0.0, 0.0), 15.8, wind, 30.0)
    assert e == pytest.approx(30.0 * (17.0 / 15.8) ** 3 * 200.0 / 3600.0)


def test_a_wind_beyond_the_maximum_airspeed_cannot_be_flown():
    t, flown = leg((1000.0, 0.0), (0.0, 0.0), 15.8, wind_to_en(24.0, 270.0))
    assert math.isinf(t) and math.isnan(flown)


def test_reserve_rule_turns_home_when_the_energy_left_reaches_home_plus_reserve():
    rule = ReserveRule(capacity_wh=10.0, reserve_pct=20.0, margin_s=0.0, home_factor=1.0)
    calm = (0.0, 0.0)
    home_wh = 30.0 * (1580.0 / 15.8) / 3600.0  # 1580 m at 15.8 m/s and 30 W
    pos, home = (1580.0, 0.0), (0.0, 0.0)
    assert not rule.must_return(2.0 + home_wh + 0.01, pos, home, 15.8, calm, 30.0)
    assert rule.must_return(2.0 + home_wh - 0.01, pos, home, 15.8, calm, 30.0)


def test_reserve_rule_is_not_fooled_by_an_impossible_wind():
    # A gust estimate above the maximum airspeed must not send a full pack home at once.
    rule = ReserveRule(capacity_wh=24.0, reserve_pct=20.0)
    assert not rule.must_return(23.0, (1000.0, 0.0), (0.0, 0.0), 15.8, wind_to_en(30.0, 270.0), 30.0)
