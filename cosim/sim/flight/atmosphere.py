"""Wind, turbulence and gust helpers for the JSBSim airframe (pure functions).

Directions are meteorological: `from_deg` is where the wind comes from,
clockwise from north; the NED wind vector points where it blows to.

Turbulence levels follow MIL-F-8785C's low-altitude Dryden model as JSBSim
implements it (atmosphere/turb-type 3): below 1000 ft the intensity is set by
the wind speed at 20 ft, W20 = 15 / 30 / 45 kt for light / moderate / severe
(MIL-F-8785C, fig. 10 and sec. 3.7.2.1); above 2000 ft by the
probability-of-exceedance index (JSBSim's `milspec/severity`, 3 / 4 / 6 for
the same levels); JSBSim blends the two in between.

JSBSim picks the regime by its altitude above sea level (FGWinds::Run calls
Turbulence(in.AltitudeASL)), not above the ground; the airframe therefore puts
JSBSim's sea level at the site's ground (airframe.py, "Datum"), with the
atmosphere of `lowered_datum_atmosphere`, so a flight 80 m above a 400 m site gets
the low-altitude law, as at sea level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.errors import UserError
from cosim.sim.flight.units import FT_M, KT_MPS

G0_MPS2 = 9.80665  # standard gravity
# ISA troposphere (ICAO Doc 7488): sea-level pressure/temperature, lapse rate, gas constant.
P0_PA = 101325.0
T0_K = 288.15
LAPSE_KPM = 0.0065
R_AIR = 287.05287
EARTH_RADIUS_GEOPOTENTIAL_M = 6356766.0  # the ISA's geopotential-altitude radius
_ISA_EXP = R_AIR * LAPSE_KPM / G0_MPS2  # 0.190263
TURB_TYPE_MILSPEC = 3  # JSBSim ttMilspec: Dryden spectra, MIL-F-8785C

# level -> (W20 kt, probability-of-exceedance index)
TURBULENCE_LEVELS = {
    "none": (0.0, 0),
    "light": (15.0, 3),
    "moderate": (30.0, 4),
    "severe": (45.0, 6),
}
_SEVERITY_W20_KT = {0: 0.0, 1: 5.0, 2: 10.0, 3: 15.0, 4: 30.0, 5: 37.5, 6: 45.0, 7: 60.0}


def wind_ned_mps(speed_mps: float, from_deg: float) -> tuple[float, float, float]:
    """Horizontal wind blowing from from_deg at speed_mps -> (north, east, down) m/s."""
    a = math.radians(from_deg)
    return (-speed_mps * math.cos(a), -speed_mps * math.sin(a), 0.0)


def turbulence_settings(turbulence: str | int) -> tuple[int, float, int]:
    """Level name or severity index 0..7 -> (JSBSim turb-type, W20 in ft/s, severity index).

    An integer is the MIL-F-8785C probability-of-exceedance index (0 = none,
    3 light, 4 moderate, 6 severe, 7 extreme), with W20 taken from the same scale.
    """
    if isinstance(turbulence, bool):
        raise UserError(f"turbulence must be one of {sorted(TURBULENCE_LEVELS)} or 0..7, got {turbulence!r}")
    if isinstance(turbulence, str):
        key = turbulence.strip().lower()
        if key not in TURBULENCE_LEVELS:
            raise UserError(f"turbulence {turbulence!r} is not one of {', '.join(TURBULENCE_LEVELS)}")
        w20_kt, sev = TURBULENCE_LEVELS[key]
    elif isinstance(turbulence, int):
        if not 0 <= turbulence <= 7:
            raise UserError(f"turbulence severity {turbulence!r} is outside 0..7")
        sev = turbulence
        w20_kt = _SEVERITY_W20_KT[sev]
    else:
        raise UserError(f"turbulence must be a level name or an integer 0..7, got {turbulence!r}")
    if sev == 0:
        return (0, 0.0, 0)
    return (TURB_TYPE_MILSPEC, w20_kt * KT_MPS / FT_M, sev)


@dataclass(frozen=True, slots=True)
class GustProfile:
    """Discrete 1 - cos gust: v(t) = A/2 (1 - cos(2 pi (t - t0) / T)) for t0 <= t <= t0 + T.

    The shape of MIL-F-8785C sec. 3.7.3 (full-wavelength form); it blows from
    from_deg, horizontally, peaking at amplitude_mps halfway through.
    """

    t_start_s: float
    duration_s: float
    amplitude_mps: float
    from_deg: float

    def __post_init__(self):
        for name in ("t_start_s", "duration_s", "amplitude_mps", "from_deg"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"gust {name} must be finite, got {getattr(self, name)!r}")
        if self.duration_s <= 0.0:
            raise UserError(f"gust duration_s must be > 0, got {self.duration_s!r}")
        if abs(self.amplitude_mps) > 25.0:
            raise UserError(f"gust amplitude {self.amplitude_mps!r} m/s is above 25 m/s")

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def speed_mps(self, t_s: float) -> float:
        """Gust speed at time t_s (0 outside the gust)."""
        if t_s < self.t_start_s or t_s > self.t_end_s:
            return 0.0
        return 0.5 * self.amplitude_mps * (1.0 - math.cos(2.0 * math.pi * (t_s - self.t_start_s) / self.duration_s))

    def ned_mps(self, t_s: float) -> tuple[float, float, float]:
        return wind_ned_mps(self.speed_mps(t_s), self.from_deg)


def geopotential_m(alt_msl_m: float) -> float:
    """Geopotential altitude of a geometric altitude above mean sea level."""
    return EARTH_RADIUS_GEOPOTENTIAL_M * alt_msl_m / (EARTH_RADIUS_GEOPOTENTIAL_M + alt_msl_m)


def isa_pressure_pa(alt_msl_m: float) -> float:
    """ISA static pressure at a geometric altitude above mean sea level (troposphere, < 11 km)."""
    return P0_PA * (1.0 - LAPSE_KPM * geopotential_m(alt_msl_m) / T0_K) ** (1.0 / _ISA_EXP)


def isa_temperature_k(alt_msl_m: float) -> float:
    return T0_K - LAPSE_KPM * geopotential_m(alt_msl_m)


def pressure_altitude_m(pressure_pa: float) -> float:
    """Geometric altitude (m above MSL) at which the ISA has `pressure_pa`: inverse of isa_pressure_pa.

    H = T0/L * (1 - (p/p0)^(R L / g0)) is geopotential (the barometric formula);
    h = r0 H / (r0 - H) converts to geometric (3.6 cm at 480 m, so it matters for
    nothing here, but it keeps the round trip exact).
    """
    hp = T0_K / LAPSE_KPM * (1.0 - (pressure_pa / P0_PA) ** _ISA_EXP)
    return EARTH_RADIUS_GEOPOTENTIAL_M * hp / (EARTH_RADIUS_GEOPOTENTIAL_M - hp)


def lowered_datum_atmosphere(datum_m: float) -> tuple[float, float]:
    """(sea-level pressure Pa, temperature bias K) that make JSBSim's atmosphere, with its
    sea level put `datum_m` above the real one, read as the real ISA above that height.

    The airframe flies JSBSim with sea level at the site's ground (see airframe.py:
    JSBSim's Dryden model picks its law by altitude above sea level). JSBSim lapses
    pressure with the biased temperature, so the real ISA's pressure and temperature at
    the datum, as its sea-level values, reproduce it at every height (measured: within
    0.3 Pa and 1e-4 K from 0 to 200 m above a 400 m site).
    """
    return isa_pressure_pa(datum_m), isa_temperature_k(datum_m) - T0_K
