"""Sensor models for the HIL bridges: IMU, barometer, pitot, magnetometer, GPS.

Pure functions turn an `AirframeState` into ideal readings (the physics);
`SensorSuite` adds noise, biases and the GPS's slow error from a seeded
`numpy.random.Generator` (the instrument). ArduPilot's JSON backend takes the
ideal state (SITL adds its own sensor noise from its SIM_* parameters); PX4's
simulator API takes the noisy readings, as a real board would deliver them.

Frames and units: body FRD, NED, SI. MAVLink's own units (hPa, gauss, degE7,
cm/s) are applied in the bridges, at the wire.

Noise defaults follow what PX4's estimators need to initialise (noise-free
magnetometers are never fused, noise-free accelerometers give a degenerate
bias estimate) and typical MEMS parts (ICM-20602-class IMU, MS5611 barometer,
a u-blox M8 GPS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.bridges import geomag
from cosim.sim.flight.atmosphere import G0_MPS2, pressure_altitude_m


# --- pure physics -------------------------------------------------------------------------

def rotation_body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Direction-cosine matrix R (3, 3) with v_ned = R @ v_body (3-2-1 Euler angles)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """Body-to-NED rotation as a unit quaternion (w, x, y, z), the MAVLink / ArduPilot order."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def differential_pressure_pa(air_density_kgpm3: float, airspeed_mps: float) -> float:
    """Pitot dynamic pressure q = rho V^2 / 2 (incompressible; Mach < 0.1 here)."""
    return 0.5 * air_density_kgpm3 * airspeed_mps * airspeed_mps


def specific_force_at_rest(roll_rad: float, pitch_rad: float, yaw_rad: float, g_mps2: float = G0_MPS2) -> np.ndarray:
    """What an accelerometer at rest reads, body FRD, m/s^2, shape (3,): f = a - g = R^T (0, 0, -g).

    Level: (0, 0, -g). Used for the ground-hold state before launch.
    """
    return rotation_body_to_ned(roll_rad, pitch_rad, yaw_rad).T @ np.array([0.0, 0.0, -g_mps2])


