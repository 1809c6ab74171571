"""Flight modes: one small class per ArduPlane mode, `enter(ctx)` / `update(ctx)`.

Modes never reach into a vehicle object: the autopilot hands them a
`NavContext` holding the current position (written in place each tick), the
parameters, home, the mission and the guided command, and they write their
navigation demand back into it: a lateral acceleration (m/s^2, + right), a
height demand (m above ground) and the target they are flying to or round.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from cosim.sim.flight import l1
from cosim.sim.flight.ap_params import AutopilotParams


class Mode(enum.IntEnum):
    """ArduPlane custom_mode numbers (HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE)."""

    MANUAL = 0
    CIRCLE = 1
    FBWA = 5
    AUTO = 10
    RTL = 11
    LOITER = 12
    GUIDED = 15


@dataclass(slots=True)
class NavContext:
    """What a mode reads (position, params, commands) and writes (demands). ENU metres."""

    params: AutopilotParams
    home_e: float
    home_n: float
    home_up: float
    # --- aircraft, updated in place every tick ---
    east_m: float = 0.0
    north_m: float = 0.0
    up_m: float = 0.0
    vel_e_mps: float = 0.0
    vel_n_mps: float = 0.0
    yaw_rad: float = 0.0
    # --- commands ---
    mission: list[tuple[float, float, float]] = field(default_factory=list)
    guided_e: float = 0.0
    guided_n: float = 0.0
    guided_radius_m: float = 60.0
    guided_direction: int = 1
    guided_up_m: float | None = None
    # --- demands written by the mode ---
    lat_accel_mps2: float = 0.0
    up_dem_m: float = 0.0
    target_e: float = 0.0
    target_n: float = 0.0
    loiter_radius_m: float = 0.0     # 0 while on a straight leg
    loiter_direction: int = 1
    crosstrack_m: float = 0.0
    mission_index: int = 0
    mission_done: bool = False


def loiter_about(ctx: NavContext, centre_e: float, centre_n: float, radius_m: float, direction: int) -> None:
    """Set the L1 loiter demand about a centre (radius > 0, direction +1 cw / -1 ccw)."""
    p = ctx.params
    ctx.target_e, ctx.target_n = centre_e, centre_n
    ctx.loiter_radius_m, ctx.loiter_direction = radius_m, direction
    ctx.lat_accel_mps2, _ = l1.loiter_lateral_accel(
        ctx.east_m, ctx.north_m, ctx.vel_e_mps, ctx.vel_n_mps, ctx.yaw_rad,
        centre_e, centre_n, radius_m, direction, p.navl1_period_s, p.navl1_damping)
    ctx.crosstrack_m = math.hypot(ctx.east_m - centre_e, ctx.north_m - centre_n) - radius_m


def signed_radius(radius_m: float) -> tuple[float, int]:
    """ArduPlane's signed loiter radius (negative = counter-clockwise) -> (|r|, direction)."""
    return abs(radius_m), (1 if radius_m >= 0.0 else -1)


class FlightMode:
    """Base: a mode can be entered (maybe refused) and updated every autopilot tick."""

    number: Mode

    def enter(self, ctx: NavContext) -> bool:
        return True

    def update(self, ctx: NavContext) -> None:
        raise NotImplementedError


class Fbwa(FlightMode):
    """Wings level with no pilot: zero lateral demand, TECS holds the entry height.

    With centred sticks ArduPlane's FBWA holds wings level; holding the height
    too is what its FBWB does. There is no pilot here, so this is the useful one.
    """

    number = Mode.FBWA

    def enter(self, ctx: NavContext) -> bool:
        ctx.up_dem_m = ctx.up_m
        ctx.loiter_radius_m = 0.0
        return True

    def update(self, ctx: NavContext) -> None:
        ctx.lat_accel_mps2 = 0.0


class Loiter(FlightMode):
    """Circle where the aircraft is when the mode is entered, at WP_LOITER_RAD, at that height."""

    number = Mode.LOITER

    def __init__(self):
        self.centre_e = self.centre_n = 0.0

    def enter(self, ctx: NavContext) -> bool:
        self.centre_e, self.centre_n = ctx.east_m, ctx.north_m
        ctx.up_dem_m = ctx.up_m
        return True

    def update(self, ctx: NavContext) -> None:
        radius_m, direction = signed_radius(ctx.params.wp_loiter_rad_m)
        loiter_about(ctx, self.centre_e, self.centre_n, radius_m, direction)


class Circle(Loiter):
    """CIRCLE maps to LOITER here (ArduPlane's CIRCLE is a gentle turn without position hold)."""

    number = Mode.CIRCLE


class Guided(FlightMode):
    """Circle the commanded point at the commanded radius and direction (DO_REPOSITION)."""

    number = Mode.GUIDED

    def enter(self, ctx: NavContext) -> bool:
        if ctx.guided_up_m is not None:
            ctx.up_dem_m = ctx.guided_up_m
        return True

    def update(self, ctx: NavContext) -> None:
        loiter_about(ctx, ctx.guided_e, ctx.guided_n, ctx.guided_radius_m, ctx.guided_direction)


