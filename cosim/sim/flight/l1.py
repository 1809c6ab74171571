"""L1 lateral guidance: waypoint tracking and loiter circles.

The non-linear guidance law of Park, Deyst & How, "A New Nonlinear Guidance
Logic for Trajectory Tracking" (AIAA GNC 2004), in the form ArduPilot's
AP_L1_Control uses it (written from the published maths, not copied):

    L1 = damping * period * Vg / pi                    # look-ahead distance, m
    a_lat = K_L1 * Vg^2 / L1 * sin(Nu),  K_L1 = 4 * damping^2      # Park Eq. (1)

where Nu is the angle from the ground-velocity vector to the line of sight to
the reference point L1 ahead on the path. For circles the law switches between
a "capture" demand (aim at the centre) and a PD-plus-centripetal demand on the
radial error, so the ground track (not the air track) is held in wind.

Everything is in the local ENU frame: positions (east_m, north_m), ground
velocity (vel_e_mps, vel_n_mps). Pure functions of floats, no numpy on scalars
(they run 60 times per simulated second). Sign convention: a positive lateral
acceleration turns right (clockwise seen from above), as does a positive bank.
"""

from __future__ import annotations

import math

GRAVITY_MPS2 = 9.80665
_HALF_PI = 0.5 * math.pi
_SIN_45 = 0.7071067811865476
# Below this groundspeed the velocity direction is meaningless: use the heading.
_MIN_GROUNDSPEED_MPS = 0.1


def cross_cw(ax: float, ay: float, bx: float, by: float) -> float:
    """Signed |a||b| sin(angle from a to b), positive when b is CLOCKWISE of a.

    a, b are (east, north) vectors. The ordinary 2-D cross product in (east,
    north) is positive counter-clockwise; ArduPilot's NE-frame `%` operator is
    its negative, which is what this returns.
    """
    return ay * bx - ax * by


def l1_distance_m(groundspeed_mps: float, period_s: float, damping: float) -> float:
    """L1 look-ahead distance (m): damping * period * Vg / pi (AP_L1_Control)."""
    return damping * period_s * groundspeed_mps / math.pi


def _ground_velocity(vel_e_mps: float, vel_n_mps: float, yaw_rad: float) -> tuple[float, float, float]:
    """(ve, vn, speed) of the ground velocity, falling back on the heading when ~0."""
    speed = math.hypot(vel_e_mps, vel_n_mps)
    if speed < _MIN_GROUNDSPEED_MPS:
        # Hovering in a head wind: steer by where the nose points (yaw 0 = north, + clockwise).
        speed = _MIN_GROUNDSPEED_MPS
        return math.sin(yaw_rad) * speed, math.cos(yaw_rad) * speed, speed
    return vel_e_mps, vel_n_mps, speed


def _accel_from_nu(nu_rad: float, groundspeed_mps: float, l1_m: float, damping: float) -> float:
    """a = K_L1 Vg^2 / L1 sin(Nu), with Nu limited to +-90 deg (Park Eq. 1)."""
    nu_rad = max(-_HALF_PI, min(_HALF_PI, nu_rad))
    k_l1 = 4.0 * damping * damping
    return k_l1 * groundspeed_mps * groundspeed_mps / max(l1_m, 0.1) * math.sin(nu_rad)


def waypoint_lateral_accel(
    east_m: float, north_m: float, vel_e_mps: float, vel_n_mps: float, yaw_rad: float,
    a_east_m: float, a_north_m: float, b_east_m: float, b_north_m: float,
    period_s: float, damping: float,
) -> tuple[float, float]:
    """Lateral acceleration (m/s^2, + right) to track the straight leg A -> B.

    Returns (lat_accel_mps2, crosstrack_m); crosstrack_m > 0 when the aircraft
    is left of the leg. Three cases, as in AP_L1_Control::update_waypoint:
    far behind A and pointing away -> fly to A; past B -> fly to B; otherwise
    Nu = Nu1 (cross-track) + Nu2 (track-angle error).
    """
    ve, vn, vg = _ground_velocity(vel_e_mps, vel_n_mps, yaw_rad)
    l1_m = l1_distance_m(vg, period_s, damping)
    ab_e, ab_n = b_east_m - a_east_m, b_north_m - a_north_m
    ab_len = math.hypot(ab_e, ab_n)
    ax_e, ax_n = east_m - a_east_m, north_m - a_north_m  # A -> aircraft
    if ab_len < 1.0e-3:
        # Degenerate leg: fly straight to B.
        return _fly_to_point(east_m, north_m, ve, vn, vg, b_east_m, b_north_m, l1_m, damping), 0.0
    ab_e, ab_n = ab_e / ab_len, ab_n / ab_len
    a_dist = math.hypot(ax_e, ax_n)
    along_m = ax_e * ab_e + ax_n * ab_n
    crosstrack_m = cross_cw(ax_e, ax_n, ab_e, ab_n)
    if a_dist > l1_m and along_m / max(a_dist, 1.0) < -_SIN_45:
        # Behind A by more than L1 and more than 45 deg off the leg: capture A first.
        return _fly_to_point(east_m, north_m, ve, vn, vg, a_east_m, a_north_m, l1_m, damping), crosstrack_m
    if along_m > ab_len + 3.0 * vg:
        # Overshot B by three seconds of flight: turn back to B.
        return _fly_to_point(east_m, north_m, ve, vn, vg, b_east_m, b_north_m, l1_m, damping), crosstrack_m
    # Nu2: angle from the ground velocity to the leg direction.
    nu2 = math.atan2(cross_cw(ve, vn, ab_e, ab_n), ve * ab_e + vn * ab_n)
    # Nu1: angle to the L1 point from the cross-track offset, sin(Nu1) = xtrack / L1.
    sin_nu1 = max(-_SIN_45, min(_SIN_45, crosstrack_m / max(l1_m, 0.1)))
    nu = math.asin(sin_nu1) + nu2
    return _accel_from_nu(nu, vg, l1_m, damping), crosstrack_m


