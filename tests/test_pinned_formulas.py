"""The formulas the core rests on, each against a computation by hand or a closed form
that does not use the code under test (issue 17: a missing square, a clamp, a gain
constant and a guard distance each passed the whole suite before these).

- channel: log-distance path loss with the distance clamped to 1 m, the reported RSSI
  (signal + noise floor, whole dBm), and the decode decision taken on the faded power;
- position filter: its steady-state covariance equals the discrete Riccati solution for
  its R = diag(sigma_p^2, sigma_v^2) and Q = a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]];
- L1: a = 4 zeta^2 Vg^2 / L1 sin(Nu), L1 = zeta T Vg / pi (ArduPilot AP_L1_Control),
  and the overshoot guard that turns back to B three seconds of flight past it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from cosim.onboard.navfilter import NavFilter
from cosim.sim.flight import l1
from cosim.sim.radio.channel import ChannelParams, LogDistanceChannel, decode_probability, path_loss_db

AREA = (1000.0, 1000.0)


# -- channel -----------------------------------------------------------------

def _hand_loss_db(d_m, n=2.2, l1m=40.0):
    return l1m + 10.0 * n * math.log10(max(d_m, 1.0))


def _hand_power_dbm(eirp_dbm, d_m):
    return eirp_dbm - _hand_loss_db(d_m)


@pytest.mark.parametrize("d_m", [0.05, 0.3, 0.999, 1.0, 2.0, 37.0, 480.0])
def test_path_loss_is_log_distance_with_the_distance_clamped_to_one_metre(d_m):
    assert float(path_loss_db(np.array([d_m]), 2.2, 40.0)[0]) == pytest.approx(_hand_loss_db(d_m), abs=1e-9)
    assert float(path_loss_db(np.array([d_m]), 3.1, 47.0)[0]) == pytest.approx(_hand_loss_db(d_m, 3.1, 47.0), abs=1e-9)


def test_channel_rssi_against_a_hand_computation_near_and_far():
    # No shadowing, no fading: the reported RSSI is round(10 log10(10^(P/10) + 10^(N0/10))).
    params = ChannelParams(shadowing_sigma_db=0.0, fast_fading_sigma_db=0.0)
    ch = LogDistanceChannel(params, AREA, 1, np.random.default_rng(0))
    tx = np.array([500.0, 500.0, 1.5])
    d = np.array([0.4, 0.9, 3.0, 60.0, 400.0, 900.0, 2566.0])  # slant distances, m (the first two under 1 m)
    rx = tx + np.column_stack([np.zeros_like(d), d, np.zeros_like(d)])
    mean = ch.mean_power_dbm(0, tx, rx, 20.0)
    hand = np.array([_hand_power_dbm(20.0, x) for x in d])
    assert mean == pytest.approx(hand, abs=1e-9)
    assert mean[0] == mean[1] == pytest.approx(-20.0)            # 20 dBm EIRP - 40 dB at (clamped) 1 m
    rssi, heard = ch.receive(0, tx, rx, 20.0)
    with_noise = np.rint(10 * np.log10(10 ** (hand / 10) + 10 ** (params.noise_floor_dbm / 10)))
    assert rssi.tolist() == with_noise.astype(int).tolist()
    assert rssi.tolist()[:5] == [-20, -20, -30, -59, -77] and rssi[5] == -85  # hand: -84.99 signal + -101 noise
    assert heard[:5].all()
    assert rssi[6] == -94 and not heard[6]   # -95.0 dBm of signal on the -101 dBm floor reads -94, unheard


def test_decode_follows_the_faded_power_of_each_frame():
    # 40 000 frames at a mean power mid-curve with 6 dB fading: a frame faded up is
    # heard more often than one faded down, as decode_probability of its own power says.
    params = ChannelParams(shadowing_sigma_db=0.0, fast_fading_sigma_db=6.0)
    ch = LogDistanceChannel(params, AREA, 1, np.random.default_rng(17))
    eirp = -88.5 + 40.0 + 22.0 * math.log10(300.0)                # mean power = -88.5 dBm, the curve's centre
    n = 40000
    tx = np.array([0.0, 0.0, 0.0])
    rx = np.tile([300.0, 0.0, 0.0], (n, 1))
    rssi, heard = ch.receive(0, tx, rx, eirp)
    for r in (-90, -89, -88, -87, -86, -84):
        sel = rssi == r
        assert sel.sum() > 800
        # The reported value is whole dBm of signal + noise: the signal power of a frame
        # reported r lies within +-0.5 dB of r - 0.3 dB (the -101 dBm floor adds ~0.3 dB).
        lo, hi = decode_probability(np.array([r - 0.9, r + 0.3]), params.sensitivity_dbm, params.loss_curve_width_db)
        frac = heard[sel].mean()
        se = math.sqrt(0.25 / sel.sum())                           # binomial standard error, at most
        assert lo - 4 * se <= frac <= hi + 4 * se, (r, frac, lo, hi)
    assert heard[rssi >= -84].mean() > 0.97 and heard[rssi < -90].sum() == 0


# -- position filter ---------------------------------------------------------

@pytest.mark.parametrize("pos_sigma, vel_sigma, accel, dt", [(2.5, 0.3, 3.0, 0.2), (1.2, 0.5, 0.7, 0.25),
                                                             ("defaults", None, None, None)])
def test_filter_steady_state_covariance_is_the_riccati_solution(pos_sigma, vel_sigma, accel, dt):
    if pos_sigma == "defaults":  # the filter the mission builds: GPS 2.5 m, 0.3 m/s, 3 m/s^2 manoeuvres, 5 Hz
        nf, (pos_sigma, vel_sigma, accel, dt) = NavFilter(), (2.5, 0.3, 3.0, 0.2)
    else:
        nf = NavFilter(pos_sigma_m=pos_sigma, vel_sigma_mps=vel_sigma, accel_noise_mps2=accel)
    rng = np.random.default_rng(4)
    for k in range(400):
        nf.add_fix(k * dt, rng.normal(0, 3, 3), rng.normal(0, 0.3, 3))
    nf.position_at(400 * dt)                                       # filters the pending fixes
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = accel**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])   # white acceleration, by hand
    R = np.diag([pos_sigma**2, vel_sigma**2])
    prior = solve_discrete_are(F.T, np.eye(2), Q, R)               # predicted covariance, steady state
    post = prior - prior @ np.linalg.inv(prior + R) @ prior
    for axis in range(3):
        block = nf.kf.P[np.ix_([axis, axis + 3], [axis, axis + 3])]
        assert block == pytest.approx(post, rel=1e-6)
    assert np.all(nf.kf.P[:3, 3:][~np.eye(3, dtype=bool)] == 0.0)     # axes independent


# -- L1 ---------------------------------------------------------------------

def _ardupilot_accel(vg, nu, period, damping):
    """AP_L1_Control: L1 = damping * period * Vg / pi; a = 4 damping^2 Vg^2 / L1 sin(Nu), |Nu| <= 90 deg."""
    l1_dist = damping * period * vg / math.pi
    return 4.0 * damping**2 * vg**2 / l1_dist * math.sin(max(-math.pi / 2, min(math.pi / 2, nu)))


@pytest.mark.parametrize("damping, period", [(0.75, 15.0), (0.6, 20.0), (0.9, 12.0)])
@pytest.mark.parametrize("track_err_deg", [10.0, -35.0, 120.0])
def test_l1_gain_matches_ardupilots_formula(damping, period, track_err_deg):
    # On a northbound leg, on its line, flying track_err_deg right of it: Nu = -track error.
    vg = 17.0
    psi = math.radians(track_err_deg)
    a, xt = l1.waypoint_lateral_accel(0.0, 100.0, vg * math.sin(psi), vg * math.cos(psi), psi,
                                      0.0, 0.0, 0.0, 2000.0, period, damping)
    assert xt == pytest.approx(0.0, abs=1e-9)
    assert a == pytest.approx(_ardupilot_accel(vg, -psi, period, damping), rel=1e-9)
    assert l1.l1_distance_m(vg, period, damping) == pytest.approx(damping * period * vg / math.pi)


def test_l1_gain_with_a_cross_track_error():
    # 30 m left of the leg, aligned with it: Nu = asin(xtrack / L1) (L1 = 60.9 m here).
    vg, period, damping = 17.0, 15.0, 0.75
    l1_dist = damping * period * vg / math.pi
    a, xt = l1.waypoint_lateral_accel(-30.0, 100.0, 0.0, vg, 0.0, 0.0, 0.0, 0.0, 2000.0, period, damping)
    assert xt == pytest.approx(30.0)
    assert a == pytest.approx(_ardupilot_accel(vg, math.asin(30.0 / l1_dist), period, damping), rel=1e-9)


def test_loiter_capture_uses_the_same_gain():
    # 500 m east of a 100 m circle, flying north: capture, Nu = angle to the centre (90 deg left, limited).
    vg, period, damping = 17.0, 15.0, 0.75
    a, captured = l1.loiter_lateral_accel(500.0, 0.0, 0.0, vg, 0.0, 0.0, 0.0, 100.0, 1, period, damping)
    assert not captured
    assert a == pytest.approx(_ardupilot_accel(vg, -math.pi / 2, period, damping), rel=1e-9)


@pytest.mark.parametrize("vg", [12.0, 20.0])
def test_overshoot_guard_turns_back_three_seconds_of_flight_past_b(vg):
    # Leg A(0,0) -> B(0,1000) north; the aircraft 2 m left of the line, flying on north past B.
    # Up to 3 s of flight past B it still tracks the leg (a small correction for the 2 m);
    # beyond, it turns back to B: the full demand (Nu limited to 90 deg).
    period, damping = 15.0, 0.75
    full = _ardupilot_accel(vg, math.pi / 2, period, damping)
    def accel(past_b_s):
        a, _ = l1.waypoint_lateral_accel(-2.0, 1000.0 + past_b_s * vg, 0.0, vg, 0.0,
                                         0.0, 0.0, 0.0, 1000.0, period, damping)
        return a
    assert 0.0 < accel(2.9) < 0.1 * full
    assert abs(accel(3.1)) == pytest.approx(full, rel=1e-6)
    assert abs(accel(10.0)) == pytest.approx(full, rel=1e-6)


# -- TECS ---------------------------------------------------------------------

@pytest.mark.parametrize("omega", [None, 1.0])
def test_tecs_speed_filter_is_second_order_complementary_at_its_crossover(omega):
    # A 1 m/s step in the measured airspeed with no measured acceleration: the estimate
    # follows X/U = (sqrt(2) w s + w^2) / (s^2 + sqrt(2) w s + w^2) (ArduPilot's TECS
    # _update_speed; w = 2 rad/s by default), here against scipy's step response.
    from scipy.signal import lti
    from cosim.sim.flight.tecs import Tecs, TecsGains

    gains = TecsGains() if omega is None else TecsGains(speed_filter_omega_radps=omega)
    w = gains.speed_filter_omega_radps
    assert omega is not None or w == 2.0
    tecs = Tecs(gains)
    dt, pitch = 1e-3, 0.05
    accel_x = l1.GRAVITY_MPS2 * math.sin(pitch)          # level, unaccelerated: f_x = g sin(theta)
    tecs.update(dt, 100.0, 0.0, 15.0, accel_x, pitch, 0.0, 100.0, 15.0, 12.0, 25.0)   # initialises at 15 m/s
    est = []
    for _ in range(3000):
        tecs.update(dt, 100.0, 0.0, 16.0, accel_x, pitch, 0.0, 100.0, 15.0, 12.0, 25.0)
        est.append(tecs.airspeed_est_mps - 15.0)
    t = dt * np.arange(1, 3001)
    _, ref = lti([math.sqrt(2.0) * w, w * w], [1.0, math.sqrt(2.0) * w, w * w]).step(T=t)
    assert np.max(np.abs(np.array(est) - ref)) < 0.01


def test_position_between_fixes_is_the_constant_velocity_prediction():
    nf = NavFilter()
    rng = np.random.default_rng(8)
    for k in range(50):
        nf.add_fix(0.2 * k, np.array([16.0 * 0.2 * k, 0.0, 80.0]) + rng.normal(0, 2.5, 3),
                   np.array([16.0, 0.0, 0.0]) + rng.normal(0, 0.3, 3))
    assert nf.n_fixes == 50                                       # (filters the pending fixes)
    x = nf.kf.x.copy()                                            # the filtered state at the last fix, t = 9.8 s
    for dt in (0.0, 0.07, 0.15, 1.3):
        p = nf.position_at(9.8 + dt)
        assert p.shape == (3,)
        assert p == pytest.approx(x[:3] + dt * x[3:], abs=1e-9)
    assert nf.velocity_at(9.9) == pytest.approx(x[3:], abs=1e-12)
    # before the first fix: the first fix's state, propagated backwards
    first = nf._xs[0]
    assert nf.position_at(-0.5) == pytest.approx(first[:3] - 0.5 * first[3:], abs=1e-9)


def test_l1_guidance_depends_only_on_positions_relative_to_the_leg():
    # The same geometry anywhere in the area: the same demand and cross-track error.
    args = dict(vel_e_mps=3.0, vel_n_mps=15.0, yaw_rad=0.2, period_s=15.0, damping=0.75)
    for e, n in ((-40.0, 300.0), (25.0, 1080.0), (-600.0, -400.0)):       # on, past B, behind A
        ref = l1.waypoint_lateral_accel(e, n, a_east_m=0.0, a_north_m=0.0, b_east_m=100.0, b_north_m=1000.0, **args)
        for de, dn in ((300.0, -200.0), (-1234.5, 987.0)):
            got = l1.waypoint_lateral_accel(e + de, n + dn, a_east_m=de, a_north_m=dn, b_east_m=100.0 + de,
                                            b_north_m=1000.0 + dn, **args)
            assert got == pytest.approx(ref, abs=1e-9)
        ref_c = l1.loiter_lateral_accel(e, n, centre_east_m=0.0, centre_north_m=0.0, radius_m=80.0, direction=-1, **args)
        got_c = l1.loiter_lateral_accel(e + 300.0, n - 200.0, centre_east_m=300.0, centre_north_m=-200.0, radius_m=80.0,
                                        direction=-1, **args)
        assert got_c[0] == pytest.approx(ref_c[0], abs=1e-9) and got_c[1] == ref_c[1]


def test_tecs_declares_underspeed_below_90_percent_of_the_minimum_at_full_throttle():
    from cosim.sim.flight.tecs import Tecs, TecsGains

    def run(tas_mps, seconds=8.0):
        tecs = Tecs(TecsGains())
        dt, pitch = 0.02, 0.0
        for _ in range(int(seconds / dt)):  # 20 m/s and 50 m higher asked for: the throttle runs to its stop
            tecs.update(dt, 100.0, 0.0, tas_mps, 0.0, pitch, 0.0, 150.0, 20.0, 12.0, 25.0)
        return tecs
    slow = run(10.0)                      # < 0.9 x 12 m/s
    assert slow.throttle >= 0.95 * TecsGains().thr_max and slow.underspeed
    assert not run(11.0).underspeed       # below the minimum, above 90 % of it: not yet
    assert not run(12.5).underspeed


def test_smoothed_position_is_the_hermite_curve_through_the_rts_states():
    nf = NavFilter()
    rng = np.random.default_rng(3)
    for k in range(21):  # a 16 m/s turn at 5 Hz
        t = 0.2 * k
        p = np.array([200.0 * math.sin(0.08 * t), 200.0 * (1 - math.cos(0.08 * t)), 80.0])
        v = np.array([16.0 * math.cos(0.08 * t), 16.0 * math.sin(0.08 * t), 0.0])
        nf.add_fix(t, p + rng.normal(0, 2.5, 3), v + rng.normal(0, 0.3, 3))
    xs = nf.smooth()
    assert xs.shape == (21, 6) and not np.allclose(xs[:-1], np.array(nf._xs)[:-1])   # RTS moved the past
    for t in (1.03, 2.5, 3.77):
        k = int(t // 0.2 + 1e-9)
        h, s = 0.2, (t - 0.2 * k) / 0.2
        a, b = xs[k], xs[k + 1]
        hand = ((2 * s**3 - 3 * s**2 + 1) * a[:3] + (s**3 - 2 * s**2 + s) * h * a[3:]
                + (-2 * s**3 + 3 * s**2) * b[:3] + (s**3 - s**2) * h * b[3:])
        assert nf.smoothed_position_at(t) == pytest.approx(hand, abs=1e-9)
    assert nf.smoothed_position_at(2.0) == pytest.approx(xs[10][:3], abs=1e-9)
    assert nf.smoothed_position_at(4.5) == pytest.approx(xs[20][:3] + 0.5 * xs[20][3:], abs=1e-9)


def test_smoothing_a_short_history():
    one = NavFilter()
    one.add_fix(0.0, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert one.smooth().shape == (1, 6)
    assert one.smoothed_position_at(0.5) == pytest.approx([3.0, 4.5, 6.0])
    three = NavFilter()
    for k, z in enumerate(([0.0, 0, 0], [10.0, 0, 0], [40.0, 0, 0])):   # a jerk at the last fix
        three.add_fix(float(k), z, [10.0, 0.0, 0.0])
    assert three.smooth()[0][0] != three._xs[0][0]                       # smoothed from 2 fixes on


def test_tecs_pitches_down_for_a_speed_deficit_in_proportion():
    # On the height asked for, slower than asked: the energy balance trades height for speed,
    # nose down, more for a bigger deficit (ArduPilot: SEB error = w_p SPE err - w_k SKE err).
    from cosim.sim.flight.tecs import Tecs, TecsGains

    def pitch_after(deficit_mps):
        tecs = Tecs(TecsGains())
        for _ in range(30):
            tecs.update(0.02, 100.0, 0.0, 15.8 - deficit_mps, 0.0, 0.0, 0.0, 100.0, 15.8, 12.0, 25.0)
        return tecs.pitch_dem_rad
    p0, p1, p2 = pitch_after(0.0), pitch_after(1.0), pitch_after(2.0)
    assert p2 < p1 < p0 == pytest.approx(0.0, abs=1e-3)
    assert (p0 - p2) == pytest.approx(2.0 * (p0 - p1), rel=0.15)        # nearly linear in the deficit


def test_grid_candidates_are_cell_centres():
    from cosim.onboard.locate.acquisition import grid_candidates

    g = grid_candidates(1000.0, 400.0, 100.0)
    assert g.shape == (40, 2)
    assert sorted(set(g[:, 0])) == pytest.approx(np.arange(50.0, 1000.0, 100.0))
    assert sorted(set(g[:, 1])) == pytest.approx([50.0, 150.0, 250.0, 350.0])
    g = grid_candidates(1000.0, 350.0, 100.0)       # 350 m in 4 rows of 87.5 m: centres 43.75 + 87.5 k
    assert sorted(set(g[:, 1])) == pytest.approx([43.75, 131.25, 218.75, 306.25])


def test_tecs_pitch_damps_the_climb_rate_on_the_height_asked_for():
    # On height and speed, climbing: the SEB rate error (demand - (w_p SPE rate - w_k SKE rate))
    # is negative, so the nose goes down; sinking, up.
    from cosim.sim.flight.tecs import Tecs, TecsGains

    def pitch_after(climb_mps):
        tecs = Tecs(TecsGains())
        for _ in range(10):
            tecs.update(0.02, 100.0, climb_mps, 15.8, 0.0, 0.0, 0.0, 100.0, 15.8, 12.0, 25.0)
        return tecs.pitch_dem_rad
    assert pitch_after(2.0) < pitch_after(0.0) - 1e-3 and pitch_after(-2.0) > pitch_after(0.0) + 1e-3


def test_ei_at_takes_the_surrogates_variance_as_given():
    from cosim.onboard.locate import acquisition as acq

    class Fixed:  # a surrogate: the Protocol's one method
        def posterior(self, points):
            return np.array([1.0, 0.2, -0.3]), np.array([0.01, 0.25, -1e-12])   # (the last: round-off below 0)
    got = acq.ei_at(Fixed(), np.zeros((3, 2)), 0.0)
    assert got == pytest.approx(acq.expected_improvement(np.array([1.0, 0.2, -0.3]), np.array([0.1, 0.5, 0.0]), 0.0))
    assert got[2] == 0.0


def test_rts_smoother_uses_each_steps_own_transition():
    # Fixes at uneven intervals; the RTS recursion written out with the step from fix k to
    # k + 1: x_k^s = x_k + C_k (x_{k+1}^s - F_k x_k), C_k = P_k F_k^T (F_k P_k F_k^T + Q_k)^-1.
    nf = NavFilter()
    rng = np.random.default_rng(12)
    t = np.cumsum(np.r_[0.0, rng.choice([0.1, 0.3, 0.5], 30)])
    for tk in t:
        nf.add_fix(float(tk), np.array([16.0 * tk, 0.5 * tk**2, 80.0]) + rng.normal(0, 2.5, 3),
                   np.array([16.0, tk, 0.0]) + rng.normal(0, 0.3, 3))
    smoothed = nf.smooth()
    xs, ps = [x.copy() for x in nf._xs], nf._ps
    for k in range(len(t) - 2, -1, -1):
        dt = t[k + 1] - t[k]
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        q = 3.0**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        Q = np.kron(q, np.eye(3))
        C = ps[k] @ F.T @ np.linalg.inv(F @ ps[k] @ F.T + Q)
        xs[k] = xs[k] + C @ (xs[k + 1] - F @ xs[k])
    assert smoothed == pytest.approx(np.array(xs), abs=1e-9)
    assert not np.allclose(smoothed[0], smoothed[1])      # (the first state is not the second's copy)
