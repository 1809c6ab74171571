"""ArduPlane-like autopilot: modes -> L1 bank demand + TECS -> roll/pitch loops -> Controls.

One tick, at RATE_HZ (60 Hz) in simulation time (never the wall clock); as in
ArduPlane's scheduler, navigation and TECS run at NAV_RATE_HZ (10 Hz, its
navigate() and update_alt() tasks) and the rest at every tick:

    mode.update(ctx)            lateral acceleration (L1) and height demand      10 Hz
    TECS                        throttle and pitch demand  (tecs.py)             10 Hz
    bank = atan(a / g)          limited to LIM_ROLL_CD     (l1.bank_from_lateral_accel)
    roll / pitch rate loops     elevon roll / pitch commands (attitude.py)
    THR_SLEWRATE                on the throttle output

Into a strong wind the airspeed demand is raised by any shortfall of the
ground speed below MIN_GNDSPD_CM (as ArduPlane does), so a gust stronger than
the cruise airspeed cannot blow the aircraft away.

The airspeed floor: TECS never demands less than ARSPD_FBW_MIN * sqrt(n) where
n = 1/cos(bank) is the load factor (stall speed grows with sqrt(n)), and at low
speed with the throttle at the stop it gives speed priority (see tecs.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.checks import finite
from cosim.errors import UserError
from cosim.sim.flight.l1 import GRAVITY_MPS2
from cosim.sim.flight.airframe import AirframeState
from cosim.sim.flight.controls import Controls
from cosim.sim.flight.ap_params import PARAM_TABLE, AutopilotParams, get_param, set_param
from cosim.sim.flight.attitude import RateLoop, RateLoopGains
from cosim.sim.flight.modes import Auto, Mode, NavContext, make_modes
from cosim.sim.flight.tecs import Tecs, TecsGains

__all__ = ["Autopilot", "AutopilotParams", "Mode", "NavStatus", "ParamView"]

# What Controls(roll, pitch, throttle) runs (a NamedTuple's __new__), without its Python frame: 60 Hz.
_new_controls = tuple.__new__


@dataclass(frozen=True, slots=True)
class NavStatus:
    """What NAV_CONTROLLER_OUTPUT reports, SI units."""

    nav_roll_rad: float
    nav_pitch_rad: float
    target_bearing_deg: float      # from the aircraft to the target, 0 = north, clockwise
    wp_dist_m: float
    alt_error_m: float             # demanded minus actual height
    airspeed_error_mps: float      # demanded minus actual airspeed
    xtrack_error_m: float          # + left of the leg / outside the circle


class ParamView:
    """Get/set the autopilot's parameters by ArduPlane name (for PARAM_* messages)."""

    def __init__(self, autopilot: "Autopilot"):
        self._ap = autopilot

    def names(self) -> list[str]:
        return list(PARAM_TABLE)

    def __contains__(self, name: str) -> bool:
        return name in PARAM_TABLE

    def __len__(self) -> int:
        return len(PARAM_TABLE)

    def __getitem__(self, name: str) -> float:
        return get_param(self._ap.params_si, name)

    def __setitem__(self, name: str, value: float) -> None:
        self._ap.set_params(set_param(self._ap.params_si, name, value))

    def get(self, name: str, default: float | None = None) -> float | None:
        return self[name] if name in PARAM_TABLE else default

    def set(self, name: str, value: float) -> float:
        """Set and return the value now in force (ArduPlane units)."""
        self[name] = value
        return self[name]

    def items(self) -> list[tuple[str, float]]:
        return [(n, self[n]) for n in PARAM_TABLE]


