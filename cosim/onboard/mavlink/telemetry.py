"""Typed telemetry events decoded from MAVLink messages.

Every event is a small frozen dataclass with SI units in its field names and a
`t_s` stamp on the *vehicle's* clock (seconds since the autopilot booted, from
`time_boot_ms` where the message carries it; otherwise the latest vehicle time
the link has seen). The onboard code never looks at a wall clock, so it cannot
tell a lock-stepped simulation from a real flight.

`decode(msg, t_now_s)` is a pure function: one pymavlink message in, one event
(or None for messages we do not surface) out. The scaled integers of MAVLink
(1e7 degrees, mm, cm/s, centidegrees, mV, cA) are converted here and only here.

Battery values a MAVLink field marks unknown (-1, UINT16_MAX) become None. So
do values our aircraft cannot have: a negative current (charging: nothing on a
flying wing with one pack charges it), negative charge or energy consumed, a
pack voltage above `MAX_PACK_VOLTAGE_V`, a remaining percentage outside 0-100
(0 V is read as no monitor, unknown and not counted). PX4's own battery simulator, when our battery does not reach it,
reports -100 cA and -273 mAh: read as numbers, the mission's power would be
negative and its reserve rule could never fire. Each such value is listed in
the event's `impossible` as (MAVLink field, reason), and the link counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Plane custom-mode numbers (ArduPlane `Mode::Number`), the names used across cosim.
ARDUPLANE_MODES: dict[int, str] = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 16: "INITIALISING",
}

# PX4 packs its mode as custom_mode = main_mode << 16 | sub_mode << 24
# (px4_custom_mode.h). Main modes and the AUTO sub-modes we use:
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_mode_name(custom_mode: int) -> str:
    """PX4 custom_mode -> e.g. 'AUTO.LOITER', 'POSCTL'."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    main_name = next((k for k, v in PX4_MAIN.items() if v == main), f"MAIN{main}")
    if main_name == "AUTO":
        sub_name = next((k for k, v in PX4_AUTO_SUB.items() if v == sub), f"SUB{sub}")
        return f"AUTO.{sub_name}"
    return main_name


def mode_name(custom_mode: int, flavour: str) -> str:
    """Human name of a HEARTBEAT.custom_mode for 'ardupilot' or 'px4'."""
    if flavour == "px4":
        return px4_mode_name(custom_mode)
    return ARDUPLANE_MODES.get(custom_mode, f"MODE{custom_mode}")


@dataclass(frozen=True, slots=True)
class Heartbeat:
    t_s: float
    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    armed: bool


@dataclass(frozen=True, slots=True)
class ModeChange:
    t_s: float
    custom_mode: int
    mode: str            # e.g. 'GUIDED' (ArduPilot) or 'AUTO.LOITER' (PX4)
    previous: str | None


@dataclass(frozen=True, slots=True)
class Position:
    """GLOBAL_POSITION_INT: the autopilot's fused (EKF) position."""
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float                       # above mean sea level
    relative_alt_m: float              # above home
    vel_ned_mps: tuple[float, float, float]
    heading_deg: float | None          # None when the autopilot does not know it


@dataclass(frozen=True, slots=True)
class GpsRaw:
    """GPS_RAW_INT: one raw receiver fix."""
    t_s: float
    fix_type: int                      # GPS_FIX_TYPE: 3 = 3D fix
    lat_deg: float
    lon_deg: float
    alt_m: float                       # above mean sea level
    eph: float | None                  # horizontal dilution (HDOP), None if unknown
    epv: float | None
    groundspeed_mps: float | None
    course_deg: float | None
    satellites: int | None
    h_acc_m: float | None              # 1-sigma horizontal accuracy, None if not given
    v_acc_m: float | None


@dataclass(frozen=True, slots=True)
class Attitude:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_radps: float
    pitchspeed_radps: float
    yawspeed_radps: float


@dataclass(frozen=True, slots=True)
class VfrHud:
    t_s: float
    airspeed_mps: float
    groundspeed_mps: float
    heading_deg: float
    throttle_pct: float
    alt_m: float
    climb_mps: float