def _fly_to_point(east_m, north_m, ve, vn, vg, p_east_m, p_north_m, l1_m, damping) -> float:
    """Demand that turns the ground velocity towards point P."""
    to_e, to_n = p_east_m - east_m, p_north_m - north_m
    nu = math.atan2(cross_cw(ve, vn, to_e, to_n), ve * to_e + vn * to_n)
    return _accel_from_nu(nu, vg, l1_m, damping)


def loiter_lateral_accel(
    east_m: float, north_m: float, vel_e_mps: float, vel_n_mps: float, yaw_rad: float,
    centre_east_m: float, centre_north_m: float, radius_m: float, direction: int,
    period_s: float, damping: float,
) -> tuple[float, bool]:
    """Lateral acceleration (m/s^2, + right) to fly a ground circle.

    direction: +1 clockwise, -1 counter-clockwise (seen from above).
    Returns (lat_accel_mps2, captured): captured is False while the capture
    (fly-towards-the-circle) demand is in charge. AP_L1_Control::update_loiter:
      capture:  Nu = angle from ground velocity to the centre, Park Eq. (1);
      circle:   a = dir * (Kx e + Kv e_dot + Vt^2 / (r + e)),
                Kx = omega^2, Kv = 2 zeta omega, omega = 2 pi / period,
                e = radial error (m, + outside), Vt = tangential ground speed.
    The circle demand uses the ground velocity, so the ground track is held in
    wind; the bank needed peaks downwind (tan(phi) ~ (Va + W)^2 / (g r)).
    """
    # (This runs every tick in GUIDED / LOITER / RTL: the helpers are inlined here.)
    ve, vn = vel_e_mps, vel_n_mps
    vg = math.hypot(ve, vn)
    if vg < _MIN_GROUNDSPEED_MPS:
        ve, vn, vg = _ground_velocity(ve, vn, yaw_rad)
    omega = 2.0 * math.pi / period_s
    kx = omega * omega
    kv = 2.0 * damping * omega
    l1_m = damping * period_s * vg / math.pi       # l1_distance_m
    r_e, r_n = east_m - centre_east_m, north_m - centre_north_m  # centre -> aircraft
    dist_m = math.hypot(r_e, r_n)
    if dist_m > 0.1:
        u_e, u_n = r_e / dist_m, r_n / dist_m
    else:
        # On the centre: any radial direction will do; take the velocity's.
        u_e, u_n = ve / vg, vn / vg
    # Capture: aim the velocity at the centre (the radial-inward direction).
    xtrack_vel_cap = u_n * ve - u_e * vn          # cross_cw(u, v): tangential ground speed, + clockwise
    ltrack_vel_cap = -(ve * u_e + vn * u_n)       # inward ground speed
    nu = math.atan2(xtrack_vel_cap, ltrack_vel_cap)
    nu = -_HALF_PI if nu < -_HALF_PI else (_HALF_PI if nu > _HALF_PI else nu)
    # Park Eq. (1), as _accel_from_nu.
    accel_cap = 4.0 * damping * damping * vg * vg / (l1_m if l1_m > 0.1 else 0.1) * math.sin(nu)
    # Circle: PD on the radial error, plus the centripetal demand of the ground circle.
    radial_vel = -ltrack_vel_cap                   # outward ground speed, m/s
    radial_err = dist_m - radius_m                 # + outside the circle
    accel_pd = radial_err * kx + radial_vel * kv
    vel_tangent = xtrack_vel_cap * direction       # + when going the right way round
    if ltrack_vel_cap < 0.0 and vel_tangent < 0.0:
        # Going outwards and the wrong way: never let the PD term turn us further away.
        accel_pd = max(accel_pd, 0.0)
    accel_centripetal = vel_tangent * vel_tangent / max(0.5 * radius_m, radius_m + radial_err)
    accel_circ = direction * (accel_pd + accel_centripetal)
    # Outside the circle and the capture demand turns less towards the circle's
    # sense than the circle demand would: keep capturing.
    if radial_err > 0.0 and direction * accel_cap < direction * accel_circ:
        return accel_cap, False
    return accel_circ, True


def bank_from_lateral_accel(lat_accel_mps2: float, bank_limit_rad: float, pitch_rad: float = 0.0) -> float:
    """Coordinated-turn bank angle (rad) for a lateral acceleration: tan(phi) = a / (g cos(theta))."""
    phi = math.atan(lat_accel_mps2 / (GRAVITY_MPS2 * max(math.cos(pitch_rad), 0.5)))
    return max(-bank_limit_rad, min(bank_limit_rad, phi))


def turn_distance_m(wp_radius_m: float, l1_m: float, turn_angle_deg: float) -> float:
    """Distance before a waypoint at which to start the turn onto the next leg.

    As AP_L1_Control::turn_distance: min(WP_RADIUS, L1) for a 90-degree turn,
    scaled down linearly for gentler turns (a straight-on waypoint needs none).
    """
    distance_90 = min(wp_radius_m, l1_m)
    turn_angle_deg = abs(turn_angle_deg)
    if turn_angle_deg >= 90.0:
        return distance_90
    return distance_90 * turn_angle_deg / 90.0
