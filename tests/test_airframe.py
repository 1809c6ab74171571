"""The JSBSim airframe wrapper: trim, control response, performance, wind, errors."""

import math

import numpy as np
import pytest

import cosim.sim.flight.airframe as airframe_mod
from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.sim.flight.airframe import Airframe
from cosim.sim.flight.controls import MOTOR_MAX_VOLTS, Controls

ORIGIN = GeoOrigin(46.52, 6.56, 400.0)
CRUISE = 15.8
G = 9.80665


@pytest.fixture(scope="module")
def af():
    return Airframe(ORIGIN)


def trimmed(af, airspeed=CRUISE, heading=0.0, up=100.0):
    af.set_wind(0.0, 0.0)
    s = af.reset(200.0, 300.0, up, heading, airspeed)
    t = af.trim
    return s, Controls(t.roll, t.pitch, t.throttle_at_max_volts)


def fly(af, controls, seconds):
    af.step(controls, int(round(seconds * Airframe.RATE_HZ)))
    return af.state


def test_reset_places_the_aircraft_where_asked_trimmed(af):
    af.set_wind(0.0, 0.0)
    s = af.reset(300.0, 700.0, 90.0, 270.0, CRUISE)
    assert s.t_s == 0.0
    assert s.east_m == pytest.approx(300.0, abs=0.01)
    assert s.north_m == pytest.approx(700.0, abs=0.01)
    assert s.up_m == pytest.approx(90.0, abs=0.01)
    assert s.alt_m == pytest.approx(490.0, abs=0.01)
    assert s.yaw_rad == pytest.approx(math.radians(270.0), abs=1e-6)
    assert s.airspeed_mps == pytest.approx(CRUISE, abs=1e-6)
    assert s.vel_ned_mps[1] == pytest.approx(-CRUISE, abs=1e-6)  # flying west
    assert abs(s.roll_rad) < 1e-6 and abs(s.p_radps) + abs(s.q_radps) + abs(s.r_radps) < 1e-9
    assert s.motor_rpm > 3000.0  # propeller already at speed


def test_trimmed_cruise_holds_with_fixed_controls(af):
    s0, c = trimmed(af)
    for _ in range(5):
        s = fly(af, c, 1.0)
        assert abs(s.airspeed_mps - CRUISE) < 0.2
        assert abs(s.up_m - s0.up_m) < 0.5
        assert abs(math.degrees(s.roll_rad)) < 3.0
    assert s.t_s == pytest.approx(5.0)


def test_specific_force_at_trim_balances_gravity(af):
    s, _ = trimmed(af)
    fx, fy, fz = s.accel_body_mps2
    assert fx == pytest.approx(G * math.sin(s.pitch_rad), abs=0.02)
    assert fy == pytest.approx(0.0, abs=0.02)
    assert fz == pytest.approx(-G * math.cos(s.pitch_rad), abs=0.02)


def test_air_data_follow_the_standard_atmosphere(af):
    s, _ = trimmed(af, up=100.0)  # 500 m above sea level
    assert s.pressure_pa == pytest.approx(95461.0, rel=2e-3)
    assert s.temperature_k == pytest.approx(284.9, abs=0.2)
    assert s.air_density_kgpm3 == pytest.approx(1.1673, rel=2e-3)


def test_cruise_power_is_25_to_40_w(af):
    s, _ = trimmed(af)
    power_w = s.motor_current_a * s.motor_voltage_v
    assert 25.0 <= power_w <= 40.0
    # ESC conserves power: winding power equals supply power.
    assert s.winding_current_a * s.winding_voltage_v == pytest.approx(power_w, rel=1e-9)


def test_throttle_up_speeds_up_throttle_down_slows_down(af):
    _, c = trimmed(af)
    fast = fly(af, Controls(c.roll, c.pitch, 1.0), 4.0)
    _, c = trimmed(af)
    slow = fly(af, Controls(c.roll, c.pitch, 0.2), 4.0)
    _, c = trimmed(af)
    same = fly(af, c, 4.0)
    assert fast.airspeed_mps > same.airspeed_mps + 1.0 or fast.climb_rate_mps > same.climb_rate_mps + 1.0
    assert fast.motor_rpm > same.motor_rpm > slow.motor_rpm
    assert slow.airspeed_mps < same.airspeed_mps - 0.5 or slow.climb_rate_mps < same.climb_rate_mps - 0.5


