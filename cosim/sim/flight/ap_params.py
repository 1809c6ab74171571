"""Autopilot parameters: SI dataclass + the ArduPlane names the MAVLink vehicle serves.

`AutopilotParams` holds every tuning value in SI units (names carry the unit).
`PARAM_TABLE` maps the ArduPlane parameter names we honour (PARAM_REQUEST_LIST /
PARAM_SET) to a field and the scale between the two (TRIM_ARSPD_CM is
centimetres per second, LIM_ROLL_CD centidegrees, ...). Values are checked on
construction and on every set: a bad one raises UserError naming it.
Defaults are tuned for the eBee-like wing in aircraft/ebee (0.7 kg, 0.96 m).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from cosim.checks import finite
from cosim.errors import UserError


@dataclass(frozen=True, slots=True)
class AutopilotParams:
    """All autopilot tuning, SI units. ArduPlane equivalents in PARAM_TABLE."""

    # --- speeds ---
    trim_airspeed_mps: float = 15.8      # TRIM_ARSPD_CM: cruise (the paper's 57 km/h)
    airspeed_min_mps: float = 12.0       # ARSPD_FBW_MIN: floor, raised by sqrt(load factor) in turns
    airspeed_max_mps: float = 25.0       # ARSPD_FBW_MAX
    scaling_speed_mps: float = 15.8      # SCALING_SPEED: speed the rate-loop gains are tuned at
    min_groundspeed_mps: float = 5.0     # MIN_GNDSPD_CM: airspeed demand raised to keep this much
                                         # ground speed into the wind (ArduPlane default 0; an eBee-like
                                         # wing in 12 m/s wind + gusts needs it not to be blown away)
    # --- attitude limits ---
    bank_limit_deg: float = 45.0         # LIM_ROLL_CD (ArduPlane default)
    pitch_max_deg: float = 20.0          # LIM_PITCH_MAX
    pitch_min_deg: float = -15.0         # LIM_PITCH_MIN
    # --- L1 navigation ---
    navl1_period_s: float = 15.0         # NAVL1_PERIOD
    navl1_damping: float = 0.75          # NAVL1_DAMPING
    wp_radius_m: float = 30.0            # WP_RADIUS: waypoint acceptance
    wp_loiter_rad_m: float = 60.0        # WP_LOITER_RAD: + clockwise, - counter-clockwise
    rtl_radius_m: float = 0.0            # RTL_RADIUS: 0 -> WP_LOITER_RAD
    alt_hold_rtl_m: float = -1.0         # ALT_HOLD_RTL: < 0 -> keep the altitude RTL started at
    # --- throttle ---
    thr_min_pct: float = 0.0             # THR_MIN
    thr_max_pct: float = 100.0           # THR_MAX
    trim_throttle_pct: float = 45.0      # TRIM_THROTTLE: cruise throttle (start of the integrator)
    thr_slewrate_pct: float = 100.0      # THR_SLEWRATE: % of full throttle per second
    # --- TECS ---
    tecs_time_const_s: float = 5.0       # TECS_TIME_CONST
    tecs_thr_damp: float = 0.5           # TECS_THR_DAMP
    tecs_ptch_damp: float = 0.3          # TECS_PTCH_DAMP
    tecs_integ_gain: float = 0.2         # TECS_INTEG_GAIN
    tecs_climb_max_mps: float = 5.0      # TECS_CLMB_MAX (the eBee model climbs 8 m/s at full
                                         # throttle and 16 m/s on a full pack, less on a low one)
    tecs_sink_min_mps: float = 1.5       # TECS_SINK_MIN
    tecs_sink_max_mps: float = 4.0       # TECS_SINK_MAX
    tecs_spd_weight: float = 1.0         # TECS_SPDWEIGHT
    tecs_rll2thr: float = 10.0           # TECS_RLL2THR
    # --- roll loop ---
    rll_tconst_s: float = 0.4            # RLL2SRV_TCONST
    rll_rate_ff: float = 0.25            # RLL_RATE_FF
    rll_rate_p: float = 0.08             # RLL_RATE_P
    rll_rate_i: float = 0.05             # RLL_RATE_I
    rll_rate_imax: float = 0.3           # RLL_RATE_IMAX
    rll_rate_max_dps: float = 90.0       # RLL_RATE_MAX
    # --- pitch loop ---
    ptch_tconst_s: float = 0.5           # PTCH2SRV_TCONST
    ptch_rate_ff: float = 0.25           # PTCH_RATE_FF
    ptch_rate_p: float = 0.1             # PTCH_RATE_P
    ptch_rate_i: float = 0.3             # PTCH_RATE_I
    ptch_rate_imax: float = 0.6          # PTCH_RATE_IMAX
    ptch_rate_max_dps: float = 60.0      # PTCH_RATE_MAX
    ptch_trim: float = 0.0               # (no ArduPlane name) Controls.pitch the pitch integrator starts from
    rll_trim: float = 0.0                # (no ArduPlane name) Controls.roll the roll integrator starts from

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"autopilot parameter {f.name} = {value!r} is not a finite number")
        for name, (lo, hi) in _SI_RANGES.items():
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise UserError(f"autopilot parameter {name} = {value!r} is out of range [{lo}, {hi}]")
        if not self.airspeed_min_mps < self.trim_airspeed_mps < self.airspeed_max_mps:
            raise UserError(
                f"autopilot parameters need airspeed_min_mps < trim_airspeed_mps < airspeed_max_mps, "
                f"got {self.airspeed_min_mps} / {self.trim_airspeed_mps} / {self.airspeed_max_mps}")
        if abs(self.wp_loiter_rad_m) < 1.0:
            raise UserError(f"autopilot parameter wp_loiter_rad_m = {self.wp_loiter_rad_m!r}: |radius| must be >= 1 m")
        if self.thr_min_pct >= self.thr_max_pct:
            raise UserError(f"autopilot parameters need thr_min_pct < thr_max_pct, got {self.thr_min_pct} / {self.thr_max_pct}")


# SI ranges checked on construction (field -> (lo, hi)).
_SI_RANGES = {
    "trim_airspeed_mps": (3.0, 60.0), "airspeed_min_mps": (3.0, 60.0), "airspeed_max_mps": (3.0, 80.0),
    "scaling_speed_mps": (3.0, 60.0), "min_groundspeed_mps": (0.0, 30.0),
    "bank_limit_deg": (10.0, 65.0), "pitch_max_deg": (0.0, 45.0), "pitch_min_deg": (-45.0, 0.0),
    "navl1_period_s": (1.0, 60.0), "navl1_damping": (0.6, 1.0),
    "wp_radius_m": (1.0, 1000.0), "wp_loiter_rad_m": (-5000.0, 5000.0), "rtl_radius_m": (-5000.0, 5000.0),
    "alt_hold_rtl_m": (-1.0, 10000.0),
    "thr_min_pct": (0.0, 100.0), "thr_max_pct": (0.0, 100.0), "trim_throttle_pct": (0.0, 100.0),
    "thr_slewrate_pct": (1.0, 1000.0),
    "tecs_time_const_s": (1.0, 20.0), "tecs_thr_damp": (0.0, 5.0), "tecs_ptch_damp": (0.0, 5.0),
    "tecs_integ_gain": (0.0, 2.0), "tecs_climb_max_mps": (0.1, 20.0), "tecs_sink_min_mps": (0.1, 10.0),
    "tecs_sink_max_mps": (0.1, 20.0), "tecs_spd_weight": (0.0, 2.0), "tecs_rll2thr": (0.0, 100.0),
    "rll_tconst_s": (0.05, 2.0), "rll_rate_ff": (0.0, 5.0), "rll_rate_p": (0.0, 5.0), "rll_rate_i": (0.0, 5.0),
    "rll_rate_imax": (0.0, 1.0), "rll_rate_max_dps": (1.0, 720.0),
    "ptch_tconst_s": (0.05, 2.0), "ptch_rate_ff": (0.0, 5.0), "ptch_rate_p": (0.0, 5.0), "ptch_rate_i": (0.0, 5.0),
    "ptch_rate_imax": (0.0, 1.0), "ptch_rate_max_dps": (1.0, 720.0), "ptch_trim": (-1.0, 1.0),
    "rll_trim": (-1.0, 1.0),
}

# ArduPlane name -> (field, scale): ArduPlane value = field value * scale.
PARAM_TABLE: dict[str, tuple[str, float]] = {
    "TRIM_ARSPD_CM": ("trim_airspeed_mps", 100.0),
    "ARSPD_FBW_MIN": ("airspeed_min_mps", 1.0),
    "ARSPD_FBW_MAX": ("airspeed_max_mps", 1.0),
    "SCALING_SPEED": ("scaling_speed_mps", 1.0),
    "MIN_GNDSPD_CM": ("min_groundspeed_mps", 100.0),
    "LIM_ROLL_CD": ("bank_limit_deg", 100.0),
    "LIM_PITCH_MAX": ("pitch_max_deg", 100.0),
    "LIM_PITCH_MIN": ("pitch_min_deg", 100.0),
    "NAVL1_PERIOD": ("navl1_period_s", 1.0),
    "NAVL1_DAMPING": ("navl1_damping", 1.0),
    "WP_RADIUS": ("wp_radius_m", 1.0),
    "WP_LOITER_RAD": ("wp_loiter_rad_m", 1.0),
    "RTL_RADIUS": ("rtl_radius_m", 1.0),
    "ALT_HOLD_RTL": ("alt_hold_rtl_m", 100.0),
    "THR_MIN": ("thr_min_pct", 1.0),
    "THR_MAX": ("thr_max_pct", 1.0),
    "TRIM_THROTTLE": ("trim_throttle_pct", 1.0),
    "THR_SLEWRATE": ("thr_slewrate_pct", 1.0),
    "TECS_TIME_CONST": ("tecs_time_const_s", 1.0),
    "TECS_THR_DAMP": ("tecs_thr_damp", 1.0),
    "TECS_PTCH_DAMP": ("tecs_ptch_damp", 1.0),
    "TECS_INTEG_GAIN": ("tecs_integ_gain", 1.0),
    "TECS_CLMB_MAX": ("tecs_climb_max_mps", 1.0),
    "TECS_SINK_MIN": ("tecs_sink_min_mps", 1.0),
    "TECS_SINK_MAX": ("tecs_sink_max_mps", 1.0),
    "TECS_SPDWEIGHT": ("tecs_spd_weight", 1.0),
    "TECS_RLL2THR": ("tecs_rll2thr", 1.0),
    "RLL2SRV_TCONST": ("rll_tconst_s", 1.0),
    "RLL_RATE_FF": ("rll_rate_ff", 1.0),
    "RLL_RATE_P": ("rll_rate_p", 1.0),
    "RLL_RATE_I": ("rll_rate_i", 1.0),
    "RLL_RATE_IMAX": ("rll_rate_imax", 1.0),
    "RLL_RATE_MAX": ("rll_rate_max_dps", 1.0),
    "PTCH2SRV_TCONST": ("ptch_tconst_s", 1.0),
    "PTCH_RATE_FF": ("ptch_rate_ff", 1.0),
    "PTCH_RATE_P": ("ptch_rate_p", 1.0),
    "PTCH_RATE_I": ("ptch_rate_i", 1.0),
    "PTCH_RATE_IMAX": ("ptch_rate_imax", 1.0),
    "PTCH_RATE_MAX": ("ptch_rate_max_dps", 1.0),
}


def get_param(params: AutopilotParams, name: str) -> float:
    """ArduPlane-unit value of parameter `name`; UserError if we do not honour it."""
    try:
        field, scale = PARAM_TABLE[name]
    except KeyError:
        raise UserError(f"unknown autopilot parameter {name!r}") from None
    return float(getattr(params, field)) * scale


def set_param(params: AutopilotParams, name: str, value: float) -> AutopilotParams:
    """A copy of `params` with ArduPlane parameter `name` set to `value` (ArduPlane units)."""
    try:
        field, scale = PARAM_TABLE[name]
    except KeyError:
        raise UserError(f"unknown autopilot parameter {name!r}") from None
    value = finite(f"autopilot parameter {name}", value)
    try:
        return dataclasses.replace(params, **{field: value / scale})
    except UserError as exc:
        raise UserError(f"autopilot parameter {name} = {value!r} rejected: {exc}") from None