def field_body(field_ned, roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotate an earth-frame vector (3,) (NED) into body FRD: v_body = R^T v_ned."""
    return rotation_body_to_ned(roll_rad, pitch_rad, yaw_rad).T @ np.asarray(field_ned, float)


def ned_to_body(v_ned, roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """R^T v for one vector, in plain floats: the same maths as field_body() at a third of
    the cost of building a numpy matrix (it runs every HIL frame)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    n, e, d = v_ned
    # rows of R^T = columns of R (rotation_body_to_ned)
    x = cp * cy * n + cp * sy * e - sp * d
    y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return x, y, z


def earth_yaw_rate_radps(p_radps: float, q_radps: float, r_radps: float, roll_rad: float, pitch_rad: float) -> float:
    """Heading rate from body rates (Euler kinematics): psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)."""
    return (q_radps * math.sin(roll_rad) + r_radps * math.cos(roll_rad)) / math.cos(pitch_rad)


# --- instruments --------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorConfig:
    """Noise (1-sigma per sample) and rates. Defaults: typical small-UAV parts (see module doc)."""

    accel_noise_mps2: float = 0.05
    accel_bias_mps2: float = 0.02  # turn-on bias, drawn once per run
    gyro_noise_radps: float = 0.003
    gyro_bias_radps: float = 0.001
    baro_noise_pa: float = 1.2  # about 0.1 m
    diff_pressure_noise_pa: float = 0.5
    mag_noise_gauss: float = 0.005
    gps_rate_hz: float = 5.0
    gps_sigma_m: float = 2.5  # horizontal; the slow (Gauss-Markov) error of a code-phase fix
    gps_vertical_factor: float = 1.5
    gps_correlation_s: float = 60.0
    gps_vel_noise_mps: float = 0.1
    gps_satellites: int = 12
    decimal_year: float = 2025.0  # for the field model; explicit, never the wall clock


@dataclass(frozen=True, slots=True)
class ImuReading:
    accel_body_mps2: tuple[float, float, float]  # specific force, FRD
    gyro_radps: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class AirDataReading:
    abs_pressure_pa: float
    diff_pressure_pa: float
    pressure_alt_m: float  # ISA pressure altitude, m above MSL
    temperature_degc: float


@dataclass(frozen=True, slots=True)
class GpsFix:
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_mps: tuple[float, float, float]
    groundspeed_mps: float
    cog_rad: float  # course over ground, [0, 2 pi)
    eph_m: float
    epv_m: float
    satellites: int


class SensorSuite:
    """Noisy instruments at one place. Thin state: biases, the GPS error process, the field.

    `field_ned_gauss` is the geomagnetic field at the scenario origin (NED, gauss); it
    changes by under 0.1 deg of declination across a 20 km area, so one value serves a run.
    """

    def __init__(self, origin, config: SensorConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        c = config
        self.field_ned_gauss = geomag.field_ned_nt(origin.lat_deg, origin.lon_deg, origin.alt_m, c.decimal_year) * 1e-5
        self._field = tuple(float(v) for v in self.field_ned_gauss)
        self.accel_bias = rng.normal(0.0, c.accel_bias_mps2, 3)
        self.gyro_bias = rng.normal(0.0, c.gyro_bias_radps, 3)
        self._gps_err_ne = rng.normal(0.0, c.gps_sigma_m, 2)
        self._gps_err_d = rng.normal(0.0, c.gps_sigma_m * c.gps_vertical_factor)
        self._gps_t_s: float | None = None

    @property
    def declination_deg(self) -> float:
        return geomag.declination_deg(self.field_ned_gauss)

    def imu(self, state) -> ImuReading:
        c = self.config
        n = self.rng.normal(0.0, 1.0, 6)
        a = np.asarray(state.accel_body_mps2) + self.accel_bias + c.accel_noise_mps2 * n[:3]
        w = np.array([state.p_radps, state.q_radps, state.r_radps]) + self.gyro_bias + c.gyro_noise_radps * n[3:]
        return ImuReading((float(a[0]), float(a[1]), float(a[2])), (float(w[0]), float(w[1]), float(w[2])))

    def mag_gauss(self, state) -> tuple[float, float, float]:
        m = field_body(self.field_ned_gauss, state.roll_rad, state.pitch_rad, state.yaw_rad)
        m = m + self.config.mag_noise_gauss * self.rng.normal(0.0, 1.0, 3)
        return float(m[0]), float(m[1]), float(m[2])

    def air_data(self, state) -> AirDataReading:
        c = self.config
        n = self.rng.normal(0.0, 1.0, 2)
        p = state.pressure_pa + c.baro_noise_pa * n[0]
        q = differential_pressure_pa(state.air_density_kgpm3, state.airspeed_mps) + c.diff_pressure_noise_pa * n[1]
        return AirDataReading(p, q, pressure_altitude_m(p), state.temperature_k - 273.15)

    def frame(self, state) -> tuple[ImuReading, tuple[float, float, float], AirDataReading]:
        """IMU, magnetometer (gauss) and air data for one HIL frame from one draw of 11 normals
        (the per-frame path of the PX4 bridge; same models as imu(), mag_gauss(), air_data())."""
        c = self.config
        w = self.rng.standard_normal(11).tolist()
        ab, gb = self.accel_bias, self.gyro_bias
        ax, ay, az = state.accel_body_mps2
        na, ng, nm = c.accel_noise_mps2, c.gyro_noise_radps, c.mag_noise_gauss
        imu = ImuReading((ax + ab[0] + na * w[0], ay + ab[1] + na * w[1], az + ab[2] + na * w[2]),
                         (state.p_radps + gb[0] + ng * w[3], state.q_radps + gb[1] + ng * w[4],
                          state.r_radps + gb[2] + ng * w[5]))
        mx, my, mz = ned_to_body(self._field, state.roll_rad, state.pitch_rad, state.yaw_rad)
        mag = (mx + nm * w[6], my + nm * w[7], mz + nm * w[8])
        p = state.pressure_pa + c.baro_noise_pa * w[9]
        q = differential_pressure_pa(state.air_density_kgpm3, state.airspeed_mps) + c.diff_pressure_noise_pa * w[10]
        return imu, mag, AirDataReading(p, q, pressure_altitude_m(p), state.temperature_k - 273.15)

    def gps(self, state, t_s: float) -> GpsFix:
        """A fix at time t_s. The position error is first-order Gauss-Markov with time constant
        gps_correlation_s (e_k+1 = a e_k + sqrt(1 - a^2) sigma w), so a loiter sees a slowly
        wandering offset as with a real receiver, not white noise."""
        c = self.config
        if self._gps_t_s is not None:
            a = math.exp(-max(t_s - self._gps_t_s, 0.0) / c.gps_correlation_s)
            s = math.sqrt(max(1.0 - a * a, 0.0))
            self._gps_err_ne = a * self._gps_err_ne + s * self.rng.normal(0.0, c.gps_sigma_m, 2)
            self._gps_err_d = a * self._gps_err_d + s * self.rng.normal(0.0, c.gps_sigma_m * c.gps_vertical_factor)
        self._gps_t_s = t_s
        # Offset in metres -> degrees on the local sphere (errors of metres; flat is exact enough).
        lat = state.lat_deg + math.degrees(self._gps_err_ne[0] / 6378137.0)
        lon = state.lon_deg + math.degrees(self._gps_err_ne[1] / (6378137.0 * math.cos(math.radians(state.lat_deg))))
        v = np.asarray(state.vel_ned_mps) + c.gps_vel_noise_mps * self.rng.normal(0.0, 1.0, 3)
        gs = math.hypot(v[0], v[1])
        cog = math.atan2(v[1], v[0]) % (2.0 * math.pi)
        return GpsFix(lat, lon, state.alt_m - self._gps_err_d, (float(v[0]), float(v[1]), float(v[2])), gs, cog,
                      c.gps_sigma_m, c.gps_sigma_m * c.gps_vertical_factor, c.gps_satellites)