def test_positive_roll_command_rolls_right(af):
    _, c = trimmed(af)
    s = fly(af, Controls(c.roll + 0.3, c.pitch, c.throttle), 0.3)
    assert s.p_radps > 0.3
    assert s.roll_rad > 0.0
    _, c = trimmed(af)
    s = fly(af, Controls(c.roll - 0.3, c.pitch, c.throttle), 0.3)
    assert s.p_radps < -0.3


def test_positive_pitch_command_pitches_nose_up(af):
    _, c = trimmed(af)
    s = fly(af, Controls(c.roll, c.pitch + 0.3, c.throttle), 0.3)
    assert s.q_radps > 0.1
    assert s.pitch_rad > af.trim.alpha_rad


def test_elevons_mix_to_roll_and_pitch():
    c = Controls.from_elevons(left=-0.2, right=0.4, throttle=0.5)  # + = trailing edge up
    assert c.roll == pytest.approx(0.3) and c.pitch == pytest.approx(0.1)
    assert c.elevons() == pytest.approx((-0.2, 0.4))


def test_right_elevon_up_rolls_right(af):
    _, c = trimmed(af)
    left, right = c.elevons()
    s = fly(af, Controls.from_elevons(left - 0.3, right + 0.3, c.throttle), 0.3)
    assert s.p_radps > 0.3


def test_stall_speed_is_9_to_10_mps(af):
    v_stall = af.stall_speed_mps(ORIGIN.alt_m + 100.0)
    assert 9.0 <= v_stall <= 10.0
    # Just below it there is no level trim: reset refuses, naming the airspeed.
    with pytest.raises(UserError, match="airspeed_mps 8.5"):
        af.reset(0.0, 0.0, 100.0, 0.0, 8.5)


def test_max_level_speed_at_full_throttle_is_at_least_25_mps(af):
    assert af.max_level_speed_mps(ORIGIN.alt_m + 100.0) >= 25.0


def test_full_throttle_flight_reaches_25_mps(af):
    _, c = trimmed(af, airspeed=24.0)
    # Full throttle, elevator trimmed for 25 m/s: the aircraft accelerates past 25 m/s.
    pitch_25 = af.trim_point(25.0, ORIGIN.alt_m + 100.0).pitch
    s = fly(af, Controls(c.roll, pitch_25, 1.0), 20.0)
    assert s.airspeed_mps >= 25.0


@pytest.mark.parametrize("from_deg, heading_deg", [(270.0, 0.0), (0.0, 0.0), (90.0, 90.0), (225.0, 135.0)])
def test_wind_from_a_direction_shows_in_groundspeed_and_velocity(af, from_deg, heading_deg):
    af.set_wind(10.0, from_deg)
    s = af.reset(0.0, 0.0, 100.0, heading_deg, CRUISE)
    blow = math.radians(from_deg + 180.0)  # where it blows to
    wn, we = 10.0 * math.cos(blow), 10.0 * math.sin(blow)
    assert s.wind_ned_mps[0] == pytest.approx(wn, abs=1e-6)
    assert s.wind_ned_mps[1] == pytest.approx(we, abs=1e-6)
    h = math.radians(heading_deg)
    vn, ve = CRUISE * math.cos(h) + wn, CRUISE * math.sin(h) + we
    assert s.vel_ned_mps[0] == pytest.approx(vn, abs=1e-6)
    assert s.vel_ned_mps[1] == pytest.approx(ve, abs=1e-6)
    assert s.groundspeed_mps == pytest.approx(math.hypot(vn, ve), abs=1e-6)
    assert s.airspeed_mps == pytest.approx(CRUISE, abs=1e-6)
    # and it keeps blowing: after 3 s the aircraft has drifted downwind.
    s2 = fly(af, Controls(af.trim.roll, af.trim.pitch, af.trim.throttle_at_max_volts), 3.0)
    drift_n = s2.north_m - s.north_m - 3.0 * CRUISE * math.cos(h)
    drift_e = s2.east_m - s.east_m - 3.0 * CRUISE * math.sin(h)
    assert drift_n * wn + drift_e * we > 0.5 * 9.0 * 10.0  # moved downwind ~ 3 s x 10 m/s
    af.set_wind(0.0, 0.0)


