"""The JSBSim eBee airframe: load, step at 120 Hz, state in SI units (trim: trim.py).

`Airframe` owns one `jsbsim.FGFDMExec` running the model in `aircraft/ebee/`.
JSBSim speaks feet, pounds and Rankine; everything here is converted at this
boundary so the rest of cosim sees metres, newtons, kelvin and radians.

Design points (see docs/interfaces.md for the contract):
- Speed: `step()` only calls `fdm.run()` n times; controls are written only
  when they change; the state is read only when `state` is asked for, through
  cached property nodes (about 0.05 us per read against 0.4 us for
  `get_property_value`, measured in tools/bench_airframe.py).
- Every property the wrapper writes is checked to exist right after the model
  loads, because JSBSim silently creates a misspelled property on write.
- Trim is our own (JSBSim's do_trim fails on this small model), a least-squares
  solve in trim.py; results are cached per (model, airspeed, altitude), so
  reset() costs a few ms.
- Determinism: reset() loads a fresh FGFDMExec (~3 ms), because JSBSim's
  initial-condition setters carry round-off from earlier values; so the same
  inputs give bit-identical flights whatever was flown before. Consequence:
  `airframe.fdm` (and any property node taken from it) changes at each reset().
- Motor power: JSBSim's brushless motor applies maxvolts * throttle to the
  windings; an ESC applies duty * supply voltage, so the wrapper writes
  throttle * supply / maxvolts (the battery's sag slows the propeller).
- Datum: JSBSim flies with its sea level at the site's ground (origin.alt_m lower
  than the real world), because its Dryden turbulence picks the MIL-F-8785C law by
  altitude above sea level: at a 400 m site, 80 m above the ground would be in the
  1000-2000 ft blend instead of the low-altitude law. Its atmosphere is set to read
  as the real one above the site (atmosphere.lowered_datum_atmosphere); the state
  reports real altitudes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

import jsbsim
import numpy as np

from cosim.checks import finite
from cosim.errors import UserError
from cosim.geo import GeoOrigin, ecef_to_geodetic, geodetic_to_ecef
from cosim.sim.flight.atmosphere import GustProfile, lowered_datum_atmosphere, turbulence_settings, wind_ned_mps
from cosim.sim.flight.controls import MOTOR_MAX_VOLTS, Controls
from cosim.sim.flight.trim import TrimPoint, trim_point
from cosim.sim.flight.units import FT_M, LBF_N, PSF_PA, SLUG_KG, SLUGFT3_KGM3

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_AIRCRAFT_DIR = REPO_ROOT / "aircraft"

MAX_WIND_MPS = 25.0  # stress limit; the eBee's operational limit is 12 m/s


@dataclass(frozen=True, slots=True)
class AirframeState:
    """The aircraft's state at time t_s, SI units, local frame ENU (see geo.py).

    Motor fields: motor_voltage_v is the supply voltage at the ESC input and
    motor_current_a the DC current the ESC + motor draw from it (what a power
    module measures, what the battery delivers: P = V * I). The winding's own
    voltage (duty * supply) and current are winding_voltage_v / winding_current_a.
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float  # above the WGS-84 ellipsoid
    east_m: float
    north_m: float
    up_m: float  # height above the (flat) ground
    vel_ned_mps: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float  # 0 = north, + clockwise, [0, 2 pi)
    p_radps: float
    q_radps: float
    r_radps: float
    accel_body_mps2: tuple[float, float, float]  # specific force, body FRD
    airspeed_mps: float  # true airspeed
    groundspeed_mps: float
    climb_rate_mps: float
    alpha_rad: float
    beta_rad: float
    wind_ned_mps: tuple[float, float, float]  # mean + turbulence + gust
    motor_current_a: float
    motor_voltage_v: float
    motor_rpm: float
    pressure_pa: float
    temperature_k: float
    air_density_kgpm3: float
    winding_current_a: float = 0.0
    winding_voltage_v: float = 0.0
    thrust_n: float = 0.0


