"""Issue 2 "Must show", flown on the JSBSim eBee with the autopilot (fixed seeds).

Each case flies in simulated time; a 5-minute flight takes well under a second.
"""

import math

import numpy as np
import pytest

from cosim.sim.flight import flight_card as fc


@pytest.fixture(scope="module")
def cruise():
    return fc.fly_cruise(duration_s=300.0, settle_s=10.0, seed=3)


@pytest.fixture(scope="module")
def stall_mps():
    return fc.fly_stall(seed=3)


def test_calm_cruise_holds_height_and_speed_for_5_min_at_25_to_40_w(cruise):
    assert cruise.alt_max_err_m <= 3.0
    assert cruise.airspeed_max_err_mps <= 0.5
    assert 25.0 <= cruise.power_min_w and cruise.power_max_w <= 40.0


def test_endurance_on_24_wh_is_40_to_50_min_flown_and_extrapolated(cruise):
    flown = fc.endurance_flown(capacity_wh=24.0, seed=3)
    extrap = fc.endurance_extrapolated(cruise, 24.0)
    assert flown.method == "flown" and extrap.method == "extrapolated"
    assert 40.0 <= flown.endurance_min <= 50.0
    assert 40.0 <= extrap.endurance_min <= 50.0
    # The voltage sags towards empty, so flying it out cannot beat the estimate by much.
    assert flown.endurance_min == pytest.approx(extrap.endurance_min, rel=0.08)


def test_stall_speed_is_plausible_for_the_ebee_class(stall_mps):
    assert 8.0 <= stall_mps <= 11.0


def test_calm_loiter_60_m_ground_radius_rms_error_within_5_m():
    lo = fc.fly_loiter(0.0, 0.0, 60.0, settle_s=90.0, measure_s=240.0, seed=3)
    assert lo.ground_radius_rms_err_m <= 5.0
    assert lo.alt_rms_err_m <= 1.0


@pytest.mark.parametrize("wind_from_deg", [0, 45, 90, 135, 180, 225, 270, 315])
def test_loiter_100_m_in_12_mps_wind_from_each_of_8_directions(wind_from_deg, stall_mps):
    lo = fc.fly_loiter(12.0, wind_from_deg, 100.0, settle_s=120.0, measure_s=300.0, seed=3)
    assert lo.ground_radius_rms_err_m <= 15.0
    assert lo.max_alt_err_m <= 10.0
    assert lo.min_airspeed_mps >= stall_mps + 2.0


def test_loiter_holds_for_30_min_in_12_mps_wind_and_moderate_turbulence(stall_mps):
    # The wind-12 scenario's air: 12 m/s mean wind and moderate Dryden turbulence.
    v = fc.make_vehicle(start=(0.0, -200.0, fc.CARD_UP_M, 0.0), wind_mps=12.0, wind_from_deg=0.0,
                        turbulence="moderate", seed=11)
    v.autopilot.guided((0.0, 0.0), 100.0, True, fc.CARD_UP_M)
    tr = fc.fly(v, 1800.0).after(120.0)
    err = np.hypot(tr.east_m, tr.north_m) - 100.0
    rms = [math.sqrt(np.mean(e ** 2)) for e in np.array_split(err, 3)]
    # Not diverging: every 9-minute third within 10 m RMS, and never blown off the circle.
    # Measured (tools/turbulence_loiter.py) with turbulence seeds 11, 12, 13: thirds 4.4-8.0 m
    # RMS, max |r - 100| 25.8, 22.7, 39.9 m, height 2.2-2.4 m RMS and 7.5-7.9 m at worst; the
    # bars hold the worst seed with some 20-50 % to spare (a gust seed is a coin toss of that size).
    assert max(rms) <= 10.0
    assert np.max(np.abs(err)) <= 50.0
    assert math.sqrt(np.mean((tr.up_m - fc.CARD_UP_M) ** 2)) <= 4.0
    assert np.max(np.abs(tr.up_m - fc.CARD_UP_M)) <= 12.0
    # The turbulence really was there: the airspeed moved by metres per second.
    assert np.std(tr.airspeed_mps) > 0.5
    assert np.min(tr.airspeed_mps) >= stall_mps + 2.0


def test_min_turn_radius_matches_the_bank_limit():
    r = fc.fly_min_turn(seed=3)
    # Level coordinated turn at 15.8 m/s and 45 deg bank: V^2 / (g tan(phi)) = 25.4 m.
    assert 24.0 <= r <= 32.0


def test_max_level_speed_is_at_least_25_mps():
    assert fc.fly_max_level_speed(seed=3) >= 25.0


def test_quick_card_reports_every_key():
    report = fc.run_card(quick=True, seed=3)
    for key in ("cruise_airspeed_mps", "cruise_power_w", "endurance_min", "endurance_method", "stall_speed_mps",
                "max_level_speed_mps", "min_turn_radius_m", "loiter", "realtime_factor",
                "bare_fdm_realtime_factor"):
        assert key in report
    winds = {case["wind_mps"] for case in report["loiter"]}
    assert {0.0, 12.0} <= winds
    for case in report["loiter"]:
        assert set(case) == {"wind_mps", "wind_from_deg", "radius_m", "ground_radius_mean_m",
                             "ground_radius_rms_err_m", "alt_rms_err_m", "min_airspeed_mps"}
    assert report["endurance_method"] == "extrapolated"
    assert report["realtime_factor"] > 0.0 and report["bare_fdm_realtime_factor"] > 0.0


def test_card_rejects_bad_radius_and_wind():
    from cosim.errors import UserError

    with pytest.raises(UserError, match="radius"):
        fc.run_card(quick=True, radius_m=0.0)
    with pytest.raises(UserError, match="wind"):
        fc.run_card(quick=True, winds=[float("nan")])


def test_flight_report_tool_exits_2_on_bad_radius():
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / "tools" / "flight_report.py"), "--quick", "--radius", "-5"],
                          capture_output=True, text=True, cwd=root, timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(root)))
    assert proc.returncode == 2
    assert "--radius -5.0" in proc.stderr and "Traceback" not in proc.stderr