def test_wind_set_before_or_after_reset_gives_the_same_start(af):
    af.set_wind(8.0, 45.0)
    a = af.reset(0.0, 0.0, 100.0, 10.0, CRUISE)
    af.set_wind(0.0, 0.0)
    af.reset(0.0, 0.0, 100.0, 10.0, CRUISE)
    b = None
    af.set_wind(8.0, 45.0)  # right after reset: restarts in the new air mass
    b = af.state
    assert a == b
    af.set_wind(0.0, 0.0)


def _turbulence_trace(af, seed, level="moderate", seconds=10.0):
    af.set_wind(6.0, 200.0, level, seed=seed)
    af.reset(0.0, 0.0, 100.0, 0.0, CRUISE)
    c = Controls(af.trim.roll, af.trim.pitch, af.trim.throttle_at_max_volts)
    out = []
    for _ in range(int(seconds * 10)):
        af.step(c, 12)
        s = af.state
        out.append((*s.wind_ned_mps, s.airspeed_mps))
    af.set_wind(0.0, 0.0)
    return np.array(out)


def test_same_seed_gives_identical_turbulence_and_other_seeds_differ(af):
    a = _turbulence_trace(af, seed=11)
    b = _turbulence_trace(af, seed=11)
    c = _turbulence_trace(af, seed=12)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # Turbulence is on: the wind fluctuates about the mean (6 m/s from 200 deg).
    assert np.std(a[:, 0]) > 0.2


def test_turbulence_grows_with_severity(af):
    light = _turbulence_trace(af, seed=5, level="light", seconds=20.0)
    severe = _turbulence_trace(af, seed=5, level="severe", seconds=20.0)
    none = _turbulence_trace(af, seed=5, level="none", seconds=2.0)
    assert np.std(severe[:, :3], axis=0).sum() > 1.5 * np.std(light[:, :3], axis=0).sum()
    assert np.std(none[:, :3], axis=0).max() < 1e-9


def test_one_minus_cosine_gust_peaks_at_its_amplitude_from_its_direction(af):
    af.set_wind(0.0, 0.0)
    af.reset(0.0, 0.0, 100.0, 0.0, CRUISE)
    af.set_gust(t_start_s=1.0, duration_s=2.0, amplitude_mps=5.0, from_deg=90.0)  # from the east
    c = Controls(af.trim.roll, af.trim.pitch, af.trim.throttle_at_max_volts)
    before = fly(af, c, 0.5)
    peak = fly(af, c, 1.5)  # t = 2.0 s: the middle of the gust
    after = fly(af, c, 2.0)  # t = 4.0 s
    assert before.wind_ned_mps == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert peak.wind_ned_mps[1] == pytest.approx(-5.0, abs=0.01)  # blowing west
    assert peak.wind_ned_mps[0] == pytest.approx(0.0, abs=0.01)
    assert after.wind_ned_mps == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    af._gust = None


def test_lower_supply_voltage_slows_the_propeller(af):
    _, c = trimmed(af)
    full = fly(af, c, 2.0)
    _, c = trimmed(af)
    af.set_supply_voltage(10.5)
    sagged = fly(af, c, 2.0)
    af.set_supply_voltage(MOTOR_MAX_VOLTS)
    assert sagged.motor_rpm < full.motor_rpm - 500.0
    assert sagged.motor_voltage_v == 10.5


def test_reset_does_not_depend_on_what_was_flown_before(af):
    a, c = trimmed(af)
    fly(af, Controls(0.5, 0.5, 1.0), 3.0)
    b, _ = trimmed(af)
    assert a == b
    sa = fly(af, c, 2.0)
    trimmed(af)
    sb = fly(af, c, 2.0)
    assert sa == sb


def test_two_airframes_fly_identically():
    a, b = Airframe(ORIGIN), Airframe(ORIGIN)
    for x in (a, b):
        x.set_wind(9.0, 120.0, "light", seed=3)
        x.reset(10.0, 20.0, 80.0, 45.0, 17.0)
    c = Controls(0.1, 0.05, 0.7)
    a.step(c, 600)
    b.step(c, 600)
    assert a.state == b.state


