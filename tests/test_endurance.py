import pytest

from cosim.endurance import PowerModel, budget, measure_power
from cosim.scenario import load_scenario
from tests.test_cosim import SMALL

POWER = PowerModel(airspeed_mps=15.8, cruise_w=30.0, loiter_w=32.0, loiter_radius_m=60.0)


@pytest.fixture
def small(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


def test_measured_power_is_the_airframes_cruise_power():
    pm = measure_power(15.8, 60.0)
    assert 25.0 <= pm.cruise_w <= 40.0
    assert pm.loiter_w > pm.cruise_w  # a banked circle costs more than straight and level


def test_budget_adds_scan_search_home_and_reserve(small):
    s = load_scenario(small, ["wind.speed_mps=0"])
    b = budget(s, POWER)
    # Calm air: the scan is its path length at cruise; the search the rest of the budget at loiter power.
    assert b.scan_wh == pytest.approx(30.0 * b.scan_s / 3600.0)
    assert b.search_s == pytest.approx(s.budget.search_s - b.scan_s)
    assert b.search_wh == pytest.approx(32.0 * b.search_s / 3600.0)
    # The worst way home in calm air is from the farthest corner of the area.
    assert b.home_s == pytest.approx((600.0**2 + 600.0**2) ** 0.5 / 15.8, rel=1e-6)
    assert b.needed_wh == pytest.approx(b.scan_wh + b.search_wh + b.home_wh + b.reserve_wh)
    assert b.verdict == "ok"


def test_a_small_pack_is_insufficient_and_says_what_budget_it_allows(small):
    b = budget(load_scenario(small, ["battery.capacity_wh=4"]), POWER)
    assert b.verdict == "insufficient" and b.margin_wh < 0
    assert b.scan_s < b.max_search_budget_s < load_scenario(small).budget.search_s
    # With that budget the pack is just enough.
    s = load_scenario(small, ["battery.capacity_wh=4", f"budget.search_s={b.max_search_budget_s:.1f}"])
    assert budget(s, POWER).margin_wh == pytest.approx(0.0, abs=0.01)


def test_wind_costs_energy_and_a_storm_cannot_be_flown(small):
    calm = budget(load_scenario(small, ["wind.speed_mps=0"]), POWER)
    windy = budget(load_scenario(small, ["wind.speed_mps=12"]), POWER)
    assert windy.home_wh > calm.home_wh and windy.scan_wh > calm.scan_wh
    assert budget(load_scenario(small, ["wind.speed_mps=25"]), POWER).verdict == "wind_too_strong"