class Autopilot:
    """ArduPlane-like autopilot. Call `update(state, dt_s)` at RATE_HZ; it returns Controls.

    Commands: set_mode(Mode | int) -> bool, guided(centre_en, radius_m,
    clockwise, up_m) (DO_REPOSITION), set_target_altitude(up_m),
    set_mission([(e, n, up), ...]), set_mission_index(i), set_airspeed(mps)
    (DO_CHANGE_SPEED), params[...] by ArduPlane name (PARAM_SET).
    Status: mode, target_en, loiter_radius_m, loiter_clockwise, mission,
    mission_index, mission_done, airspeed_dem_mps, up_dem_m, home_en,
    nav_status (NAV_CONTROLLER_OUTPUT). Modes: FBWA (wings level, height
    held), LOITER, CIRCLE (= LOITER), GUIDED, RTL, AUTO; MANUAL is refused
    (there is no pilot). The start mode is entered at the first update.
    """

    RATE_HZ = 60
    NAV_RATE_HZ = 10  # ArduPlane's navigate() / update_alt() rate

    def __init__(self, params: AutopilotParams, home_en: tuple[float, float], home_up_m: float,
                 mode: Mode = Mode.LOITER):
        if not isinstance(params, AutopilotParams):
            raise UserError(f"autopilot params must be AutopilotParams, got {type(params).__name__}")
        he = finite("home east_m", home_en[0])
        hn = finite("home north_m", home_en[1])
        hu = finite("home_up_m", home_up_m)
        self._ctx = NavContext(params=params, home_e=he, home_n=hn, home_up=hu, up_dem_m=hu)
        self._modes = make_modes()
        self._mode = self._modes[Mode.LOITER]
        try:
            self._pending: Mode | None = Mode(mode)
        except ValueError:
            raise UserError(f"autopilot start mode {mode!r} is not an ArduPlane mode number") from None
        if self._pending not in self._modes:
            raise UserError(f"autopilot start mode {mode!r} is not supported")
        self._airspeed_dem_mps = params.trim_airspeed_mps
        self._bank_dem_rad = 0.0
        self._nav_divider = self.RATE_HZ // self.NAV_RATE_HZ
        self._since_nav = self._nav_divider  # ticks since the last navigation update
        self._nav_due = True  # navigate at the next tick (start, new mode)
        self._tecs = Tecs(TecsGains())
        self._throttle_out = params.trim_throttle_pct / 100.0
        self._roll = RateLoop(RateLoopGains(1, 0, 0, 0, 0, 1), integ=params.rll_trim)
        self._pitch = RateLoop(RateLoopGains(1, 0, 0, 0, 0, 1), integ=params.ptch_trim)
        self._airspeed_mps = params.trim_airspeed_mps
        self.set_params(params)
        self.params = ParamView(self)

    # ------------------------------------------------------------------ parameters
    @property
    def params_si(self) -> AutopilotParams:
        return self._ctx.params

    def set_params(self, params: AutopilotParams) -> None:
        """Replace all parameters; the controllers keep their integrators."""
        self._ctx.params = params
        p = params
        self._tecs.gains = TecsGains(
            time_const_s=p.tecs_time_const_s, thr_damp=p.tecs_thr_damp, ptch_damp=p.tecs_ptch_damp,
            integ_gain=p.tecs_integ_gain, climb_max_mps=p.tecs_climb_max_mps, sink_min_mps=p.tecs_sink_min_mps,
            sink_max_mps=p.tecs_sink_max_mps, spd_weight=p.tecs_spd_weight, rll2thr=p.tecs_rll2thr,
            pitch_max_rad=math.radians(p.pitch_max_deg), pitch_min_rad=math.radians(p.pitch_min_deg),
            thr_min=p.thr_min_pct / 100.0, thr_max=p.thr_max_pct / 100.0, thr_trim=p.trim_throttle_pct / 100.0,
            thr_slew_per_s=p.thr_slewrate_pct / 100.0)
        self._roll.gains = RateLoopGains(p.rll_tconst_s, p.rll_rate_ff, p.rll_rate_p, p.rll_rate_i,
                                         p.rll_rate_imax, math.radians(p.rll_rate_max_dps))
        self._pitch.gains = RateLoopGains(p.ptch_tconst_s, p.ptch_rate_ff, p.ptch_rate_p, p.ptch_rate_i,
                                          p.ptch_rate_imax, math.radians(p.ptch_rate_max_dps))
        self._bank_limit_rad = math.radians(p.bank_limit_deg)
        self._thr_slew_per_s = p.thr_slewrate_pct / 100.0
        self._airspeed_dem_mps = min(max(self._airspeed_dem_mps, p.airspeed_min_mps), p.airspeed_max_mps)

    # ------------------------------------------------------------------ commands
    def set_mode(self, mode: Mode | int) -> bool:
        """Switch mode (ArduPlane number). False if unknown or refused (AUTO without a mission)."""
        try:
            mode = Mode(int(mode))
        except (TypeError, ValueError):
            return False
        if mode not in self._modes:
            return False
        if mode == Mode.AUTO and not self._ctx.mission:
            return False
        if self._pending is not None:
            self._pending = mode          # no state yet: enter on the first update
            return True
        return self._enter(mode)

    def _enter(self, mode: Mode) -> bool:
        new = self._modes[mode]
        if not new.enter(self._ctx):
            return False
        self._mode = new
        self._nav_due = True  # a new mode navigates at once
        return True

    def guided(self, center_en, radius_m: float, clockwise: bool = True, up_m: float | None = None) -> None:
        """Circle `center_en` (east, north m) at `radius_m` (> 0) and switch to GUIDED (DO_REPOSITION)."""
        ce = finite("guided centre east_m", center_en[0])
        cn = finite("guided centre north_m", center_en[1])
        r = finite("guided radius_m", radius_m)
        if r <= 0.0:
            raise UserError(f"guided radius_m = {radius_m!r} must be > 0")
        if up_m is not None:
            up_m = finite("guided up_m", up_m)
            if up_m <= 0.0:
                raise UserError(f"guided up_m = {up_m!r} must be above the ground (> 0)")
        ctx = self._ctx
        ctx.guided_e, ctx.guided_n, ctx.guided_radius_m = ce, cn, r
        ctx.guided_direction = 1 if clockwise else -1
        ctx.guided_up_m = up_m
        if self._mode.number == Mode.GUIDED and self._pending is None:
            self._mode.enter(ctx)
        else:
            self.set_mode(Mode.GUIDED)

    def set_target_altitude(self, up_m: float) -> None:
        """New height demand (m above ground) for the current mode (SET_POSITION_TARGET on Plane)."""
        up_m = finite("target up_m", up_m)
        if up_m <= 0.0:
            raise UserError(f"target up_m = {up_m!r} must be above the ground (> 0)")
        self._ctx.up_dem_m = up_m
        if self._mode.number == Mode.GUIDED:
            self._ctx.guided_up_m = up_m

    def set_mission(self, waypoints) -> None:
        """Waypoints [(east_m, north_m, up_m), ...] for AUTO; restarts the mission at the first."""
        wps = []
        for i, wp in enumerate(waypoints):
            if len(wp) != 3:
                raise UserError(f"mission waypoint {i} = {wp!r} must be (east_m, north_m, up_m)")
            e, n, u = (finite(f"mission waypoint {i} {k}", v) for k, v in zip(("east_m", "north_m", "up_m"), wp))
            if u <= 0.0:
                raise UserError(f"mission waypoint {i} up_m = {u!r} must be above the ground (> 0)")
            wps.append((e, n, u))
        if not wps:
            raise UserError("mission has no waypoints")
        ctx = self._ctx
        ctx.mission = wps
        ctx.mission_index = 0
        ctx.mission_done = False
        if self._mode.number == Mode.AUTO and self._pending is None:
            mode = self._mode
            assert isinstance(mode, Auto)
            mode.restart(ctx)

    def set_mission_index(self, index: int) -> None:
        """Fly to waypoint `index` (0-based) next (MISSION_SET_CURRENT); the leg starts from here."""
        ctx = self._ctx
        if not ctx.mission:
            raise UserError("mission index set with no mission loaded")
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(ctx.mission):
            raise UserError(f"mission index {index!r} is outside 0..{len(ctx.mission) - 1}")
        ctx.mission_index = index
        ctx.mission_done = False
        if self._mode.number == Mode.AUTO and self._pending is None:
            mode = self._mode
            assert isinstance(mode, Auto)
            mode.restart(ctx)

    def set_airspeed(self, airspeed_mps: float) -> None:
        """Airspeed demand (DO_CHANGE_SPEED), clamped into [ARSPD_FBW_MIN, ARSPD_FBW_MAX]."""
        v = finite("airspeed_mps", airspeed_mps)
        if v <= 0.0:
            raise UserError(f"airspeed_mps = {airspeed_mps!r} must be > 0")
        p = self._ctx.params
        self._airspeed_dem_mps = min(max(v, p.airspeed_min_mps), p.airspeed_max_mps)

    # ------------------------------------------------------------------ status
    @property
    def mode(self) -> Mode:
        return self._pending if self._pending is not None else self._mode.number

    @property
    def target_en(self) -> tuple[float, float]:
        return (self._ctx.target_e, self._ctx.target_n)

    @property
    def loiter_radius_m(self) -> float:
        """Radius of the circle being flown (0 on a straight leg)."""
        return self._ctx.loiter_radius_m

    @property
    def loiter_clockwise(self) -> bool:
        return self._ctx.loiter_direction > 0

    @property
    def mission_index(self) -> int:
        return self._ctx.mission_index

    @property
    def mission_done(self) -> bool:
        return self._ctx.mission_done

    @property
    def mission(self) -> list[tuple[float, float, float]]:
        return list(self._ctx.mission)

    @property
    def airspeed_dem_mps(self) -> float:
        return self._airspeed_dem_mps

    @property
    def up_dem_m(self) -> float:
        return self._ctx.up_dem_m

    @property
    def home_en(self) -> tuple[float, float]:
        return (self._ctx.home_e, self._ctx.home_n)

    @property
    def nav_status(self) -> NavStatus:
        c = self._ctx
        d_e, d_n = c.target_e - c.east_m, c.target_n - c.north_m
        return NavStatus(
            nav_roll_rad=self._bank_dem_rad, nav_pitch_rad=self._tecs.pitch_dem_rad,
            target_bearing_deg=math.degrees(math.atan2(d_e, d_n)) % 360.0, wp_dist_m=math.hypot(d_e, d_n),
            alt_error_m=c.up_dem_m - c.up_m, airspeed_error_mps=self._airspeed_dem_mps - self._airspeed_mps,
            xtrack_error_m=c.crosstrack_m)

    # ------------------------------------------------------------------ the tick
    def update(self, state: AirframeState, dt_s: float) -> Controls:
        """One autopilot tick: state (SI) -> elevon/throttle Controls. dt_s: time since the last tick."""
        if not 0.0 < dt_s < 1.0:
            raise UserError(f"autopilot dt_s = {dt_s!r} must be in (0, 1) s")
        return self.update_values(
            state.east_m, state.north_m, state.up_m, state.vel_ned_mps[1], state.vel_ned_mps[0],
            state.climb_rate_mps, state.yaw_rad, state.roll_rad, state.pitch_rad, state.p_radps,
            state.q_radps, state.airspeed_mps, state.accel_body_mps2[0], dt_s)

    def update_values(self, east_m: float, north_m: float, up_m: float, vel_e_mps: float, vel_n_mps: float,
                      climb_rate_mps: float, yaw_rad: float, roll_rad: float, pitch_rad: float,
                      p_radps: float, q_radps: float, airspeed_mps: float, accel_x_mps2: float,
                      dt_s: float) -> Controls:
        """`update` from the fields it needs (lets the Vehicle skip building a full AirframeState)."""
        c = self._ctx
        c.east_m, c.north_m, c.up_m = east_m, north_m, up_m
        c.vel_e_mps, c.vel_n_mps, c.yaw_rad = vel_e_mps, vel_n_mps, yaw_rad
        self._airspeed_mps = airspeed_mps
        if self._pending is not None:
            mode, self._pending = self._pending, None
            c.up_dem_m = up_m
            if not self._enter(mode):
                self._enter(Mode.LOITER)
        p = c.params
        # --- navigation (L1, mode logic) and TECS at NAV_RATE_HZ, as ArduPlane's
        # navigate() and update_alt() tasks; bank from the latest demand every tick ---
        self._since_nav += 1
        nav_now = self._since_nav >= self._nav_divider or self._nav_due
        if nav_now:
            dt_nav_s = self._since_nav * dt_s
            self._since_nav, self._nav_due = 0, False
            self._mode.update(c)
        # Coordinated turn: tan(phi) = a / (g cos(theta))   (l1.bank_from_lateral_accel, inlined)
        cos_theta = math.cos(pitch_rad)
        bank = math.atan(c.lat_accel_mps2 / (GRAVITY_MPS2 * (cos_theta if cos_theta > 0.5 else 0.5)))
        lim = self._bank_limit_rad
        bank = -lim if bank < -lim else (lim if bank > lim else bank)
        self._bank_dem_rad = bank
        # --- energy: throttle and pitch demand ---
        cos_phi = math.cos(roll_rad)
        tecs = self._tecs
        if nav_now:
            # Stall speed grows with sqrt(load factor n = 1/cos(phi)): raise the floor in turns.
            v_min = p.airspeed_min_mps / math.sqrt(cos_phi if cos_phi > 0.3 else 0.3)
            # MIN_GNDSPD_CM: into a strong wind, fly faster through the air by the shortfall.
            # As ArduPlane, the ground speed along the heading: a wind blowing the
            # aircraft backwards is a shortfall, not ground speed.
            v_dem = self._airspeed_dem_mps
            gs_short = p.min_groundspeed_mps - (vel_e_mps * math.sin(yaw_rad) + vel_n_mps * math.cos(yaw_rad))
            if gs_short > 0.0:
                v_dem += gs_short
            tecs.update(dt_nav_s, up_m, climb_rate_mps, airspeed_mps, accel_x_mps2, pitch_rad,
                        roll_rad, c.up_dem_m, v_dem, v_min, p.airspeed_max_mps)
        # --- attitude loops ---
        v = airspeed_mps if airspeed_mps > 3.0 else 3.0
        s = p.scaling_speed_mps / v                               # attitude.scaler, inlined
        s = 0.5 if s < 0.5 else (2.0 if s > 2.0 else s)
        roll_cmd = self._roll.update(bank - roll_rad, 0.0, p_radps, s, dt_s)
        # Coordinated-turn pitch rate (g/V) sin^2(phi)/cos(phi)   (attitude.coordinated_turn_pitch_rate)
        sin_phi = math.sin(roll_rad)
        q_turn = GRAVITY_MPS2 / v * sin_phi * sin_phi / (cos_phi if cos_phi > 0.3 else 0.3)
        pitch_cmd = self._pitch.update(tecs.pitch_dem_rad - pitch_rad, q_turn, q_radps, s, dt_s)
        # THR_SLEWRATE on the output too, at the tick rate (ArduPlane slews the servo output
        # every loop): TECS's 10 Hz demand steps would otherwise reach the motor as steps.
        slew = self._thr_slew_per_s * dt_s
        last = self._throttle_out
        thr = tecs.throttle
        thr = last - slew if thr < last - slew else (last + slew if thr > last + slew else thr)
        self._throttle_out = thr
        return _new_controls(Controls, (roll_cmd, pitch_cmd, thr))