def test_a_trim_is_not_reused_at_another_site(monkeypatch):
    # The trim solve flies at the site (gravity varies with latitude): one solved in the
    # tropics must not be handed to a flight in the Alps, or a run depends on what the
    # process flew before it.
    from cosim.sim.flight import trim as trim_mod

    alps = Airframe(ORIGIN)
    monkeypatch.setattr(trim_mod, "_TRIM_CACHE", {})
    fresh = alps.trim_point(15.8, ORIGIN.alt_m + 80.0)
    monkeypatch.setattr(trim_mod, "_TRIM_CACHE", {})
    Airframe(GeoOrigin(5.0, 6.56, 400.0)).trim_point(15.8, ORIGIN.alt_m + 80.0)
    assert alps.trim_point(15.8, ORIGIN.alt_m + 80.0) == fresh


def test_nothing_written_in_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    x = Airframe(ORIGIN)
    x.reset(0.0, 0.0, 100.0, 0.0, CRUISE)
    x.step(Controls(0.0, 0.0, 0.5), 240)
    assert list(tmp_path.iterdir()) == []


def test_unknown_aircraft_and_missing_folder_raise_user_error(tmp_path):
    with pytest.raises(UserError, match="'concorde9'"):
        Airframe(ORIGIN, model="concorde9")
    missing = tmp_path / "no-such-folder"
    with pytest.raises(UserError, match="no-such-folder"):
        Airframe(ORIGIN, aircraft_dir=missing)


@pytest.mark.parametrize("airspeed", [float("nan"), -5.0, 0.0, float("inf")])
def test_bad_airspeed_raises_user_error_naming_the_value(af, airspeed):
    with pytest.raises(UserError, match=f"airspeed_mps.*{airspeed!r}"):
        af.reset(0.0, 0.0, 100.0, 0.0, airspeed)


@pytest.mark.parametrize("speed", [25.5, 40.0])
def test_wind_above_25_mps_raises_user_error_naming_the_value(af, speed):
    with pytest.raises(UserError, match=f"{speed!r}"):
        af.set_wind(speed, 0.0)


def test_wind_of_25_mps_is_accepted_for_stress(af):
    af.set_wind(25.0, 0.0)
    s = af.reset(0.0, 0.0, 100.0, 0.0, CRUISE)
    assert s.wind_ned_mps[0] == pytest.approx(-25.0, abs=1e-6)   # from the north: blows south
    assert s.groundspeed_mps == pytest.approx(abs(CRUISE - 25.0), abs=1e-6)   # flying backwards over the ground
    assert s.vel_ned_mps[0] == pytest.approx(CRUISE - 25.0, abs=1e-6)
    af.set_wind(0.0, 0.0)


def test_bad_turbulence_and_wind_raise_user_error(af):
    with pytest.raises(UserError, match="'stormy'"):
        af.set_wind(5.0, 0.0, "stormy")
    with pytest.raises(UserError, match="9"):
        af.set_wind(5.0, 0.0, 9)
    with pytest.raises(UserError, match="-1"):
        af.set_wind(-1.0, 0.0)
    with pytest.raises(UserError, match="nan"):
        af.set_wind(float("nan"), 0.0)


def test_written_properties_are_verified_at_load(monkeypatch):
    # JSBSim silently creates a misspelled property on write; the wrapper refuses it.
    monkeypatch.setattr(airframe_mod, "_WRITTEN", airframe_mod._WRITTEN + ("fcs/elevatorr-cmd-norm",))
    with pytest.raises(UserError, match="fcs/elevatorr-cmd-norm"):
        Airframe(ORIGIN)


def test_every_written_property_exists_in_the_loaded_model(af):
    pm = af.fdm.get_property_manager()
    assert all(pm.hasNode(p) for p in airframe_mod._WRITTEN)


def test_jsbsim_prints_nothing(capfd):
    x = Airframe(ORIGIN)
    x.set_wind(5.0, 30.0, "light", seed=1)
    x.reset(0.0, 0.0, 100.0, 0.0, 16.5)
    x.step(Controls(0.0, 0.0, 0.5), 120)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_a_trim_solve_mid_flight_leaves_the_flight_untouched(af):
    _, c = trimmed(af)
    straight = fly(af, c, 2.0)
    _, c = trimmed(af)
    fly(af, c, 1.0)
    af.trim_point(13.37, 777.0)  # a new trim: solved on its own model
    assert fly(af, c, 1.0) == straight


def test_reset_rejects_non_numbers_and_heights_below_ground(af):
    with pytest.raises(UserError, match="heading_deg"):
        af.reset(0.0, 0.0, 100.0, "north", CRUISE)
    with pytest.raises(UserError, match="up_m"):
        af.reset(0.0, 0.0, -5.0, 0.0, CRUISE)


