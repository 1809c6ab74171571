"""Autopilot modes and commands, flown on the JSBSim eBee (fixed seeds), and its input checks."""

import math

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.sim.flight import flight_card as fc
from cosim.sim.flight.autopilot import Autopilot, AutopilotParams, Mode

UP = fc.CARD_UP_M


def circulation_sign(tr, centre=(0.0, 0.0)):
    """Sign of the angular momentum about centre: +1 counter-clockwise, -1 clockwise (per sample)."""
    e, n = tr.east_m - centre[0], tr.north_m - centre[1]
    de, dn = np.diff(e), np.diff(n)
    return np.sign(e[:-1] * dn - n[:-1] * de)


def test_auto_flies_the_waypoints_in_order_then_loiters_at_the_last():
    wps = [(400.0, 0.0, UP), (400.0, 400.0, 110.0), (0.0, 400.0, 110.0), (0.0, 800.0, UP)]
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 90.0))
    v.autopilot.set_mission(wps)
    assert v.autopilot.set_mode(Mode.AUTO)
    indices, closest = [], [math.inf] * len(wps)
    for _ in range(int(260 * fc.SAMPLE_HZ)):
        v.step(12)
        s = v.state
        indices.append(v.autopilot.mission_index)
        for i, (e, n, _) in enumerate(wps):
            closest[i] = min(closest[i], math.hypot(s.east_m - e, s.north_m - n))
    assert np.all(np.diff(indices) >= 0)                 # in order, never back
    assert sorted(set(indices)) == [0, 1, 2, 3]
    assert max(closest) < 30.0                           # each waypoint really reached (L1 cuts the turns a little)
    assert v.autopilot.mission_done
    assert v.autopilot.mode == Mode.AUTO
    # Then it circles the last waypoint at WP_LOITER_RAD.
    t0 = v.t_s
    tr = fc.fly(v, 120.0).after(t0 + 40.0)
    r = np.hypot(tr.east_m - wps[-1][0], tr.north_m - wps[-1][1])
    assert abs(r.mean() - 60.0) < 5.0
    assert abs(tr.up_m.mean() - UP) < 2.0


def test_auto_holds_the_leg_altitude():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.set_mission([(0.0, 5000.0, 120.0)])
    v.autopilot.set_mode(Mode.AUTO)
    tr = fc.fly(v, 90.0)
    assert abs(tr.up_m[-1] - 120.0) < 1.5
    assert np.max(np.abs(tr.east_m)) < 2.5               # on the leg (2.0 m at t = 4 s in the climb, 10 Hz L1)


def test_rtl_returns_home_and_circles_it():
    v = fc.make_vehicle(start=(800.0, 600.0, UP, 45.0))   # home is the start point...
    v.autopilot.set_mission([(1500.0, 1500.0, UP)])
    v.autopilot.set_mode(Mode.AUTO)
    fc.fly(v, 40.0)                                       # ...fly away from it first
    v.autopilot.set_mode(Mode.RTL)
    assert v.autopilot.mode == Mode.RTL
    tr = fc.fly(v, 200.0)
    late = tr.after(tr.t_s[-1] - 80.0)
    r = np.hypot(late.east_m - 800.0, late.north_m - 600.0)
    assert np.sqrt(np.mean((r - 60.0) ** 2)) < 5.0
    assert np.all(circulation_sign(late, (800.0, 600.0)) < 0)     # WP_LOITER_RAD > 0: clockwise


@pytest.mark.parametrize("clockwise", [True, False])
def test_guided_circles_the_commanded_point_in_the_commanded_direction(clockwise):
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.guided((300.0, 200.0), 80.0, clockwise=clockwise, up_m=110.0)
    assert v.autopilot.mode == Mode.GUIDED
    tr = fc.fly(v, 180.0).after(90.0)
    r = np.hypot(tr.east_m - 300.0, tr.north_m - 200.0)
    assert np.sqrt(np.mean((r - 80.0) ** 2)) < 5.0
    assert np.all(circulation_sign(tr, (300.0, 200.0)) == (-1 if clockwise else 1))
    assert abs(tr.up_m.mean() - 110.0) < 1.0
    assert v.autopilot.target_en == (300.0, 200.0) and v.autopilot.loiter_radius_m == 80.0


