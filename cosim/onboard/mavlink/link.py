"""MAVLink command layer of the onboard computer: non-blocking, event-driven.

    link = Link(transport, clock)          # transport: memory_pipe() end or open_url(url)
    events = link.poll()                   # parse what arrived, send heartbeats, re-send commands
    cmd = link.reposition(lat, lon, 80.0, radius_m=60.0)
    ... later ... cmd.done, cmd.accepted, cmd.result, cmd.error

Nothing here blocks or sleeps, so the co-simulation can lock-step it against the
simulated vehicle: step the world, `poll()` the link, repeat. The `wait_*`
helpers at the end are conveniences for real links only (they sleep).

Identity and protocol. MAVLink 2, ardupilotmega dialect, via the pymavlink
dialect module (no mavutil globals, no environment switches). We speak as a
companion computer: sysid 1 (the vehicle's system, as a companion on the
aircraft's own bus is), compid 191 `MAV_COMP_ID_ONBOARD_COMPUTER`, heartbeat
`MAV_TYPE_ONBOARD_CONTROLLER` / `MAV_AUTOPILOT_INVALID` once a second on the
vehicle's clock or the link's, whichever runs faster (see Clocks). The vehicle is the first component whose HEARTBEAT names a real
autopilot (then, unless `request_home=False`, the link asks it for
HOME_POSITION once, kept in `link.home`; a HOME_POSITION that came before that
first HEARTBEAT is kept too, and applied if it came from the vehicle's system);
its `autopilot` field picks the command flavour:

- ArduPilot (Plane): modes by `MAV_CMD_DO_SET_MODE` (param1 = 1 custom, param2 =
  Plane mode number); circle a point by `COMMAND_INT` + `MAV_CMD_DO_REPOSITION`
  (frame GLOBAL_RELATIVE_ALT_INT, param2 = MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
  param3 = radius m, param4 = 0 clockwise / 1 counter-clockwise, as
  ArduPlane's `handle_command_int_do_reposition` reads it); missions with
  seq 0 = home (ArduPilot's rule; never sent while home is unknown).
- PX4: modes by main/sub mode (param2/param3); circle by `MAV_CMD_DO_ORBIT`
  (param1 = radius, + clockwise, frame GLOBAL_INT, AMSL altitude); missions
  without a home item.

Every command is a `PendingCommand`: sent at once, re-sent every
`retry_interval_s` (on the link's clock) until its COMMAND_ACK, and after
`max_tries` sends without an answer it ends with `.error` = "timed out".
With `link.hold_when_silent_s` set (the mission sets HOLD_WHEN_SILENT_S), while a
vehicle once heard is silent that long (the link is down) nothing is re-sent or
given up: it goes again when the link is back.
Missions (`PendingMission`) and parameters (`PendingParam`) follow the same rule.
These objects, and the mission-upload protocol, are in `pending.py`.

Clocks. `clock()` (seconds) measures re-send periods and timeouts: the
simulation's clock in lock-step, the transport's monotonic wall clock on a real
link. Events are stamped with the *vehicle's* time (`time_boot_ms`), see
`telemetry.py`; `link.vehicle_time_s` is the latest vehicle time seen (once the
vehicle is identified, from its own messages only). A heartbeat is due one
period after the last one on whichever clock gets there first: the link clock
(a fixed grid), or the vehicle clock (its latest stamp carried forward on the
link clock until the next, `vehicle_clock_now()`). A simulation running 5x
real time behind a wall-clock link thus hears 5 heartbeats a wall second, one
per second of its own time (PX4 counts a companion lost after 2.5 s of its
time without one); in lock-step the two clocks are one and the link clock's
grid alone sets the heartbeats (the vehicle's millisecond stamps never get
ahead of it by `HEARTBEAT_STAMP_SLACK_S`).

Restarts. A vehicle whose time_boot_ms goes back by more than
`RESTART_BACKSTEP_S` has restarted: the link emits `VehicleRestart`, counts it
in `restarts`, forgets home and the last position (a restarted vehicle sets
them again; HOME_POSITION is asked for), and keeps its own vehicle clock
running on: later stamps are shifted by the offset that continues it, so no
timeout or time series ever runs backwards.

Readiness. `not_ready_for_mission()` is None once the vehicle can take a mission
(identified, past its boot - not INITIALISING -, home known, a position seen),
else a short reason ('vehicle INITIALISING', 'home position not known yet').
ArduPlane answers an upload it gets while booting with MAV_MISSION_NO_SPACE.
`airborne` says whether the position says it flies (None before a position).

Texts. A STATUSTEXT longer than 50 characters comes in chunks (MAVLink 2 `id`,
`chunk_seq`): the link joins them into one `StatusText` event.

The vehicle's fence. Once a SYS_STATUS reports MAV_SYS_STATUS_GEOFENCE present
(ArduPilot does when a fence is enabled), the link downloads the fence with the
mission protocol (fence_download.py; `download_fence()` asks again): `fence`
is the FenceDownload (None: not asked), `fence_items` its items once complete.
A vehicle without a fence is never asked, so a fence-less flight's bytes stay
what they were.

Hooks: `add_hook(fn)` calls `fn(direction, raw, t_s)` for every packet both ways
('in' / 'out', the raw MAVLink bytes, vehicle time) - e.g. `TlogWriter.record`.

API (all commands return at once with a Pending* object):

    Link(transport, clock=None, *, sysid=1, compid=191, heartbeat_period_s=1.0,
         retry_interval_s=1.0, max_tries=5, request_home=True)
    poll() -> list[TelemetryEvent]
    set_mode(name_or_number) / set_message_interval(msg, rate_hz) / request_message(msg)
    request_streams(rates_hz=DEFAULT_RATES_HZ) -> list[PendingCommand]
    reposition(lat_deg, lon_deg, relative_alt_m, radius_m, clockwise=True)
    change_speed(airspeed_mps) / return_to_launch() / start_mission()
    command_long(cmd, p1..p7) / command_int(cmd, frame, p1..p4, x, y, z)
    upload_mission([(lat_deg, lon_deg, relative_alt_m), ...], takeoff_alt_m=None) -> PendingMission
    clear_mission() -> PendingMission   (MISSION_CLEAR_ALL: PX4 checks a mission again only when it changes)
    not_ready_for_mission() -> str | None; airborne -> bool | None
    get_param(name) / set_param(name, value) -> PendingParam
    wait_vehicle(timeout_s) -> VehicleInfo; wait(pending, timeout_s=None)   (real links)
    state: connected, vehicle (VehicleInfo), flavour, mode, custom_mode, system_status, armed,
           home, last_position, vehicle_time_s, vehicle_clock_known, vehicle_clock_now(),
           seconds_since_heartbeat(), restarts, sent, received, impossible ({MAVLink field: {reason: count}} of telemetry values
           read as None because our aircraft cannot have them, see telemetry.py)
    download_fence() -> FenceDownload; fence, fence_items
    require_signing(key, unix_clock=time.time): MAVLink 2 signing (cosim.signing); `refused` counts
           what it refused, `other_sources` the messages from others than the vehicle
    RepositionRoute(link, waypoints, ...): a scan flown as successive repositions.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError
from cosim.onboard.mavlink import telemetry as tm
from cosim.signing import enable_signing
from cosim.onboard.mavlink.fence_download import FENCE, FenceDownload
from cosim.onboard.mavlink.framing import parse_packets
from cosim.onboard.mavlink.pending import MissionUpload, PendingCommand, PendingMission, PendingParam

ONBOARD_SYSID = 1
ONBOARD_COMPID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

HEARTBEAT_PERIOD_S = 1.0
# time_boot_ms is in milliseconds and read when a message arrives: a vehicle clock this little
# ahead of the link's is still the same clock (lock-step), not a faster one.
HEARTBEAT_STAMP_SLACK_S = 0.005
# A time_boot_ms this far below the highest seen is a restarted vehicle, not a late packet.
RESTART_BACKSTEP_S = 2.0
# STATUSTEXT carries 50 characters; MAVLink 2 sends a longer text as chunks of one `id`
# (chunk_seq 0, 1, ...), the last one shorter. PX4's "Mission rejected: Landing waypoint/pattern
# required" is 51. A full chunk waits this long (link clock) for its continuation.
STATUSTEXT_CHARS = 50
STATUSTEXT_HOLD_S = 1.0
RETRY_INTERVAL_S = 1.0
MAX_TRIES = 5
# A vehicle heard before and silent this long (link clock): the link is down, and a command in flight
# waits for it to come back (then it is sent again) instead of timing out - it is neither lost nor
# given up while nobody can answer. Off by default (`hold_when_silent_s`); the mission turns it on.
HOLD_WHEN_SILENT_S = 2.5

# ArduPlane names -> PX4 (main, sub) for the modes a mission uses.
_PX4_EQUIVALENT = {
    "MANUAL": ("MANUAL", 0), "FBWA": ("STABILIZED", 0), "GUIDED": ("AUTO", "LOITER"),
    "LOITER": ("AUTO", "LOITER"), "AUTO": ("AUTO", "MISSION"), "RTL": ("AUTO", "RTL"),
    "CIRCLE": ("AUTO", "LOITER"),
}
_ARDUPLANE_NUMBERS = {name: number for number, name in tm.ARDUPLANE_MODES.items()}

# A position this high above home, or this fast over the ground, is a flying aircraft.
AIRBORNE_RELATIVE_ALT_M = 5.0
AIRBORNE_GROUNDSPEED_MPS = 5.0
# MAV_CMD_NAV_TAKEOFF param1 on a plane: the minimum pitch of the climb-out (a flying wing: 12-15 deg).
TAKEOFF_PITCH_DEG = 12.0
# Heartbeat states of a vehicle still starting (ArduPlane reports its INITIALISING mode
# as CALIBRATING, and UNINIT / BOOT before its GCS code runs). PX4 sends no HEARTBEAT before
# its boot is done, and then UNINIT for as long as a pre-flight check fails (STANDBY only once
# they pass: mavlink/streams/HEARTBEAT.hpp) - airframe 1030 fails "No connection to the GCS"
# until the eBee parameters are loaded: not a boot, and no bar to taking a mission.
_BOOTING_STATES = (mavlink2.MAV_STATE_UNINIT, mavlink2.MAV_STATE_BOOT, mavlink2.MAV_STATE_CALIBRATING)
_PX4_BOOTING_STATES = (mavlink2.MAV_STATE_BOOT, mavlink2.MAV_STATE_CALIBRATING)
_ARDUPLANE_INITIALISING = 16

# Default telemetry rates the mission asks for (Hz), by message name.
DEFAULT_RATES_HZ = {
    "GLOBAL_POSITION_INT": 4.0, "GPS_RAW_INT": 5.0, "ATTITUDE": 4.0, "VFR_HUD": 2.0,
    "SYS_STATUS": 1.0, "BATTERY_STATUS": 1.0, "WIND": 1.0, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0,
}


def message_id(name_or_id: str | int) -> int:
    """'GLOBAL_POSITION_INT' or 33 -> 33. Unknown names raise ValueError."""
    if isinstance(name_or_id, int):
        return name_or_id
    value = getattr(mavlink2, f"MAVLINK_MSG_ID_{name_or_id.upper()}", None)
    if value is None:
        raise ValueError(f"unknown MAVLink message {name_or_id!r}")
    return value


@dataclass(frozen=True, slots=True)
class VehicleInfo:
    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    flavour: str            # 'ardupilot' or 'px4' (anything else is treated as ardupilot)


class _Sink:
    def __init__(self, link: "Link"):
        self._link = link

    def write(self, buf) -> None:
        self._link._emit(bytes(buf))


class Link:
    """The onboard MAVLink command layer. See the module docstring."""

    def __init__(self, transport, clock: Callable[[], float] | None = None, *,
                 sysid: int = ONBOARD_SYSID, compid: int = ONBOARD_COMPID,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
                 retry_interval_s: float = RETRY_INTERVAL_S, max_tries: int = MAX_TRIES,
                 request_home: bool = True):
        self.transport = transport
        self.request_home = request_home
        self.home_request: PendingCommand | None = None  # the automatic HOME_POSITION request
        self.clock = clock if clock is not None else transport.clock
        self.heartbeat_period_s = heartbeat_period_s
        self.retry_interval_s = retry_interval_s
        self.max_tries = max_tries
        self._mav = mavlink2.MAVLink(_Sink(self), srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self._hooks: list[Callable[[str, bytes, float], None]] = []
        self.sent = 0
        self.received = 0
        self.vehicle: VehicleInfo | None = None
        self.vehicle_time_s = 0.0
        self.vehicle_clock_known = False  # a message stamped with time_boot_ms has arrived
        self.restarts = 0                 # times the vehicle's boot clock went back
        self._boot_offset_s = 0.0         # added to the vehicle's boot stamps since its last restart
        self._boot_high_s = -math.inf     # highest time_boot_ms (s) since identification / the last restart
        self._t_link_at_vehicle_s = 0.0   # link clock when vehicle_time_s last advanced
        self.custom_mode: int | None = None
        self.system_status: int | None = None  # MAV_STATE of the vehicle's last HEARTBEAT
        self.armed: bool | None = None
        self._mode_name: str | None = None
        self.last_heartbeat_s: float | None = None   # link clock, last vehicle HEARTBEAT
        # Hold what awaits an answer while the vehicle is silent this long (None: never; see HOLD_WHEN_SILENT_S).
        self.hold_when_silent_s: float | None = None
        self.home: tuple[float, float, float] | None = None  # lat deg, lon deg, alt m AMSL
        self._early_homes: dict[int, tuple[float, float, float]] = {}  # sysid -> HOME_POSITION before identification
        self.last_position: tm.Position | None = None
        self.impossible: dict[str, dict[str, int]] = {}
        self._next_heartbeat_s = -math.inf          # on the link clock
        self._next_heartbeat_vehicle_s = math.inf   # on the vehicle clock (inf: not known at the last one)
        self._text_held: tuple[int, int, float, tm.StatusText] | None = None  # (id, next chunk, link t, so far)
        self._commands: dict[int, deque[PendingCommand]] = {}
        self._upload = MissionUpload(self.send)
        self._params: dict[str, deque[PendingParam]] = {}
        self._signing = None
        self.other_sources = 0   # messages from other systems/components than the vehicle, ignored
        self.fence: FenceDownload | None = None   # the vehicle's fence download (None: not asked)

    def require_signing(self, key: bytes, unix_clock: Callable[[], float] = time.time, link_id: int = 0) -> None:
        """MAVLink 2 signing (cosim.signing): sign every command; ignore telemetry that is not
        signed with `key` (unsigned, wrongly signed or replayed), even when it claims to be the
        vehicle - the vehicle is identified from signed HEARTBEATs only.

        unix_clock: UNIX seconds for the timestamps: the wall clock on a real link (default),
        a fixed epoch + simulated time in a lock-stepped co-simulation.
        """
        self._signing = enable_signing(self._mav, key, unix_clock=unix_clock, link_id=link_id)

    @property
    def refused(self) -> dict[str, int]:
        """Packets refused by signing ('unsigned', 'bad_signature', 'replayed'; empty when off)."""
        return dict(self._signing.refused) if self._signing is not None else {}

    # ----------------------------------------------------------------- plumbing
    def add_hook(self, fn: Callable[[str, bytes, float], None]) -> None:
        """Call fn('in'|'out', raw packet bytes, vehicle time s) for every message."""
        self._hooks.append(fn)

    def _emit(self, raw: bytes) -> None:
        self.sent += 1
        for fn in self._hooks:
            fn("out", raw, self.vehicle_time_s)
        self.transport.write(raw)

    def send(self, msg) -> None:
        """Encode and send any pymavlink message object from this component."""
        self._mav.send(msg)

    @property
    def connected(self) -> bool:
        return self.vehicle is not None

    @property
    def flavour(self) -> str | None:
        return None if self.vehicle is None else self.vehicle.flavour

    @property
    def mode(self) -> str | None:
        """The vehicle's current mode name (ArduPlane names, or 'AUTO.LOITER' style for PX4)."""
        return self._mode_name

    def seconds_since_heartbeat(self) -> float:
        """Link-clock seconds since the vehicle's last HEARTBEAT (inf before the first)."""
        if self.last_heartbeat_s is None:
            return math.inf
        return self.clock() - self.last_heartbeat_s

    def vehicle_clock_now(self, now_s: float | None = None) -> float | None:
        """The vehicle's time now: its latest stamp carried forward on the link clock; None before one."""
        if not self.vehicle_clock_known:
            return None
        now = self.clock() if now_s is None else now_s
        return self.vehicle_time_s + max(0.0, now - self._t_link_at_vehicle_s)

    def close(self) -> None:
        self.transport.close()

    # --------------------------------------------------------------------- poll
    def poll(self) -> list[tm.TelemetryEvent]:
        """Parse what arrived, answer the mission protocol, send due heartbeats and re-sends.

        Returns the telemetry events from the vehicle, in arrival order.
        """
        now_s = self.clock()
        events: list[tm.TelemetryEvent] = []
        if self._signing is not None:
            self._signing.advance()
        data = self.transport.read()
        if data:
            for msg in parse_packets(self._mav, data):
                if msg.get_type() == "BAD_DATA" or (self._signing is not None and self._signing.unverifiable(msg)):
                    continue
                self._handle(msg, now_s, events)
        if self._text_held is not None and now_s - self._text_held[2] > STATUSTEXT_HOLD_S:
            events.append(self._text_held[3])  # a text of exactly 50 characters: no shorter chunk follows
            self._text_held = None
        if self._heartbeat_due(now_s):
            self.send(self._mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                                                 mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE))
        self._service_retries(now_s)
        return events

    def _heartbeat_due(self, now_s: float) -> bool:
        """One period after the last heartbeat on the link clock or on the vehicle's (see Clocks)."""
        period = self.heartbeat_period_s
        v_now = self.vehicle_clock_now(now_s)
        on_link = now_s >= self._next_heartbeat_s
        if not on_link and (v_now is None or v_now < self._next_heartbeat_vehicle_s):
            return False
        if on_link:
            # On a fixed grid (no drift with the caller's tick length); after a gap, restart it.
            nxt = self._next_heartbeat_s + period
            self._next_heartbeat_s = nxt if nxt > now_s else now_s + period
        else:
            self._next_heartbeat_s = now_s + period  # the vehicle's clock came first: both start again
        self._next_heartbeat_vehicle_s = math.inf if v_now is None else v_now + period + HEARTBEAT_STAMP_SLACK_S
        return True

    def _read_clock(self, msg, now_s: float, events: list) -> None:
        """Advance the vehicle clock from a message of the vehicle (any message before identification)."""
        ms = getattr(msg, "time_boot_ms", None)
        if ms is None:
            return
        boot_s = ms / 1000.0
        if self.vehicle is not None and boot_s < self._boot_high_s - RESTART_BACKSTEP_S:
            self._on_restart(boot_s, events)
        if boot_s > self._boot_high_s:
            self._boot_high_s = boot_s
        t_msg = boot_s + self._boot_offset_s
        if t_msg > self.vehicle_time_s:
            self.vehicle_time_s = t_msg
            self._t_link_at_vehicle_s = now_s
        self.vehicle_clock_known = True

    def _on_restart(self, boot_s: float, events: list) -> None:
        self.restarts += 1
        events.append(tm.VehicleRestart(self.vehicle_time_s, self._boot_high_s, boot_s))
        self._boot_offset_s = self.vehicle_time_s - boot_s  # the link's vehicle clock runs on from here
        self._boot_high_s = -math.inf
        self.home = None            # set again by the restarted vehicle
        self.last_position = None
        if self.request_home:
            self.home_request = self.request_message("HOME_POSITION")

    def _handle(self, msg, now_s: float, events: list) -> None:
        self.received += 1
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.vehicle is None or src == (self.vehicle.sysid, self.vehicle.compid):
            self._read_clock(msg, now_s, events)
        for fn in self._hooks:
            fn("in", bytes(msg.get_msgbuf()), self.vehicle_time_s)
        if self.vehicle is None:
            if (kind == "HEARTBEAT" and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
                    and msg.type != mavlink2.MAV_TYPE_GCS):
                flavour = "px4" if msg.autopilot == mavlink2.MAV_AUTOPILOT_PX4 else "ardupilot"
                self.vehicle = VehicleInfo(src[0], src[1], msg.type, msg.autopilot, flavour)
                self._boot_high_s = -math.inf  # restarts are judged on the vehicle's own stamps from here
                if src[0] in self._early_homes:
                    self.home = self._early_homes[src[0]]  # sent before we knew the vehicle: still its home
                self._early_homes.clear()
                if self.request_home:
                    # Home is sent when it changes or on request: ask, in case we came late.
                    self.home_request = self.request_message("HOME_POSITION")
            else:
                if kind == "HOME_POSITION":
                    self._early_homes[src[0]] = _home_of(msg)
                return
        if src != (self.vehicle.sysid, self.vehicle.compid):
            self.other_sources += 1
            return  # another GCS or component on the network: not our vehicle
        event = tm.decode(msg, self.vehicle_time_s, self._boot_offset_s)
        if kind == "HEARTBEAT":
            self.last_heartbeat_s = now_s
            self.system_status = msg.system_status
            self.armed = event.armed
            if msg.custom_mode != self.custom_mode:
                previous = self._mode_name
                self.custom_mode = msg.custom_mode
                self._mode_name = tm.mode_name(msg.custom_mode, self.vehicle.flavour)
                events.append(tm.ModeChange(event.t_s, msg.custom_mode, self._mode_name, previous))
        elif kind == "COMMAND_ACK":
            self._on_command_ack(msg, now_s)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._upload.on_request(msg.seq, now_s)
            return
        elif kind == "MISSION_ACK":
            self._upload.on_ack(msg.type, self.vehicle_time_s)
            return
        elif kind == "PARAM_VALUE":
            self._on_param_value(event, now_s)
        elif kind == "HOME_POSITION":
            self.home = _home_of(msg)
        elif kind == "GLOBAL_POSITION_INT":
            self.last_position = event
        elif kind in ("MISSION_COUNT", "MISSION_ITEM_INT") and getattr(msg, "mission_type", 0) == FENCE:
            if self.fence is not None:
                self.fence.on_message(msg, now_s)
            return
        elif kind in ("SYS_STATUS", "BATTERY_STATUS"):
            if (kind == "SYS_STATUS" and self.fence is None
                    and msg.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_GEOFENCE):
                self.download_fence()
            for name, reason in event.impossible:
                counts = self.impossible.setdefault(name, {})
                counts[reason] = counts.get(reason, 0) + 1
        elif kind == "STATUSTEXT":
            event = self._join_statustext(msg, event, now_s, events)
        if event is not None:
            events.append(event)

    def _join_statustext(self, msg, event: tm.StatusText, now_s: float, events: list) -> tm.StatusText | None:
        """The whole text once its last chunk is in (see Texts), else None."""
        text_id, chunk = getattr(msg, "id", 0), getattr(msg, "chunk_seq", 0)
        held = self._text_held
        if held is not None and (text_id != held[0] or chunk != held[1]):
            events.append(held[3])  # its continuation never came
            held = self._text_held = None
        last = text_id == 0 or len(event.text) < STATUSTEXT_CHARS
        if held is not None:
            event = tm.StatusText(held[3].t_s, held[3].severity, held[3].text + event.text)
        if last:
            self._text_held = None
            return event
        self._text_held = (text_id, chunk + 1, now_s, event)
        return None

    # ---------------------------------------------------------------- readiness
    def not_ready_for_mission(self) -> str | None:
        """None when the vehicle can take a mission now, else what it still lacks (one short phrase).

        Ready means: identified (a HEARTBEAT), past its boot (HEARTBEAT system_status not
        UNINIT / BOOT / CALIBRATING, and on ArduPilot not in its INITIALISING mode; on PX4
        UNINIT is a failing pre-flight check, which does not count), home
        known (a HOME_POSITION: the autopilot sets it at its first GPS fix) and a position
        seen (GLOBAL_POSITION_INT: whether it is airborne decides the take-off).
        """
        if self.vehicle is None:
            return "no vehicle HEARTBEAT yet"
        booting = _PX4_BOOTING_STATES if self.flavour == "px4" else _BOOTING_STATES
        if self.system_status in booting or (
                self.flavour != "px4" and self.custom_mode == _ARDUPLANE_INITIALISING):
            status = mavlink2.enums["MAV_STATE"].get(self.system_status)
            return f"vehicle INITIALISING ({status.name if status else self.system_status})"
        if self.home is None:
            return "home position not known yet (no HOME_POSITION: the autopilot sets home at its first GPS fix)"
        if self.last_position is None:
            return "no position (GLOBAL_POSITION_INT) from the vehicle yet"
        return None

    @property
    def airborne(self) -> bool | None:
        """Is the aircraft flying? None before a position. ArduPilot: HEARTBEAT system_status
        ACTIVE (ArduPlane's `is_flying()`); otherwise, and on PX4 (ACTIVE = armed there), the
        last position is more than AIRBORNE_RELATIVE_ALT_M above home or moving faster than
        AIRBORNE_GROUNDSPEED_MPS over the ground."""
        p = self.last_position
        if p is None:
            return None
        if self.flavour != "px4" and self.system_status == mavlink2.MAV_STATE_ACTIVE:
            return True
        return (p.relative_alt_m > AIRBORNE_RELATIVE_ALT_M
                or math.hypot(p.vel_ned_mps[0], p.vel_ned_mps[1]) > AIRBORNE_GROUNDSPEED_MPS)

    # ----------------------------------------------------------------- commands
    def _target(self) -> tuple[int, int]:
        if self.vehicle is None:
            raise RuntimeError("no vehicle yet: poll() until link.connected (or wait_vehicle on a real link)")
        return self.vehicle.sysid, self.vehicle.compid

    def command_long(self, command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, p5=0.0, p6=0.0, p7=0.0) -> PendingCommand:
        """Send a COMMAND_LONG (re-sent with confirmation 1, 2, ... until acknowledged)."""
        ts, tc = self._target()
        build = lambda conf: self._mav.command_long_encode(ts, tc, command, conf, p1, p2, p3, p4, p5, p6, p7)
        return self._start_command(command, build)

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                    x: int = 0, y: int = 0, z: float = 0.0) -> PendingCommand:
        """Send a COMMAND_INT (x, y: lat/lon in 1e7 degrees; z: metres in `frame`)."""
        ts, tc = self._target()
        build = lambda conf: self._mav.command_int_encode(ts, tc, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)
        return self._start_command(command, build)

    def _start_command(self, command: int, build) -> PendingCommand:
        pending = PendingCommand(command, build, self.max_tries, self.retry_interval_s)
        self._commands.setdefault(command, deque()).append(pending)
        self._send_command(pending, self.clock())
        return pending

    def _send_command(self, pending: PendingCommand, now_s: float) -> None:
        self.send(pending._build(min(pending.tries, 255)))
        pending.tries += 1
        pending.t_last_sent_s = now_s

    def _on_command_ack(self, msg, now_s: float) -> None:
        queue = self._commands.get(msg.command)
        if not queue:
            return
        pending = queue[0]
        if msg.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            pending.t_last_sent_s = now_s  # the vehicle is working on it: do not re-send yet
            return
        queue.popleft()
        pending.result = msg.result
        error = None if msg.result == mavlink2.MAV_RESULT_ACCEPTED else \
            f"{pending.name}: vehicle answered MAV_RESULT_{tm.MAV_RESULT_NAMES.get(msg.result, msg.result)}"
        pending._finish(self.vehicle_time_s, error)

    def download_fence(self) -> FenceDownload:
        """Ask the vehicle for its fence (supersedes a download in flight)."""
        self.fence = FenceDownload(self._mav, self.send, self._target(), self.clock(), self.retry_interval_s,
                                   self.max_tries)
        return self.fence

    @property
    def fence_items(self) -> list[tuple[int, float, float, float]] | None:
        """The vehicle's fence items (command, lat_deg, lon_deg, param1), once downloaded; else None."""
        f = self.fence
        return list(f.items) if f is not None and f.ok else None

    def _service_retries(self, now_s: float) -> None:
        if self.fence is not None and not self.fence.done:
            self.fence.service(now_s)
        if self._upload.mission is None and not any(self._commands.values()) and not any(self._params.values()):
            return  # the common tick: nothing awaits an answer
        hold = self.hold_when_silent_s
        if hold is not None and self.last_heartbeat_s is not None and now_s - self.last_heartbeat_s > hold:
            return  # the link is down: what awaits an answer is held, neither re-sent nor given up, until it is back
        for queue in self._commands.values():
            for pending in list(queue):
                if not pending._due(now_s):
                    continue
                if pending._timed_out():
                    queue.remove(pending)
                    pending._finish(self.vehicle_time_s, f"{pending.name}: no COMMAND_ACK after "
                                    f"{pending.tries} tries ({pending.tries * pending.retry_interval_s:g} s): timed out")
                else:
                    self._send_command(pending, now_s)
        self._upload.service(now_s, self.vehicle_time_s)
        for queue in self._params.values():
            for pending in list(queue):
                if not pending._due(now_s):
                    continue
                if pending._timed_out():
                    queue.remove(pending)
                    pending._finish(self.vehicle_time_s, f"parameter {pending.name}: no PARAM_VALUE after "
                                    f"{pending.tries} tries: timed out")
                else:
                    self.send(pending._build())
                    pending.tries += 1
                    pending.t_last_sent_s = now_s

    # ------------------------------------------------------- high-level commands
    def set_mode(self, mode: str | int) -> PendingCommand:
        """MAV_CMD_DO_SET_MODE. `mode`: an ArduPlane name ('GUIDED', 'AUTO', 'RTL', 'LOITER', ...)
        or an ArduPlane number; on PX4 the name is mapped to its main/sub mode."""
        name = tm.ARDUPLANE_MODES.get(mode, str(mode)) if isinstance(mode, int) else mode.upper()
        custom = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.flavour == "px4":
            if name not in _PX4_EQUIVALENT:
                raise ValueError(f"mode {mode!r} has no PX4 equivalent here")
            main, sub = _PX4_EQUIVALENT[name]
            sub_number = tm.PX4_AUTO_SUB[sub] if isinstance(sub, str) else sub
            return self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, custom, tm.PX4_MAIN[main], sub_number)
        if name not in _ARDUPLANE_NUMBERS:
            raise ValueError(f"unknown ArduPlane mode {mode!r}")
        return self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, custom, _ARDUPLANE_NUMBERS[name])

    def set_message_interval(self, message: str | int, rate_hz: float) -> PendingCommand:
        """MAV_CMD_SET_MESSAGE_INTERVAL: `rate_hz` > 0 streams, 0 stops (interval -1)."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, message_id(message), interval_us)

    def request_streams(self, rates_hz: dict[str, float] | None = None) -> list[PendingCommand]:
        """Ask for each message at its rate (default `DEFAULT_RATES_HZ`)."""
        return [self.set_message_interval(name, hz) for name, hz in (rates_hz or DEFAULT_RATES_HZ).items()]

    def request_message(self, message: str | int) -> PendingCommand:
        """MAV_CMD_REQUEST_MESSAGE: have the vehicle send one message now (e.g. HOME_POSITION)."""
        return self.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, message_id(message))

    def _home_amsl_m(self) -> float:
        if self.home is not None:
            return self.home[2]
        if self.last_position is not None:
            return self.last_position.alt_m - self.last_position.relative_alt_m
        return 0.0

    def reposition(self, lat_deg: float, lon_deg: float, relative_alt_m: float,
                   radius_m: float, clockwise: bool = True) -> PendingCommand:
        """Fly to (lat, lon) at `relative_alt_m` above home and circle it at `radius_m`.

        ArduPilot: COMMAND_INT DO_REPOSITION with the change-mode flag (switches to
        GUIDED). PX4: COMMAND_INT DO_ORBIT (radius sign = direction).
        """
        x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        if self.flavour == "px4":
            radius = abs(radius_m) if clockwise else -abs(radius_m)
            return self.command_int(mavlink2.MAV_CMD_DO_ORBIT, mavlink2.MAV_FRAME_GLOBAL_INT,
                                    radius, math.nan, math.nan, math.nan, x, y, self._home_amsl_m() + relative_alt_m)
        return self.command_int(mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                -1.0, mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, abs(radius_m),
                                0.0 if clockwise else 1.0, x, y, relative_alt_m)

    def change_speed(self, airspeed_mps: float) -> PendingCommand:
        """MAV_CMD_DO_CHANGE_SPEED (airspeed, throttle unchanged). ArduPlane takes it in GUIDED/AUTO."""
        return self.command_long(mavlink2.MAV_CMD_DO_CHANGE_SPEED, 0, airspeed_mps, -1)

    def return_to_launch(self) -> PendingCommand:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        return self.command_long(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    # ------------------------------------------------------------------ mission
    def upload_mission(self, waypoints: list[tuple[float, float, float]], *, takeoff_alt_m: float | None = None,
                       takeoff_pitch_deg: float = TAKEOFF_PITCH_DEG) -> PendingMission:
        """Upload NAV_WAYPOINTs [(lat deg, lon deg, alt m above home), ...].

        ArduPilot gets seq 0 = home (its convention; the vehicle keeps its own home)
        then the waypoints as 1..n; PX4 gets the waypoints from seq 0. With
        `takeoff_alt_m`, a MAV_CMD_NAV_TAKEOFF to that height above home comes first
        (seq 1 on ArduPilot, 0 on PX4; param1 = `takeoff_pitch_deg`, the plane's minimum
        climb pitch; its lat/lon the first waypoint's: ArduPlane ignores them, PX4 climbs
        out towards them), so an aircraft on the ground launches in AUTO. Start it with
        `start_mission()`. A new upload supersedes one still running.

        Raises ValueError on ArduPilot while home is unknown (no HOME_POSITION yet):
        wait for `not_ready_for_mission()` to be None first.
        """
        ts, tc = self._target()
        items = []  # (frame, command, param1, lat deg, lon deg, z m)
        if self.flavour != "px4":
            if self.home is None:
                raise ValueError("no mission without home: the vehicle has sent no HOME_POSITION yet "
                                 "(wait until not_ready_for_mission() is None)")
            lat, lon, alt = self.home
            items.append((mavlink2.MAV_FRAME_GLOBAL_INT, mavlink2.MAV_CMD_NAV_WAYPOINT, 0, lat, lon, alt))
        if takeoff_alt_m is not None:
            if not waypoints:
                raise ValueError("a take-off needs a first waypoint to climb out towards")
            lat, lon, _ = waypoints[0]
            items.append((mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_TAKEOFF,
                          float(takeoff_pitch_deg), lat, lon, float(takeoff_alt_m)))
        for lat, lon, alt in waypoints:
            items.append((mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT, 0, lat, lon, alt))
        msgs = [self._mav.mission_item_int_encode(ts, tc, seq, frame, command, 0, 1, p1, 0, 0, 0,
                                                  int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
                for seq, (frame, command, p1, lat, lon, alt) in enumerate(items)]
        build_count = lambda: self._mav.mission_count_encode(ts, tc, len(msgs))
        mission = PendingMission(msgs, build_count, self.max_tries, self.retry_interval_s)
        self._upload.start(mission, self.clock(), self.vehicle_time_s)
        return mission

    def clear_mission(self) -> PendingMission:
        """MISSION_CLEAR_ALL (mission items), answered by MISSION_ACK: `.accepted` once cleared.

        It runs in the upload's place (one at a time; it supersedes an upload in flight).
        PX4 checks a mission's feasibility only when it changes (same items, same CRC: no new
        check), so a mission it rejected is cleared before it is uploaded again."""
        ts, tc = self._target()
        build = lambda: self._mav.mission_clear_all_encode(ts, tc, mavlink2.MAV_MISSION_TYPE_MISSION)
        mission = PendingMission([], build, self.max_tries, self.retry_interval_s, label="mission clear")
        self._upload.start(mission, self.clock(), self.vehicle_time_s)
        return mission

    def start_mission(self) -> PendingCommand:
        """Switch to AUTO (PX4: AUTO.MISSION) to fly the uploaded mission."""
        return self.set_mode("AUTO")

    # --------------------------------------------------------------- parameters
    def get_param(self, name: str) -> PendingParam:
        """PARAM_REQUEST_READ by name; `.value` when the PARAM_VALUE arrives."""
        ts, tc = self._target()
        build = lambda: self._mav.param_request_read_encode(ts, tc, name.encode("ascii"), -1)
        return self._start_param(name, build, None)

    def set_param(self, name: str, value: float) -> PendingParam:
        """PARAM_SET (REAL32); `.accepted` when the vehicle echoes the new value."""
        ts, tc = self._target()
        build = lambda: self._mav.param_set_encode(ts, tc, name.encode("ascii"), float(value),
                                                   mavlink2.MAV_PARAM_TYPE_REAL32)
        return self._start_param(name, build, float(value))

    def _start_param(self, name, build, requested) -> PendingParam:
        pending = PendingParam(name, build, requested, self.max_tries, self.retry_interval_s)
        self._params.setdefault(name, deque()).append(pending)
        self.send(build())
        pending.tries = 1
        pending.t_last_sent_s = self.clock()
        return pending

    def _on_param_value(self, event: tm.ParamValue, now_s: float) -> None:
        queue = self._params.get(event.name)
        while queue:
            pending = queue.popleft()
            pending.value = event.value
            error = None
            if not pending._matches(event.value):
                error = f"parameter {pending.name}: vehicle kept {event.value:g}, not {pending.requested:g}"
            pending._finish(self.vehicle_time_s, error)

    # ---------------------------------------------- blocking helpers (real links)
    def wait_vehicle(self, timeout_s: float = 10.0, *, sleep: Callable[[float], None] = time.sleep) -> VehicleInfo:
        """Poll until the first vehicle HEARTBEAT; UserError after `timeout_s` on the link clock."""
        t0 = self.clock()
        while self.vehicle is None:
            self.poll()
            if self.vehicle is not None:
                break
            if self.clock() - t0 > timeout_s:
                raise UserError(f"no MAVLink vehicle answered on {self.transport.description} "
                                f"within {timeout_s:g} s (no HEARTBEAT from an autopilot)")
            sleep(0.01)
        return self.vehicle

    def wait(self, pending, timeout_s: float | None = None, *,
             sleep: Callable[[float], None] = time.sleep):
        """Poll until `pending` is done (its own retries bound the wait); returns it.

        Events that arrive meanwhile are dropped: use poll() yourself if you need them.
        """
        t0 = self.clock()
        while not pending.done:
            self.poll()
            if timeout_s is not None and self.clock() - t0 > timeout_s:
                break
            if not pending.done:
                sleep(0.005)
        return pending


def _home_of(msg) -> tuple[float, float, float]:
    """HOME_POSITION -> (lat deg, lon deg, alt m AMSL)."""
    return msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3


class RepositionRoute:
    """Fly waypoints as successive DO_REPOSITIONs instead of an uploaded mission.

        route = RepositionRoute(link, [(lat_deg, lon_deg, relative_alt_m), ...], acceptance_m=30.0)
        route.start()
        for each Position event: route.update(event)

    The aircraft is sent to waypoint k (GUIDED circles it at `radius_m`); once
    it is within `radius_m + acceptance_m` of it (horizontal: it has reached
    the circle), waypoint k+1 is commanded. After the last one it keeps
    circling it (`done` = True). A small `radius_m` makes the corners tight.
    A refused or unanswered reposition is re-issued up to `max_reissues`
    times, then `error` says why and the route stops.
    """

    def __init__(self, link: Link, waypoints: list[tuple[float, float, float]], *,
                 acceptance_m: float = 30.0, radius_m: float = 60.0, clockwise: bool = True, max_reissues: int = 3):
        from cosim.geo import GeoOrigin  # local frames round each waypoint, for the distance test

        if not waypoints:
            raise ValueError("RepositionRoute needs at least one waypoint")
        self.link = link
        self.waypoints = list(waypoints)
        self._frames = [GeoOrigin(lat, lon, 0.0) for lat, lon, _ in self.waypoints]
        self.acceptance_m = acceptance_m
        self.radius_m = radius_m
        self.clockwise = clockwise
        self.max_reissues = max_reissues
        self.index = 0
        self.pending: PendingCommand | None = None
        self.reissues = 0
        self.done = False
        self.error: str | None = None

    def _command(self) -> None:
        lat, lon, alt = self.waypoints[self.index]
        self.pending = self.link.reposition(lat, lon, alt, radius_m=self.radius_m, clockwise=self.clockwise)

    def start(self) -> PendingCommand:
        self._command()
        return self.pending

    def update(self, position: tm.Position) -> None:
        """Advance on a Position event (call with every one)."""
        if self.error is not None or self.pending is None:
            return
        if self.pending.done and not self.pending.accepted:
            if self.reissues >= self.max_reissues:
                self.error = f"route waypoint {self.index}: {self.pending.error}"
                return
            self.reissues += 1
            self._command()
            return
        e, n, _ = self._frames[self.index].to_enu(position.lat_deg, position.lon_deg, 0.0)
        if math.hypot(e, n) > self.radius_m + self.acceptance_m:
            return
        if self.index == len(self.waypoints) - 1:
            self.done = True
            return
        self.index += 1
        self.reissues = 0
        self._command()