def test_out_of_range_and_nan_commands_saturate_and_never_reach_jsbsim(af):
    trimmed(af)
    af.step(Controls(float("nan"), 5.0, float("nan")), 1)
    fdm = af.fdm
    assert fdm["fcs/aileron-cmd-norm"] == 0.0
    assert fdm["fcs/elevator-cmd-norm"] == -1.0  # full nose up
    assert fdm["fcs/throttle-cmd-norm"] == 0.0
    s = fly(af, Controls(0.0, 0.0, 2.0), 1.0)
    assert fdm["fcs/throttle-cmd-norm"] == pytest.approx(1.0)
    assert all(math.isfinite(v) for v in (s.airspeed_mps, s.roll_rad, s.motor_rpm))


def test_supply_voltage_scales_the_saturated_duty(af):
    trimmed(af)
    af.step(Controls(0.0, 0.0, 3.0), 1)  # saturates to full duty
    af.set_supply_voltage(11.34)
    assert af.fdm["fcs/throttle-cmd-norm"] == pytest.approx(11.34 / 12.6)
    af.set_supply_voltage(-2.0)  # a collapsed pack delivers nothing
    assert af.fdm["fcs/throttle-cmd-norm"] == 0.0
    af.set_supply_voltage(MOTOR_MAX_VOLTS)


def test_motor_obeys_the_three_constant_model_and_efficiencies_are_physical(af):
    s, _ = trimmed(af)
    kv_rpm_per_v, rm_ohm = 1650.0, 0.20  # aircraft/ebee/Engines/ebee_motor.xml
    back_emf_v = s.motor_rpm / kv_rpm_per_v
    assert s.winding_current_a == pytest.approx((s.winding_voltage_v - back_emf_v) / rm_ohm, rel=0.02)
    p_elec = s.motor_current_a * s.motor_voltage_v
    p_thrust = s.thrust_n * s.airspeed_mps
    assert 0.3 < p_thrust / p_elec < 0.8  # motor x propeller efficiency of a small electric drive


@pytest.mark.parametrize("up_m", [20.0, 80.0, 250.0])
def test_the_atmosphere_is_the_real_one_above_the_site(up_m):
    """JSBSim flies with its sea level at the site's ground; the state still reports the
    real altitude, and pressure, temperature and density are the ISA's there."""
    from cosim.sim.flight.atmosphere import R_AIR, isa_pressure_pa, isa_temperature_k

    af = Airframe(ORIGIN)
    s = af.reset(-300.0, 700.0, up_m, 30.0, CRUISE)
    assert s.alt_m == pytest.approx(ORIGIN.alt_m + up_m, abs=1e-6) and s.up_m == pytest.approx(up_m, abs=1e-6)
    assert (s.east_m, s.north_m) == pytest.approx((-300.0, 700.0), abs=1e-3)
    assert s.pressure_pa == pytest.approx(isa_pressure_pa(s.alt_m), abs=0.5)
    assert s.temperature_k == pytest.approx(isa_temperature_k(s.alt_m), abs=1e-3)
    assert s.air_density_kgpm3 == pytest.approx(s.pressure_pa / (R_AIR * s.temperature_k), rel=1e-4)


def test_turbulence_follows_the_height_above_the_ground_not_the_sea():
    """The Dryden model's low-altitude law (sigma_w = 0.1 W20) at 80 m above a 400 m site,
    as at sea level: JSBSim picks the law by its altitude, which is now above the ground."""
    from cosim.sim.flight.vehicle import Vehicle

    sigmas = []
    for site_m in (0.0, 400.0):
        v = Vehicle(GeoOrigin(46.5, 6.6, site_m), start=(0.0, 0.0, 80.0, 0.0), wind_speed_mps=12.0,
                    wind_from_deg=0.0, turbulence="moderate", seed=3)
        w = []
        for _ in range(120 * 120 // 6):
            v.step(6)
            w.append(v.airframe.fdm["atmosphere/turb-down-fps"] * 0.3048)
        sigmas.append(float(np.std(w)))
    w20_mps = 30.0 * 0.514444  # moderate
    assert sigmas[1] == pytest.approx(sigmas[0], rel=0.05)
    assert sigmas[1] == pytest.approx(0.1 * w20_mps, rel=0.25)
