"""The simulated aircraft as an ArduPlane-compatible MAVLink vehicle (sysid 1, compid 1).

    mv = MavlinkVehicle(vehicle, transport, gps_rng=np.random.default_rng(seed))
    loop:  vehicle.step(2); mv.tick()           # lock-step, in memory
    or:    mv.run_until(t_s)                      # steps the vehicle itself
    or:    run_realtime(mv, open_url("udpin:0.0.0.0:14550"))   # for MAVProxy / QGC

`tick()` reads what arrived on the transport, answers it the way ArduPlane does
(the ArduPilot source, ArduPlane/GCS_Mavlink.cpp and GCS_MAVLink/, is the
reference for every rule below), and sends the telemetry streams that are due on
the simulation clock. It is cheap when nothing is due: the vehicle's state is
built at most once per tick and only when a message needs it.

Speaks MAVLink 2, ardupilotmega dialect. Sends: HEARTBEAT 1 Hz (MAV_TYPE_FIXED_WING,
MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = Plane mode number, armed, ACTIVE),
and the streams below at ArduPilot-like default rates (`DEFAULT_RATES_HZ`; SRx_
groups EXT_STAT / POSITION / EXTRA1..3), changeable by SET_MESSAGE_INTERVAL or
REQUEST_DATA_STREAM. GLOBAL_POSITION_INT carries an EKF-like estimate (truth
plus a small smooth error), GPS_RAW_INT the simulated receiver (`gps.py`).

Answers:
- COMMAND_LONG / COMMAND_INT: DO_SET_MODE, DO_REPOSITION (COMMAND_INT; radius
  param3 if > 0, param4 0 = clockwise else counter-clockwise; refused with
  FAILED unless param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or the aircraft
  is already GUIDED; DENIED for a bad location), NAV_RETURN_TO_LAUNCH,
  NAV_LOITER_UNLIM, MISSION_START, DO_CHANGE_SPEED (FAILED outside GUIDED/AUTO
  or outside [ARSPD_FBW_MIN, ARSPD_FBW_MAX]), DO_CHANGE_ALTITUDE, SET_MESSAGE_INTERVAL,
  GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES,
  COMPONENT_ARM_DISARM; anything else MAV_RESULT_UNSUPPORTED (e.g. PX4's DO_ORBIT).
- SET_MODE (legacy), REQUEST_DATA_STREAM, SET_POSITION_TARGET_GLOBAL_INT
  (altitude only, in GUIDED, as on Plane).
- The mission protocol both ways (MISSION_COUNT / MISSION_REQUEST_INT /
  MISSION_ITEM_INT / MISSION_ACK, MISSION_REQUEST_LIST, MISSION_CLEAR_ALL;
  seq 0 is home and is not flown; NAV_WAYPOINT items), MISSION_ITEM_INT with
  current=2 (guided point; GUIDED mode only) and current=3 (altitude change):
  `mavlink_mission.py`.
- PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET for the ArduPlane
  parameters the autopilot honours (`autopilot.params`): `mavlink_params.py`.
- FILE_TRANSFER_PROTOCOL: answered "file not found" at once (we hold no files),
  so MAVProxy / QGC fall back to the parameter protocol without a timeout.

Failsafes (docs/failsafes.md, failsafe.py): GCS heartbeat, battery, GPS loss and the
geofence, set by their ArduPlane parameters (served with the autopilot's), the fence uploaded
with mission_type FENCE; fault hooks for an injector: set_gps_available, set_gps_glitch,
lose_battery_capacity, set_battery_sag, set_fence. All off by default.

The door (docs/security.md): `require_signing(key)` signs what we send and refuses unsigned,
wrongly signed and replayed packets; `accept_commands_from([(sysid, compid), ...])` ignores
everything but HEARTBEAT / RADIO_STATUS from anyone else; `refused` counts both. Input from
outside is refused, never a traceback: a NaN / inf / out-of-range command parameter is DENIED.

Altitudes: the terrain is flat at the origin's height and home is on the
ground, so relative altitude = ENU up; AMSL = origin.alt_m + up (we take the
geoid as the ellipsoid).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError
from cosim.signing import RADIO_STATUS_ID, enable_signing
from cosim.sim.flight.gps import EkfPositionModel, GpsModel
from cosim.sim.mavlink.failsafe import Failsafes, dead_reckoning_error_m
from cosim.sim.mavlink.failsafe_params import FailsafeParams
from cosim.sim.mavlink.fence import zones_from_items
from cosim.sim.mavlink.mission_protocol import MissionProtocol, deg_e7, latlon_ok
from cosim.sim.mavlink.param_protocol import ParamProtocol

SYSID = 1
COMPID = 1
ROUTED = ("STATUSTEXT", "ADSB_VEHICLE")  # what a companion says to the ground station (route_broadcasts)
HEARTBEAT_PERIOD_S = 1.0
LOG_EPOCH_S = 1_704_067_200.0  # SYSTEM_TIME's UNIX time = this + simulated time (deterministic)

# Streams and their default rates (Hz), grouped as ArduPilot's SRx_ parameters.
STREAM_GROUPS = {
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT", "NAV_CONTROLLER_OUTPUT"),
    mavlink2.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    mavlink2.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink2.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink2.MAV_DATA_STREAM_EXTRA3: ("BATTERY_STATUS", "WIND", "SYSTEM_TIME"),
}
DEFAULT_RATES_HZ = {
    "SYS_STATUS": 2.0, "GPS_RAW_INT": 5.0, "MISSION_CURRENT": 2.0, "NAV_CONTROLLER_OUTPUT": 2.0,
    "GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 4.0, "VFR_HUD": 4.0,
    "BATTERY_STATUS": 1.0, "WIND": 1.0, "SYSTEM_TIME": 1.0,
}
_ONE_SHOT = ("HOME_POSITION", "AUTOPILOT_VERSION")
_MSG_IDS = {name: getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in (*DEFAULT_RATES_HZ, *_ONE_SHOT)}
_MSG_NAMES = {v: k for k, v in _MSG_IDS.items()}

_RELATIVE_FRAMES = (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_AMSL_FRAMES = (mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT)
_TERRAIN_FRAMES = (mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
# MAVLink FTP opcodes and errors (mavlink.io/en/services/ftp.html) for the "no files" answer.
_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS, _FTP_ACK, _FTP_NAK = 1, 2, 128, 129
_FTP_FILE_OPS = (3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16)   # list, open, read, create, ... crc
_FTP_ERR_UNKNOWN_COMMAND, _FTP_ERR_FILE_NOT_FOUND = 7, 10
_EPS_S = 1e-6      # time tolerance: JSBSim's clock is a sum of 1/120 s steps
_WIND_TAU_S = 10.0  # the EKF's wind estimate is smooth: low-pass the true wind (assumed time constant)
# How fast a dead-reckoned position drifts once the GPS is gone (m/s east, north): the airspeed
# is measured but the wind is no longer observed, so its estimate's error (assumed ~0.3 m/s) is
# integrated into the position.
DEAD_RECKONING_DRIFT_EN_MPS = (0.2, -0.2)

R = mavlink2  # short alias for MAV_RESULT_* below


class _Sink:
    def __init__(self, owner: "MavlinkVehicle"):
        self._owner = owner

    def write(self, buf) -> None:
        self._owner._emit(bytes(buf))


class MavlinkVehicle:
    """MAVLink endpoint around a `cosim.sim.flight.vehicle.Vehicle`. See the module docstring.

    vehicle:   has step(n), t_s, state (AirframeState), battery, autopilot, origin (GeoOrigin)
    transport: a byte transport (memory_pipe end, open_url(...)); may be attached later
    gps_rng:   the generator for GPS and EKF errors (seeded from the scenario seed)
    origin:    GeoOrigin, if the vehicle has no `.origin`
    rates_hz:  stream rates overriding DEFAULT_RATES_HZ (0 = off)
    """

    def __init__(self, vehicle, transport=None, gps_rng: np.random.Generator | None = None, *,
                 origin=None, rates_hz: dict[str, float] | None = None, gps_rate_hz: float = 5.0):
        if gps_rng is None:
            raise ValueError("MavlinkVehicle needs gps_rng (a numpy Generator seeded from the scenario seed)")
        self.vehicle = vehicle
        self.autopilot = vehicle.autopilot
        if origin is None:
            origin = getattr(vehicle, "origin", None) or vehicle.airframe.origin
        self.origin = origin
        # Metres -> degrees for the small (< tens of m) sensor errors added to the true
        # lat/lon JSBSim reports: scale factors from geo.py at the origin (the full
        # conversion costs ~80 us a call; this is exact to ~1e-6 of the offset).
        lat1, _, _ = origin.to_geodetic(0.0, 1000.0, 0.0)
        _, lon1, _ = origin.to_geodetic(1000.0, 0.0, 0.0)
        self._deg_per_m_n = (lat1 - origin.lat_deg) / 1000.0
        self._deg_per_m_e = (lon1 - origin.lon_deg) / 1000.0
        self.transport = transport
        self._mav = mavlink2.MAVLink(_Sink(self), srcSystem=SYSID, srcComponent=COMPID)
        self._mav.robust_parsing = True
        self.gps = GpsModel(gps_rng, rate_hz=gps_rate_hz)
        self.ekf = EkfPositionModel(np.random.default_rng(gps_rng.integers(2**63)))
        self._fix = None
        self._hooks: list[Callable[[str, bytes, float], None]] = []
        self.sent = 0
        self.received = 0
        self.home_up_m = 0.0  # home is on the ground (flat terrain at up = 0)
        self._intervals_s: dict[str, float] = {}
        self._next_s: dict[str, float] = {}
        self._next_any_s = 0.0
        self._fix_latlon_e7 = (0, 0)
        for name, hz in {**DEFAULT_RATES_HZ, **(rates_hz or {})}.items():
            self._set_rate(name, hz, 0.0)
        self._next_heartbeat_s = 0.0
        self._missions = MissionProtocol(self._mav, self.autopilot, origin, up_from_frame=self._up_from_frame,
                                         current_up_m=lambda: self._st().up_m,
                                         send_current=lambda: self._send_named("MISSION_CURRENT"))
        self.failsafe_params = FailsafeParams()
        self.failsafes = Failsafes(self.autopilot, vehicle.battery, self.failsafe_params, self.send_text)
        self._missions.on_fence = self._install_fence
        self._params = ParamProtocol(self._mav, self.autopilot, extra=(self.failsafe_params,))
        self._gps_glitch_en = (0.0, 0.0)
        self._wind_ned = None
        self._state = None
        self._t_s = vehicle.t_s
        self._send_home = True
        self._signing = None            # a cosim.signing.SignatureCheck once require_signing() is called
        self._command_sources = None    # None: anyone may command (ArduPilot's SYSID_ENFORCE = 0)
        self.unexpected_source = 0      # messages ignored because of who sent them
        # ArduPilot forwards a companion's broadcast messages to its other links (MAVLink routing):
        # with route_broadcasts, the ROUTED ones go back out on the transport to every peer (a
        # ground station on the same UDP port sees the companion's estimates). Off in lock-step runs.
        self.route_broadcasts = False
        self.routed = 0

    # ---------------------------------------------------------------- plumbing
    def attach(self, transport) -> None:
        self.transport = transport

    # ---------------------------------------------------------------- fault hooks
    # For a fault injector (the `faults:` of a scenario) or a test: each takes effect at the
    # next tick and lasts until called again; the failsafes see them as ArduPlane would.
    def set_gps_available(self, available: bool) -> None:
        """GPS fix on (True) or lost (False). While lost: GPS_RAW_INT says NO_FIX with 0
        satellites, SYS_STATUS's GPS health bit is clear, the navigation and GLOBAL_POSITION_INT
        dead-reckon (their error grows at DEAD_RECKONING_DRIFT_EN_MPS) and, after FS_LONG_TIMEOUT,
        the long failsafe action (FS_LONG_ACTN) is taken (failsafe.py). Back: the estimate
        snaps onto the GPS again, as the EKF resets to it."""
        self.failsafes.set_gps(bool(available), self._t_s)
        if available:
            self._apply_nav_error(self._gps_glitch_en)

    def set_gps_glitch(self, east_m: float, north_m: float) -> None:
        """A GPS glitch: every fix from now on is off the truth by (east_m, north_m) metres
        (a jump of tens of metres); the EKF follows it, so GLOBAL_POSITION_INT and the
        navigation are off by as much. (0, 0) ends it."""
        e = float(east_m)
        n = float(north_m)
        if not (math.isfinite(e) and math.isfinite(n)):
            raise UserError(f"GPS glitch ({east_m!r}, {north_m!r}) m must be finite")
        self._gps_glitch_en = (e, n)
        if self.failsafes.gps_ok:
            self._apply_nav_error(self._gps_glitch_en)

    def lose_battery_capacity(self, fraction: float) -> None:
        """A failing cell: `fraction` (0..1) of the charge left is gone (Battery.lose_capacity)."""
        self.vehicle.battery.lose_capacity(fraction)

    def set_battery_sag(self, sag_v: float) -> None:
        """An extra terminal-voltage drop of sag_v volts until set to 0 (Battery.set_voltage_sag)."""
        self.vehicle.battery.set_voltage_sag(sag_v)

    def set_fence(self, items: list[tuple]) -> int:
        """Install a fence as an upload would (items: (command, frame, lat_e7, lon_e7, z, p1..p4),
        fence.py) -> MAV_MISSION_RESULT; for a scenario or test that starts with a fence set."""
        return self._missions.set_fence(items)

    def send_text(self, severity: int, text: str) -> None:
        """A STATUSTEXT (MAV_SEVERITY_*, at most 50 characters as ArduPilot sends them)."""
        self._send(self._mav.statustext_encode(severity, text[:50].encode("ascii", "replace")))

    def _apply_nav_error(self, error_en: tuple[float, float]) -> None:
        set_error = getattr(self.vehicle, "set_nav_error", None)
        if set_error is not None:
            set_error(*error_en)

    def _nav_error(self) -> tuple[float, float]:
        get = getattr(self.vehicle, "nav_error_en_m", None)
        return get if get is not None else (0.0, 0.0)

    def _install_fence(self, items: list[tuple]) -> None:
        """A fence upload's items -> the failsafes' zones (UserError: refused, nothing installed)."""
        origin = self.origin
        zones = zones_from_items(items, lambda lat, lon: origin.to_enu(lat, lon, origin.alt_m)[:2])
        self.failsafes.set_zones(zones)

    def _run_failsafes(self, t_s: float) -> None:
        if not self.failsafes.due(t_s) or self.failsafes.pass_quietly(t_s):
            return  # not due, or every failsafe off and none active (the default): nothing to check
        lost_s = self.failsafes.gps_lost_s
        if lost_s is not None:
            dr = dead_reckoning_error_m(t_s - lost_s, DEAD_RECKONING_DRIFT_EN_MPS)
            g = self._gps_glitch_en
            self._apply_nav_error((g[0] + dr[0], g[1] + dr[1]))
        e, n, up = self.vehicle.position_enu() if hasattr(self.vehicle, "position_enu") else (
            self._st().east_m, self._st().north_m, self._st().up_m)
        de, dn = self._nav_error()
        self.failsafes.update(t_s, e + de, n + dn, up - self.home_up_m)

    def require_signing(self, key: bytes, unix_clock: Callable[[], float] | None = None, link_id: int = 0) -> None:
        """MAVLink 2 signing (cosim.signing): sign what we send; refuse unsigned, wrongly signed
        and replayed packets, as ArduPilot does once SETUP_SIGNING gave it a key.

        unix_clock: UNIX seconds for the timestamps; default LOG_EPOCH_S + simulated time (a
        lock-stepped run stays deterministic). `cosim vehicle` passes the wall clock.
        """
        clock = unix_clock if unix_clock is not None else (lambda: LOG_EPOCH_S + self._t_s)
        self._signing = enable_signing(self._mav, key, unix_clock=clock, link_id=link_id)

    def accept_commands_from(self, sources) -> None:
        """Only these senders may command: (sysid, compid) pairs, compid None = any component of
        that system (ArduPilot's SYSID_ENFORCE with SYSID_MYGCS). Their HEARTBEATs and RADIO_STATUS
        still count; everything else from anyone else is ignored and counted (`refused`)."""
        self._command_sources = frozenset((int(sysid), None if comp is None else int(comp)) for sysid, comp in sources)

    @property
    def refused(self) -> dict[str, int]:
        """Packets refused at the door: by signing ('unsigned', 'bad_signature', 'replayed', when
        signing is on) and 'unexpected_source'."""
        out = dict(self._signing.refused) if self._signing is not None else {}
        out["unexpected_source"] = self.unexpected_source
        return out

    def _trusted(self, msg) -> bool:
        allowed = self._command_sources
        if allowed is None or msg.get_msgId() in (mavlink2.MAVLINK_MSG_ID_HEARTBEAT, RADIO_STATUS_ID):
            return True
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        return (sysid, compid) in allowed or (sysid, None) in allowed

    def add_hook(self, fn: Callable[[str, bytes, float], None]) -> None:
        """fn('in'|'out', raw packet, vehicle time s) for every message (e.g. a vehicle-side tlog)."""
        self._hooks.append(fn)

    def _emit(self, raw: bytes) -> None:
        self.sent += 1
        for fn in self._hooks:
            fn("out", raw, self._t_s)
        if self.transport is not None:
            self.transport.write(raw)

    def _send(self, msg) -> None:
        self._mav.send(msg)

    def _st(self):
        if self._state is None:
            self._state = self.vehicle.state
        return self._state

    def _boot_ms(self) -> int:
        return int(round(self._t_s * 1000.0))

    # ---------------------------------------------------------------- the tick
    def tick(self) -> None:
        """Handle what arrived, then send every message due at the vehicle's current time."""
        t_s = self._t_s = self.vehicle.t_s
        self._state = None
        if self._signing is not None:
            self._signing.advance()
        if self.transport is not None:
            data = self.transport.read()
            if data:
                for msg in self._mav.parse_buffer(data) or ():
                    if msg.get_type() == "BAD_DATA" or (self._signing is not None and self._signing.unverifiable(msg)):
                        continue
                    self._handle(msg, t_s)
        self._run_failsafes(t_s)
        if self.gps.due(t_s):
            s = self._st()
            if self.failsafes.gps_ok:
                ge, gn = self._gps_glitch_en
                self._fix = self.gps.fix(t_s, s.east_m + ge, s.north_m + gn, s.up_m, s.vel_ned_mps)
                self._fix_latlon_e7 = self._offset_latlon_e7(s, self._fix.east_m - s.east_m,
                                                             self._fix.north_m - s.north_m)
            else:
                self.gps.next_fix_s = t_s + self.gps.period_s
        if t_s + _EPS_S >= self._next_heartbeat_s:
            self._next_heartbeat_s = _next_due(self._next_heartbeat_s, HEARTBEAT_PERIOD_S, t_s)
            self._send_heartbeat()
        if self._send_home:
            self._send_home = False
            self._send_named("HOME_POSITION")
        if t_s + _EPS_S >= self._next_any_s:
            for name, due_s in self._next_s.items():
                if t_s + _EPS_S >= due_s:
                    self._next_s[name] = _next_due(due_s, self._intervals_s[name], t_s)
                    self._send_named(name)
            self._next_any_s = min(self._next_s.values(), default=math.inf)
        self._missions.tick(t_s)

    def run_until(self, t_s: float, steps_per_tick: int = 2) -> None:
        """Step the vehicle (and tick after each `steps_per_tick` 120 Hz steps) until t_s."""
        while self.vehicle.t_s < t_s - 1e-9:
            self.vehicle.step(steps_per_tick)
            self.tick()

    # ---------------------------------------------------------------- streams
    def _set_rate(self, name: str, hz: float, t_s: float) -> None:
        if hz > 0:
            interval = 1.0 / hz
            self._intervals_s[name] = interval
            # Keep every stream on its grid from boot (k * interval): streams of commensurate
            # rates then fall on the same ticks, and the vehicle state is built once for them.
            self._next_s[name] = math.ceil((t_s - _EPS_S) / interval) * interval
        else:
            self._intervals_s.pop(name, None)
            self._next_s.pop(name, None)
        self._next_any_s = min(self._next_s.values(), default=math.inf)

    def _send_heartbeat(self) -> None:
        mode = int(self.autopilot.mode)
        base = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
                | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if mode != 0:  # not MANUAL: ArduPlane adds GUIDED_ENABLED for its navigating modes
            base |= mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        # ArduPlane reports CRITICAL while a failsafe is active (GCS, battery), and so do we, as
        # for a flat battery.
        critical = getattr(self.vehicle.battery, "empty", False) or self.failsafes.critical
        state = mavlink2.MAV_STATE_CRITICAL if critical else mavlink2.MAV_STATE_ACTIVE
        self._send(self._mav.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              base, mode, state))

    def _latlon_e7(self, east_m, north_m, up_m) -> tuple[int, int, float]:
        lat, lon, alt = self.origin.to_geodetic(east_m, north_m, up_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt

    def _offset_latlon_e7(self, s, d_east_m: float, d_north_m: float) -> tuple[int, int]:
        """The true lat/lon of state `s` moved by a small ENU offset (m), in 1e7 degrees."""
        return (int(round((s.lat_deg + d_north_m * self._deg_per_m_n) * 1e7)),
                int(round((s.lon_deg + d_east_m * self._deg_per_m_e) * 1e7)))

    def _send_named(self, name: str) -> bool:
        """Encode and send one message by name; False if we do not produce it."""
        m = self._mav
        if name == "GLOBAL_POSITION_INT":
            s = self._st()
            e, n, u = self.ekf.estimate(self._t_s, s.east_m, s.north_m, s.up_m)
            de, dn = self._nav_error()
            if de or dn:
                e, n = e + de, n + dn
            lat, lon = self._offset_latlon_e7(s, e - s.east_m, n - s.north_m)
            alt = self.origin.alt_m + u
            vn, ve, vd = s.vel_ned_mps
            self._send(m.global_position_int_encode(self._boot_ms(), lat, lon, int(round(alt * 1000)),
                                                    int(round((u - self.home_up_m) * 1000)),
                                                    _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
                                                    int(round(math.degrees(s.yaw_rad) * 100)) % 36000))
        elif name == "GPS_RAW_INT":
            f = self._fix
            if f is None:
                return True
            lat, lon = self._fix_latlon_e7
            alt = self.origin.alt_m + f.up_m
            vn, ve, _ = f.vel_ned_mps
            cog = int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000
            if not self.failsafes.gps_ok:   # ArduPilot: the last position, no fix, unknown accuracy
                self._send(m.gps_raw_int_encode(int(round(self._t_s * 1e6)), mavlink2.GPS_FIX_TYPE_NO_FIX, lat, lon,
                                                int(round(alt * 1000)), 65535, 65535, 0, 65535, 0,
                                                int(round(alt * 1000)), 0, 0, 0, 0, 0))
                return True
            self._send(m.gps_raw_int_encode(int(round(f.t_s * 1e6)), mavlink2.GPS_FIX_TYPE_3D_FIX, lat, lon,
                                            int(round(alt * 1000)), 90, 150, int(round(math.hypot(vn, ve) * 100)),
                                            cog, f.satellites, int(round(alt * 1000)), int(round(f.h_acc_m * 1000)),
                                            int(round(f.v_acc_m * 1000)), 100, 0, 0))
        elif name == "ATTITUDE":
            s = self._st()
            yaw = math.remainder(s.yaw_rad, 2 * math.pi)  # ArduPilot sends yaw in [-pi, pi]
            self._send(m.attitude_encode(self._boot_ms(), s.roll_rad, s.pitch_rad, yaw,
                                         s.p_radps, s.q_radps, s.r_radps))
        elif name == "VFR_HUD":
            s = self._st()
            throttle = _throttle_pct(self.vehicle)
            self._send(m.vfr_hud_encode(s.airspeed_mps, s.groundspeed_mps, int(round(math.degrees(s.yaw_rad))) % 360,
                                        throttle, self.origin.alt_m + s.up_m, s.climb_rate_mps))
        elif name == "SYS_STATUS":
            b = _battery_fields(self.vehicle.battery)
            sensors = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
                       | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mavlink2.MAV_SYS_STATUS_AHRS)
            # GEOFENCE reported healthy (no breach) though not present, as ArduPilot does:
            # ground stations read a present-but-unhealthy fence bit as a breach.
            health = sensors | mavlink2.MAV_SYS_STATUS_GEOFENCE
            present, enabled, health = self.failsafes.sys_status_bits(sensors, sensors, health)
            self._send(m.sys_status_encode(present, enabled, health, 200, b["voltage_mv"], b["current_ca"],
                                           b["remaining_pct"], 0, 0, 0, 0, 0, 0))
        elif name == "BATTERY_STATUS":
            b = _battery_fields(self.vehicle.battery)
            cells = list(b["cells_mv"])[:10]
            cells += [65535] * (10 - len(cells))
            self._send(m.battery_status_encode(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO,
                                               b["temperature_cdegc"], cells, b["current_ca"], b["consumed_mah"], b["energy_hj"],
                                               b["remaining_pct"]))
        elif name == "WIND":
            wn, we, wd = self._smoothed_wind()
            # ArduPilot: direction = degrees(atan2(-wind.y, -wind.x)): where the wind comes FROM.
            self._send(m.wind_encode(math.degrees(math.atan2(-we, -wn)) % 360.0, math.hypot(wn, we), wd))
        elif name == "SYSTEM_TIME":
            self._send(m.system_time_encode(int(round((LOG_EPOCH_S + self._t_s) * 1e6)), self._boot_ms()))
        elif name == "MISSION_CURRENT":
            total = len(self._missions.items)
            seq = self.autopilot.mission_index + 1 if total else 0
            state = mavlink2.MISSION_STATE_NO_MISSION if not total else (
                mavlink2.MISSION_STATE_COMPLETE if self.autopilot.mission_done else mavlink2.MISSION_STATE_ACTIVE)
            self._send(m.mission_current_encode(min(seq, 65535), total, state))
        elif name == "NAV_CONTROLLER_OUTPUT":
            ns = self.autopilot.nav_status
            self._send(m.nav_controller_output_encode(
                math.degrees(ns.nav_roll_rad), math.degrees(ns.nav_pitch_rad), int(round(ns.target_bearing_deg)),
                int(round(ns.target_bearing_deg)), min(int(ns.wp_dist_m), 65535), ns.alt_error_m,
                ns.airspeed_error_mps, ns.xtrack_error_m))
        elif name == "HOME_POSITION":
            he, hn = self.autopilot.home_en
            lat, lon, alt = self._latlon_e7(he, hn, self.home_up_m)
            self._send(m.home_position_encode(lat, lon, int(round(alt * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                              0.0, 0.0, 0.0, int(round(self._t_s * 1e6))))
        elif name == "AUTOPILOT_VERSION":
            caps = (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
            self._send(m.autopilot_version_encode(caps, (4 << 24) | (5 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                  0, 0, 0))
        else:
            return False
        return True

    def _smoothed_wind(self) -> tuple[float, float, float]:
        w = self._st().wind_ned_mps
        if self._wind_ned is None:
            self._wind_ned = tuple(w)
        else:
            a = min(1.0, self._intervals_s.get("WIND", 1.0) / _WIND_TAU_S)
            self._wind_ned = tuple(p + a * (x - p) for p, x in zip(self._wind_ned, w))
        return self._wind_ned

    # ---------------------------------------------------------------- incoming
    def _handle(self, msg, t_s: float) -> None:
        self.received += 1
        for fn in self._hooks:
            fn("in", bytes(msg.get_msgbuf()), t_s)
        kind = msg.get_type()
        if self.route_broadcasts and kind in ROUTED and self.transport is not None and (
                msg.get_srcSystem(), msg.get_srcComponent()) != (SYSID, COMPID):
            self.routed += 1
            self.transport.write(bytes(msg.get_msgbuf()))
            return
        target = (getattr(msg, "target_system", SYSID), getattr(msg, "target_component", COMPID))
        if target[0] not in (0, SYSID) or target[1] not in (0, COMPID):
            return  # addressed to someone else
        if not self._trusted(msg):
            self.unexpected_source += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if src != (SYSID, COMPID):
                self.failsafes.heard_heartbeat(t_s)
        elif kind == "COMMAND_LONG":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            x, y = deg_e7(msg.param5), deg_e7(msg.param6)
            result = self._command(msg.command, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, p, x, y, msg.param7, t_s)
            self._ack(msg.command, result, src)
        elif kind == "COMMAND_INT":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float("nan"), float("nan"), msg.z]
            result = self._command(msg.command, msg.frame, p, msg.x, msg.y, msg.z, t_s)
            self._ack(msg.command, result, src)
        elif kind == "SET_MODE":
            ok = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._set_mode(msg.custom_mode)
            self._ack(mavlink2.MAVLINK_MSG_ID_SET_MODE, R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_FAILED, src)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            # On Plane this changes only the altitude of the GUIDED target (ArduPlane
            # handle_set_position_target_global_int); ignored in other modes.
            if int(self.autopilot.mode) == 15 and not msg.type_mask & mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE:
                try:
                    up_m = self._up_from_frame(msg.coordinate_frame, msg.alt)
                    if up_m is not None and up_m > 0:
                        self.autopilot.set_target_altitude(up_m)
                except (ValueError, UserError):
                    pass
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self._ftp(msg, src)
        elif kind == "REQUEST_DATA_STREAM":
            self._request_data_stream(msg.req_stream_id, msg.req_message_rate if msg.start_stop else 0, t_s)
        elif kind.startswith("MISSION_"):
            self._missions.handle(kind, msg, src, t_s)
        elif kind.startswith("PARAM_"):
            self._params.handle(kind, msg)

    def _ftp(self, msg, src) -> None:
        """MAVLink FTP: we hold no files. Answer at once (ACK session resets, NAK the rest) so a
        ground station falls back to PARAM_REQUEST_LIST without waiting for its FTP timeout."""
        payload = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
            reply, size, data = _FTP_ACK, 0, b""
        else:
            error = _FTP_ERR_FILE_NOT_FOUND if opcode in _FTP_FILE_OPS else _FTP_ERR_UNKNOWN_COMMAND
            reply, size, data = _FTP_NAK, 1, bytes([error])
        body = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, reply, size, opcode, 0, 0, 0) + data
        self._send(self._mav.file_transfer_protocol_encode(0, src[0], src[1], list(body.ljust(251, b"\0"))))

    def _ack(self, command: int, result: int, src) -> None:
        self._send(self._mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def _set_mode(self, number: float) -> bool:
        return bool(self.autopilot.set_mode(int(number)))

    def _command(self, cmd: int, frame: int, p: list[float], x: int, y: int, z: float, t_s: float) -> int:
        """Run one command (COMMAND_LONG or COMMAND_INT) -> MAV_RESULT; a malformed one is DENIED."""
        try:
            return self._run_command(cmd, frame, p, x, y, z, t_s)
        except (ValueError, OverflowError, UserError):  # NaN / inf where a number is needed
            return R.MAV_RESULT_DENIED

    def _run_command(self, cmd: int, frame: int, p: list[float], x: int, y: int, z: float, t_s: float) -> int:
        if cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return R.MAV_RESULT_UNSUPPORTED  # ArduPilot only takes custom modes here
            return R.MAV_RESULT_ACCEPTED if self._set_mode(p[1]) else R.MAV_RESULT_FAILED
        if cmd == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return R.MAV_RESULT_ACCEPTED if self._set_mode(11) else R.MAV_RESULT_FAILED
        if cmd == mavlink2.MAV_CMD_NAV_LOITER_UNLIM:
            return R.MAV_RESULT_ACCEPTED if self._set_mode(12) else R.MAV_RESULT_FAILED
        if cmd == mavlink2.MAV_CMD_MISSION_START:
            if p[0] or p[1]:
                return R.MAV_RESULT_DENIED  # first/last item not supported (as ArduPlane)
            return R.MAV_RESULT_ACCEPTED if self._set_mode(10) else R.MAV_RESULT_FAILED
        if cmd == mavlink2.MAV_CMD_DO_REPOSITION:
            return self._reposition(frame, p, x, y, z)
        if cmd == mavlink2.MAV_CMD_DO_CHANGE_SPEED:
            return self._change_speed(p)
        if cmd == mavlink2.MAV_CMD_DO_CHANGE_ALTITUDE:
            # ArduPlane handle_command_int_DO_CHANGE_ALTITUDE: param1 altitude, param2 its frame.
            up_m = self._up_from_frame(int(p[1]), p[0])
            if up_m is None or up_m <= 0:
                return R.MAV_RESULT_DENIED
            self.autopilot.set_target_altitude(up_m)
            return R.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None or name in _ONE_SHOT:
                return R.MAV_RESULT_DENIED
            interval_us = p[1]
            if interval_us == 0:
                hz = DEFAULT_RATES_HZ.get(name, 0.0)
            elif interval_us < 0:
                hz = 0.0
            else:
                hz = 1e6 / interval_us
            self._set_rate(name, hz, t_s)
            return R.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None:
                return R.MAV_RESULT_DENIED
            interval = self._intervals_s.get(name)
            self._send(self._mav.message_interval_encode(int(p[0]), -1 if interval is None else int(interval * 1e6)))
            return R.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None:
                return R.MAV_RESULT_DENIED
            self._send_named(name)
            return R.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_named("AUTOPILOT_VERSION")
            return R.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            # Always armed and flying: arming is a no-op; disarming in flight is refused.
            return R.MAV_RESULT_ACCEPTED if p[0] == 1 else R.MAV_RESULT_FAILED
        return R.MAV_RESULT_UNSUPPORTED

    def _up_from_frame(self, frame: int, z: float) -> float | None:
        """Altitude in a MAVLink frame -> ENU up (m); None: keep the current altitude."""
        if frame in _RELATIVE_FRAMES:
            return None if z == 0 else self.home_up_m + z   # Location::sanitize: alt 0 = "current"
        if frame in _AMSL_FRAMES:
            return z - self.origin.alt_m
        if frame in _TERRAIN_FRAMES:
            return z
        raise ValueError(frame)

    def _reposition(self, frame: int, p: list[float], x: int, y: int, z: float) -> int:
        # ArduPlane handle_command_int_do_reposition: DENIED for a bad location or
        # frame; FAILED unless the change-mode flag is set or we are already GUIDED.
        if not latlon_ok(x, y) or (x == 0 and y == 0):
            return R.MAV_RESULT_DENIED
        try:
            up_m = self._up_from_frame(frame, z)
        except ValueError:
            return R.MAV_RESULT_DENIED
        if up_m is not None and up_m <= 0:
            return R.MAV_RESULT_DENIED
        flags = 0 if math.isnan(p[1]) else int(p[1])
        if not (flags & mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) and int(self.autopilot.mode) != 15:
            return R.MAV_RESULT_FAILED
        clockwise = math.isnan(p[3]) or p[3] == 0
        radius = p[2] if (not math.isnan(p[2]) and p[2] > 0) else abs(self.autopilot.params["WP_LOITER_RAD"])
        e, n, _ = self.origin.to_enu(x * 1e-7, y * 1e-7, self.origin.alt_m)
        try:
            self.autopilot.guided((e, n), radius, clockwise=clockwise, up_m=up_m)
        except UserError:
            return R.MAV_RESULT_DENIED
        return R.MAV_RESULT_ACCEPTED

    def _change_speed(self, p: list[float]) -> int:
        # ArduPlane handle_command_DO_CHANGE_SPEED: only in GUIDED or AUTO.
        if int(self.autopilot.mode) not in (10, 15):
            return R.MAV_RESULT_FAILED
        speed_type, speed = int(p[0]), p[1]
        if speed_type not in (mavlink2.SPEED_TYPE_AIRSPEED, mavlink2.SPEED_TYPE_GROUNDSPEED):
            return R.MAV_RESULT_DENIED
        if speed in (-1.0, -2.0) or math.isnan(speed):
            return R.MAV_RESULT_ACCEPTED  # "no change" / "default"
        if speed_type == mavlink2.SPEED_TYPE_GROUNDSPEED:
            return R.MAV_RESULT_FAILED    # our autopilot has no minimum-groundspeed control
        params = self.autopilot.params
        if not params["ARSPD_FBW_MIN"] <= speed <= params["ARSPD_FBW_MAX"]:
            return R.MAV_RESULT_FAILED
        self.autopilot.set_airspeed(speed)
        return R.MAV_RESULT_ACCEPTED

    def _request_data_stream(self, stream_id: int, rate_hz: float, t_s: float) -> None:
        groups = STREAM_GROUPS if stream_id == mavlink2.MAV_DATA_STREAM_ALL else {
            stream_id: STREAM_GROUPS.get(stream_id, ())}
        for names in groups.values():
            for name in names:
                self._set_rate(name, rate_hz, t_s)


def _next_due(due_s: float, period_s: float, now_s: float) -> float:
    """Next send time on a fixed grid; after a gap (or a period shorter than the tick), from now."""
    nxt = due_s + period_s
    return nxt if nxt > now_s + _EPS_S else now_s + period_s


def _i16(value: float) -> int:
    return max(-32768, min(32767, int(round(value))))


def _throttle_pct(vehicle) -> int:
    controls = getattr(vehicle, "controls", None)
    throttle = getattr(controls, "throttle", 0.0) if controls is not None else 0.0
    return max(0, min(100, int(round(throttle * 100))))


def _battery_fields(battery) -> dict:
    """The battery's `mavlink_values()` (a battery.BatteryReport, already MAVLink-scaled)."""
    r = battery.mavlink_values()
    return {
        "voltage_mv": r.voltage_battery_mv, "current_ca": r.current_battery_ca,
        "remaining_pct": r.battery_remaining_pct, "cells_mv": r.cell_voltages_mv,
        "consumed_mah": r.current_consumed_mah, "energy_hj": r.energy_consumed_hj,
        "temperature_cdegc": r.temperature_cdegc,
    }


def run_realtime(mav_vehicle: MavlinkVehicle, transport, speedup: float = 1.0, duration_s: float | None = None, *,
                 stop: Callable[[], bool] | None = None, steps_per_tick: int = 2) -> None:
    """Serve the simulated aircraft on a byte transport, stepped against the wall clock.

    transport: an open one (the caller's `open_url(url)`: UDP, TCP, serial); closed on return.

    speedup: simulated seconds per wall second (1.0 = real time). duration_s: stop
    after this many *simulated* seconds (None: run until `stop()` is true or Ctrl-C).
    The wall clock is used here, and only here, on the simulation side: a ground
    station expects messages in (scaled) real time.
    """
    if speedup <= 0:
        transport.close()
        raise UserError(f"speedup = {speedup!r} must be > 0")
    mav_vehicle.attach(transport)
    vehicle = mav_vehicle.vehicle
    sim0, wall0 = vehicle.t_s, time.monotonic()
    step_s = steps_per_tick / 120.0
    try:
        while True:
            if stop is not None and stop():
                return
            target = sim0 + (time.monotonic() - wall0) * speedup
            if duration_s is not None:
                target = min(target, sim0 + duration_s)
            stepped = False
            # Catch up with the wall clock, but answer the link at least every 0.1 s of wall time.
            deadline = time.monotonic() + 0.1
            while vehicle.t_s + step_s <= target + 1e-9 and time.monotonic() < deadline:
                vehicle.step(steps_per_tick)
                mav_vehicle.tick()
                stepped = True
            if not stepped:
                mav_vehicle.tick()
                if duration_s is not None and vehicle.t_s >= sim0 + duration_s - step_s:
                    return
                time.sleep(min(0.005, step_s / speedup))
    finally:
        transport.close()
