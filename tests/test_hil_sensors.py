"""HIL sensor models are physically right: rest, level flight, a steady turn, baro, magnetometer, GPS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.bridges import geomag
from cosim.bridges.sensors import (SensorConfig, SensorSuite, earth_yaw_rate_radps, field_body,
                                   quaternion_from_euler, rotation_body_to_ned, specific_force_at_rest)
from cosim.sim.flight.atmosphere import isa_pressure_pa, pressure_altitude_m
from cosim.bridges.world import rest_state
from cosim.geo import GeoOrigin
from cosim.sim.flight.airframe import Airframe
from cosim.sim.flight.controls import Controls

LAUSANNE = GeoOrigin(46.5180, 6.5660, 400.0)

# WMM-2020 at epoch 2023.6083 on PX4's 10-degree grid (PX4-Autopilot
# src/lib/world_magnetic_model/geo_magnetic_tables.hpp, generated from NOAA's
# calculator; declination and inclination in 1e-4 rad). Our degree-8 IGRF-13 must
# agree within 0.5 deg everywhere (measured worst: 0.41 deg at 60N 90W); the
# degree-1 tilted dipole misses these by up to 19 deg, so the test can fail.
WMM_GRID = [  # lat, lon, declination 1e-4 rad, inclination 1e-4 rad
    (40, -110, 1756, 11416), (50, 10, 660, 11493), (-30, 150, 1914, -10611), (30, 140, -1036, 7262),
    (0, -40, -3427, -2221), (60, -90, -1123, 14090), (-40, 20, -5440, -10915), (20, 80, -54, 5259),
    (-50, -60, 460, -8612),
]


@pytest.mark.parametrize("lat,lon,dec_e4,inc_e4", WMM_GRID)
def test_field_model_matches_wmm_within_half_a_degree(lat, lon, dec_e4, inc_e4):
    b = geomag.field_ned_nt(lat, lon, 0.0, 2023.6083)
    assert geomag.declination_deg(b) == pytest.approx(math.degrees(dec_e4 * 1e-4), abs=0.5)
    assert geomag.inclination_deg(b) == pytest.approx(math.degrees(inc_e4 * 1e-4), abs=0.5)
    assert 22_000 < np.linalg.norm(b) < 67_000  # nT: the range of the main field at the surface


def test_dipole_alone_would_be_far_off_in_europe():
    b1 = geomag.field_ned_nt(50, 10, 0.0, 2023.6083, nmax=1)
    assert abs(geomag.declination_deg(b1) - math.degrees(660e-4)) > 10.0


def test_dipole_truncation_is_vertical_at_its_own_pole():
    g, h = geomag.coefficients(2025.0, nmax=1)
    b0 = math.sqrt(g[1, 0] ** 2 + g[1, 1] ** 2 + h[1, 1] ** 2)
    theta0 = math.acos(-g[1, 0] / b0)  # geocentric colatitude of the boreal dipole pole
    phi0 = math.atan2(-h[1, 1], -g[1, 1])
    lat_c = 90.0 - math.degrees(theta0)
    b = geomag.field_ned_nt(lat_c, math.degrees(phi0), 0.0, 2025.0, nmax=1)
    # geodetic vs geocentric latitude differ by ~0.03 deg this far north: horizontal < 0.5 % of |B|
    assert math.hypot(b[0], b[1]) < 0.005 * np.linalg.norm(b)
    assert b[2] > 0  # pointing down into the northern hemisphere
    # and a pure dipole at its pole is twice as strong as at its equator (B0 (a/r)^3 * 2)
    assert np.linalg.norm(b) == pytest.approx(2 * b0 * (6371200.0 / 6356900.0) ** 3, rel=0.01)


def test_rest_state_specific_force_is_minus_g_on_body_z():
    st = rest_state(LAUSANNE, 100.0, 200.0, 45.0, 0.0)
    s = SensorSuite(LAUSANNE, SensorConfig(accel_bias_mps2=0.0, gyro_bias_radps=0.0), np.random.default_rng(1))
    acc = np.array([s.imu(st).accel_body_mps2 for _ in range(2000)])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, -9.80665], abs=0.01)
    assert acc.std(axis=0) == pytest.approx([0.05] * 3, rel=0.1)
    # tilted at rest (nose up 10 deg on its skid): x reads +g sin(pitch)
    f = specific_force_at_rest(0.0, math.radians(10), 1.0)
    assert f == pytest.approx([9.80665 * math.sin(math.radians(10)), 0.0, -9.80665 * math.cos(math.radians(10))])


@pytest.fixture(scope="module")
def turn_track():
    """Trimmed eBee, then a bank-hold / pitch-hold loop on the true state to a steady 25 deg turn."""
    af = Airframe(LAUSANNE)
    st = af.reset(0.0, 0.0, 80.0, 0.0, 15.8)
    trim = af.trim
    level = []
    for _ in range(120):
        af.step(Controls(trim.roll, trim.pitch, trim.throttle_at_max_volts))
        level.append(af.state)
    track = []
    bank = math.radians(25)
    st = af.state
    for k in range(120 * 25):
        roll_cmd = trim.roll + 1.5 * (bank - st.roll_rad) - 0.2 * st.p_radps
        pitch_cmd = trim.pitch + 2.0 * (trim.alpha_rad + 0.03 - st.pitch_rad) - 0.3 * st.q_radps
        af.step(Controls(max(-1, min(1, roll_cmd)), max(-1, min(1, pitch_cmd)), min(1.0, trim.throttle_at_max_volts + 0.15)))
        st = af.state
        track.append(st)
    return level, track


def test_level_flight_specific_force_is_about_one_g_up(turn_track):
    level, _ = turn_track
    az = np.mean([s.accel_body_mps2[2] for s in level])
    assert az == pytest.approx(-9.8, abs=0.25)


def test_steady_turn_gyro_yaw_rate_matches_the_turn_rate(turn_track):
    _, track = turn_track
    steady = track[-120 * 8:]  # the last 8 s
    rolls = np.array([s.roll_rad for s in steady])
    assert rolls.mean() == pytest.approx(math.radians(25), abs=math.radians(3)) and rolls.std() < math.radians(1)
    s = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(7))
    gyro_psi_dot = []
    for st in steady:
        p, q, r = s.imu(st).gyro_radps
        gyro_psi_dot.append(earth_yaw_rate_radps(p, q, r, st.roll_rad, st.pitch_rad))
    yaw = np.unwrap([st.yaw_rad for st in steady])
    t = np.array([st.t_s for st in steady])
    turn_rate = np.polyfit(t, yaw, 1)[0]  # measured heading rate, rad/s
    assert turn_rate > 0.2  # a real turn (right, at 25 deg bank: g tan(phi)/V ~ 0.29 rad/s)
    assert np.mean(gyro_psi_dot) == pytest.approx(turn_rate, abs=0.005)
    # and the body-z gyro alone carries most of it: r = psi_dot cos(theta) cos(phi)
    r_mean = np.mean([st.r_radps for st in steady])
    assert r_mean == pytest.approx(turn_rate * math.cos(math.radians(25)), rel=0.05)


def test_pressure_altitude_matches_altitude_within_one_metre(turn_track):
    level, track = turn_track
    s = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(3))
    errors = []
    for st in level + track[::10]:
        errors.append(s.air_data(st).pressure_alt_m - st.alt_m)
    errors = np.array(errors)
    assert np.abs(errors).max() < 1.0
    assert abs(errors.mean()) < 0.2
    # the ISA round trip itself is exact
    assert pressure_altitude_m(isa_pressure_pa(480.0)) == pytest.approx(480.0, abs=1e-6)


def test_pitot_reads_true_airspeed(turn_track):
    level, _ = turn_track
    s = SensorSuite(LAUSANNE, SensorConfig(diff_pressure_noise_pa=0.0), np.random.default_rng(3))
    st = level[-1]
    q = s.air_data(st).diff_pressure_pa
    assert math.sqrt(2 * q / st.air_density_kgpm3) == pytest.approx(st.airspeed_mps, rel=1e-9)


@pytest.mark.parametrize("yaw_deg,roll_deg,pitch_deg", [(0, 0, 0), (90, 0, 0), (200, 0, 0), (300, 20, 5)])
def test_magnetometer_points_north_within_the_declination(yaw_deg, roll_deg, pitch_deg):
    s = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(11))
    st = rest_state(LAUSANNE, 0.0, 0.0, 0.0, 0.0)
    import dataclasses
    st = dataclasses.replace(st, roll_rad=math.radians(roll_deg), pitch_rad=math.radians(pitch_deg),
                             yaw_rad=math.radians(yaw_deg))
    m = np.mean([s.mag_gauss(st) for _ in range(400)], axis=0)
    # tilt-compensate: back to the horizontal plane with roll and pitch only
    r_tilt = rotation_body_to_ned(st.roll_rad, st.pitch_rad, 0.0)
    mh = r_tilt @ m
    magnetic_heading = math.degrees(math.atan2(-mh[1], mh[0]))
    true_heading = (magnetic_heading + s.declination_deg) % 360
    assert (true_heading - yaw_deg + 180) % 360 - 180 == pytest.approx(0.0, abs=0.7)
    assert s.declination_deg == pytest.approx(3.0, abs=0.6)  # Lausanne, 2025
    assert np.linalg.norm(m) == pytest.approx(0.477, abs=0.01)  # gauss


def test_field_body_is_the_inverse_rotation():
    b_ned = np.array([0.2, 0.01, 0.42])
    for angles in [(0.1, -0.2, 2.0), (0.5, 0.3, -1.0)]:
        rb = field_body(b_ned, *angles)
        assert rotation_body_to_ned(*angles) @ rb == pytest.approx(b_ned)
    w, x, y, z = quaternion_from_euler(0.1, -0.2, 2.0)
    assert w * w + x * x + y * y + z * z == pytest.approx(1.0)


def test_gps_error_is_unbiased_correlated_and_of_the_configured_size():
    cfg = SensorConfig(gps_sigma_m=2.5, gps_correlation_s=20.0, gps_vel_noise_mps=0.1)
    st = rest_state(LAUSANNE, 0.0, 0.0, 0.0, 0.0)
    errs = []
    for seed in range(6):
        s = SensorSuite(LAUSANNE, cfg, np.random.default_rng(seed))
        for k in range(1000):  # 200 s at 5 Hz: 10 correlation times per seed
            fix = s.gps(st, k * 0.2)
            e, n, u = LAUSANNE.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m)
            errs.append((e, n, u))
    errs = np.array(errs)
    assert np.abs(errs[:, :2].mean(axis=0)).max() < 0.6
    assert errs[:, 0].std() == pytest.approx(2.5, rel=0.3) and errs[:, 1].std() == pytest.approx(2.5, rel=0.3)
    # consecutive fixes 0.2 s apart are strongly correlated (a = exp(-0.2/20) = 0.99)
    e = errs[:1000, 1]
    assert np.corrcoef(e[:-1], e[1:])[0, 1] > 0.95


def test_same_seed_same_readings():
    st = rest_state(LAUSANNE, 0.0, 0.0, 10.0, 0.0)
    a = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(5))
    b = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(5))
    for _ in range(5):
        assert a.imu(st) == b.imu(st) and a.mag_gauss(st) == b.mag_gauss(st) and a.gps(st, 1.0) == b.gps(st, 1.0)


def test_per_frame_path_is_the_same_model_as_the_single_sensors():
    import dataclasses
    st = dataclasses.replace(rest_state(LAUSANNE, 0.0, 0.0, 30.0, 0.0), roll_rad=0.3, pitch_rad=-0.1,
                             p_radps=0.2, q_radps=-0.1, r_radps=0.05, airspeed_mps=15.0)
    cfg = SensorConfig(accel_noise_mps2=0.0, gyro_noise_radps=0.0, mag_noise_gauss=0.0, baro_noise_pa=0.0,
                       diff_pressure_noise_pa=0.0)
    a = SensorSuite(LAUSANNE, cfg, np.random.default_rng(2))
    b = SensorSuite(LAUSANNE, cfg, np.random.default_rng(2))
    imu, mag, air = a.frame(st)
    assert imu == b.imu(st)
    assert mag == pytest.approx(b.mag_gauss(st), abs=1e-12)
    assert air == b.air_data(st)
    noisy = SensorSuite(LAUSANNE, SensorConfig(), np.random.default_rng(4))
    acc = np.array([noisy.frame(st)[0].accel_body_mps2 for _ in range(3000)])
    assert acc.std(axis=0) == pytest.approx([0.05] * 3, rel=0.1)
