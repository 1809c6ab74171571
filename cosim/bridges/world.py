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

Before launch the aircraft sits at rest on a launcher rail launch_up_m above the
start point (`rest_state`): accelerometer -g on body z, zero rates and velocity.
That is what an autopilot needs to align, calibrate and arm. When the autopilot
first commands throttle >= launch_throttle the catapult fires: a `LaunchStroke`
pushes the aircraft along the level rail, heading the scenario start heading, at
a constant launch_accel_mps2 (4 g) until its airspeed along the rail is the
scenario airspeed (about 0.4 s and 3.2 m in calm air). Position and velocity are
integrated kinematically on the bridge clock, frame by frame, and the
accelerometer reads the stroke's specific force (a, 0, -g): an autopilot's
navigation filter sees GPS velocity ramp up exactly as its IMU says it should.
At the end of the stroke the JSBSim airframe takes over, trimmed at the scenario
airspeed, at the release point and rail height, with the rail's ground velocity
(the JSBSim eBee has no ground contact model, so a rolling take-off cannot be
flown). With `airborne=True` the flight starts at once at the scenario altitude -
the tests and SITL-restart drills use that.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from cosim.bridges.mapping import SAFE, Demand
from cosim.checks import finite
from cosim.sim.flight.atmosphere import G0_MPS2, R_AIR, isa_pressure_pa, isa_temperature_k
from cosim.geo import GeoOrigin

LAUNCH_RAIL_UP_M = 2.0  # a launcher rail (or a launching hand) above the ground
# A bungee or pneumatic catapult for a 0.7 kg flying wing: a few g for a fraction of a second.
LAUNCH_ACCEL_MPS2 = 4.0 * G0_MPS2


@dataclass(frozen=True)
class StartSpec:
    east_m: float
    north_m: float
    up_m: float  # airborne start altitude above ground
    heading_deg: float
    airspeed_mps: float
    airborne: bool = False  # False: wait on the launcher rail until the launch throttle
    launch_throttle: float = 0.5
    launch_up_m: float = LAUNCH_RAIL_UP_M  # height of the launcher rail above the ground
    launch_accel_mps2: float = LAUNCH_ACCEL_MPS2  # the catapult stroke's constant acceleration

    def __post_init__(self):
        # Caught here, not at the release a minute into a flight, where the airframe would refuse it.
        finite("launch_up_m (launcher height above the ground)", self.launch_up_m, 0.0, open_lo=True)
        finite("launch_accel_mps2", self.launch_accel_mps2, 0.0, open_lo=True)


@dataclass(frozen=True)
class LaunchStroke:
    """A catapult stroke: constant acceleration along a level rail from rest at t0_s until
    release_speed_mps (ground speed along the rail), then release."""

    t0_s: float
    accel_mps2: float
    release_speed_mps: float

    @property
    def duration_s(self) -> float:
        return self.release_speed_mps / self.accel_mps2  # v = a t

    @property
    def release_t_s(self) -> float:
        return self.t0_s + self.duration_s

    @property
    def length_m(self) -> float:
        return self.release_speed_mps ** 2 / (2.0 * self.accel_mps2)  # s = v^2 / (2 a)

    def at(self, t_s: float) -> tuple[float, float]:
        """(distance along the rail m, speed m/s) at t_s; the release values from release_t_s on."""
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        return 0.5 * self.accel_mps2 * tau * tau, self.accel_mps2 * tau  # s = a t^2 / 2, v = a t


