"""Total-energy control of airspeed and height (TECS): throttle and pitch demands.

Lambregts, "Vertical flight path and speed control autopilot design using total
energy principles" (AIAA 1983), in the structure ArduPilot's AP_TECS uses
(written from the published description, not copied). Per unit mass:

    SPE = g h,   SKE = V^2 / 2                       specific potential / kinetic energy, J/kg
    STE = SPE + SKE                                  total: what the throttle changes
    SEB = w_p SPE - w_k SKE                          balance: what the pitch trades

Throttle closes the total-energy (rate) error, pitch the energy-balance error,
both with the time constant TECS_TIME_CONST:

    thr   = thr_trim + STEdot_dem / (STEdot_max - STEdot_min) * (thr_max - thr_min)
            + K_thr (STE_err + TECS_THR_DAMP * STEdot_err) + I_thr
            K_thr = (thr_max - thr_min) / (tau (STEdot_max - STEdot_min))
    pitch = (SEB_err + tau SEBdot_dem + TECS_PTCH_DAMP SEBdot_err + I_seb) / (g V tau)

(since SEBdot ~ g V gamma, the last line is a flight-path-angle demand). The
integrators absorb the trim throttle and the trim angle of attack; they start
bumpless from the first measured pitch and the trim throttle.

Speed weighting (TECS_SPDWEIGHT) w in [0, 2]: w_k = min(w, 1), w_p = min(2 - w, 1);
when too slow at full throttle the controller goes to w = 2 (pitch looks after
speed only: never trade airspeed for height near the stall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class TecsGains:
    """TECS tuning (ArduPlane TECS_* parameters, SI units)."""

    time_const_s: float = 5.0        # TECS_TIME_CONST
    thr_damp: float = 0.5            # TECS_THR_DAMP, s
    ptch_damp: float = 0.3           # TECS_PTCH_DAMP, s
    integ_gain: float = 0.2          # TECS_INTEG_GAIN, 1/s
    climb_max_mps: float = 5.0       # TECS_CLMB_MAX: climb rate at full throttle and trim speed
    sink_min_mps: float = 1.5        # TECS_SINK_MIN: sink rate at idle and trim speed
    sink_max_mps: float = 4.0        # TECS_SINK_MAX: largest sink rate demanded
    spd_weight: float = 1.0          # TECS_SPDWEIGHT
    rll2thr: float = 10.0            # TECS_RLL2THR: extra STEdot (W/kg) per unit (1/cos^2 phi - 1)
    pitch_max_rad: float = math.radians(20.0)   # LIM_PITCH_MAX
    pitch_min_rad: float = math.radians(-15.0)  # LIM_PITCH_MIN
    pitch_rate_max_radps: float = math.radians(15.0)
    thr_min: float = 0.0             # THR_MIN / 100
    thr_max: float = 1.0             # THR_MAX / 100
    thr_trim: float = 0.45           # TRIM_THROTTLE / 100
    thr_slew_per_s: float = 1.0      # THR_SLEWRATE / 100: full range in one second
    speed_filter_omega_radps: float = 2.0  # complementary speed filter crossover


def speed_weights(spd_weight: float, underspeed: bool) -> tuple[float, float]:
    """(w_potential, w_kinetic) for the energy balance; underspeed forces speed priority."""
    w = 2.0 if underspeed else max(0.0, min(2.0, spd_weight))
    return min(2.0 - w, 1.0), min(w, 1.0)


def _clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi] (conditional expressions: ~4x faster than min/max here)."""
    return lo if x < lo else (hi if x > hi else x)


