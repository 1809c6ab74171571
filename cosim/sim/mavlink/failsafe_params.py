"""The failsafe and fence parameters of the simulated ArduPlane, by their ArduPlane names.

Served beside the autopilot's tuning (`autopilot.params`) by the parameter
protocol, so a user sets them as on the real aircraft (PARAM_SET from MAVProxy,
QGC or the onboard side). Defaults are ArduPlane's (ArduPlane/Parameters.cpp,
AP_BattMonitor_Params.cpp, AC_Fence.cpp), which leave every failsafe action off:
a default flight is the same flight with or without this module. Values are in
ArduPlane units (seconds, volts, mAh, metres); a value outside what ArduPlane
accepts, or an action this aircraft cannot take (a parachute, FBWB, terminate,
a VTOL landing), is refused with a UserError naming the parameter and the values
it takes, and the parameter keeps its value.

FS_SHORT_TIMEOUT is the name ArduPlane 4.4 and earlier gave the short-failsafe
delay (now RC_FS_TIMEOUT): in ArduPlane the short stage follows the loss of the
RC link, which this aircraft does not have; its control link is MAVLink, so here
the short stage follows the loss of the GCS / companion heartbeat (failsafe.py).
"""

from __future__ import annotations

from cosim.checks import finite
from cosim.errors import UserError

# Accepted values: a tuple of allowed numbers, or (lo, hi) as a closed range marked "range".
_CHOICES = "choices"
_RANGE = "range"

# name -> (default, kind, allowed, what it means); ArduPlane units.
FAILSAFE_PARAMS: dict[str, tuple[float, str, tuple, str]] = {
    "FS_GCS_ENABL": (0, _CHOICES, (0, 1, 2, 3), "0 off, 1 heartbeat, 2 heartbeat (RSSI not modelled), 3 heartbeat in AUTO"),
    "FS_SHORT_ACTN": (0, _CHOICES, (0, 1, 2, 3), "0 CIRCLE / no change in AUTO, GUIDED, LOITER; 1 CIRCLE; 2 FBWA; 3 off"),
    "FS_SHORT_TIMEOUT": (1.5, _RANGE, (1.0, 100.0), "s without a heartbeat before the short action"),
    "FS_LONG_ACTN": (0, _CHOICES, (0, 1, 2, 4, 5), "0 continue, 1 RTL, 2 glide (FBWA), 4 AUTO, 5 AUTOLAND (-> RTL)"),
    "FS_LONG_TIMEOUT": (5.0, _RANGE, (1.0, 300.0), "s without a heartbeat (or GPS) before the long action"),
    "BATT_CAPACITY": (0, _RANGE, (0.0, 1.0e6), "mAh of the pack (0: the simulated pack's own)"),
    "BATT_LOW_VOLT": (0, _RANGE, (0.0, 100.0), "V below which (for BATT_LOW_TIMER) the battery is low; 0 off"),
    "BATT_LOW_MAH": (0, _RANGE, (0.0, 1.0e6), "mAh remaining below which the battery is low; 0 off"),
    "BATT_CRT_VOLT": (0, _RANGE, (0.0, 100.0), "V below which (for BATT_LOW_TIMER) the battery is critical; 0 off"),
    "BATT_CRT_MAH": (0, _RANGE, (0.0, 1.0e6), "mAh remaining below which the battery is critical; 0 off"),
    "BATT_FS_LOW_ACT": (0, _CHOICES, (0, 1, 2, 7), "0 warn, 1 RTL, 2 land (no landing sequence: RTL), 7 AUTOLAND (-> RTL)"),
    "BATT_FS_CRT_ACT": (0, _CHOICES, (0, 1, 2, 7), "as BATT_FS_LOW_ACT"),
    "BATT_LOW_TIMER": (10, _RANGE, (0.0, 120.0), "s a voltage must stay below its level; 0 never"),
    "BATT_FS_VOLTSRC": (0, _CHOICES, (0, 1), "0 raw voltage, 1 sag-compensated (resting) voltage"),
    "FENCE_ENABLE": (0, _CHOICES, (0, 1), "0 off, 1 on"),
    "FENCE_TYPE": (4, _RANGE, (0.0, 15.0), "bitmask: 1 max alt, 2 circle about home, 4 polygons / circles, 8 min alt"),
    "FENCE_ACTION": (1, _CHOICES, (0, 1, 6, 7, 8), "0 report, 1 RTL, 6 GUIDED to the return point, 7 as 6, 8 AUTOLAND (-> RTL)"),
    "FENCE_ALT_MAX": (100.0, _RANGE, (10.0, 1000.0), "m above home"),
    "FENCE_ALT_MIN": (-10.0, _RANGE, (-100.0, 100.0), "m above home"),
    "FENCE_RADIUS": (300.0, _RANGE, (30.0, 10000.0), "m from home (circle fence)"),
    "FENCE_MARGIN": (2.0, _RANGE, (1.0, 10.0), "m the autopilot keeps from the fence"),
}


class FailsafeParams:
    """The values now in force, by ArduPlane name (the same get / set interface as ParamView)."""

    def __init__(self, **overrides: float):
        self._values = {name: float(spec[0]) for name, spec in FAILSAFE_PARAMS.items()}
        self.version = 0  # counts the values set: a reader may cache what it derived from them
        for name, value in overrides.items():
            self.set(name, value)

    def names(self) -> list[str]:
        return list(FAILSAFE_PARAMS)

    def __contains__(self, name: str) -> bool:
        return name in FAILSAFE_PARAMS

    def __len__(self) -> int:
        return len(FAILSAFE_PARAMS)

    def __getitem__(self, name: str) -> float:
        try:
            return self._values[name]
        except KeyError:
            raise UserError(f"unknown failsafe parameter {name!r}") from None

    def __setitem__(self, name: str, value: float) -> None:
        self.set(name, value)

    def get(self, name: str, default: float | None = None) -> float | None:
        return self._values.get(name, default)

    def set(self, name: str, value: float) -> float:
        """Set and return the value now in force; UserError (value unchanged) if refused."""
        if name not in FAILSAFE_PARAMS:
            raise UserError(f"unknown failsafe parameter {name!r}")
        _, kind, allowed, meaning = FAILSAFE_PARAMS[name]
        v = finite(name, value)
        if kind == _CHOICES and v not in allowed:
            raise UserError(f"{name} = {v:g} not supported ({meaning})")
        if kind == _RANGE and not allowed[0] <= v <= allowed[1]:
            raise UserError(f"{name} = {v:g} outside {allowed[0]:g}..{allowed[1]:g}")
        self._values[name] = v
        self.version += 1
        return v

    def items(self) -> list[tuple[str, float]]:
        return list(self._values.items())
