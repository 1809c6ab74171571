"""The simulated aircraft: JSBSim airframe + autopilot + battery, stepped together.

The airframe runs at Airframe.RATE_HZ (120 Hz); the autopilot runs every
second step (60 Hz) and its Controls are held in between. The battery is
integrated at the autopilot rate from the motor current the airframe reports,
and its terminal voltage is fed back to the motor (so a sagging pack gives
less thrust). All of it runs on simulation time; the same seed gives the same
flight, step for step.

Speed: the state is read once per autopilot tick, through the airframe's
`state` (one AirframeState per tick); nothing else is allocated per step.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.sim.airframe import Airframe, AirframeState, Controls
from cosim.sim.autopilot import Autopilot, AutopilotParams, Mode
from cosim.sim.battery import Battery

AUTOPILOT_DIVIDER = 2   # airframe steps per autopilot tick: 120 Hz / 60 Hz


def _check(name: str, value, lo: float | None = None, hi: float | None = None, open_lo: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"vehicle {name} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise UserError(f"vehicle {name} = {value!r} is not a finite number")
    if lo is not None and (v <= lo if open_lo else v < lo):
        raise UserError(f"vehicle {name} = {value!r} must be {'>' if open_lo else '>='} {lo}")
    if hi is not None and v > hi:
        raise UserError(f"vehicle {name} = {value!r} must be <= {hi}")
    return v


class Vehicle:
    """Airframe + Autopilot + Battery at 120 Hz; the autopilot every 2nd step.

    start: (east_m, north_m, up_m, heading_deg) in the local ENU frame of
    `origin`; the aircraft starts airborne and trimmed at `airspeed_mps`.
    Wind: mean `wind_speed_mps` from `wind_from_deg` (0 = from the north),
    JSBSim Dryden `turbulence` ("none", "light", "moderate", "severe" or a
    0-7 severity), optional 1-cos `gust` = (t_start_s, duration_s,
    amplitude_mps, from_deg). `seed` seeds the turbulence.
    """

    def __init__(self, origin: GeoOrigin, start: tuple[float, float, float, float] = (0.0, 0.0, 100.0, 0.0),
                 airspeed_mps: float = 15.8, wind_speed_mps: float = 0.0, wind_from_deg: float = 0.0,
                 turbulence: str | int = "none", gust: tuple[float, float, float, float] | None = None,
                 battery_capacity_wh: float = 24.0, seed: int = 0, params: AutopilotParams | None = None,
                 mode: Mode = Mode.LOITER, home_en: tuple[float, float] | None = None,
                 aircraft_dir: str | Path | None = None, model: str = "ebee"):
        if len(start) != 4:
            raise UserError(f"vehicle start = {start!r} must be (east_m, north_m, up_m, heading_deg)")
        east = _check("start east_m", start[0])
        north = _check("start north_m", start[1])
        up = _check("start up_m", start[2], 0.0, open_lo=True)
        heading = _check("start heading_deg", start[3])
        airspeed = _check("airspeed_mps", airspeed_mps, 0.0, open_lo=True)
        _check("battery_capacity_wh", battery_capacity_wh, 0.0, open_lo=True)
        self.origin = origin
        self.airframe = Airframe(origin) if aircraft_dir is None else Airframe(origin, aircraft_dir, model)
        self._af_state = self.airframe.reset(east, north, up, heading, airspeed)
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
        self.controls = self.autopilot.update(self._af_state, self._dt_ap_s)
        self._feed_battery(self._af_state, 0.0)

    # ------------------------------------------------------------------ stepping
    def _feed_battery(self, s: AirframeState, dt_s: float) -> None:
        if dt_s > 0.0:
            self.battery.step(s.motor_current_a, dt_s)
        self.airframe.set_supply_voltage(self.battery.voltage_v)

    def step(self, n: int = 1) -> None:
        """Advance n airframe steps (n / 120 s); the autopilot runs on every 2nd."""
        if n < 0:
            raise UserError(f"vehicle step n = {n!r} must be >= 0")
        airframe = self.airframe
        autopilot = self.autopilot
        dt = self._dt_ap_s
        while n > 0:
            k = min(n, AUTOPILOT_DIVIDER - self._phase)
            airframe.step(self.controls, k)
            self._steps += k
            self._phase += k
            n -= k
            if self._phase == AUTOPILOT_DIVIDER:
                self._phase = 0
                s = airframe.state
                self._af_state = s
                self._state_steps = self._steps
                self._feed_battery(s, dt)
                self.controls = autopilot.update(s, dt)

    def run_for(self, t_s: float) -> None:
        """Advance by t_s simulated seconds (rounded to whole airframe steps)."""
        self.step(int(round(_check("run_for t_s", t_s, 0.0) * Airframe.RATE_HZ)))

    # ------------------------------------------------------------------ status
    @property
    def state(self) -> AirframeState:
        """The airframe state now (rebuilt only if the airframe moved since the last read)."""
        if self._state_steps != self._steps:
            self._af_state = self.airframe.state
            self._state_steps = self._steps
        return self._af_state

    @property
    def t_s(self) -> float:
        return self.airframe.t_s

    @property
    def steps(self) -> int:
        return self._steps


def _trim_ok(airspeed_mps: float) -> bool:
    p = AutopilotParams()
    return p.airspeed_min_mps < airspeed_mps < p.airspeed_max_mps
