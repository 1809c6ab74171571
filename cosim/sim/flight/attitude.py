"""Roll and pitch loops: attitude error -> body-rate demand -> elevon command.

The structure of ArduPilot's AP_RollController / AP_PitchController (written
from the published description): an outer proportional loop turns the angle
error into a rate demand with time constant tau (RLL2SRV_TCONST,
PTCH2SRV_TCONST), an inner PI loop with feed-forward tracks that rate on the
measured body rate (the rate damping). Surface effectiveness grows with dynamic
pressure, so the gains are scaled by the airspeed: the feed-forward (a rate per
unit surface, ~ 1/V) by s = V_scaling / V, the P and I terms (a moment per unit
surface, ~ 1/V^2) by s^2 (ArduPlane SCALING_SPEED).

In a banked turn the aircraft must pitch up at q = (g / V) tan(phi) sin(phi)
(coordinated turn: psi_dot = g tan(phi) / V, q = psi_dot sin(phi) cos(theta)),
added to the pitch-rate demand so the nose does not drop in turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class RateLoopGains:
    """One axis. ArduPlane names: *_RATE_FF, *_RATE_P, *_RATE_I, *2SRV_TCONST, *_RATE_IMAX."""

    tau_s: float          # angle error -> rate demand time constant, s
    ff: float             # surface per rad/s of demanded rate, at the scaling speed
    p: float              # surface per rad/s of rate error
    i: float              # surface per rad of integrated rate error
    imax: float           # integrator limit, surface fraction
    rate_max_radps: float  # rate demand limit


def scaler(airspeed_mps: float, scaling_speed_mps: float) -> float:
    """Gain scaler s = V_scaling / V, limited to [0.5, 2] (ArduPlane speed scaling)."""
    return max(0.5, min(2.0, scaling_speed_mps / max(airspeed_mps, 1.0)))


def coordinated_turn_pitch_rate(roll_rad: float, airspeed_mps: float) -> float:
    """Body pitch rate (rad/s) of a level coordinated turn at this bank: (g/V) tan(phi) sin(phi)."""
    c = max(math.cos(roll_rad), 0.3)
    return GRAVITY_MPS2 / max(airspeed_mps, 3.0) * math.sin(roll_rad) ** 2 / c


class RateLoop:
    """Angle -> rate -> surface loop for one axis; state: the rate integrator."""

    def __init__(self, gains: RateLoopGains, integ: float = 0.0):
        self.gains = gains
        self.integ = integ

    def update(self, angle_err_rad: float, rate_ff_radps: float, rate_radps: float, s: float, dt_s: float) -> float:
        """Surface command in [-1, 1].

        angle_err_rad: demanded minus measured angle; rate_ff_radps: rate
        added to the demand (turn compensation); rate_radps: measured body
        rate; s: speed scaler (see `scaler`).
        """
        g = self.gains
        rmax = g.rate_max_radps
        rate_dem = angle_err_rad / g.tau_s + rate_ff_radps
        rate_dem = -rmax if rate_dem < -rmax else (rmax if rate_dem > rmax else rate_dem)
        rate_err = rate_dem - rate_radps
        s2 = s * s
        base = g.ff * rate_dem * s + g.p * rate_err * s2
        unc = base + self.integ
        # Integrate only while the surface is not saturated in the same sense (anti-windup).
        if (unc < 1.0 or rate_err < 0.0) and (unc > -1.0 or rate_err > 0.0):
            integ = self.integ + g.i * rate_err * s2 * dt_s
            imax = g.imax
            self.integ = -imax if integ < -imax else (imax if integ > imax else integ)
        out = base + self.integ
        return -1.0 if out < -1.0 else (1.0 if out > 1.0 else out)