def test_loiter_circles_where_it_was_entered():
    v = fc.make_vehicle(start=(100.0, 100.0, UP, 0.0))
    v.autopilot.set_mission([(100.0, 5000.0, UP)])
    v.autopilot.set_mode(Mode.AUTO)
    fc.fly(v, 20.0)
    s = v.state
    entry = (s.east_m, s.north_m)
    v.autopilot.set_mode(Mode.LOITER)
    t0 = v.t_s
    tr = fc.fly(v, 150.0).after(t0 + 60.0)
    assert v.autopilot.target_en == pytest.approx(entry)
    r = np.hypot(tr.east_m - entry[0], tr.north_m - entry[1])
    assert abs(r.mean() - 60.0) < 5.0


def test_set_airspeed_changes_the_cruise_speed_and_is_clamped():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.set_mission([(0.0, 10_000.0, UP)])
    v.autopilot.set_mode(Mode.AUTO)
    v.autopilot.set_airspeed(20.0)
    tr = fc.fly(v, 60.0).after(40.0)
    assert abs(tr.airspeed_mps.mean() - 20.0) < 0.5
    assert np.max(np.abs(tr.up_m - UP)) < 3.0
    v.autopilot.set_airspeed(99.0)
    assert v.autopilot.airspeed_dem_mps == AutopilotParams().airspeed_max_mps


def test_bank_limit_parameter_is_honoured():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    assert v.autopilot.params.set("LIM_ROLL_CD", 3000) == 3000.0
    v.autopilot.guided((0.0, 0.0), 1.0)                  # tighter than it can turn
    tr = fc.fly(v, 90.0).after(30.0)
    assert np.degrees(np.max(np.abs(tr.roll_rad))) < 33.0
    assert np.degrees(np.mean(np.abs(tr.roll_rad))) > 27.0


def test_params_by_ardupilot_name():
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    params = ap.params
    assert params["TRIM_ARSPD_CM"] == pytest.approx(1580.0)
    assert params["WP_LOITER_RAD"] == pytest.approx(60.0)
    assert "NAVL1_PERIOD" in params and len(params) == len(params.names())
    params["WP_LOITER_RAD"] = -75.0
    assert ap.params_si.wp_loiter_rad_m == -75.0
    assert dict(params.items())["WP_LOITER_RAD"] == -75.0
    assert params.get("NO_SUCH_PARAM") is None
    with pytest.raises(UserError, match="NO_SUCH_PARAM"):
        params["NO_SUCH_PARAM"] = 1.0
    with pytest.raises(UserError, match="LIM_ROLL_CD"):
        params["LIM_ROLL_CD"] = 9000.0                    # 90 deg: out of range
    with pytest.raises(UserError, match="NAVL1_PERIOD"):
        params["NAVL1_PERIOD"] = float("nan")


def test_mode_switch_refusals():
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    assert not ap.set_mode(Mode.AUTO)                    # no mission yet
    assert not ap.set_mode(Mode.MANUAL)                  # needs a pilot
    assert not ap.set_mode(99)
    assert ap.set_mode(Mode.CIRCLE) and ap.mode == Mode.CIRCLE
    ap.set_mission([(0.0, 100.0, 100.0)])
    assert ap.set_mode(10) and ap.mode == Mode.AUTO


@pytest.mark.parametrize("bad", [float("nan"), -3.0, 0.0, float("inf"), "fast"])
def test_bad_airspeed_command_names_the_value(bad):
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    with pytest.raises(UserError, match="airspeed_mps"):
        ap.set_airspeed(bad)


@pytest.mark.parametrize("radius", [0.0, -10.0, float("nan")])
def test_bad_guided_radius_names_the_value(radius):
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    with pytest.raises(UserError, match="radius_m"):
        ap.guided((0.0, 0.0), radius)


def test_bad_guided_centre_and_altitude():
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    with pytest.raises(UserError, match="centre east_m"):
        ap.guided((float("nan"), 0.0), 50.0)
    with pytest.raises(UserError, match="up_m"):
        ap.guided((0.0, 0.0), 50.0, up_m=-5.0)