class Tecs:
    """Stateful TECS: call `update` at the autopilot rate; read `throttle`, `pitch_dem_rad`."""

    def __init__(self, gains: TecsGains):
        self.gains = gains
        self.throttle = gains.thr_trim
        self.pitch_dem_rad = 0.0
        self.underspeed = False
        self._initialised = False
        self._tas_mps = 0.0          # filtered true airspeed
        self._tas_rate_mps2 = 0.0
        self._tas_integ = 0.0        # complementary-filter integrator
        self._integ_thr = 0.0        # throttle integrator (fraction)
        self._integ_seb = 0.0        # pitch integrator, J/kg

    @property
    def gains(self) -> TecsGains:
        return self._gains

    @gains.setter
    def gains(self, g: TecsGains) -> None:
        """Set the tuning and the constants derived from it (once, not every tick)."""
        self._gains = g
        self._ste_dot_max = g.climb_max_mps * GRAVITY_MPS2     # W/kg at full throttle
        self._ste_dot_min = -g.sink_min_mps * GRAVITY_MPS2     # W/kg at idle
        self._thr_span = g.thr_max - g.thr_min
        ste_span = self._ste_dot_max - self._ste_dot_min
        self._thr_per_ste_dot = self._thr_span / ste_span
        self._k_thr = self._thr_span / (g.time_const_s * ste_span)
        self._w_p, self._w_k = speed_weights(g.spd_weight, False)
        w = g.speed_filter_omega_radps
        self._filt_k1 = w * math.sqrt(2.0)
        self._filt_k2 = w * w

    @property
    def airspeed_est_mps(self) -> float:
        return self._tas_mps

    def reset(self) -> None:
        """Forget the state: the next update starts bumpless again."""
        self._initialised = False

    def _initialise(self, up_m: float, airspeed_mps: float, pitch_rad: float) -> None:
        g = self._gains
        self._tas_mps = airspeed_mps
        self._tas_rate_mps2 = 0.0
        self._tas_integ = 0.0
        self._integ_thr = 0.0
        # Bumpless: the first pitch demand equals the measured pitch.
        self._integ_seb = pitch_rad * GRAVITY_MPS2 * max(airspeed_mps, 1.0) * g.time_const_s
        self.pitch_dem_rad = pitch_rad
        self.throttle = g.thr_trim
        self._initialised = True

    def update(
        self, dt_s: float, up_m: float, climb_rate_mps: float, airspeed_mps: float,
        accel_x_mps2: float, pitch_rad: float, roll_rad: float,
        up_dem_m: float, airspeed_dem_mps: float, airspeed_min_mps: float, airspeed_max_mps: float,
    ) -> None:
        """One TECS step.

        accel_x_mps2: specific force along body x (accelerometer, m/s^2); the
        longitudinal acceleration is f_x - g sin(theta). Demands: height up_dem_m
        (m above ground), airspeed_dem_mps (true, m/s), clamped into
        [airspeed_min_mps, airspeed_max_mps] (the caller raises the minimum in turns).
        """
        g = self._gains
        if not self._initialised:
            self._initialise(up_m, airspeed_mps, pitch_rad)
        tau = g.time_const_s
        G = GRAVITY_MPS2

        # --- speed: second-order complementary filter of airspeed and accelerometer ---
        vdot_meas = accel_x_mps2 - G * math.sin(pitch_rad)
        err = airspeed_mps - self._tas_mps
        self._tas_integ += err * self._filt_k2 * dt_s
        tas_rate = vdot_meas + err * self._filt_k1 + self._tas_integ
        self._tas_rate_mps2 = tas_rate
        tas = self._tas_mps + tas_rate * dt_s
        self._tas_mps = tas
        v = tas if tas > 3.0 else 3.0

        # --- demands ---
        v_dem = _clamp(airspeed_dem_mps, airspeed_min_mps, airspeed_max_mps)
        # Largest speed rate the energy budget allows, shared half and half with height.
        vdot_lim = 0.5 * self._ste_dot_max / v
        vdot_dem = _clamp((v_dem - tas) / tau, -vdot_lim, vdot_lim)
        h_err = _clamp(up_dem_m - up_m, -g.sink_max_mps * tau, g.climb_max_mps * tau)
        hdot_dem = _clamp(h_err / tau, -g.sink_max_mps, g.climb_max_mps)

        spe_err = G * h_err                                      # J/kg
        ske_lim = vdot_lim * v * tau
        ske_err = _clamp(0.5 * (v_dem * v_dem - tas * tas), -ske_lim, ske_lim)
        spe_dot_dem = G * hdot_dem                               # W/kg
        ske_dot_dem = v * vdot_dem
        spe_dot = G * climb_rate_mps
        ske_dot = v * tas_rate

        # Underspeed: slower than the minimum with the throttle already at the stop.
        if tas > airspeed_min_mps:
            self.underspeed = False
        elif tas < 0.9 * airspeed_min_mps and self.throttle >= 0.95 * g.thr_max:
            self.underspeed = True

        # --- throttle: total energy ---
        cos2 = math.cos(roll_rad) ** 2
        turn_extra = g.rll2thr * (1.0 / (cos2 if cos2 > 0.1 else 0.1) - 1.0)  # induced drag in turns
        ste_dot_dem = _clamp(spe_dot_dem + ske_dot_dem, self._ste_dot_min, self._ste_dot_max) + turn_extra
        ste_err = spe_err + ske_err
        ste_dot_err = ste_dot_dem - (spe_dot + ske_dot)
        k_thr = self._k_thr
        thr_ff = g.thr_trim + ste_dot_dem * self._thr_per_ste_dot
        thr_p = k_thr * (ste_err + g.thr_damp * ste_dot_err)
        integ = self._integ_thr + ste_err * g.integ_gain * dt_s * k_thr
        thr_unc = thr_ff + thr_p + integ
        # Anti-windup: integrate only while the output is not pushed further into a stop.
        if (thr_unc < g.thr_max or ste_err < 0.0) and (thr_unc > g.thr_min or ste_err > 0.0):
            self._integ_thr = _clamp(integ, -self._thr_span, self._thr_span)
        thr = _clamp(thr_ff + thr_p + self._integ_thr, g.thr_min, g.thr_max)
        # THR_SLEWRATE: the throttle moves at most this fast (a step would surge the speed
        # before the slower pitch loop can turn the energy into height).
        slew = g.thr_slew_per_s * dt_s
        last = self.throttle
        self.throttle = _clamp(thr, last - slew, last + slew)

        # --- pitch: energy balance ---
        w_p, w_k = (0.0, 1.0) if self.underspeed else (self._w_p, self._w_k)
        seb_err = w_p * spe_err - w_k * ske_err
        seb_dot_dem = w_p * spe_dot_dem - w_k * ske_dot_dem
        seb_dot_err = seb_dot_dem - (w_p * spe_dot - w_k * ske_dot)
        gain_inv = v * tau * G                                   # SEB -> flight-path angle
        temp = seb_err + seb_dot_dem * tau + seb_dot_err * g.ptch_damp
        integ = self._integ_seb + seb_err * g.integ_gain * dt_s
        pitch_unc = (temp + integ) / gain_inv
        if (pitch_unc < g.pitch_max_rad or seb_err < 0.0) and (pitch_unc > g.pitch_min_rad or seb_err > 0.0):
            self._integ_seb = integ
        pitch = _clamp((temp + self._integ_seb) / gain_inv, g.pitch_min_rad, g.pitch_max_rad)
        step = g.pitch_rate_max_radps * dt_s
        last = self.pitch_dem_rad
        self.pitch_dem_rad = _clamp(pitch, last - step, last + step)