@dataclass(frozen=True, slots=True)
class Battery:
    """SYS_STATUS / BATTERY_STATUS. None: unknown (the field's sentinel) or impossible (see `impossible`)."""
    t_s: float
    source: str                        # 'SYS_STATUS' or 'BATTERY_STATUS'
    voltage_v: float | None
    current_a: float | None            # discharge current, >= 0
    remaining_pct: float | None        # 0..100
    consumed_mah: float | None         # BATTERY_STATUS only, >= 0
    energy_consumed_j: float | None    # BATTERY_STATUS only, >= 0
    impossible: tuple[tuple[str, str], ...] = ()  # (MAVLink field, reason) of values read as None


@dataclass(frozen=True, slots=True)
class Wind:
    """WIND (ArduPilot) or WIND_COV (common; PX4 sends it)."""
    t_s: float
    from_deg: float                    # direction the wind comes FROM, 0 = north, clockwise
    speed_mps: float                   # horizontal
    speed_z_mps: float | None          # vertical component, down positive (NED); None: unknown
    source: str = "WIND"               # 'WIND' or 'WIND_COV'


@dataclass(frozen=True, slots=True)
class SystemTime:
    t_s: float
    time_unix_usec: int


@dataclass(frozen=True, slots=True)
class CommandAck:
    t_s: float
    command: int
    result: int                        # MAV_RESULT
    result_name: str


@dataclass(frozen=True, slots=True)
class MissionProgress:
    t_s: float
    seq: int
    reached: bool                      # True: MISSION_ITEM_REACHED; False: MISSION_CURRENT
    total: int | None                  # items the vehicle holds (None: not said; PX4 sends UINT16_MAX for none)
    state: int | None = None           # MISSION_CURRENT.mission_state (MAVLink 2 extension), None: not sent / UNKNOWN

    @property
    def no_mission(self) -> bool:
        """The vehicle says it holds no mission it would fly (MISSION_STATE_NO_MISSION). PX4 says so
        for a mission it took (MISSION_ACK ACCEPTED) and then found infeasible: its navigator's
        `mission_result.valid` is false."""
        return self.state == MISSION_STATE_NO_MISSION


@dataclass(frozen=True, slots=True)
class StatusText:
    t_s: float
    severity: int
    text: str

    @property
    def rejects_mission(self) -> bool:
        """The text says the vehicle will not fly its mission (see `mission_rejection`)."""
        return mission_rejection(self.text)


@dataclass(frozen=True, slots=True)
class VehicleRestart:
    """The vehicle's boot clock went back: it restarted (made by the link, not decoded from one message).
    `t_s` is on the link's continuous vehicle clock (see `Link`), the boot times are the vehicle's own."""
    t_s: float
    previous_boot_s: float             # the highest time_boot_ms seen before, s
    boot_s: float                      # the time_boot_ms that went back, s


@dataclass(frozen=True, slots=True)
class ParamValue:
    t_s: float
    name: str
    value: float
    index: int
    count: int


TelemetryEvent = (Heartbeat | ModeChange | Position | GpsRaw | Attitude | VfrHud | Battery | Wind
                  | SystemTime | CommandAck | MissionProgress | StatusText | ParamValue | VehicleRestart)

MISSION_STATE_NAMES = {0: "UNKNOWN", 1: "NO_MISSION", 2: "NOT_STARTED", 3: "ACTIVE", 4: "PAUSED", 5: "COMPLETE"}
MISSION_STATE_NO_MISSION = 1  # MAVLink MISSION_STATE
# STATUSTEXT phrases of a vehicle refusing to fly the mission it holds (lower case). PX4's navigator:
# "Mission rejected: Landing waypoint/pattern required", "... Takeoff waypoint required", ...
# (FeasibilityChecker.cpp), "Geofence violation for waypoint 3" (mission_feasibility_checker.cpp).
MISSION_REJECTION_PHRASES = ("mission rejected", "mission invalid", "geofence violation for waypoint")


def mission_rejection(text: str) -> bool:
    """Does a STATUSTEXT say the vehicle rejects its mission?"""
    low = text.lower()
    return any(phrase in low for phrase in MISSION_REJECTION_PHRASES)

MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                    4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}

_UNIX_EPOCH_THRESHOLD_US = 10**15  # a time_usec above this (~31 years) is UNIX time, not boot time


def message_time_s(msg, t_now_s: float, boot_offset_s: float = 0.0) -> float:
    """The vehicle time a message is stamped with: its time_boot_ms (+ `boot_offset_s`, the link's
    shift that keeps its clock running on across a vehicle restart), else `t_now_s`."""
    ms = getattr(msg, "time_boot_ms", None)
    if ms is not None:
        return ms / 1000.0 + boot_offset_s
    return t_now_s


def _opt(value, scale: float, invalid) -> float | None:
    return None if value == invalid else value * scale


def _usec_time_s(time_usec: int, t_now_s: float, boot_offset_s: float = 0.0) -> float:
    """A time_usec field on the vehicle clock: boot time (+ the link's offset); UNIX time or 0 -> `t_now_s`."""
    return t_now_s if time_usec > _UNIX_EPOCH_THRESHOLD_US or time_usec == 0 else time_usec * 1e-6 + boot_offset_s


# A pack above this is not on a small UAV (16S LiPo is 67 V full); MAVLink's fields would allow far more.
MAX_PACK_VOLTAGE_V = 70.0
_INT_UNKNOWN = -1        # current_battery, current_consumed, energy_consumed, battery_remaining
_UINT16_UNKNOWN = 65535  # voltage_battery, cell voltages


def _voltage(field: str, volts: float | None, impossible: list) -> float | None:
    """Pack voltage (V, or None if unknown) -> the same, or None if impossible."""
    if volts is None or volts <= 0.0:
        return None  # 0 V: what a vehicle with no battery monitor sends (ArduPilot's BATT_MONITOR 0), not a fault
    if volts > MAX_PACK_VOLTAGE_V:
        impossible.append((field, f"above {MAX_PACK_VOLTAGE_V:g} V"))
        return None
    return volts


def _non_negative(field: str, raw: int, scale: float, impossible: list, reason: str = "negative") -> float | None:
    """A field whose -1 means unknown and whose other negative values cannot happen."""
    if raw == _INT_UNKNOWN:
        return None
    if raw < 0:
        impossible.append((field, reason))
        return None
    return raw * scale


def _percent(field: str, raw: int, impossible: list) -> float | None:
    if raw == _INT_UNKNOWN:
        return None
    if not 0 <= raw <= 100:
        impossible.append((field, "outside 0-100 %"))
        return None
    return float(raw)


def _battery(msg, t_s: float) -> Battery:
    """SYS_STATUS or BATTERY_STATUS -> Battery, unknown and impossible values as None."""
    kind = msg.get_type()
    bad: list[tuple[str, str]] = []
    current = _non_negative(f"{kind}.current_battery", msg.current_battery, 0.01, bad, "negative (charging)")
    remaining = _percent(f"{kind}.battery_remaining", msg.battery_remaining, bad)
    if kind == "SYS_STATUS":
        mv = None if msg.voltage_battery == _UINT16_UNKNOWN else msg.voltage_battery
        voltage = _voltage("SYS_STATUS.voltage_battery", None if mv is None else mv * 1e-3, bad)
        return Battery(t_s, kind, voltage, current, remaining, None, None, tuple(bad))
    cells = [v for v in msg.voltages if v != _UINT16_UNKNOWN]
    voltage = _voltage("BATTERY_STATUS.voltages", sum(cells) * 1e-3 if cells else None, bad)
    consumed = _non_negative("BATTERY_STATUS.current_consumed", msg.current_consumed, 1.0, bad)
    energy = _non_negative("BATTERY_STATUS.energy_consumed", msg.energy_consumed, 100.0, bad)  # hJ -> J
    return Battery(t_s, kind, voltage, current, remaining, consumed, energy, tuple(bad))