def rail_state(origin: GeoOrigin, east_m: float, north_m: float, up_m: float, heading_deg: float, t_s: float,
               speed_mps: float = 0.0, accel_mps2: float = 0.0, airspeed_mps: float = 0.0,
               wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    """An AirframeState held level, heading heading_deg, on a level rail (or the ground) up_m high,
    moving along it at speed_mps (ground) while pushed along it at accel_mps2.

    The accelerometer reads the specific force f = a - g in body FRD: (accel_mps2, 0, -g), the
    push along body x and the rail carrying the weight. airspeed_mps is what the pitot reads.
    """
    from cosim.sim.flight.airframe import AirframeState

    lat, lon, alt = origin.to_geodetic(east_m, north_m, up_m)
    p = isa_pressure_pa(alt)
    temp = isa_temperature_k(alt)
    psi = math.radians(heading_deg) % (2 * math.pi)
    return AirframeState(
        t_s=t_s, lat_deg=lat, lon_deg=lon, alt_m=alt, east_m=east_m, north_m=north_m, up_m=up_m,
        vel_ned_mps=(speed_mps * math.cos(psi), speed_mps * math.sin(psi), 0.0), roll_rad=0.0, pitch_rad=0.0,
        yaw_rad=psi, p_radps=0.0, q_radps=0.0, r_radps=0.0, accel_body_mps2=(accel_mps2, 0.0, -G0_MPS2),
        airspeed_mps=airspeed_mps, groundspeed_mps=abs(speed_mps), climb_rate_mps=0.0, alpha_rad=0.0, beta_rad=0.0,
        wind_ned_mps=wind_ned_mps, motor_current_a=0.0, motor_voltage_v=0.0, motor_rpm=0.0,
        pressure_pa=p, temperature_k=temp, air_density_kgpm3=p / (R_AIR * temp),
    )


def rest_state(origin: GeoOrigin, east_m: float, north_m: float, heading_deg: float, t_s: float, up_m: float = 0.0):
    """An AirframeState at rest, level, up_m above flat ground (on the ground by default), at the
    ISA pressure of the place."""
    return rail_state(origin, east_m, north_m, up_m, heading_deg, t_s)


@dataclass(frozen=True)
class SegmentRecord:
    """One autopilot run between restarts (a segment), as the world stood at its end.

    sim_time_s: the segment's simulated time (its clock starts at 0); frames: bridge frames
    stepped; launched: the aircraft left the rail (or started airborne); energy_wh: delivered
    by this segment's pack (None on an ideal supply); remaining_pct: left in it.
    """

    index: int
    sim_time_s: float
    frames: int
    launched: bool
    energy_wh: float | None
    remaining_pct: float | None
    final_enu_m: tuple[float, float, float]


class HilWorld:
    """Airframe + battery advanced on a bridge clock. Thin state; the physics lives in cosim.sim.

    airframe: a `cosim.sim.flight.airframe.Airframe` with its wind already set (the wind persists
    across resets); make_battery: a callable returning a fresh `cosim.sim.flight.battery.Battery`
    (called at start and on every reset), or None to fly on an ideal supply.

    Each reset (the autopilot restarted) ends a segment: `past_segments` keeps a
    `SegmentRecord` of each one ended, `segment()` describes the current one.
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
        self.past_segments: list[SegmentRecord] = []
        self._reset_clock()

    # --- clock and life cycle --------------------------------------------------------------

    def _reset_clock(self):
        self.battery = self._make_battery() if self._make_battery is not None else None
        if self.battery is not None:
            self.airframe.set_supply_voltage(self.battery.voltage_v)
        self.t_s = 0.0
        self.frames = 0  # frames advanced in this segment
        self._rate_t0 = 0.0  # time at the start of the current stretch of constant frame rate
        self._rate_frames = 0
        self._rate = 0
        self._steps_before = 0  # airframe steps completed before this stretch
        self._steps = 0  # airframe steps since launch (launch happened at _launch_t_s)
        self._launch_t_s = 0.0
        self.airborne = False
        self.stroke: LaunchStroke | None = None  # the catapult's, once fired
        self._state = None
        self._last_demand = None
        self._controls = None
        s = self.start
        if s.airborne:
            self._launch(0.0, s.east_m, s.north_m, s.up_m)
        else:
            self._state = rest_state(self.origin, s.east_m, s.north_m, s.heading_deg, 0.0, up_m=s.launch_up_m)

    def reset(self) -> None:
        """Back to the initial conditions (the autopilot restarted: SITL's frame_count went back).
        The segment that ends is kept in `past_segments`."""
        self.past_segments.append(self.segment())
        self.resets += 1
        self._reset_clock()

    def segment(self) -> SegmentRecord:
        """The current segment as it stands."""
        b, st = self.battery, self._state
        return SegmentRecord(
            index=self.resets, sim_time_s=self.t_s, frames=self.frames, launched=self.airborne,
            energy_wh=None if b is None else b.consumed_wh, remaining_pct=None if b is None else b.remaining_pct,
            final_enu_m=(st.east_m, st.north_m, st.up_m))

    @property
    def on_rail(self) -> bool:
        """True while the catapult stroke is under way."""
        return self.stroke is not None and not self.airborne

    def _fire(self, t_s: float) -> None:
        s = self.start
        psi = math.radians(s.heading_deg)
        self._rail_ne = (math.cos(psi), math.sin(psi))
        wn, we, _ = self.airframe.mean_wind_ned_mps
        self._tailwind_mps = wn * self._rail_ne[0] + we * self._rail_ne[1]
        # Air speed, not ground speed, ends the stroke: the wing flies on the air, and the airframe
        # takes over trimmed at the scenario airspeed. So the rail runs up to airspeed + tailwind
        # over the ground (19.6 m/s in paper-single's 3.8 m/s tailwind). Released at 15.8 m/s
        # over the ground, the trimmed airframe would gain the 3.8 m/s in one frame - the jump an
        # EKF rejects - or, trimmed at 15.8 m/s less the tailwind, wind-12's eBee would leave the
        # rail at 4 m/s of air: a stall. A headwind above the airspeed flies it off the rail at once.
        release_mps = max(s.airspeed_mps + self._tailwind_mps, 0.0)
        self.stroke = LaunchStroke(t_s, s.launch_accel_mps2, release_mps)

    def _rail_point(self, t_s: float) -> tuple[float, float, float]:
        """(east m, north m, speed m/s) on the rail at t_s."""
        dist_m, speed_mps = self.stroke.at(t_s)
        return (self.start.east_m + dist_m * self._rail_ne[1], self.start.north_m + dist_m * self._rail_ne[0],
                speed_mps)

    def _on_rail_state(self, t_s: float):
        s = self.start
        east_m, north_m, speed_mps = self._rail_point(t_s)
        # A pitot along body x senses the air's speed along the rail; from behind it reads nothing.
        airspeed_mps = max(speed_mps - self._tailwind_mps, 0.0)
        return rail_state(self.origin, east_m, north_m, s.launch_up_m, s.heading_deg, t_s, speed_mps,
                          self.stroke.accel_mps2, airspeed_mps, self.airframe.mean_wind_ned_mps)

    def _release(self) -> None:
        t_s = self.stroke.release_t_s
        east_m, north_m, speed_mps = self._rail_point(t_s)
        # The rail's ground velocity, not airspeed along the heading + wind: in a crosswind the
        # airframe leaves with some sideslip and weathervanes, rather than stepping sideways by
        # the crosswind in one frame.
        n, e = self._rail_ne
        self._launch(t_s, east_m, north_m, self.start.launch_up_m, (speed_mps * n, speed_mps * e))

    def _launch(self, t_s: float, east_m: float, north_m: float, up_m: float, ground_vel_ne_mps=None) -> None:
        s = self.start
        self.airframe.reset(east_m, north_m, up_m, s.heading_deg, s.airspeed_mps, ground_vel_ne_mps)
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
        if rate != self._rate:  # a new stretch of constant frame rate (SIM_RATE_HZ changed)
            self._rate_t0, self._rate_frames, self._rate = self.t_s, 0, rate
        self._rate_frames += 1
        self.frames += 1
        self.t_s = self._rate_t0 + self._rate_frames / rate
        d = demand or SAFE
        if not self.airborne:
            # Once fired, a catapult runs its stroke whatever the throttle does.
            if self.stroke is None and d.throttle >= self.start.launch_throttle:
                self._fire(self.t_s)
            if self.stroke is None:
                self._state = dataclasses.replace(self._state, t_s=self.t_s)
                return 0
            if self.t_s < self.stroke.release_t_s:
                self._state = self._on_rail_state(self.t_s)
                return 0
            # Released between the last frame and this one: the airframe flies from the release
            # instant, so this frame already carries what it flew since then.
            self._release()
        # Integer step count since launch: floor((t - t_launch) * 120) with a tolerance for
        # the float sum t_rate0 + k/rate (errors ~1e-12 s, far below a 1/120 s step).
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


def world_from_scenario(scenario, airborne: bool = False, launch_up_m: float = LAUNCH_RAIL_UP_M,
                        aircraft_dir=None) -> HilWorld:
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
