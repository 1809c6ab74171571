"""The simulated world behind a HIL bridge: JSBSim airframe + battery on the bridge's clock.

The autopilot sets the pace: each lock-step frame advances the bridge clock by
1/frame_rate (400 Hz for ArduPilot by default, 250 Hz for PX4), while the
airframe integrates at its own fixed 120 Hz (`Airframe.RATE_HZ`). We
*accumulate fractional steps* rather than re-run JSBSim at the frame rate:
the eBee model (aero tables, actuator lags, the Dryden turbulence filter) is
validated at 120 Hz, stays identical to `cosim run`, and an AirframeState
(the costly part) is built only after a real step. Airframe steps are counted
with integer arithmetic (floor(frames * 120 / rate)), so no drift in 1e6
frames; between steps the state is held and only the position is moved on
by velocity * (t_frame - t_step), keeping position and time consistent.

Before launch the aircraft sits at the start point on the ground, at rest
(`rest_state`): accelerometer -g on body z, zero rates and velocity. That is
what an autopilot needs to align, calibrate and arm. When the autopilot first
commands throttle >= launch_throttle the world is *catapulted*: the airframe
is reset to trimmed flight at launch_up_m and the scenario airspeed, heading
the scenario start heading (the JSBSim eBee has no ground contact model,
so a rolling take-off cannot be flown; the launch is instantaneous and this
is documented in docs/hil.md). With `airborne=True` the flight starts at
once at the scenario altitude - the tests and SITL-restart drills use that.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from cosim.bridges.mapping import SAFE, Demand
from cosim.sim.flight.atmosphere import R_AIR, isa_pressure_pa, isa_temperature_k
from cosim.geo import GeoOrigin


@dataclass(frozen=True)
class StartSpec:
    east_m: float
    north_m: float
    up_m: float  # airborne start altitude above ground
    heading_deg: float
    airspeed_mps: float
    airborne: bool = False  # False: rest on the ground until the launch throttle
    launch_throttle: float = 0.5
    launch_up_m: float = 10.0


def rest_state(origin: GeoOrigin, east_m: float, north_m: float, heading_deg: float, t_s: float):
    """An AirframeState at rest on flat ground (up = 0), level, at the ISA pressure of the place."""
    from cosim.sim.flight.airframe import AirframeState

    lat, lon, alt = origin.to_geodetic(east_m, north_m, 0.0)
    p = isa_pressure_pa(alt)
    temp = isa_temperature_k(alt)
    g = 9.80665
    return AirframeState(
        t_s=t_s, lat_deg=lat, lon_deg=lon, alt_m=alt, east_m=east_m, north_m=north_m, up_m=0.0,
        vel_ned_mps=(0.0, 0.0, 0.0), roll_rad=0.0, pitch_rad=0.0, yaw_rad=math.radians(heading_deg) % (2 * math.pi),
        p_radps=0.0, q_radps=0.0, r_radps=0.0, accel_body_mps2=(0.0, 0.0, -g),
        airspeed_mps=0.0, groundspeed_mps=0.0, climb_rate_mps=0.0, alpha_rad=0.0, beta_rad=0.0,
        wind_ned_mps=(0.0, 0.0, 0.0), motor_current_a=0.0, motor_voltage_v=0.0, motor_rpm=0.0,
        pressure_pa=p, temperature_k=temp, air_density_kgpm3=p / (R_AIR * temp),
    )


class HilWorld:
    """Airframe + battery advanced on a bridge clock. Thin state; the physics lives in cosim.sim.

    airframe: a `cosim.sim.flight.airframe.Airframe` with its wind already set (the wind persists
    across resets); make_battery: a callable returning a fresh `cosim.sim.flight.battery.Battery`
    (called at start and on every reset), or None to fly on an ideal supply.
    """

    def __init__(self, origin: GeoOrigin, airframe, start: StartSpec, make_battery=None):
        self.origin = origin
        self.airframe = airframe
        self.start = start
        self._make_battery = make_battery
        self.battery = None
        self.rate_hz = int(airframe.RATE_HZ)
        self.resets = 0
        self.launches = 0
        self._reset_clock()

    # --- clock and life cycle --------------------------------------------------------------

    def _reset_clock(self):
        self.battery = self._make_battery() if self._make_battery is not None else None
        if self.battery is not None:
            self.airframe.set_supply_voltage(self.battery.voltage_v)
        self.t_s = 0.0
        self._seg_t0 = 0.0  # time at the start of the current constant-rate segment
        self._seg_frames = 0
        self._seg_rate = 0
        self._steps_before = 0  # airframe steps completed before this segment
        self._steps = 0  # airframe steps since launch (launch happened at _launch_t_s)
        self._launch_t_s = 0.0
        self.airborne = False
        self._state = None
        self._last_demand = None
        self._controls = None
        if self.start.airborne:
            self._launch(0.0, self.start.up_m)
        else:
            self._state = rest_state(self.origin, self.start.east_m, self.start.north_m, self.start.heading_deg, 0.0)

    def reset(self) -> None:
        """Back to the initial conditions (the autopilot restarted: SITL's frame_count went back)."""
        self.resets += 1
        self._reset_clock()

    def _launch(self, t_s: float, up_m: float) -> None:
        s = self.start
        self.airframe.reset(s.east_m, s.north_m, up_m, s.heading_deg, s.airspeed_mps)
        self.airborne = True
        self.launches += 1
        self._launch_t_s = t_s
        self._steps = 0
        self._state = self._stamp(self.airframe.state, t_s)

    def _stamp(self, state, t_s: float):
        return dataclasses.replace(state, t_s=t_s)

    # --- stepping -----------------------------------------------------------------------------

    def advance(self, frame_rate_hz: int, demand: Demand | None) -> int:
        """Advance the clock by one frame of 1/frame_rate_hz with `demand` (None -> SAFE).

        Returns the number of 120 Hz airframe steps taken (0, 1 or more).
        """
        from cosim.sim.flight.controls import Controls

        rate = int(frame_rate_hz)
        if rate <= 0:
            raise ValueError(f"frame rate must be positive, got {frame_rate_hz}")
        if rate != self._seg_rate:  # a new constant-rate segment (SIM_RATE_HZ changed)
            self._seg_t0, self._seg_frames, self._seg_rate = self.t_s, 0, rate
        self._seg_frames += 1
        self.t_s = self._seg_t0 + self._seg_frames / rate
        d = demand or SAFE
        if not self.airborne:
            if d.throttle >= self.start.launch_throttle:
                self._launch(self.t_s, self.start.launch_up_m)
            else:
                self._state = dataclasses.replace(self._state, t_s=self.t_s)
            return 0
        # Integer step count since launch: floor((t - t_launch) * 120) with a tolerance for
        # the float sum t_seg0 + k/rate (errors ~1e-12 s, far below a 1/120 s step).
        due = math.floor((self.t_s - self._launch_t_s) * self.rate_hz + 1e-6)
        n = due - self._steps
        if n > 0:
            if d is not self._last_demand:  # same object -> same Controls: the airframe skips the write
                self._controls = Controls.from_elevons(d.left_elevon, d.right_elevon, d.throttle)
                self._last_demand = d
            self.airframe.step(self._controls, n)
            self._steps = due
            st = self.airframe.state
            if self.battery is not None:
                self.battery.step(st.motor_current_a, n / self.rate_hz)
                self.airframe.set_supply_voltage(self.battery.voltage_v)
            self._state = self._stamp(st, self._launch_t_s + self._steps / self.rate_hz)
        return max(n, 0)

    @property
    def state(self):
        """The AirframeState at the last airframe step (t_s on the bridge clock)."""
        return self._state

    def position_ned_m(self) -> tuple[float, float, float]:
        """NED position from the origin at the current frame time, moved on from the last step
        by velocity * dt (dt < 1/120 s) so that position and timestamp agree."""
        s = self._state
        dt = self.t_s - s.t_s if self.airborne else 0.0
        vn, ve, vd = s.vel_ned_mps
        return s.north_m + vn * dt, s.east_m + ve * dt, -s.up_m + vd * dt


def world_from_scenario(scenario, airborne: bool = False, launch_up_m: float = 10.0, aircraft_dir=None) -> HilWorld:
    """The HIL world for a `cosim.scenario.Scenario`: eBee airframe with the scenario's wind,
    turbulence (seeded from the scenario seed) and gust, a fresh battery of its capacity."""
    from cosim.sim.flight.airframe import Airframe
    from cosim.sim.flight.battery import Battery

    origin = scenario.area.origin
    airframe = Airframe(origin) if aircraft_dir is None else Airframe(origin, aircraft_dir)
    w = scenario.wind
    airframe.set_wind(w.speed_mps, w.from_deg, w.turbulence, seed=scenario.seed)
    if w.gust is not None:
        airframe.set_gust(w.gust.start_s, w.gust.duration_s, w.gust.amplitude_mps, w.gust.from_deg)
    f = scenario.flight
    start = StartSpec(f.start_en[0], f.start_en[1], f.alt_m, f.start_heading_deg, f.airspeed_mps,
                      airborne=airborne, launch_up_m=launch_up_m)
    capacity = scenario.battery.capacity_wh
    return HilWorld(origin, airframe, start, make_battery=lambda: Battery(capacity_wh=capacity))