def _wind_cov(msg, t_now_s: float, boot_offset_s: float) -> Wind | None:
    """WIND_COV: wind_x / wind_y are the velocity the air moves at (north, east; NED), i.e.
    towards where it blows; WIND's direction is where it comes FROM. NaN: unknown -> None."""
    north, east, down = msg.wind_x, msg.wind_y, msg.wind_z
    if not (math.isfinite(north) and math.isfinite(east)):
        return None
    from_deg = math.degrees(math.atan2(-east, -north)) % 360.0  # as ArduPilot computes WIND.direction
    return Wind(_usec_time_s(msg.time_usec, t_now_s, boot_offset_s), from_deg, math.hypot(north, east),
                down if math.isfinite(down) else None, "WIND_COV")


def decode(msg, t_now_s: float, boot_offset_s: float = 0.0) -> TelemetryEvent | None:
    """One pymavlink message -> a typed event, or None if it is not telemetry we surface.

    `t_now_s` is the latest vehicle time known, for messages without time_boot_ms;
    `boot_offset_s` is added to the vehicle's boot-time stamps (the link's, after a restart).
    HEARTBEAT is decoded to `Heartbeat` (mode changes are detected by the link,
    which knows the previous mode).
    """
    kind = msg.get_type()
    t_s = message_time_s(msg, t_now_s, boot_offset_s)
    if kind == "GLOBAL_POSITION_INT":
        return Position(t_s, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.relative_alt * 1e-3,
                        (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
                        None if msg.hdg == 65535 else msg.hdg * 0.01)
    if kind == "GPS_RAW_INT":
        # ArduPilot stamps GPS_RAW_INT with UNIX time; our simulator with boot time.
        t_gps = _usec_time_s(msg.time_usec, t_now_s, boot_offset_s)
        h_acc = getattr(msg, "h_acc", 0)
        v_acc = getattr(msg, "v_acc", 0)
        return GpsRaw(t_gps, msg.fix_type, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                      _opt(msg.eph, 0.01, 65535), _opt(msg.epv, 0.01, 65535),
                      _opt(msg.vel, 0.01, 65535), _opt(msg.cog, 0.01, 65535),
                      None if msg.satellites_visible == 255 else msg.satellites_visible,
                      h_acc * 1e-3 if h_acc else None, v_acc * 1e-3 if v_acc else None)
    if kind == "ATTITUDE":
        return Attitude(t_s, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if kind == "VFR_HUD":
        return VfrHud(t_s, msg.airspeed, msg.groundspeed, float(msg.heading), float(msg.throttle), msg.alt, msg.climb)
    if kind in ("SYS_STATUS", "BATTERY_STATUS"):
        return _battery(msg, t_s)
    if kind == "WIND":
        return Wind(t_s, msg.direction % 360.0, msg.speed, msg.speed_z)
    if kind == "WIND_COV":
        return _wind_cov(msg, t_now_s, boot_offset_s)
    if kind == "SYSTEM_TIME":
        return SystemTime(t_s, msg.time_unix_usec)
    if kind == "COMMAND_ACK":
        return CommandAck(t_s, msg.command, msg.result, MAV_RESULT_NAMES.get(msg.result, str(msg.result)))
    if kind == "MISSION_CURRENT":
        total = getattr(msg, "total", 0)
        state = getattr(msg, "mission_state", 0)  # 0: MISSION_STATE_UNKNOWN (or a MAVLink 1 sender)
        return MissionProgress(t_s, msg.seq, False, None if total in (0, 65535) else total, state or None)
    if kind == "MISSION_ITEM_REACHED":
        return MissionProgress(t_s, msg.seq, True, None)
    if kind == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        return StatusText(t_s, msg.severity, text.rstrip("\x00"))
    if kind == "PARAM_VALUE":
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        value = msg.param_value
        if not math.isfinite(value):
            value = float("nan")
        return ParamValue(t_s, name.rstrip("\x00"), value, msg.param_index, msg.param_count)
    if kind == "HEARTBEAT":
        armed = bool(msg.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
        return Heartbeat(t_s, msg.get_srcSystem(), msg.get_srcComponent(), msg.type, msg.autopilot,
                         msg.base_mode, msg.custom_mode, msg.system_status, armed)
    return None
