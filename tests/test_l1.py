"""L1 guidance: sign conventions, and closed-loop tracking on a kinematic aircraft.

The kinematic aircraft flies at constant airspeed; its heading turns at
g tan(phi) / Va with phi the bank L1 asks for (limited), and the wind adds to
its air velocity. That is the model L1 was designed on (Park et al. 2004), so
the law must track legs and ground circles on it, including in a 12 m/s wind.
"""

import math

import numpy as np
import pytest

from cosim.sim.flight import l1

G = l1.GRAVITY_MPS2
BANK_LIMIT = math.radians(45.0)


def fly(nav, start_en, heading_deg, airspeed_mps=15.8, wind_en=(0.0, 0.0), t_s=300.0, dt_s=1 / 60,
        roll_tau_s=0.3):
    """Integrate the kinematic aircraft; nav(e, n, ve, vn, yaw) -> lateral accel. Returns (N,2) track."""
    e, n = start_en
    psi = math.radians(heading_deg)
    phi = 0.0
    out = []
    for _ in range(int(t_s / dt_s)):
        ve = airspeed_mps * math.sin(psi) + wind_en[0]
        vn = airspeed_mps * math.cos(psi) + wind_en[1]
        a = nav(e, n, ve, vn, psi)
        phi_dem = l1.bank_from_lateral_accel(a, BANK_LIMIT)
        phi += (phi_dem - phi) * dt_s / roll_tau_s     # first-order roll response
        psi += G * math.tan(phi) / airspeed_mps * dt_s
        e += ve * dt_s
        n += vn * dt_s
        out.append((e, n))
    return np.array(out)


def test_cross_cw_is_positive_for_a_clockwise_turn():
    # From north to east is a right (clockwise) turn.
    assert l1.cross_cw(0.0, 1.0, 1.0, 0.0) > 0.0
    assert l1.cross_cw(1.0, 0.0, 0.0, 1.0) < 0.0


def test_on_the_leg_and_aligned_asks_for_no_turn():
    a, xt = l1.waypoint_lateral_accel(0.0, 100.0, 0.0, 15.8, 0.0, 0.0, 0.0, 0.0, 1000.0, 15.0, 0.75)
    assert abs(a) < 1e-9 and abs(xt) < 1e-9


def test_left_of_a_northbound_leg_turns_right():
    # Leg runs north along east = 0; aircraft 50 m west (left) heading north.
    a, xt = l1.waypoint_lateral_accel(-50.0, 100.0, 0.0, 15.8, 0.0, 0.0, 0.0, 0.0, 1000.0, 15.0, 0.75)
    assert xt > 0.0 and a > 0.0
    a, xt = l1.waypoint_lateral_accel(50.0, 100.0, 0.0, 15.8, 0.0, 0.0, 0.0, 0.0, 1000.0, 15.0, 0.75)
    assert xt < 0.0 and a < 0.0


@pytest.mark.parametrize("wind_en", [(0.0, 0.0), (12.0, 0.0), (-8.0, -8.0)])
def test_waypoint_leg_is_captured_from_a_200_m_offset(wind_en):
    # Leg from (0,0) to (0,5000): start 200 m east, heading east (away from it).
    def nav(e, n, ve, vn, psi):
        return l1.waypoint_lateral_accel(e, n, ve, vn, psi, 0.0, 0.0, 0.0, 5000.0, 15.0, 0.75)[0]

    track = fly(nav, (200.0, 0.0), 90.0, wind_en=wind_en, t_s=150.0)
    late = track[-1200:]  # last 20 s
    assert np.max(np.abs(late[:, 0])) < 2.0
    assert track[-1, 1] > track[-600, 1]  # making progress northwards


def test_turn_distance_scales_with_the_turn_angle():
    assert l1.turn_distance_m(90.0, 50.0, 90.0) == pytest.approx(50.0)
    assert l1.turn_distance_m(30.0, 50.0, 120.0) == pytest.approx(30.0)
    assert l1.turn_distance_m(90.0, 50.0, 45.0) == pytest.approx(25.0)
    assert l1.turn_distance_m(90.0, 50.0, 0.0) == 0.0


def test_bank_from_lateral_accel_is_coordinated_and_limited():
    assert l1.bank_from_lateral_accel(G * math.tan(0.3), 1.0) == pytest.approx(0.3)
    assert l1.bank_from_lateral_accel(100.0, BANK_LIMIT) == pytest.approx(BANK_LIMIT)
    assert l1.bank_from_lateral_accel(-100.0, BANK_LIMIT) == pytest.approx(-BANK_LIMIT)


