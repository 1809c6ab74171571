"""The simulated aircraft: JSBSim airframe + autopilot + battery, stepped together.

The airframe runs at Airframe.RATE_HZ (120 Hz); the autopilot runs every
second step (60 Hz) and its Controls are held in between. The battery is
integrated at the autopilot rate from the motor current the airframe reports,
and its terminal voltage is fed back to the motor (so a sagging pack gives
less thrust). All of it runs on simulation time; the same seed gives the same
flight, step for step.

Speed: the autopilot needs 13 of the ~36 values an AirframeState carries, so
once per tick `_NavReader` reads just those from the airframe's JSBSim
property nodes (about 1.1 us against 4-6 us for building the full state;
tools/bench_vehicle.py, docs/benchmarks.md). It converts with the airframe's own constants and
ECEF->ENU map, and tests/test_vehicle.py checks it against `Airframe.state`
field by field. The full state is built only when `state` is asked for.
`_run_ticks`, the 60 Hz loop, carries the same read, the airframe's step and its
control write inline (the same expressions): their call frames were a tenth of a
co-simulation (docs/benchmarks.md, issue 15).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path


from cosim.checks import finite
from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.sim.flight.airframe import Airframe, AirframeState
from cosim.sim.flight.controls import MOTOR_MAX_VOLTS
from cosim.sim.flight.units import FT_M, LBF_N, SLUG_KG
from cosim.sim.flight.autopilot import Autopilot, AutopilotParams, Mode
from cosim.sim.flight.battery import Battery

AUTOPILOT_DIVIDER = 2   # airframe steps per autopilot tick: 120 Hz / 60 Hz
# The motor's supply voltage is rewritten when the battery's terminal voltage has
# moved by more than this (0.1 % of a 3S pack: below the ESC's own resolution).
SUPPLY_DEADBAND_V = 0.01


_NAV_PROPERTIES = (
    "position/ecef-x-ft", "position/ecef-y-ft", "position/ecef-z-ft", "position/h-sl-ft",
    "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/vt-fps",
    "forces/fbx-total-lbs", "inertia/mass-slugs",
    "propulsion/engine/current-amperes", "fcs/throttle-pos-norm",
)


class _NavReader:
    """The values the autopilot and the battery need, straight from JSBSim's property nodes.

    Same conversions as Airframe.state (ft -> m, lbf / mass -> specific force,
    ECEF -> ENU through geo.py, ESC power balance for the supply current).
    """

    def __init__(self, airframe: Airframe):
        pm = airframe.fdm.get_property_manager()
        nodes = [pm.get_node(name, False) for name in _NAV_PROPERTIES]
        missing = [n for n, node in zip(_NAV_PROPERTIES, nodes) if node is None]
        if missing:
            raise UserError(f"aircraft {airframe.model!r}: JSBSim has no property {', '.join(missing)}")
        self.getters = tuple(node.get_double_value for node in nodes)  # in _NAV_PROPERTIES order
        self.ecef_to_en = airframe.ecef_to_en_coefficients  # the airframe's own ENU conversion
        self._x0, self._r = self.ecef_to_en

    def read(self, supply_v: float) -> tuple:
        """(east, north, up, vel_e, vel_n, climb, yaw, roll, pitch, p, q, airspeed, accel_x, current_a).

        SI units; current_a is what the ESC draws from a supply of supply_v volts.
        """
        (ex, ey, ez, h_ft, vn, ve, vd, phi, theta, psi, p, q, vt, fx, m_slug, i_w, thr) = [g() for g in self.getters]
        x0, y0, z0 = self._x0
        dx, dy, dz = ex * FT_M - x0, ey * FT_M - y0, ez * FT_M - z0
        r00, r01, r02, r10, r11, r12 = self._r
        current_a = thr * MOTOR_MAX_VOLTS * i_w / supply_v if supply_v > 0.0 else 0.0
        return (r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy + r12 * dz, h_ft * FT_M,
                ve * FT_M, vn * FT_M, -vd * FT_M, psi % (2.0 * math.pi), phi, theta, p, q, vt * FT_M,
                fx * LBF_N / (m_slug * SLUG_KG), current_a)


class Vehicle:
    """Airframe + Autopilot + Battery at 120 Hz; the autopilot every 2nd step.

    start: (east_m, north_m, up_m, heading_deg) in the local ENU frame of
    `origin`; the aircraft starts airborne and trimmed at `airspeed_mps`.
    Wind: mean `wind_speed_mps` from `wind_from_deg` (0 = from the north),
    JSBSim Dryden `turbulence` ("none", "light", "moderate", "severe" or a
    0-7 severity), optional 1-cos `gust` = (t_start_s, duration_s,
    amplitude_mps, from_deg). `seed` seeds the turbulence.
    params: autopilot tuning (default: AutopilotParams with TRIM_ARSPD at
    airspeed_mps); the integrators always start from the airframe's trim.
    mode: the autopilot's mode at the first tick (LOITER: circle the start).
    home_en: RTL's home (default: the start point). aircraft_dir / model:
    another JSBSim model folder (default: the repo's aircraft/ebee).

    Read: state (AirframeState), battery, autopilot, airframe, controls (the
    last Controls), t_s, steps. Bad values raise UserError naming them.
    """

    def __init__(self, origin: GeoOrigin, start: tuple[float, float, float, float] = (0.0, 0.0, 100.0, 0.0),
                 airspeed_mps: float = 15.8, wind_speed_mps: float = 0.0, wind_from_deg: float = 0.0,
                 turbulence: str | int = "none", gust: tuple[float, float, float, float] | None = None,
                 battery_capacity_wh: float = 24.0, seed: int = 0, params: AutopilotParams | None = None,
                 mode: Mode = Mode.LOITER, home_en: tuple[float, float] | None = None,
                 aircraft_dir: str | Path | None = None, model: str = "ebee"):
        if len(start) != 4:
            raise UserError(f"vehicle start = {start!r} must be (east_m, north_m, up_m, heading_deg)")
        east = finite("vehicle start east_m", start[0])
        north = finite("vehicle start north_m", start[1])
        up = finite("vehicle start up_m", start[2], 0.0, open_lo=True)
        heading = finite("vehicle start heading_deg", start[3])
        airspeed = finite("vehicle airspeed_mps", airspeed_mps, 0.0, open_lo=True)
        finite("vehicle battery_capacity_wh", battery_capacity_wh, 0.0, open_lo=True)
        self.origin = origin
        self.airframe = Airframe(origin) if aircraft_dir is None else Airframe(origin, aircraft_dir, model)
        self.airframe.reset(east, north, up, heading, airspeed)
        # Wind set right after reset: the airframe restarts in that air mass.
        self.airframe.set_wind(wind_speed_mps, wind_from_deg, turbulence, seed)
        if gust is not None:
            if len(gust) != 4:
                raise UserError(f"vehicle gust = {gust!r} must be (t_start_s, duration_s, amplitude_mps, from_deg)")
            self.airframe.set_gust(*gust)
        self.battery = Battery(capacity_wh=battery_capacity_wh)
        if params is None:
            # Cruise at the start airspeed when the autopilot's envelope allows it.
            params = AutopilotParams(trim_airspeed_mps=airspeed) if _trim_ok(airspeed) else AutopilotParams()
        trim = self.airframe.trim
        if trim is not None:
            # Start the integrators from the airframe's level trim (bumpless start; as
            # TRIM_THROTTLE and the servo trims are set from a test flight on the real one).
            params = dataclasses.replace(params, ptch_trim=trim.pitch, rll_trim=trim.roll,
                                         trim_throttle_pct=100.0 * min(1.0, trim.throttle_at_max_volts))
        home = (east, north) if home_en is None else home_en
        self.autopilot = Autopilot(params, home, up, mode)
        self._dt_ap_s = AUTOPILOT_DIVIDER / Airframe.RATE_HZ
        self._phase = 0                 # airframe steps since the last autopilot tick
        self._steps = 0
        self._state_steps = 0           # step count the cached state belongs to
        self._nav = _NavReader(self.airframe)
        self._nav_last, self._nav_steps = None, -1  # the autopilot's last read and its step count
        self._nav_error = (0.0, 0.0)    # what the autopilot's position estimate is off by (m)
        self._af_state = self.airframe.state
        self.controls = self.autopilot.update(self._af_state, self._dt_ap_s)
        self._supply_v = self.battery.voltage_v
        self.airframe.set_supply_voltage(self._supply_v)

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance n airframe steps (n / 120 s); the autopilot runs on every 2nd."""
        if n < 0:
            raise UserError(f"vehicle step n = {n!r} must be >= 0")
        if self._phase:                        # finish the tick a previous odd n left open
            k = min(n, AUTOPILOT_DIVIDER - self._phase)
            self.airframe.step(self.controls, k)
            self._steps += k
            self._phase += k
            n -= k
            if self._phase == AUTOPILOT_DIVIDER:
                self._phase = 0
                self._tick()
        ticks, rest = divmod(n, AUTOPILOT_DIVIDER)
        if ticks:
            self._run_ticks(ticks)
        if rest:
            self.airframe.step(self.controls, rest)
            self._steps += rest
            self._phase = rest

    def _tick(self) -> None:
        """One autopilot tick: read, battery, supply voltage, autopilot (see _run_ticks)."""
        nav = self._nav.read(self._supply_v)
        self._nav_last, self._nav_steps = nav, self._steps
        self.battery.step(nav[13], self._dt_ap_s)
        volts = self.battery.voltage_v
        if abs(volts - self._supply_v) > SUPPLY_DEADBAND_V:
            self.airframe.set_supply_voltage(volts)
            self._supply_v = volts
        self.controls = self.autopilot.update_values(*self._as_estimated(nav), self._dt_ap_s)

    def _as_estimated(self, nav: tuple) -> tuple:
        """nav[:13] with the position the autopilot believes (truth + nav error)."""
        de, dn = self._nav_error
        if de == 0.0 and dn == 0.0:
            return nav[:13]
        return (nav[0] + de, nav[1] + dn, *nav[2:13])

    def set_nav_error(self, east_m: float, north_m: float) -> None:
        """From the next tick on, the autopilot navigates on a position off the truth by
        (east_m, north_m): a GPS glitch it followed, or a dead-reckoning drift without GPS.
        (0, 0) ends it. The airframe, the radio and the track keep the true position."""
        self._nav_error = (finite("nav error east_m", east_m), finite("nav error north_m", north_m))

    @property
    def nav_error_en_m(self) -> tuple[float, float]:
        return self._nav_error

    def _run_ticks(self, ticks: int) -> None:
        """`ticks` x (2 airframe steps + _tick), with everything looked up once (the hot loop).

        The airframe's step and control write and the nav read are inlined here (the same
        expressions, so the same numbers): at 60 Hz their call frames and the read's
        temporary list cost about a tenth of a closed-loop run. A gust on the way goes
        through Airframe.step, which times it."""
        airframe = self.airframe
        if not airframe.steps_plain():
            self._run_ticks_stepped(ticks)
            return
        run = airframe.run_one
        set_ail, set_elev, set_thr = airframe.control_setters
        (get_ex, get_ey, get_ez, get_h, get_vn, get_ve, get_vd, get_phi, get_theta, get_psi, get_p, get_q, get_vt,
         get_fx, get_m, get_iw, get_thr) = self._nav.getters
        (x0, y0, z0), (r00, r01, r02, r10, r11, r12) = self._nav.ecef_to_en
        battery = self.battery
        battery_step = battery.step
        update = self.autopilot.update_values
        dt = self._dt_ap_s
        supply = self._supply_v
        af_supply = airframe.supply_voltage_v
        de, dn = self._nav_error
        off_truth = de != 0.0 or dn != 0.0   # rare (a fault): the autopilot navigates off the truth
        controls = self.controls
        two_pi = 2.0 * math.pi
        for _ in range(ticks):
            # Airframe._write_controls: saturate; a NaN command (x != x) is held neutral / idle.
            # (The same values as its min(1.0, max(-1.0, x)), without the six builtin calls.)
            roll, pitch, duty = controls
            roll = (-1.0 if roll < -1.0 else (1.0 if roll > 1.0 else roll)) if roll == roll else 0.0
            pitch = (-1.0 if pitch < -1.0 else (1.0 if pitch > 1.0 else pitch)) if pitch == pitch else 0.0
            duty = (0.0 if duty <= 0.0 else (1.0 if duty > 1.0 else duty)) if duty == duty else 0.0  # -0.0 -> 0.0 too
            set_ail(roll)
            set_elev(-pitch)
            set_thr(duty * af_supply / MOTOR_MAX_VOLTS)
            written = controls
            run()
            run()
            # _NavReader.read
            dx, dy, dz = get_ex() * FT_M - x0, get_ey() * FT_M - y0, get_ez() * FT_M - z0
            up = get_h() * FT_M
            vn, ve, vd = get_vn(), get_ve(), get_vd()
            phi, theta, psi = get_phi(), get_theta(), get_psi()
            p, q, vt = get_p(), get_q(), get_vt()
            accel_x = get_fx() * LBF_N / (get_m() * SLUG_KG)
            i_w, thr = get_iw(), get_thr()
            current_a = thr * MOTOR_MAX_VOLTS * i_w / supply if supply > 0.0 else 0.0
            east, north = r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy + r12 * dz
            vel_e, vel_n, climb, yaw, airspeed = ve * FT_M, vn * FT_M, -vd * FT_M, psi % two_pi, vt * FT_M
            battery_step(current_a, dt)
            volts = battery.voltage_v
            if abs(volts - supply) > SUPPLY_DEADBAND_V:
                airframe.set_supply_voltage(volts)
                supply = volts
                af_supply = airframe.supply_voltage_v
            if off_truth:
                controls = update(east + de, north + dn, up, vel_e, vel_n, climb, yaw, phi, theta, p, q, airspeed,
                                  accel_x, dt)
            else:
                controls = update(east, north, up, vel_e, vel_n, climb, yaw, phi, theta, p, q, airspeed, accel_x, dt)
        airframe.controls_written(written, duty)
        self._supply_v = supply
        self.controls = controls
        self._steps += ticks * AUTOPILOT_DIVIDER
        self._nav_last = (east, north, up, vel_e, vel_n, climb, yaw, phi, theta, p, q, airspeed, accel_x, current_a)
        self._nav_steps = self._steps

    def _run_ticks_stepped(self, ticks: int) -> None:
        """_run_ticks through Airframe.step (a gust is due: it writes the gust at every step)."""
        airframe_step = self.airframe.step
        read = self._nav.read
        battery = self.battery
        battery_step = battery.step
        update = self.autopilot.update_values
        dt = self._dt_ap_s
        supply = self._supply_v
        controls = self.controls
        if self._nav_error != (0.0, 0.0):
            estimated = self._as_estimated
            update_plain = update
            update = lambda *values: update_plain(*estimated(values), values[-1])
        for _ in range(ticks):
            airframe_step(controls, AUTOPILOT_DIVIDER)
            nav = read(supply)
            battery_step(nav[13], dt)
            volts = battery.voltage_v
            if abs(volts - supply) > SUPPLY_DEADBAND_V:
                self.airframe.set_supply_voltage(volts)
                supply = volts
            controls = update(*nav[:13], dt)
        self._supply_v = supply
        self.controls = controls
        self._steps += ticks * AUTOPILOT_DIVIDER
        self._nav_last, self._nav_steps = nav, self._steps

    def run_for(self, t_s: float) -> None:
        """Advance by t_s simulated seconds (rounded to whole airframe steps)."""
        self.step(int(round(finite("vehicle run_for t_s", t_s, 0.0) * Airframe.RATE_HZ)))

    # ------------------------------------------------------------------ status
    @property
    def state(self) -> AirframeState:
        """The airframe state now (rebuilt only if the airframe moved since the last read)."""
        if self._state_steps != self._steps:
            self._af_state = self.airframe.state
            self._state_steps = self._steps
        return self._af_state

    def position_enu(self) -> tuple[float, float, float]:
        """(east, north, up) m now; the autopilot's read of this step when there is one,
        which spares building the full state (the same conversions, the same numbers)."""
        if self._nav_steps == self._steps:
            nav = self._nav_last
            return nav[0], nav[1], nav[2]
        s = self.state
        return s.east_m, s.north_m, s.up_m

    @property
    def t_s(self) -> float:
        return self.airframe.t_s

    @property
    def steps(self) -> int:
        return self._steps


def _trim_ok(airspeed_mps: float) -> bool:
    p = AutopilotParams()
    return p.airspeed_min_mps < airspeed_mps < p.airspeed_max_mps
