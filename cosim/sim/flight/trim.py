"""Level-flight trim of the JSBSim airframe: `TrimPoint` and the cached `trim_point`.

Split from airframe.py: solving the trim is a numerical search that borrows the
Airframe's model loading and settling, while the Airframe itself is about
flying (load, step, state, wind and gusts, controls). Airframe.trim_point()
is the entry point; this module takes the Airframe it is handed and imports
only the controls and the units, so airframe.py can import it and not the reverse.

Trim is our own (JSBSim's do_trim fails on this small model, "Trim Failed"):
scipy's least_squares solves alpha, symmetric elevon, elevon difference (the
propeller's reaction torque) and throttle so that udot = wdot = qdot = pdot =
0 in level flight, with the propeller spun up to its steady speed. Each solve
runs on its own freshly loaded model, so the same inputs give the same trim
and the flight in progress is left untouched; results are cached per (model,
airspeed, altitude), so reset() costs a few ms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import least_squares

from cosim.sim.flight.controls import MOTOR_MAX_VOLTS, Controls
from cosim.sim.flight.units import FT_M

if TYPE_CHECKING:
    from cosim.sim.flight.airframe import Airframe


@dataclass(frozen=True, slots=True)
class TrimPoint:
    """Steady level flight: alpha (rad), Controls.pitch/roll and ESC duty at full supply.

    roll is the small elevon difference that holds the propeller's reaction torque.
    """

    airspeed_mps: float
    alt_m: float
    alpha_rad: float
    pitch: float
    roll: float
    throttle_at_max_volts: float  # duty with supply = MOTOR_MAX_VOLTS
    residual: float  # max |udot, wdot (m/s^2), qdot (rad/s^2)| at the solution


# Attributes that bind an Airframe to its current FGFDMExec (saved around a trim solve).
_BINDINGS = ("_fdm", "_nodes", "_run", "_set_ail", "_set_elev", "_set_thr", "_getters", "_lbf_to_mps2",
             "_controls", "_duty", "_supply_v", "_wind", "_turb")

# Trim cache shared by all Airframe instances of one model file:
# (model xml path, airspeed mm/s, altitude dm, JSBSim's datum dm, site lat/lon) -> TrimPoint.
# The site is in the key because the solve flies there (gravity varies with latitude):
# without it, a trim solved for one site was reused at another, and a run's bytes
# depended on what else the process had flown before it.
_TRIM_CACHE: dict[tuple, TrimPoint] = {}


def trim_point(airframe: Airframe, airspeed_mps: float, alt_m: float) -> TrimPoint:
    """Level-flight trim of `airframe`'s model at true airspeed and altitude (cached)."""
    key = (airframe._xml_key, round(airspeed_mps * 1000), round(alt_m * 10), round(airframe._datum_m * 10),
           airframe.origin.lat_deg, airframe.origin.lon_deg)
    tp = _TRIM_CACHE.get(key)
    if tp is None:
        tp = _solve_trim(airframe, airspeed_mps, alt_m)
        _TRIM_CACHE[key] = tp
    return tp


def _solve_trim(af: Airframe, airspeed_mps: float, alt_m: float) -> TrimPoint:
    """Solve (alpha, pitch, roll, duty) for udot = wdot = qdot = pdot = 0, wings level, gamma = 0."""
    # The solve runs on its own freshly loaded model (the same inputs give the same
    # trim) and leaves the flight in progress untouched.
    bound = {k: getattr(af, k) for k in _BINDINGS}
    try:
        return _solve_trim_fresh(af, airspeed_mps, alt_m)
    finally:
        for k, v in bound.items():
            setattr(af, k, v)


def _solve_trim_fresh(af: Airframe, airspeed_mps: float, alt_m: float) -> TrimPoint:
    lat, lon = af.origin.lat_deg, af.origin.lon_deg
    af._new_fdm()
    saved = (af._wind, af._turb)
    af._wind, af._turb = (0.0, 0.0, 0.0), (0, 0.0, 0)
    af._apply_atmosphere(turbulence=False)
    supply = af._supply_v
    af._supply_v = MOTOR_MAX_VOLTS
    get_ud = af._nodes["accelerations/udot-ft_sec2"].get_double_value
    get_wd = af._nodes["accelerations/wdot-ft_sec2"].get_double_value
    get_qd = af._nodes["accelerations/qdot-rad_sec2"].get_double_value
    get_pd = af._nodes["accelerations/pdot-rad_sec2"].get_double_value

    def residual(x):
        alpha, pitch, roll, thr = x
        af._settle((lat, lon, alt_m, 0.0, airspeed_mps, alpha), Controls(roll, pitch, thr))
        # Angular accelerations scaled by a typical lever (c/2) so the residuals weigh alike.
        return np.array([get_ud() * FT_M, get_wd() * FT_M, get_qd() * 0.13, get_pd() * 0.13])

    x0 = np.array([0.03, 0.0, 0.0, 0.4])
    sol = least_squares(residual, x0, bounds=([-0.15, -1.0, -0.3, 0.0], [0.25, 1.0, 0.3, 1.0]), diff_step=1e-4,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200)
    res = residual(sol.x)
    af._supply_v = supply
    af._wind, af._turb = saved
    alpha, pitch, roll, thr = (float(v) for v in sol.x)
    return TrimPoint(airspeed_mps, alt_m, alpha, pitch, roll, thr, float(np.max(np.abs(res / [1, 1, 0.13, 0.13]))))
