"""TECS on a point-mass longitudinal aircraft: it must reach height and speed steps.

Point mass per unit mass: Vdot = (T - D) - g sin(gamma), hdot = V sin(gamma),
T = thr * T_max, D = k V^2; the flight-path angle follows (pitch - alpha_trim)
with a 0.5 s lag (the attitude loop and the lift build-up). The model's trim
throttle (0.25) differs from TECS's guess (0.45), so the integrator must find it.
"""

import math

import pytest

from cosim.sim.flight.tecs import GRAVITY_MPS2 as G
from cosim.sim.flight.tecs import Tecs, TecsGains, speed_weights

T_MAX = 6.0          # m/s^2 at full throttle
K_DRAG = 0.006       # D = k V^2: 1.5 m/s^2 at 15.8 m/s -> trim throttle 0.25
ALPHA_TRIM = math.radians(3.0)


def fly(tecs, up_dem_m, v_dem_mps, t_s, up_m=100.0, v_mps=15.8, dt_s=1 / 60):
    gamma = 0.0
    pitch = ALPHA_TRIM
    hist = []
    for _ in range(int(t_s / dt_s)):
        thrust = tecs.throttle * T_MAX
        vdot = thrust - K_DRAG * v_mps * v_mps - G * math.sin(gamma)
        accel_x = vdot + G * math.sin(pitch)   # what an accelerometer along body x reads
        tecs.update(dt_s, up_m, v_mps * math.sin(gamma), v_mps, accel_x, pitch, 0.0,
                    up_dem_m, v_dem_mps, 12.0, 25.0)
        pitch += (tecs.pitch_dem_rad - pitch) * dt_s / 0.2
        gamma += (pitch - ALPHA_TRIM - gamma) * dt_s / 0.5
        v_mps += vdot * dt_s
        up_m += v_mps * math.sin(gamma) * dt_s
        hist.append((up_m, v_mps, tecs.throttle))
    return hist


def test_speed_weights_give_speed_priority_when_underspeed():
    assert speed_weights(1.0, False) == (1.0, 1.0)
    assert speed_weights(0.0, False) == (1.0, 0.0)
    assert speed_weights(1.0, True) == (0.0, 1.0)
    # TECS_SPDWEIGHT is clamped to [0, 2] (2: speed only, pitch ignores height)
    assert speed_weights(3.0, False) == (0.0, 1.0) and speed_weights(-1.0, False) == (1.0, 0.0)
    assert speed_weights(1.5, False) == (0.5, 1.0)


def test_holds_height_and_speed_and_finds_the_trim_throttle():
    tecs = Tecs(TecsGains())
    hist = fly(tecs, 100.0, 15.8, 120.0)
    late = hist[-1800:]  # last 30 s
    assert max(abs(h - 100.0) for h, _, _ in late) < 0.5
    assert max(abs(v - 15.8) for _, v, _ in late) < 0.2
    assert sum(t for _, _, t in late) / len(late) == pytest.approx(0.25, abs=0.02)


def test_climbs_20_m_without_losing_speed():
    tecs = Tecs(TecsGains())
    fly(tecs, 100.0, 15.8, 60.0)
    hist = fly(tecs, 120.0, 15.8, 60.0)
    assert abs(hist[-1][0] - 120.0) < 1.0
    assert min(v for _, v, _ in hist) > 14.5
    # Climb limited to about TECS_CLMB_MAX: 20 m cannot take less than 5 s.
    t_reach = next(i for i, (h, _, _) in enumerate(hist) if h > 119.0) / 60.0
    assert t_reach > 5.0


def test_speeds_up_at_constant_height():
    tecs = Tecs(TecsGains())
    fly(tecs, 100.0, 15.8, 60.0)
    hist = fly(tecs, 100.0, 20.0, 60.0)
    assert abs(hist[-1][1] - 20.0) < 0.3
    assert max(abs(h - 100.0) for h, _, _ in hist) < 5.0


def test_airspeed_demand_is_clamped_to_the_floor():
    tecs = Tecs(TecsGains())
    hist = fly(tecs, 100.0, 5.0, 90.0)   # asked for 5 m/s, floor is 12
    assert min(v for _, v, _ in hist[-1800:]) > 11.7


def test_throttle_integrator_wound_to_the_idle_stop_recovers_at_a_small_height_deficit():
    # Anti-windup holds the integrator only while the error pushes further into the stop: at
    # idle, any positive energy error (here 5 cm of height, 0.49 J/kg) must wind it back up at
    # integ_gain * k_thr per J/kg s, however small.
    g = TecsGains()
    tecs = Tecs(g)
    dt, up, v = 1 / 60, 100.0, 15.8
    def step():
        tecs.update(dt, up, 0.0, v, G * math.sin(ALPHA_TRIM), ALPHA_TRIM, 0.0, up + 0.05, v, 12.0, 25.0)
    step()
    span = g.thr_max - g.thr_min
    tecs._integ_thr = -span  # wound down to its limit, as after a long descent at idle
    ste_err = G * 0.05
    k_thr = span / (g.time_const_s * (g.climb_max_mps + g.sink_min_mps) * G)
    rate = ste_err * g.integ_gain * k_thr  # fraction per second
    step()
    assert tecs._integ_thr == pytest.approx(-span + rate * dt, rel=0, abs=1e-6 * rate * dt)
    n = 600
    for _ in range(n):
        step()
    assert tecs._integ_thr == pytest.approx(-span + rate * dt * (n + 1), rel=1e-3)
