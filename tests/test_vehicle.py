"""Vehicle: airframe + autopilot + battery stepped together; determinism, energy, fast read, input checks."""

import dataclasses
import math

import pytest

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.sim.flight.autopilot import Mode
from cosim.sim.flight.vehicle import Vehicle

ORIGIN = GeoOrigin(46.52, 6.57, 400.0)


def make(**kw):
    args = dict(start=(0.0, 0.0, 100.0, 30.0), airspeed_mps=15.8, seed=5)
    args.update(kw)
    return Vehicle(ORIGIN, **args)


def test_time_advances_by_steps_at_120_hz():
    v = make()
    v.step(240)
    assert v.t_s == pytest.approx(2.0)
    assert v.steps == 240
    v.run_for(0.5)
    assert v.t_s == pytest.approx(2.5)


def test_same_seed_same_flight_different_seed_different_turbulence():
    runs = []
    for seed in (7, 7, 8):
        v = make(wind_speed_mps=8.0, wind_from_deg=200.0, turbulence="moderate", seed=seed)
        v.autopilot.guided((100.0, 100.0), 80.0)
        v.step(120 * 60)
        runs.append(v.state)
    assert runs[0] == runs[1]                      # byte for byte: every field equal
    assert runs[0].east_m != runs[2].east_m


def test_odd_step_counts_give_the_same_flight():
    # The autopilot runs on every 2nd step whatever n the caller steps by.
    a, b = make(), make()
    a.step(2 * 301)
    for _ in range(2 * 301):
        b.step(1)
    assert a.state == b.state


def test_nav_read_matches_the_airframe_state():
    v = make(wind_speed_mps=10.0, wind_from_deg=45.0, turbulence="light", seed=3)
    v.autopilot.guided((200.0, 0.0), 70.0)
    v.step(120 * 40 + 1)
    s = v.airframe.state
    nav = v._nav.read(s.motor_voltage_v)
    expect = (s.east_m, s.north_m, s.up_m, s.vel_ned_mps[1], s.vel_ned_mps[0], s.climb_rate_mps, s.yaw_rad,
              s.roll_rad, s.pitch_rad, s.p_radps, s.q_radps, s.airspeed_mps, s.accel_body_mps2[0],
              s.motor_current_a)
    assert nav == pytest.approx(expect, rel=1e-9, abs=1e-9)


def test_battery_is_drawn_by_the_motor_and_feeds_it():
    v = make()
    v.autopilot.set_mission([(0.0, 20_000.0, 100.0)])
    v.autopilot.set_mode(Mode.AUTO)
    v.step(120 * 120)
    b = v.battery
    s = v.state
    # Two minutes at ~30 W: about 1 Wh, matching the motor's electrical power.
    assert b.consumed_wh == pytest.approx(s.motor_current_a * s.motor_voltage_v * 120.0 / 3600.0, rel=0.05)
    assert 0.8 < b.consumed_wh < 1.6
    assert b.current_a == pytest.approx(s.motor_current_a, rel=0.02)
    # The motor sees the battery's (sagging) terminal voltage, not the full pack.
    assert s.motor_voltage_v == pytest.approx(b.voltage_v, abs=0.02)
    assert s.motor_voltage_v < 12.6


def test_a_smaller_pack_lasts_less():
    big, small = make(battery_capacity_wh=24.0), make(battery_capacity_wh=6.0)
    for v in (big, small):
        v.step(120 * 60)
    assert small.battery.remaining_pct < big.battery.remaining_pct


def test_start_in_wind_is_trimmed_at_the_airspeed():
    v = make(wind_speed_mps=12.0, wind_from_deg=30.0)
    s = v.state
    assert s.airspeed_mps == pytest.approx(15.8, abs=0.05)
    assert s.groundspeed_mps == pytest.approx(3.8, abs=0.3)   # heading 30 deg, straight into it


def test_gust_reaches_the_airframe():
    calm, gusty = make(), make(gust=(5.0, 4.0, 6.0, 90.0))
    for v in (calm, gusty):
        v.step(120 * 7)
    w = gusty.state.wind_ned_mps
    assert math.hypot(w[0], w[1]) > 3.0
    assert calm.state.wind_ned_mps == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_state_is_the_airframe_state_and_is_cached():
    v = make()
    v.step(3)
    s1, s2 = v.state, v.state
    assert s1 is s2
    assert dataclasses.asdict(s1) == dataclasses.asdict(v.airframe.state)
    assert v.origin is ORIGIN


@pytest.mark.parametrize("kw,name", [
    (dict(airspeed_mps=float("nan")), "airspeed_mps"),
    (dict(airspeed_mps=-5.0), "airspeed_mps"),
    (dict(start=(0.0, 0.0, -10.0, 0.0)), "up_m"),
    (dict(start=(float("nan"), 0.0, 100.0, 0.0)), "east_m"),
    (dict(start=(0.0, 0.0, 100.0)), "start"),
    (dict(battery_capacity_wh=0.0), "battery_capacity_wh"),
    (dict(wind_speed_mps=30.0), "wind"),
    (dict(turbulence="stormy"), "turbulence"),
    (dict(gust=(1.0, 2.0)), "gust"),
])
def test_bad_input_raises_user_error_naming_it(kw, name):
    with pytest.raises(UserError, match=name):
        make(**kw)


def test_bad_aircraft_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        make(aircraft_dir=tmp_path / "nope")
    with pytest.raises(UserError, match="unknown aircraft"):
        make(aircraft_dir=tmp_path, model="cessna")


def test_negative_step_is_refused():
    with pytest.raises(UserError, match="step"):
        make().step(-1)


def test_autopilot_runs_on_every_second_step():
    v = make()
    calls = []
    inner = v.autopilot.update_values

    def counting(*args):
        calls.append(args[-1])
        return inner(*args)

    v.autopilot.update_values = counting
    v.step(121)
    assert len(calls) == 60                          # 121 steps of 1/120 s: 60 ticks at 60 Hz
    assert calls[0] == pytest.approx(1.0 / 60.0)     # and told its own period