def _loiter_nav(radius_m, direction):
    def nav(e, n, ve, vn, psi):
        return l1.loiter_lateral_accel(e, n, ve, vn, psi, 0.0, 0.0, radius_m, direction, 15.0, 0.75)[0]
    return nav


def _settled_radius_stats(track, settle_fraction=0.5):
    r = np.hypot(track[:, 0], track[:, 1])
    r = r[int(len(r) * settle_fraction):]
    return r


@pytest.mark.parametrize("start_en,heading_deg", [((500.0, 300.0), 0.0), ((0.0, 0.0), 45.0), ((20.0, -30.0), 200.0)])
def test_calm_loiter_is_captured_from_outside_and_inside(start_en, heading_deg):
    track = fly(_loiter_nav(60.0, 1), start_en, heading_deg, t_s=240.0)
    r = _settled_radius_stats(track)
    assert np.sqrt(np.mean((r - 60.0) ** 2)) < 2.0


@pytest.mark.parametrize("direction", [1, -1])
def test_loiter_goes_round_in_the_commanded_direction(direction):
    track = fly(_loiter_nav(80.0, direction), (300.0, 0.0), 0.0, t_s=200.0)
    late = track[-3000:]
    d = np.diff(late, axis=0)
    # Angular momentum about the centre, sign: + counter-clockwise in (east, north).
    h = late[:-1, 0] * d[:, 1] - late[:-1, 1] * d[:, 0]
    assert np.all(np.sign(h) == -direction)


@pytest.mark.parametrize("wind_from_deg", [0, 45, 90, 135, 180, 225, 270, 315])
def test_loiter_holds_the_ground_circle_in_12_mps_wind(wind_from_deg):
    # Wind "from" 0 deg blows towards the south.
    w = math.radians(wind_from_deg)
    wind_en = (-12.0 * math.sin(w), -12.0 * math.cos(w))
    track = fly(_loiter_nav(100.0, 1), (0.0, -400.0), 90.0, wind_en=wind_en, t_s=300.0)
    r = _settled_radius_stats(track)
    assert np.sqrt(np.mean((r - 100.0) ** 2)) < 10.0
    assert np.max(np.abs(r - 100.0)) < 30.0


def _reference_loiter(e, n, ve, vn, yaw, ce, cn, radius, direction, period, damping):
    """AP_L1_Control::update_loiter written out plainly with numpy vectors (ENU, cw-positive cross)."""
    pos, vel = np.array([e - ce, n - cn]), np.array([ve, vn])
    vg = np.linalg.norm(vel)
    l1_m = damping * period * vg / math.pi
    u = pos / np.linalg.norm(pos)
    cross = lambda a, b: a[1] * b[0] - a[0] * b[1]   # + when b is clockwise of a
    xt_cap, lt_cap = cross(u, vel), -(vel @ u)
    nu = np.clip(math.atan2(xt_cap, lt_cap), -math.pi / 2, math.pi / 2)
    a_cap = 4 * damping ** 2 * vg ** 2 / l1_m * math.sin(nu)
    omega = 2 * math.pi / period
    err = np.linalg.norm(pos) - radius
    pd = err * omega ** 2 + (-lt_cap) * 2 * damping * omega
    vt = xt_cap * direction
    if lt_cap < 0 and vt < 0:
        pd = max(pd, 0.0)
    a_circ = direction * (pd + vt ** 2 / max(0.5 * radius, radius + err))
    if err > 0 and direction * a_cap < direction * a_circ:
        return a_cap
    return a_circ


def test_loiter_law_matches_a_plain_vector_implementation():
    rng = np.random.default_rng(42)
    for _ in range(500):
        e, n = rng.uniform(-400, 400, 2)
        ve, vn = rng.uniform(-25, 25, 2)
        r = rng.uniform(20, 200)
        d = int(rng.choice([-1, 1]))
        got, _ = l1.loiter_lateral_accel(e, n, ve, vn, 0.0, 10.0, -20.0, r, d, 15.0, 0.75)
        assert got == pytest.approx(_reference_loiter(e, n, ve, vn, 0.0, 10.0, -20.0, r, d, 15.0, 0.75), rel=1e-9,
                                    abs=1e-9)