# Properties the wrapper writes: each is checked to exist after load.
_WRITTEN = (
    "fcs/aileron-cmd-norm",
    "fcs/elevator-cmd-norm",
    "fcs/throttle-cmd-norm",
    "ic/lat-geod-deg",
    "ic/long-gc-deg",
    "ic/h-sl-ft",
    "ic/terrain-elevation-ft",
    "ic/vw-mag-fps",
    "ic/vw-dir-deg",
    "ic/vn-fps",
    "ic/ve-fps",
    "ic/vd-fps",
    "ic/theta-rad",
    "ic/phi-rad",
    "ic/psi-true-rad",
    "ic/p-rad_sec",
    "ic/q-rad_sec",
    "ic/r-rad_sec",
    "atmosphere/wind-north-fps",
    "atmosphere/wind-east-fps",
    "atmosphere/wind-down-fps",
    "atmosphere/gust-north-fps",
    "atmosphere/gust-east-fps",
    "atmosphere/gust-down-fps",
    "atmosphere/turb-type",
    "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
    "atmosphere/turbulence/milspec/severity",
    "atmosphere/randomseed",
    "simulation/randomseed",
    "atmosphere/P-sl-psf",
    "atmosphere/delta-T",
)

# Properties the state reads (a KeyError at load if one is missing).
_READ = (
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-ft",
    "position/ecef-x-ft",
    "position/ecef-y-ft",
    "position/ecef-z-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "forces/fbx-total-lbs",
    "forces/fby-total-lbs",
    "forces/fbz-total-lbs",
    "velocities/vt-fps",
    "velocities/vg-fps",
    "aero/alpha-rad",
    "aero/beta-rad",
    "atmosphere/total-wind-north-fps",
    "atmosphere/total-wind-east-fps",
    "atmosphere/total-wind-down-fps",
    "propulsion/engine/current-amperes",
    "propulsion/engine/propeller-rpm",
    "propulsion/engine/thrust-lbs",
    "fcs/throttle-pos-norm",
    "atmosphere/P-psf",
    "atmosphere/T-R",
    "atmosphere/rho-slugs_ft3",
)
# Read by the trim solver (trim.py) and at load only.
_READ_OTHER = (
    "inertia/mass-slugs",
    "accelerations/udot-ft_sec2",
    "accelerations/wdot-ft_sec2",
    "accelerations/qdot-rad_sec2",
    "accelerations/pdot-rad_sec2",
)

_TWO_PI = 2.0 * math.pi
_new_object = object.__new__
_STATE_SETTERS = tuple(getattr(AirframeState, f.name).__set__ for f in fields(AirframeState))


def ecef_to_en(origin: GeoOrigin, datum_m: float = 0.0) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """(x0, R) with east, north = R (ecef - x0): the origin's ECEF point (m) and the six
    coefficients of the east and north rows, as plain floats for the per-step reads.

    JSBSim reports ECEF (WGS-84, as geo.py); R is recovered through geo.py's public
    conversions, column by column (the map is linear in the ECEF offset). datum_m:
    JSBSim's points sit that far below the real ones (the airframe's lowered datum);
    R maps them back to the real point above, so distances are not shrunk by
    datum / earth radius."""
    x0 = np.array(geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_m - datum_m), float)
    cols = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1000.0
        lat, lon, alt = ecef_to_geodetic(*(x0 + d))
        cols.append(np.array(origin.to_enu(lat, lon, alt + datum_m)) / 1000.0)
    r_enu = np.array(cols).T  # (3, 3): ENU = R @ (ecef - x0)
    return tuple(float(v) for v in x0), tuple(float(v) for v in r_enu[:2].ravel())