class Rtl(FlightMode):
    """Return home and circle it at RTL_RADIUS (0 -> WP_LOITER_RAD), at ALT_HOLD_RTL.

    L1's loiter capture already flies straight at the centre from far away, as
    ArduPlane's RTL does (it loiters about home from the moment it is entered).
    """

    number = Mode.RTL

    def enter(self, ctx: NavContext) -> bool:
        p = ctx.params
        ctx.up_dem_m = p.alt_hold_rtl_m if p.alt_hold_rtl_m >= 0.0 else ctx.up_m
        return True

    def update(self, ctx: NavContext) -> None:
        p = ctx.params
        radius = p.rtl_radius_m if p.rtl_radius_m != 0.0 else p.wp_loiter_rad_m
        radius_m, direction = signed_radius(radius)
        loiter_about(ctx, ctx.home_e, ctx.home_n, radius_m, direction)


class Auto(FlightMode):
    """Fly the mission's waypoints in order, then loiter at the last (mission_done).

    A leg runs from the previous waypoint (for the first: where AUTO was
    entered) to the next. The waypoint counts as reached inside the L1 turn
    distance (AP_L1_Control::turn_distance, capped by WP_RADIUS) or once past
    the line through it square to the leg (ArduPlane's "passed point" test).
    """

    number = Mode.AUTO

    def __init__(self):
        self.prev_e = self.prev_n = 0.0

    def enter(self, ctx: NavContext) -> bool:
        if not ctx.mission:
            return False
        self.restart(ctx)
        return True

    def restart(self, ctx: NavContext) -> None:
        """Start the current leg from where the aircraft is now."""
        self.prev_e, self.prev_n = ctx.east_m, ctx.north_m
        if ctx.mission_index < len(ctx.mission):
            ctx.up_dem_m = ctx.mission[ctx.mission_index][2]

    def update(self, ctx: NavContext) -> None:
        p = ctx.params
        mission = ctx.mission
        if ctx.mission_done:
            e, n, _ = mission[-1]
            radius_m, direction = signed_radius(p.wp_loiter_rad_m)
            loiter_about(ctx, e, n, radius_m, direction)
            return
        i = ctx.mission_index
        b_e, b_n, b_up = mission[i]
        if self._reached(ctx, b_e, b_n, i):
            self.prev_e, self.prev_n = b_e, b_n
            ctx.mission_index = i + 1
            if ctx.mission_index >= len(mission):
                ctx.mission_index = len(mission) - 1
                ctx.mission_done = True
                self.update(ctx)
                return
            i = ctx.mission_index
            b_e, b_n, b_up = mission[i]
        ctx.up_dem_m = b_up
        ctx.target_e, ctx.target_n = b_e, b_n
        ctx.loiter_radius_m = 0.0
        ctx.lat_accel_mps2, ctx.crosstrack_m = l1.waypoint_lateral_accel(
            ctx.east_m, ctx.north_m, ctx.vel_e_mps, ctx.vel_n_mps, ctx.yaw_rad,
            self.prev_e, self.prev_n, b_e, b_n, p.navl1_period_s, p.navl1_damping)

    def _reached(self, ctx: NavContext, b_e: float, b_n: float, i: int) -> bool:
        p = ctx.params
        d_e, d_n = b_e - ctx.east_m, b_n - ctx.north_m
        dist_m = math.hypot(d_e, d_n)
        leg_e, leg_n = b_e - self.prev_e, b_n - self.prev_n
        leg_len = math.hypot(leg_e, leg_n)
        acceptance_m = p.wp_radius_m
        if i + 1 < len(ctx.mission):
            n_e, n_n, _ = ctx.mission[i + 1]
            turn_deg = _turn_angle_deg(leg_e, leg_n, n_e - b_e, n_n - b_n)
            vg = math.hypot(ctx.vel_e_mps, ctx.vel_n_mps)
            l1_m = l1.l1_distance_m(vg, p.navl1_period_s, p.navl1_damping)
            acceptance_m = max(l1.turn_distance_m(p.wp_radius_m, l1_m, turn_deg), 1.0)
        if dist_m <= acceptance_m:
            return True
        # Passed the finish line: along-track progress beyond the leg's length.
        if leg_len > 1.0e-3:
            along = ((ctx.east_m - self.prev_e) * leg_e + (ctx.north_m - self.prev_n) * leg_n) / leg_len
            return along >= leg_len
        return False


def _turn_angle_deg(ae: float, an: float, be: float, bn: float) -> float:
    """Angle (deg, 0..180) between leg directions a and b."""
    la, lb = math.hypot(ae, an), math.hypot(be, bn)
    if la < 1.0e-6 or lb < 1.0e-6:
        return 0.0
    c = max(-1.0, min(1.0, (ae * be + an * bn) / (la * lb)))
    return math.degrees(math.acos(c))


def make_modes() -> dict[Mode, FlightMode]:
    """One instance of each mode the autopilot flies (MANUAL needs a pilot: not offered)."""
    return {m.number: m for m in (Fbwa(), Loiter(), Circle(), Guided(), Rtl(), Auto())}