def test_bad_mission_names_the_waypoint():
    ap = Autopilot(AutopilotParams(), (0.0, 0.0), 100.0)
    with pytest.raises(UserError, match="no waypoints"):
        ap.set_mission([])
    with pytest.raises(UserError, match="waypoint 1 north_m"):
        ap.set_mission([(0.0, 0.0, 100.0), (0.0, float("nan"), 100.0)])
    with pytest.raises(UserError, match="waypoint 0 up_m"):
        ap.set_mission([(0.0, 0.0, 0.0)])
    with pytest.raises(UserError, match="waypoint 0"):
        ap.set_mission([(0.0, 0.0)])


def test_bad_params_construction_names_the_field():
    with pytest.raises(UserError, match="trim_airspeed_mps"):
        AutopilotParams(trim_airspeed_mps=float("nan"))
    with pytest.raises(UserError, match="bank_limit_deg"):
        AutopilotParams(bank_limit_deg=80.0)
    with pytest.raises(UserError, match="airspeed_min_mps"):
        AutopilotParams(airspeed_min_mps=16.0)


def test_guided_circle_is_captured_from_its_centre():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0), wind_mps=8.0, wind_from_deg=250.0, seed=2)
    v.autopilot.guided((0.0, 0.0), 90.0, clockwise=False)
    tr = fc.fly(v, 200.0).after(100.0)
    r = np.hypot(tr.east_m, tr.north_m)
    assert np.sqrt(np.mean((r - 90.0) ** 2)) < 6.0
    assert np.all(circulation_sign(tr) > 0)


def test_new_guided_command_moves_the_circle():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.guided((0.0, 0.0), 60.0)
    fc.fly(v, 60.0)
    v.autopilot.guided((500.0, -300.0), 70.0, up_m=90.0)
    assert v.autopilot.mode == Mode.GUIDED and v.autopilot.up_dem_m == 90.0
    tr = fc.fly(v, 200.0).after(140.0)
    r = np.hypot(tr.east_m - 500.0, tr.north_m + 300.0)
    assert np.sqrt(np.mean((r - 70.0) ** 2)) < 5.0
    assert abs(tr.up_m.mean() - 90.0) < 1.0


def test_set_mission_index_skips_ahead():
    wps = [(0.0, 300.0, UP), (300.0, 300.0, UP), (300.0, 0.0, UP)]
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.set_mission(wps)
    v.autopilot.set_mode(Mode.AUTO)
    v.autopilot.set_mission_index(2)
    closest = [math.inf] * 3
    for _ in range(int(60 * fc.SAMPLE_HZ)):
        v.step(12)
        s = v.state
        for i, (e, n, _) in enumerate(wps):
            closest[i] = min(closest[i], math.hypot(s.east_m - e, s.north_m - n))
    assert closest[2] < 30.0 and closest[1] > 100.0      # went straight to the third
    assert v.autopilot.mission_done
    with pytest.raises(UserError, match="mission index 3"):
        v.autopilot.set_mission_index(3)


def test_update_rejects_a_bad_time_step():
    v = fc.make_vehicle()
    with pytest.raises(UserError, match="dt_s"):
        v.autopilot.update(v.state, 0.0)


def test_unknown_start_mode_is_a_user_error():
    with pytest.raises(UserError, match="start mode"):
        Autopilot(AutopilotParams(), (0.0, 0.0), 100.0, mode=7)
    with pytest.raises(UserError, match="start mode"):
        Autopilot(AutopilotParams(), (0.0, 0.0), 100.0, mode=Mode.MANUAL)


def test_throttle_slew_rate_is_honoured():
    v = fc.make_vehicle(start=(0.0, 0.0, UP, 0.0))
    v.autopilot.params["THR_SLEWRATE"] = 50.0            # 50 % per second
    v.autopilot.set_target_altitude(150.0)               # asks for full throttle at once
    throttles = []
    for _ in range(120):                                  # 2 s at the autopilot rate
        v.step(2)
        throttles.append(v.controls.throttle)
    steps = np.abs(np.diff(throttles))
    assert np.max(steps) <= 0.5 / 60.0 + 1e-12
    assert throttles[-1] > throttles[0] + 0.3             # and it did open up