class Airframe:
    """JSBSim eBee stepped at RATE_HZ; see module docstring and docs/interfaces.md."""

    RATE_HZ = 120
    DT_S = 1.0 / RATE_HZ
    # Propeller/servo spin-up at reset: 30 x 1/12 s with the kinematics re-imposed
    # between segments; the propeller's speed settles with a time constant of
    # ~0.1 s, so 2.5 s leaves it converged to ~1e-9.
    WARMUP_SEGMENTS = 30
    WARMUP_STEPS = 10
    TRIM_TOL = 1e-3  # max |udot|, |wdot| (m/s^2), |c/2 qdot|, |c/2 pdot| accepted as trimmed

    def __init__(self, origin: GeoOrigin, aircraft_dir: str | Path = DEFAULT_AIRCRAFT_DIR, model: str = "ebee"):
        aircraft_dir = Path(aircraft_dir)
        if not aircraft_dir.is_dir():
            raise UserError(f"aircraft folder {str(aircraft_dir)!r} does not exist")
        xml = aircraft_dir / model / f"{model}.xml"
        if not xml.is_file():
            raise UserError(f"unknown aircraft {model!r}: no {model}/{model}.xml in {str(aircraft_dir)!r}")
        self.origin = origin
        self.model = model
        self._xml_key = str(xml.resolve())
        self._aircraft_dir = aircraft_dir.resolve()
        self._new_fdm()
        self._datum_m = float(origin.alt_m)  # JSBSim's sea level, m above the real one
        self._x0, self._r_en = ecef_to_en(origin, self._datum_m)
        p_sl_pa, bias_k = lowered_datum_atmosphere(self._datum_m)
        self._p_sl_psf, self._dt_rankine = p_sl_pa / PSF_PA, bias_k * 1.8
        self._supply_v = MOTOR_MAX_VOLTS
        self._controls: Controls | None = None
        self._duty = 0.0  # saturated throttle last written (ESC duty)
        self._t0_s = 0.0
        self._wind = (0.0, 0.0, 0.0)  # mean wind NED, m/s
        self._turb = (0, 0.0, 0)  # (turb-type, W20 fps, severity)
        self._seed = 0
        self._gust: GustProfile | None = None
        self._last_reset: tuple | None = None
        self.trim: TrimPoint | None = None

    # ------------------------------------------------------------------ setup

    def reset(self, east_m: float, north_m: float, up_m: float, heading_deg: float,
              airspeed_mps: float, ground_vel_ne_mps: tuple[float, float] | None = None) -> AirframeState:
        """Start airborne, wings level, trimmed for level flight at airspeed_mps (true).

        ground_vel_ne_mps: (north, east) m/s to start with instead of airspeed along the heading
        plus the mean wind - an aircraft leaving a launcher rail moves along the rail, so a
        crosswind meets it with some sideslip (the trim is still the one at airspeed_mps).
        """
        east_m, north_m, heading_deg = (finite(n, v) for n, v in
                                        (("east_m", east_m), ("north_m", north_m), ("heading_deg", heading_deg)))
        if ground_vel_ne_mps is not None:
            ground_vel_ne_mps = (finite("ground north velocity", ground_vel_ne_mps[0]),
                                 finite("ground east velocity", ground_vel_ne_mps[1]))
        up_m = finite("up_m (height above the ground)", up_m, 0.0, open_lo=True)
        airspeed_mps = finite("airspeed_mps", airspeed_mps, 0.0, open_lo=True)
        alt_m = self.origin.alt_m + up_m
        trim = self.trim_point(airspeed_mps, alt_m)
        if trim.residual > self.TRIM_TOL:
            raise UserError(f"airspeed_mps {airspeed_mps!r} cannot be flown level at {float(up_m):g} m: "
                            f"no trim (the eBee flies between about {self.stall_speed_mps(alt_m):.1f} m/s "
                            f"and {self.max_level_speed_mps(alt_m):.1f} m/s)")
        lat, lon, _ = self.origin.to_geodetic(east_m, north_m, up_m)
        self._last_reset = (east_m, north_m, up_m, heading_deg, airspeed_mps, ground_vel_ne_mps)
        self.trim = trim
        supply = self._supply_v
        duty = min(1.0, trim.throttle_at_max_volts * MOTOR_MAX_VOLTS / supply) if supply > 0.0 else 1.0
        controls = Controls(trim.roll, trim.pitch, duty)
        ic = (lat, lon, alt_m, math.radians(heading_deg) % _TWO_PI, airspeed_mps, trim.alpha_rad, ground_vel_ne_mps)
        self._new_fdm()
        self._settle(ic, controls)
        self._apply_atmosphere(turbulence=True)
        self._t0_s = self._fdm.get_sim_time()
        return self.state

    def trim_point(self, airspeed_mps: float, alt_m: float) -> TrimPoint:
        """Level-flight trim at true airspeed and altitude (cached; solved with the FDM, see trim.py)."""
        return trim_point(self, airspeed_mps, alt_m)

    def stall_speed_mps(self, alt_m: float) -> float:
        """Lowest speed with a level trim (trim alpha reaches CLmax), by bisection, +-0.01 m/s."""
        lo, hi = 6.0, 15.8
        if self.trim_point(lo, alt_m).residual <= self.TRIM_TOL:
            return lo
        while hi - lo > 0.01:
            mid = round(0.5 * (lo + hi), 3)
            if self.trim_point(mid, alt_m).residual <= self.TRIM_TOL:
                hi = mid
            else:
                lo = mid
        return hi

    def max_level_speed_mps(self, alt_m: float, supply_v: float = MOTOR_MAX_VOLTS) -> float:
        """Highest level-flight speed at full throttle with the given supply voltage, +-0.01 m/s."""
        def ok(v):
            tp = self.trim_point(v, alt_m)
            return tp.residual <= self.TRIM_TOL and tp.throttle_at_max_volts * MOTOR_MAX_VOLTS <= supply_v

        lo, hi = 15.8, 40.0
        if not ok(lo):
            return float("nan")
        while hi - lo > 0.01:
            mid = round(0.5 * (lo + hi), 3)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        return lo

    def set_wind(self, speed_mps: float, from_deg: float, turbulence: str | int = "none", seed: int = 0) -> None:
        """Steady wind (blowing from from_deg, clockwise from north), Dryden turbulence, seed."""
        try:
            speed = float(speed_mps)
            frm = float(from_deg)
        except (TypeError, ValueError):
            raise UserError(f"wind speed and direction must be numbers, got {speed_mps!r}, {from_deg!r}") from None
        if not math.isfinite(speed) or speed < 0.0:
            raise UserError(f"wind speed must be a finite number >= 0 m/s, got {speed_mps!r}")
        if speed > MAX_WIND_MPS:
            raise UserError(f"wind speed {speed_mps!r} m/s is above the {MAX_WIND_MPS:g} m/s the model supports")
        if not math.isfinite(frm):
            raise UserError(f"wind direction must be finite, got {from_deg!r}")
        self._wind = wind_ned_mps(speed, frm)
        self._turb = turbulence_settings(turbulence)
        try:
            # JSBSim keeps the seed in a C int: fold any integer seed into 0 .. 2^31 - 1.
            self._seed = int(seed) % 2147483647
        except (TypeError, ValueError):
            raise UserError(f"turbulence seed must be an integer, got {seed!r}") from None
        if self._last_reset is not None and self.t_s == 0.0:
            # Wind set between reset() and the first step: start again in this air mass.
            self.reset(*self._last_reset)
        else:
            self._apply_atmosphere(turbulence=True)

    def set_gust(self, t_start_s: float, duration_s: float, amplitude_mps: float, from_deg: float) -> None:
        """A 1 - cos gust (MIL-F-8785C discrete gust shape) added to the wind."""
        self._gust = GustProfile(float(t_start_s), float(duration_s), float(amplitude_mps), float(from_deg))

    def set_supply_voltage(self, volts: float) -> None:
        """Battery terminal voltage at the ESC: the motor sees duty * volts."""
        v = float(volts)
        if not math.isfinite(v):
            raise ValueError(f"supply voltage must be finite, got {volts!r}")
        v = max(0.0, v)  # a pack sagging past zero delivers nothing
        self._supply_v = v
        if self._controls is not None:
            self._set_thr(self._duty * v / MOTOR_MAX_VOLTS)

    @property
    def mean_wind_ned_mps(self) -> tuple[float, float, float]:
        """The steady wind set by set_wind() (north, east, down) m/s, without turbulence or gust."""
        return self._wind

    # ------------------------------------------------------------------ running

    def step(self, controls: Controls, n: int = 1) -> None:
        """Advance n * 1/120 s holding controls."""
        if controls is not self._controls:
            self._write_controls(controls)
        run = self._run
        gust = self._gust
        if gust is None:
            for _ in range(n):
                run()
            return
        t_rel = self._fdm.get_sim_time() - self._t0_s
        if t_rel + n * self.DT_S < gust.t_start_s or t_rel > gust.t_end_s + self.DT_S:
            for _ in range(n):
                run()
            if t_rel > gust.t_end_s + self.DT_S:
                self._write_gust((0.0, 0.0, 0.0))
            return
        for i in range(n):
            self._write_gust(gust.ned_mps(t_rel + i * self.DT_S))
            run()

    # For a caller's hot loop (Vehicle._run_ticks) that inlines step() and _write_controls():
    # valid until the next reset(), which loads a fresh executive.
    def steps_plain(self) -> bool:
        """True when step() only runs the executive (no gust to write at each step)."""
        return self._gust is None

    @property
    def run_one(self):
        """The executive's run(): one 1/120 s step with what was written."""
        return self._run

    @property
    def control_setters(self):
        """(aileron, elevator, throttle) command setters, JSBSim's conventions (see _write_controls)."""
        return self._set_ail, self._set_elev, self._set_thr

    @property
    def supply_voltage_v(self) -> float:
        """The supply the motor sees at full duty (set_supply_voltage, floored at 0)."""
        return self._supply_v

    def controls_written(self, controls: Controls, duty: float) -> None:
        """What a hot loop wrote last, as _write_controls records it (duty: the saturated throttle)."""
        self._controls = controls
        self._duty = duty

    @property
    def ecef_to_en_coefficients(self) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """(x0, R) of `ecef_to_en` for JSBSim's lowered datum: east, north = R (ecef - x0);
        up is JSBSim's altitude itself (its sea level is the site's ground)."""
        return self._x0, self._r_en

    @property
    def t_s(self) -> float:
        """Simulated time since reset, s."""
        return self._fdm.get_sim_time() - self._t0_s

    @property
    def state(self) -> AirframeState:
        """The current state, read from JSBSim (32 cached property nodes, ~5 us)."""
        (lat, lon, h_ft, ex, ey, ez, vn, ve, vd, phi, theta, psi, p, q, r, fx, fy, fz, vt, vg, alpha, beta,
         wn, we, wd, i_w, rpm, thrust, thr_pos, p_psf, t_r, rho) = [g() for g in self._getters]
        x0, y0, z0 = self._x0
        dx = ex * FT_M - x0
        dy = ey * FT_M - y0
        dz = ez * FT_M - z0
        r00, r01, r02, r10, r11, r12 = self._r_en
        alt = h_ft * FT_M
        k = self._lbf_to_mps2
        v_w = thr_pos * MOTOR_MAX_VOLTS
        supply = self._supply_v
        # ESC conserves power: supply current = winding power / supply voltage.
        i_supply = (v_w * i_w / supply) if supply > 0.0 else 0.0
        values = (
            self._fdm.get_sim_time() - self._t0_s,
            lat, lon, alt + self._datum_m,
            r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy + r12 * dz, alt,
            (vn * FT_M, ve * FT_M, vd * FT_M),
            phi, theta, psi % _TWO_PI,
            p, q, r,
            (fx * k, fy * k, fz * k),
            vt * FT_M, vg * FT_M, -vd * FT_M,
            alpha, beta,
            (wn * FT_M, we * FT_M, wd * FT_M),
            i_supply, supply, rpm,
            p_psf * PSF_PA, t_r * (5.0 / 9.0), rho * SLUGFT3_KGM3,
            i_w, v_w, thrust * LBF_N,
        )
        # Fill the frozen slots directly: 2x faster than the generated __init__.
        st = _new_object(AirframeState)
        for setter, v in zip(_STATE_SETTERS, values):
            setter(st, v)
        return st

    @property
    def fdm(self) -> jsbsim.FGFDMExec:
        """The underlying JSBSim executive (benchmarks, tests). A fresh one after every reset()."""
        return self._fdm

    # ------------------------------------------------------------------ internals

    def _new_fdm(self) -> None:
        """Load a fresh FGFDMExec and bind the property nodes the wrapper uses.

        reset() and the trim solver start from a freshly loaded model (~3 ms):
        JSBSim's initial-condition setters carry round-off from earlier values
        (1e-15 level), so reusing one executive would make a run depend, in its
        last bits, on what was flown before; a fresh one makes the same inputs
        give bit-identical results.
        """
        model = self.model
        fdm = _load_fdm(self._aircraft_dir, model)
        pm = fdm.get_property_manager()
        missing = [p for p in _WRITTEN if not pm.hasNode(p)]
        if missing:
            raise UserError(f"aircraft {model!r}: JSBSim has no writable property {', '.join(missing)}")
        nodes = {p: pm.get_node(p, False) for p in _WRITTEN + _READ + _READ_OTHER}
        for p, node in nodes.items():
            if node is None:
                raise UserError(f"aircraft {model!r}: JSBSim has no property {p!r}")
        fdm.set_dt(self.DT_S)
        self._fdm = fdm
        self._nodes = nodes
        self._run = fdm.run
        self._set_ail = nodes["fcs/aileron-cmd-norm"].set_double_value
        self._set_elev = nodes["fcs/elevator-cmd-norm"].set_double_value
        self._set_thr = nodes["fcs/throttle-cmd-norm"].set_double_value
        self._getters = tuple(nodes[p].get_double_value for p in _READ)
        # Mass is constant (electric: no fuel burn): lbf -> specific force in m/s^2.
        self._lbf_to_mps2 = LBF_N / (nodes["inertia/mass-slugs"].get_double_value() * SLUG_KG)
        self._controls = None

    def _write_controls(self, c: Controls) -> None:
        # Saturate to the servo/ESC ranges; a NaN command (x != x) is held neutral / idle.
        roll, pitch, thr = c.roll, c.pitch, c.throttle
        roll = min(1.0, max(-1.0, roll)) if roll == roll else 0.0
        pitch = min(1.0, max(-1.0, pitch)) if pitch == pitch else 0.0
        thr = min(1.0, max(0.0, thr)) if thr == thr else 0.0
        self._set_ail(roll)
        self._set_elev(-pitch)  # JSBSim elevator-cmd-norm: + = trailing edge down (nose down)
        self._set_thr(thr * self._supply_v / MOTOR_MAX_VOLTS)
        self._duty = thr
        self._controls = c

    def _write_gust(self, ned: tuple[float, float, float]) -> None:
        n = self._nodes
        n["atmosphere/gust-north-fps"].set_double_value(ned[0] / FT_M)
        n["atmosphere/gust-east-fps"].set_double_value(ned[1] / FT_M)
        n["atmosphere/gust-down-fps"].set_double_value(ned[2] / FT_M)

    def _apply_atmosphere(self, turbulence: bool) -> None:
        n = self._nodes
        n["atmosphere/wind-north-fps"].set_double_value(self._wind[0] / FT_M)
        n["atmosphere/wind-east-fps"].set_double_value(self._wind[1] / FT_M)
        n["atmosphere/wind-down-fps"].set_double_value(self._wind[2] / FT_M)
        self._write_gust((0.0, 0.0, 0.0))
        ttype, w20_fps, severity = self._turb if turbulence else (0, 0.0, 0)
        # FGWinds' own generator drives the Dryden filters; the executive's one is seeded too
        # (it only serves dispersions, which this model has none of).
        n["atmosphere/randomseed"].set_double_value(float(self._seed))
        n["simulation/randomseed"].set_double_value(float(self._seed))
        n["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"].set_double_value(w20_fps)
        n["atmosphere/turbulence/milspec/severity"].set_double_value(float(severity))
        n["atmosphere/turb-type"].set_double_value(float(ttype))
        # reset_to_initial_conditions() restores the standard atmosphere: set the datum's again.
        n["atmosphere/P-sl-psf"].set_double_value(self._p_sl_psf)
        n["atmosphere/delta-T"].set_double_value(self._dt_rankine)

    def _set_ic(self, lat, lon, alt_m, psi_rad, airspeed_mps, alpha_rad, ground_ne=None) -> None:
        """Initial state: level, wings level, zero sideslip, at airspeed through the mean wind.

        Ground velocity = air velocity along the heading + mean wind, or ground_ne (north, east)
        when given (then the sideslip is whatever that velocity less the wind makes). JSBSim's
        run_ic() copies the IC wind (ic/vw-*) into the atmosphere, so the mean
        wind is given here too (ic/vw-dir-deg is where it blows to).
        """
        n = self._nodes
        wn, we, _ = self._wind
        w_mps = math.hypot(wn, we)
        n["ic/terrain-elevation-ft"].set_double_value(0.0)  # the site's ground is JSBSim's sea level
        n["ic/lat-geod-deg"].set_double_value(lat)
        n["ic/long-gc-deg"].set_double_value(lon)
        n["ic/h-sl-ft"].set_double_value((alt_m - self._datum_m) / FT_M)
        n["ic/vw-mag-fps"].set_double_value(w_mps / FT_M)
        n["ic/vw-dir-deg"].set_double_value(math.degrees(math.atan2(we, wn)) if w_mps > 0.0 else 0.0)
        n["ic/phi-rad"].set_double_value(0.0)
        n["ic/theta-rad"].set_double_value(alpha_rad)  # level flight: gamma = 0, theta = alpha
        n["ic/psi-true-rad"].set_double_value(psi_rad)
        if ground_ne is None:
            ground_ne = (airspeed_mps * math.cos(psi_rad) + wn, airspeed_mps * math.sin(psi_rad) + we)
        n["ic/vn-fps"].set_double_value(ground_ne[0] / FT_M)
        n["ic/ve-fps"].set_double_value(ground_ne[1] / FT_M)
        n["ic/vd-fps"].set_double_value(0.0)
        for p in ("ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            n[p].set_double_value(0.0)

    def _settle(self, ic: tuple, controls: Controls) -> None:
        """Impose the initial state, spin the propeller and servos up, impose it again.

        JSBSim's run_ic() re-imposes the kinematics but keeps the propeller's
        speed and the servo filters, so short segments of flight between
        run_ic() calls bring them to steady state at (almost) the target speed.
        It starts from reset_to_initial_conditions() (propeller stopped, filters
        and turbulence zeroed), so the result never depends on earlier history.
        """
        self._set_ic(*ic)
        self._fdm.reset_to_initial_conditions(0)  # also zeroes the FCS commands and the wind: write them after
        self._write_controls(controls)
        self._apply_atmosphere(turbulence=False)
        for k in range(self.WARMUP_SEGMENTS):
            if k:
                self._set_ic(*ic)
                self._fdm.run_ic()
            for _ in range(self.WARMUP_STEPS):
                self._run()
        self._set_ic(*ic)
        self._fdm.run_ic()


def _load_fdm(aircraft_dir: Path, model: str) -> jsbsim.FGFDMExec:
    """Load `model` from aircraft_dir with JSBSim's console output silenced.

    No <output> element exists in our model, and output is disabled anyway, so
    nothing is written to the working directory.
    """
    jsbsim.FGJSBBase().debug_lvl = 0  # the startup banner is printed by the constructor
    root = aircraft_dir.parent
    fdm = jsbsim.FGFDMExec(str(root), None)
    fdm.set_debug_level(0)
    fdm.disable_output()
    with _quiet_stdout():
        ok = fdm.load_model_with_paths(model, str(aircraft_dir), str(aircraft_dir / model / "Engines"),
                                       str(aircraft_dir / model / "Systems"), True)
    if not ok:
        raise UserError(f"JSBSim could not load aircraft {model!r} from {str(aircraft_dir)!r}")
    return fdm


class _quiet_stdout:
    """Redirect the C-level stdout to /dev/null (JSBSim prints warnings with cout)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self._fd = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
        return self

    def __exit__(self, *exc):
        os.dup2(self._fd, 1)
        os.close(self._fd)
        return False
