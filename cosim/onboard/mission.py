"""The mission loop of the companion computer: link + sniffer + position filter + planner.

    mission = Mission(link, frames, config, logs)
    while not mission.finished:
        mission.tick()          # lock-step: once per co-simulation tick; real: in a loop

Everything is driven by the vehicle's clock (`link.vehicle_time_s`, from the
autopilot's `time_boot_ms`); nothing here reads the wall clock, so the same
code runs lock-stepped against the simulation and against a real autopilot.

Phases: connect (first HEARTBEAT; ask for the telemetry rates) -> wait (until
the vehicle is ready: past its boot, home known, a position seen; see
`Link.not_ready_for_mission`; home within `home_margin_m` of the scenario's
area) -> setup (upload the scan as a mission - after a NAV_TAKEOFF when the
aircraft is on the ground -, retried while ArduPlane answers
MAV_MISSION_NO_SPACE; then AUTO) -> scan -> search (each planner decision
becomes a DO_REPOSITION circle) -> return (RTL, until the aircraft is back
over home) -> done. `terminated` says why it ended (`TERMINATIONS`): the
search ends converged | budget | battery_reserve (then RTL); the mission stops
without flying the search on link_lost (no HEARTBEAT for `link_timeout_s`, default LINK_TIMEOUT_S),
not_ready (not ready within `ready_timeout_s`), home_far (the vehicle's home
is not at the scenario's area: the scan would be flown wherever home is),
mission_refused (the vehicle answered the upload with an error, NO_SPACE
after NO_SPACE_TRIES tries), mission_timeout (it never finished the upload
protocol), mode_refused (AUTO refused) or mission_rejected (see below).
`failures` keeps each problem's sentence.

Rejected missions. PX4 takes an upload (MISSION_ACK ACCEPTED) and only then
checks it: one it finds infeasible (its fixed-wing default wants a landing in
every mission: "Mission rejected: Landing waypoint/pattern required") it keeps
but never flies, and says so in MISSION_CURRENT.mission_state = NO_MISSION and
in a STATUSTEXT (sent only where a ground station shares the link). Either,
after an accepted upload and before the scan has reached an item, puts the
mission in phase rejected: it reports the vehicle's reason, and uploads the
scan again (after MISSION_CLEAR_ALL: PX4 checks a mission again only when it
changes) once the vehicle's parameters change (a PARAM_VALUE burst, settled
for PARAM_SETTLE_S) or once it has restarted (`VehicleRestart`: its readiness
is awaited first), at most REUPLOADS times; a vehicle that reports a mission
it will fly again (any other mission_state) resumes the scan. It ends as
mission_rejected, with the vehicle's reason, when nothing changes within
`rejected_timeout_s` (vehicle time) of a rejection, or when the vehicle
rejects the last of the REUPLOADS re-uploads too.

`report(text)` (default: nothing) hears, as it happens, what the mission waits
for, what it uploads, each refusal, rejection and retry, the launch and every
ending, and every PROGRESS_PERIOD_S of vehicle time a progress line (phase,
mission item - and how long it has not moved -, frames, estimate, energy); the
commands pass one that prints to stderr.

Airspeed. With `command_airspeed` the scenario's airspeed is commanded
(MAV_CMD_DO_CHANGE_SPEED) when the scan starts and again at every later entry
into AUTO or GUIDED (ArduPlane forgets it at each mode change). `cosim search`
and `cosim hil --mission` set it; `cosim run` does not (the simulated autopilot
cruises at the scenario's airspeed already, and its runs stay byte-identical).

Geofence (geofence.py, docs/failsafes.md). No circle or scan waypoint is sent outside the
area grown by `fence_margin_m`, or outside the vehicle's own fence once the link has downloaded
it (the scan waits for that download): a proposal outside is clipped to the nearest circle
inside, or refused when none fits; each is reported, logged in geofence.csv and counted
(`geofence_counts`).

Frames are placed where the position filter says the drone was at each frame's
own time, then handed to the planner under their device's key: with `identity`
"device" the device id the online association gives (onboard/radio/associate.py:
one phone behind many random addresses is one device), with "mac" the address
itself (one device per address, the paper's way). The reserve rule watches the energy the
autopilot reports (BATTERY_STATUS energy consumed, else SYS_STATUS remaining %)
against the cost of flying home into the reported wind (WIND, or PX4's WIND_COV)
plus the reserve (`BatteryWatch`: the power, the energy used and left, and whose
pack - the scenario's, or the vehicle's own where its telemetry shows another;
`battery.source`). Battery values
the telemetry finds impossible (PX4's own simulated battery: negative current
and charge) arrive as None, so such a vehicle is treated as one without battery
telemetry: no power estimate, no reserve rule; `link.impossible` counts them
for the run's summary.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cosim.geo import GeoOrigin, great_circle_m
from cosim.onboard import checkpoint
from cosim.onboard.link_watch import LinkWatch
from cosim.onboard.mavlink.link import HOLD_WHEN_SILENT_S
from cosim.onboard.mavlink import telemetry as tm
from cosim.onboard.position_trust import PositionTrust, frame_problem
from cosim.onboard.battery_watch import BatteryWatch
from cosim.onboard.energy import ReserveRule, wind_to_en
from cosim.onboard.geofence import CommandFence
from cosim.frames import Frame
from cosim.onboard.mission_logs import MissionLogs
from cosim.onboard.navfilter import NavFilter
from cosim.onboard.radio.associate import Associator
from cosim.onboard.locate.bayes_planner import BayesParams, BayesPlanner
from cosim.onboard.locate.planner import Area, Planner, PlannerParams

SEARCH_ENDINGS = ("converged", "budget", "battery_reserve")  # the search ran: the aircraft is sent home (RTL)
# The mission stops without an RTL: the link is gone, or the search never began.
STOPS = ("link_lost", "not_ready", "home_far", "mission_refused", "mission_timeout", "mode_refused",
         "mission_rejected", "vehicle_failsafe")
TERMINATIONS = (*SEARCH_ENDINGS, *STOPS)

# Seconds without a vehicle HEARTBEAT (on the link clock) before the link counts as lost.
LINK_TIMEOUT_S = 5.0
# Back home when this close to the home point (beyond the RTL circle's radius).
HOME_REACHED_MARGIN_M = 40.0
# Give up waiting for the aircraft to come home after this long (s of vehicle time).
RETURN_TIMEOUT_S = 600.0
# Before the upload (seconds of vehicle time): ask again for HOME_POSITION this often while it is unknown.
HOME_REQUEST_PERIOD_S = 5.0
# ArduPlane answers MAV_MISSION_NO_SPACE while its mission storage is not set up (at boot):
# try the upload this many times in all, this far apart (vehicle time).
NO_SPACE_TRIES = 10
NO_SPACE_RETRY_S = 2.0
# After an accepted upload, PX4 checks the mission at once, but a MISSION_CURRENT sent meanwhile
# still describes the old one: NO_MISSION means rejected only this long after the ACK (vehicle s).
MISSION_CHECK_GRACE_S = 3.0
# A rejected mission is uploaded again this many times at most (after parameter changes, restarts).
REUPLOADS = 5
# Upload again this long (vehicle s) after the last PARAM_VALUE of a burst (a parameter file loads many).
PARAM_SETTLE_S = 3.0
# A progress line every this many vehicle seconds. It says so when the scan has made no
# progress (no new mission item, not STALL_MOVE_M flown) for STALL_S.
PROGRESS_PERIOD_S = 30.0
STALL_S = 60.0
STALL_MOVE_M = 50.0
# Modes ArduPlane (and PX4) fly a commanded airspeed in; ArduPlane resets it on entering any mode.
SPEED_MODES = ("AUTO", "GUIDED", "AUTO.MISSION", "AUTO.LOITER")
# STATUSTEXT at this severity or worse (MAV_SEVERITY_WARNING = 4) is reported before the launch
# (ArduPlane's "PreArm: ..." reasons, "Only 0 items are supported").
REPORT_SEVERITY = 4
# The reserve rule wants means, not one gust: the wind is an average over WIND_TAU_S
# (the power one over a window, see battery_watch.py).
WIND_TAU_S = 60.0
# Phases in which the aircraft flies the mission: a lost link is waited for (link_watch.py).
FLYING_PHASES = ("scan", "search", "return", "failsafe")
# Modes the autopilot's own failsafes fly; entering one unasked ends the search for as long as it lasts.
FAILSAFE_MODES = ("RTL", "AUTO.RTL", "QRTL")
# Modes an operator hands control back in, after a failsafe.
CONTROL_MODES = ("AUTO", "GUIDED", "AUTO.MISSION", "AUTO.LOITER")
# Once home in a failsafe, the mission waits this long (vehicle s) for control back, then ends.
FAILSAFE_WAIT_S = 120.0


class FrameSource(Protocol):
    """Where the mission's probe requests come from (simulation, pcap replay, live interface)."""

    def frames_until(self, t_s: float) -> list[Frame]:
        """The frames with t_s up to the vehicle time `t_s` not delivered yet, in time order."""


@dataclass(frozen=True)
class MissionConfig:
    origin: GeoOrigin
    area: Area
    alt_m: float  # above home
    airspeed_mps: float
    loiter_radius_m: float
    planner: PlannerParams
    capacity_wh: float
    reserve_pct: float
    home_en: tuple[float, float]  # used until the vehicle reports its home
    stream_rates_hz: dict = field(default_factory=lambda: {
        "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0, "ATTITUDE": 1.0, "VFR_HUD": 1.0,
        "SYS_STATUS": 1.0, "BATTERY_STATUS": 1.0, "WIND": 1.0, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0,
        "NAV_CONTROLLER_OUTPUT": 0.0})  # 0: off (the mission does not read it)
    focus_mac: str | None = None  # the device of the posterior snapshots (None: the planner's first)
    snapshot_times_s: tuple[float, ...] = (305.0, 532.0)  # the paper's 5:05 and 8:52; the end is added
    snapshot_grid: int = 50
    bayes: BayesParams | None = None  # the Bayesian locator (planner.method: bayes); None: the paper's GP-EI
    takeoff_alt_m: float = 30.0  # NAV_TAKEOFF height above home for a ground start (at most alt_m)
    ready_timeout_s: float = 300.0  # vehicle seconds to wait for a ready vehicle before giving up
    rejected_timeout_s: float = 600.0  # vehicle seconds a rejected mission waits for a fix (parameters, restart)
    # The vehicle's home may lie this far outside the area (as the scenario's own flight.home_en may).
    home_margin_m: float = 2000.0
    command_airspeed: bool = False  # DO_CHANGE_SPEED to airspeed_mps (see the module docstring)
    # The command-layer geofence (geofence.py): no circle or waypoint sent reaches further than this
    # outside the area (a loiter of loiter_radius_m centred on the area's edge stays inside).
    fence_margin_m: float = 100.0
    identity: str = "mac"  # "device": frames keyed by associated device id; "mac": by address


@dataclass
class Snapshot:
    """The focus device's posterior maps at t_s. kind "rssi" (the paper's GP): mean and std of
    RSSI (dB); kind "position" (bayes): position density (1/m^2) and the 90 % region (1 inside)."""

    t_s: float
    n: int
    mean: np.ndarray  # (grid, grid), rows north
    std: np.ndarray
    estimate: tuple[float, float]
    kind: str = "rssi"


class Mission:
    """See the module docstring."""

    def __init__(self, link, frames: FrameSource, config: MissionConfig, logs: MissionLogs | None,
                 rng: np.random.Generator, report: Callable[[str], None] | None = None,
                 link_timeout_s: float = LINK_TIMEOUT_S, observers: tuple = (),
                 reconnect: Callable[[], None] | None = None):
        self.link = link
        self.observers = observers  # on_tick(mission) after each tick: ground_report.py, live_maps.py
        self.link_timeout_s = link_timeout_s  # no HEARTBEAT this long (link clock): link_lost
        self.report = report if report is not None else _quiet
        self.frames = frames
        self.config = config
        self.logs = logs
        self.planner = (Planner(config.area, config.planner, rng) if config.bayes is None
                        else BayesPlanner(config.area, config.planner, rng, config.bayes))
        self.nav = NavFilter()
        self.associator = Associator() if config.identity == "device" else None
        self.frames_by_address: dict[tuple[str, str], int] = {}  # (address, device key) -> frames
        self.reserve = ReserveRule(config.capacity_wh, config.reserve_pct)
        self.phase = "connect"
        self.terminated: str | None = None
        self.finished = False
        self.t_end_search_s: float | None = None
        self.estimate_history: list[tuple[float, str, float, float]] = []  # (t, mac, east, north)
        self.first_fix_t_s: dict[str, float] = {}
        self.frames_kept: dict[str, int] = {}
        self.frames_dropped: dict[str, int] = {}
        self.placed_frames: dict[str, list[tuple[float, float, float, float]]] = {}  # mac -> (t, e, n, up)
        self.decisions = 0
        self.snapshots: list[Snapshot] = []
        self.failures: list[str] = []
        self._pending_upload = None
        self._pending_start = None
        self._pending_rtl = None
        self._position: tuple[float, float, float] | None = None
        self._t_s = 0.0
        self._wind_en = (0.0, 0.0)
        self._t_wind_s: float | None = None
        self._airspeed_mps = config.airspeed_mps
        self.battery = BatteryWatch(config.capacity_wh, self.report)
        self._home_en = config.home_en
        self._reserve_inputs: tuple | None = None  # what the reserve rule last saw
        self._home_seen = None  # the link's home the last _home_en was converted from
        self._snap_next = 0
        self._last_est: dict[str, tuple] = {}
        self._t_return_s: float | None = None
        self.t_home_s: float | None = None
        self._scan_last_seq: int | None = None
        self._wait_reason: str | None = None
        self._t_wait0_s: float | None = None  # vehicle time the readiness wait started (once it has a clock)
        self._t_home_asked_s = 0.0
        self._upload_tries = 0
        self._t_retry_upload_s: float | None = None
        self._takeoff_alt_m: float | None = None  # the uploaded NAV_TAKEOFF's height, None: none uploaded
        self._launch_said: set[str] = set()
        self.t_start_s: float | None = None  # vehicle time the scan started (AUTO accepted): mission time 0
        self.rejection: str | None = None  # the vehicle's reason while it rejects the uploaded mission
        self.reuploads = 0
        self._t_rejected_s: float | None = None
        self._t_params_s: float | None = None  # last PARAM_VALUE while rejected
        self._params_changed: list[str] = []
        self._clear_first = False  # the next upload clears the vehicle's mission first
        self._rejection_from_text = False
        self._pending_clear = None
        self._scan_progressed = False  # an item of the uploaded mission was reached
        self._mission_seq: int | None = None  # MISSION_CURRENT.seq
        self._t_moved_s: float | None = None  # vehicle time the scan last made progress (item, or STALL_MOVE_M)
        self._moved_from: tuple[float, float] | None = None
        self._t_progress_s: float | None = None
        self.airspeed_command: str | None = None  # None: not sent; 'accepted' or the vehicle's refusal
        self._speed_pending: list = []
        self.watch = LinkWatch(self.report, reconnect)
        if hasattr(link, "hold_when_silent_s"):  # a command in flight outlives a lost link (link.py)
            link.hold_when_silent_s = HOLD_WHEN_SILENT_S
        self.trust = PositionTrust()
        self.frames_flagged: dict[str, int] = {}  # frames kept in packets.csv without a position, by reason
        self.frames_invalid: dict[str, int] = {}  # frames no radio can have heard, by reason
        self.failsafes: list[dict] = []  # the autopilot's own failsafes seen: mode, t_s, outcome
        self._failsafe_from: str | None = None
        self._t_failsafe_home_s: float | None = None
        self._last_reposition: tuple | None = None
        self._resume_state: dict | None = None
        self._saved: tuple | None = None
        self.fence = CommandFence((config.area.width_m, config.area.height_m), config.fence_margin_m)
        self.geofence_counts = {"clipped": 0, "refused": 0}
        self._vehicle_fence_seen = None  # the link's FenceDownload the fence was last built from

    # ----------------------------------------------------------------- the tick
    def tick(self) -> None:
        if self.finished:
            return
        for event in self.link.poll():
            self._on_event(event)
        self._t_s = max(self._t_s, self.link.vehicle_time_s)
        silent_s = self.link.seconds_since_heartbeat() if self.link.connected else 0.0
        if silent_s > self.link_timeout_s:
            if self.phase not in FLYING_PHASES or (self.watch.down and not self.watch.waiting(self.link.clock())):
                self._fail("link_lost", f"link lost: no HEARTBEAT from the vehicle for {self.link_timeout_s:g} s "
                                        f"(phase {self.phase})" if not self.watch.down else
                           f"link lost: no HEARTBEAT from the vehicle for {silent_s:.0f} s (phase {self.phase}): "
                           f"gave up waiting")
            elif not self.watch.down:
                self.watch.went_down(self.link.clock(), silent_s, self._t_s, self.phase)
            return
        if self.watch.down:
            self.watch.came_back(self.link.clock())
        self._refresh_fence()
        if self.phase == "connect" and self.link.connected:
            self._connect()
        if self.phase in ("scan", "search") and self.link.mode in FAILSAFE_MODES:
            self._enter_failsafe()
        if self.phase == "wait":
            self._wait_ready()
        elif self.phase == "setup":
            self._check_setup()
        elif self.phase == "scan" and self.rejection is not None:
            self._enter_rejected()
        elif self.phase in ("scan", "search"):
            if self._takeoff_alt_m is not None:
                self._watch_launch()
            self._take_frames()
            if self._launched:
                self._search_step()
        elif self.phase == "return":
            self._take_frames()
            self._return_step()
        if self.phase == "rejected":
            self._take_frames()
            self._rejected_step()
        if self.phase == "failsafe":
            self._take_frames()
            self._failsafe_step()
        self._checkpoint()
        if self._speed_pending:
            self._check_speed()
        if not self.finished and self.phase != "connect":
            self._progress()
        for observer in self.observers:
            observer.on_tick(self)

    # ------------------------------------------------------------- telemetry
    def _on_event(self, ev) -> None:
        if isinstance(ev, tm.Position):
            self._on_position(ev)
        elif isinstance(ev, tm.Battery):
            self._on_battery(ev)
        elif isinstance(ev, tm.Wind):
            self._on_wind(ev)
        elif isinstance(ev, tm.VfrHud):
            self._airspeed_mps = ev.airspeed_mps
        elif isinstance(ev, tm.MissionProgress):
            if ev.reached and self._scan_last_seq is not None and ev.seq >= self._scan_last_seq:
                self.planner.notify_scan_done(ev.t_s)
            self._on_mission_progress(ev)
        elif isinstance(ev, tm.StatusText):
            before_launch = self.phase in ("connect", "wait", "setup", "rejected") or (
                self._takeoff_alt_m is not None and "airborne" not in self._launch_said)
            if ev.rejects_mission and self._accepted_upload_t_s() is not None:
                self._note_rejection(ev.text, from_text=True)
            elif ev.severity <= REPORT_SEVERITY and before_launch:
                self.report(f"vehicle says: {ev.text}")
        elif isinstance(ev, tm.ParamValue):
            if self.phase == "rejected":
                self._t_params_s = ev.t_s
                if ev.name not in self._params_changed:
                    self._params_changed.append(ev.name)
        elif isinstance(ev, tm.ModeChange):
            if self.config.command_airspeed and self.phase in ("scan", "search") and ev.mode in SPEED_MODES:
                self._command_airspeed()
        elif isinstance(ev, tm.VehicleRestart):
            self._on_restart(ev)
        elif isinstance(ev, tm.GpsRaw):
            self.trust.on_gps(ev.t_s, ev.fix_type, ev.h_acc_m)

    def _on_position(self, ev: tm.Position) -> None:
        c = self.config
        e, n, _ = c.origin.to_enu(ev.lat_deg, ev.lon_deg, ev.alt_m)
        up = ev.relative_alt_m
        vn, ve, vd = ev.vel_ned_mps
        self.trust.on_position(ev.t_s, e, n, ve, vn)
        self.nav.add_fix(ev.t_s, (e, n, up), (ve, vn, -vd))
        self._position = (e, n, up)
        home = self.link.home
        if home is not None and home is not self._home_seen:
            he, hn, _ = c.origin.to_enu(*home)
            self._home_en, self._home_seen = (he, hn), home
        if self.phase in ("scan", "search", "return", "failsafe"):
            self.planner.on_position(ev.t_s, e, n, up)
        if self.phase == "scan":
            if self._moved_from is None:
                self._moved_from = (e, n)
            elif math.hypot(e - self._moved_from[0], n - self._moved_from[1]) > STALL_MOVE_M:
                self._moved_from, self._t_moved_s = (e, n), ev.t_s
        if self.logs is not None:
            gs = math.hypot(vn, ve)
            self.logs.track.row((f"{ev.t_s:.3f}", f"{ev.lat_deg:.7f}", f"{ev.lon_deg:.7f}", f"{ev.alt_m:.2f}",
                                 f"{e:.2f}", f"{n:.2f}", f"{up:.2f}", f"{gs:.2f}", f"{self._airspeed_mps:.2f}",
                                 self.link.mode or "", "" if self.battery.pct is None else f"{self.battery.pct:.0f}",
                                 f"{self.battery.energy_used_wh:.4f}", self.phase))

    def _on_wind(self, ev: tm.Wind) -> None:
        w = wind_to_en(ev.speed_mps, ev.from_deg)
        if self._t_wind_s is None:
            self._wind_en = w
        else:
            a = min(1.0, max(0.0, ev.t_s - self._t_wind_s) / WIND_TAU_S)
            self._wind_en = tuple(old + a * (new - old) for old, new in zip(self._wind_en, w))
        self._t_wind_s = ev.t_s

    def _on_battery(self, ev: tm.Battery) -> None:
        if self.battery.on_battery(ev):  # the vehicle's own pack replaces the scenario's
            self.reserve.capacity_wh = self.battery.capacity_wh

    # ------------------------------------------------------------------ phases
    def _latlon(self, east_m: float, north_m: float) -> tuple[float, float]:
        lat, lon, _ = self.config.origin.to_geodetic(east_m, north_m, 0.0)
        return lat, lon

    def _connect(self) -> None:
        v = self.link.vehicle
        self.report(f"vehicle found: {v.flavour} (sysid {v.sysid}, component {v.compid}), mode {self.link.mode}")
        self.link.request_streams(self.config.stream_rates_hz)
        self.phase = "wait"
        if self._resume_state is not None:
            self._resume()

    def _wait_ready(self) -> None:
        """Upload the scan once the vehicle is ready; say what it waits for; give up after ready_timeout_s."""
        reason = self.link.not_ready_for_mission()
        fence = getattr(self.link, "fence", None)
        if reason is None and fence is not None and not fence.done:
            reason = "the vehicle's fence is still downloading"
        if reason is None:
            if not self._home_far():
                self._upload()
            return
        if reason != self._wait_reason:
            self._wait_reason = reason
            self.report(f"waiting for the vehicle before uploading the scan: {reason}")
        if self._t_wait0_s is None:
            if self.link.vehicle_clock_known:  # timeouts run on the vehicle's clock, once it has one
                self._t_wait0_s = self._t_home_asked_s = self._t_s
            return
        if self.link.home is None and self._t_s - self._t_home_asked_s >= HOME_REQUEST_PERIOD_S:
            self._t_home_asked_s = self._t_s
            self.link.request_message("HOME_POSITION")  # sent when set or asked for: ask again
        if self._t_s - self._t_wait0_s > self.config.ready_timeout_s:
            self._fail("not_ready", f"the vehicle was not ready for the mission within "
                                    f"{self.config.ready_timeout_s:g} s: {reason}")

    def _home_far(self) -> bool:
        """End the mission (home_far) when the vehicle's home is not at the scenario's area."""
        c = self.config
        lat, lon, alt = self.link.home
        e, n, _ = c.origin.to_enu(lat, lon, alt)
        m = c.home_margin_m
        if -m <= e <= c.area.width_m + m and -m <= n <= c.area.height_m + m:
            return False
        d_km = great_circle_m(c.origin.lat_deg, c.origin.lon_deg, lat, lon) / 1000.0
        self._fail("home_far", f"the vehicle's home ({lat:.6f}, {lon:.6f}) is {d_km:,.1f} km from the scenario's "
                               f"origin ({c.origin.lat_deg:.6f}, {c.origin.lon_deg:.6f}), more than {m:g} m outside "
                               f"its {c.area.width_m:g} x {c.area.height_m:g} m area: the scan would be flown there. "
                               f"Start the autopilot at the area (ArduPilot SITL: sim_vehicle.py -l LAT,LON,ALT,HDG; "
                               f"PX4 SITL: PX4_HOME_LAT, PX4_HOME_LON) or set the scenario's area.origin at the "
                               f"vehicle's home")
        return True

    def _upload(self) -> None:
        c = self.config
        if self._clear_first:  # a re-upload: clear first (PX4 checks a mission only when it changes)
            self._clear_first = False
            self._pending_clear = self.link.clear_mission()
            self.phase = "setup"
            return
        fenced = (self._fenced("waypoint", (e, n), 0.0) for e, n in self.planner.scan_waypoints())
        waypoints = [(*self._latlon(*en), c.alt_m) for en in fenced if en is not None]
        takeoff = None if self.link.airborne else min(c.takeoff_alt_m, c.alt_m)
        self._pending_upload = self.link.upload_mission(waypoints, takeoff_alt_m=takeoff)
        self._takeoff_alt_m = takeoff
        self._upload_tries += 1
        # ArduPilot numbers the items from 1 after home at 0; PX4 from 0. A take-off comes first.
        first_seq = (0 if self.link.flavour == "px4" else 1) + (takeoff is not None)
        self._scan_last_seq = first_seq + len(waypoints) - 1
        if self._upload_tries == 1 and self.reuploads == 0:
            lat, lon, alt = self.link.home
            how = (f"after a NAV_TAKEOFF to {takeoff:g} m (the aircraft is on the ground)" if takeoff is not None
                   else "no take-off (the aircraft is airborne)")
            self.report(f"vehicle ready (home {lat:.6f}, {lon:.6f}, {alt:.1f} m): uploading the scan, "
                        f"{len(waypoints)} waypoints at {c.alt_m:g} m, {how}")
        self.phase = "setup"

    def _check_setup(self) -> None:
        if self._pending_clear is not None:
            clear = self._pending_clear
            if not clear.done:
                return
            self._pending_clear = None
            if not clear.accepted:
                self.report(f"the vehicle did not clear its mission ({clear.error}): uploading over it")
            self._upload()
            return
        up = self._pending_upload
        if self._t_retry_upload_s is not None:
            if self._t_s >= self._t_retry_upload_s:
                self._t_retry_upload_s = None
                self._upload()
            return
        if self._pending_start is None:
            if up.done and up.accepted:
                self.report(f"scan mission accepted ({up.count} items): switching to AUTO")
                self._pending_start = self.link.start_mission()
            elif up.done and up.no_space and self._upload_tries < NO_SPACE_TRIES:
                self._t_retry_upload_s = self._t_s + NO_SPACE_RETRY_S
                self.report(f"the vehicle has no room for the mission yet (MAV_MISSION_NO_SPACE: still starting?); "
                            f"upload {self._upload_tries + 1} of {NO_SPACE_TRIES} in {NO_SPACE_RETRY_S:g} s")
            elif up.done:
                tries = f" ({self._upload_tries} tries)" if self._upload_tries > 1 else ""
                self._fail("mission_refused" if up.refused else "mission_timeout",
                           f"scan mission upload failed{tries}: {up.error}")
            return
        start = self._pending_start
        if start.done and self.rejection is not None:
            if not start.accepted:
                self.report(f"AUTO refused ({start.error}): the vehicle rejects the mission")
            self._enter_rejected()
        elif start.done and start.accepted:
            self.phase = "scan"
            if self.t_start_s is None:
                self.t_start_s = self._t_s
            self._t_moved_s, self._moved_from = self._t_s, None
            self.report("AUTO: flying the scan" + (" from its NAV_TAKEOFF" if self._takeoff_alt_m is not None else ""))
            if self.config.command_airspeed and self.link.mode in SPEED_MODES:
                self._command_airspeed()  # already in AUTO: no ModeChange to come (see _on_event)
        elif start.done:
            self._fail("mode_refused", f"could not switch to AUTO for the scan: {start.error}")

    # ------------------------------------------------------- rejected missions
    def _accepted_upload_t_s(self) -> float | None:
        """Vehicle time the current scan upload was accepted; None while none is."""
        up = self._pending_upload
        return up.t_done_s if up is not None and up.accepted and self._pending_clear is None else None

    def _on_mission_progress(self, ev: tm.MissionProgress) -> None:
        if ev.reached:
            if self._accepted_upload_t_s() is not None and self.phase in ("scan", "search"):
                self._scan_progressed = True
            return
        if ev.seq != self._mission_seq:
            self._mission_seq, self._t_moved_s = ev.seq, ev.t_s
        t_ok = self._accepted_upload_t_s()
        if ev.state is None or t_ok is None or ev.t_s < t_ok + MISSION_CHECK_GRACE_S:
            return
        if ev.no_mission:
            self._note_rejection("the vehicle holds no mission it will fly (MISSION_CURRENT mission_state "
                                 "NO_MISSION after it accepted the upload)", from_text=False)
        elif self.rejection is not None and self.phase in ("setup", "rejected"):
            name = tm.MISSION_STATE_NAMES.get(ev.state, f"mission_state {ev.state}")
            self.report(f"the vehicle now takes the mission (MISSION_CURRENT {name}): switching to AUTO")
            self.rejection = None
            self._pending_start = self.link.start_mission()
            self.phase = "setup"

    def _note_rejection(self, reason: str, *, from_text: bool) -> None:
        if self._scan_progressed or self.phase not in ("setup", "scan", "rejected"):
            return  # the scan is flying (or over): the vehicle flies this mission
        if self.rejection is not None and not from_text and self._rejection_from_text:
            return  # keep the vehicle's own words
        if self.phase == "rejected" and self.rejection is not None and reason != self.rejection:
            self.report(f"the vehicle says: {reason}")
        self.rejection = reason
        self._rejection_from_text = from_text

    def _enter_rejected(self) -> None:
        reason = self.rejection
        self.phase = "rejected"
        self.t_start_s = None  # the scan never started: mission time begins with one the vehicle flies
        self._t_rejected_s = self._t_s
        self._t_params_s = None
        self._params_changed = []
        if self.reuploads >= REUPLOADS:
            self._fail("mission_rejected", f"the vehicle rejected the scan mission again after {self.reuploads} "
                                           f"re-uploads: {reason}")
            return
        hint = ""
        if "landing" in reason.lower():
            hint = (" (PX4 fixed wing wants a landing in every mission by default: set MIS_TKO_LAND_REQ to 0, "
                    "e.g. `param set MIS_TKO_LAND_REQ 0`)")
        elif not self._rejection_from_text:
            hint = (" (PX4 says why - 'Mission rejected: ...' - in a STATUSTEXT to a ground station on its link: "
                    "QGroundControl shows it)")
        self.report(f"the vehicle accepted the scan upload but will not fly it: {reason}{hint}. The scan is "
                    f"uploaded again after a parameter change or a restart of the vehicle ({REUPLOADS - self.reuploads} "
                    f"re-uploads left); the mission gives up {self.config.rejected_timeout_s:g} s (vehicle time) "
                    f"from now")

    def _rejected_step(self) -> None:
        if self._t_params_s is not None and self._t_s - self._t_params_s >= PARAM_SETTLE_S:
            names = ", ".join(self._params_changed[:5]) + (" ..." if len(self._params_changed) > 5 else "")
            self._reupload(f"the vehicle's parameters changed ({names})")
            return
        if self._t_s - self._t_rejected_s > self.config.rejected_timeout_s:
            self._fail("mission_rejected", f"the vehicle rejected the scan mission and nothing changed within "
                                           f"{self.config.rejected_timeout_s:g} s: {self.rejection}")

    def _reupload(self, why: str) -> None:
        self.reuploads += 1
        self.report(f"{why}: uploading the scan again ({self.reuploads} of {REUPLOADS})")
        self._restart_setup()
        self._upload()

    def _restart_setup(self) -> None:
        """Forget the last upload: the next one clears the vehicle's mission first."""
        self.rejection = None
        self._pending_upload = self._pending_start = self._pending_clear = None
        self._t_retry_upload_s = None
        self._upload_tries = 0
        self._clear_first = True
        if not self._scan_progressed:
            self.t_start_s = None
            self._launch_said -= {"disarmed", "armed"}  # said again for the new upload: when to arm

    def _on_restart(self, ev: tm.VehicleRestart) -> None:
        if self.phase in ("connect", "wait") or self.finished:
            return  # not uploaded yet: the readiness wait covers the restart
        if self._scan_progressed or self.phase not in ("setup", "scan", "rejected"):
            self.report(f"the vehicle restarted (its boot clock went back from {ev.previous_boot_s:.0f} s to "
                        f"{ev.boot_s:.0f} s) in phase {self.phase}: carrying on")
            return
        if self.phase == "rejected":
            self.reuploads += 1
        self.report(f"the vehicle restarted (boot clock back from {ev.previous_boot_s:.0f} s to {ev.boot_s:.0f} s): "
                    f"waiting for it to be ready, then uploading the scan again"
                    + (f" ({self.reuploads} of {REUPLOADS})" if self.phase == "rejected" else ""))
        self._restart_setup()
        self._wait_reason = None
        self._t_wait0_s = None
        self.phase = "wait"

    # ------------------------------------------------------------- airspeed
    def _command_airspeed(self) -> None:
        self._speed_pending.append(self.link.change_speed(self.config.airspeed_mps))

    def _check_speed(self) -> None:
        for cmd in [c for c in self._speed_pending if c.done]:
            self._speed_pending.remove(cmd)
            if cmd.accepted:
                if self.airspeed_command != "accepted":
                    self.report(f"airspeed {self.config.airspeed_mps:g} m/s commanded (DO_CHANGE_SPEED accepted)")
                self.airspeed_command = "accepted"
            elif self.airspeed_command != cmd.error:
                self.airspeed_command = cmd.error
                self.report(f"the vehicle did not take airspeed {self.config.airspeed_mps:g} m/s ({cmd.error}): "
                            f"it flies its own cruise airspeed")

    # ------------------------------------------------------------- progress
    def _progress(self) -> None:
        """A progress line every PROGRESS_PERIOD_S of vehicle time (never a silent wait)."""
        if not self.link.vehicle_clock_known:
            return
        t = self._t_s
        if self._t_progress_s is None:
            self._t_progress_s = t
            return
        if t - self._t_progress_s < PROGRESS_PERIOD_S:
            return
        self._t_progress_s = t
        self.report(progress_line(self, t))

    def _watch_launch(self) -> None:
        """Say, once each, that a ground start waits to be armed, and when it is airborne."""
        said = self._launch_said
        if "airborne" in said:
            return
        if self.link.airborne:
            said.add("airborne")
            self.planner.start_budget(self._t_s)  # the search budget counts from the launch
            self.report(f"airborne: climbing out to {self._takeoff_alt_m:g} m, then the scan")
        elif self.link.armed is False and "disarmed" not in said:
            said.add("disarmed")
            how = "`commander arm` in PX4's pxh shell" if self.link.flavour == "px4" else "MAVProxy `arm throttle`"
            self.report(f"on the ground in AUTO but disarmed: arm the aircraft (e.g. {how}) "
                        "and the autopilot launches on the NAV_TAKEOFF; the mission never arms it")
        elif self.link.armed and "armed" not in said:
            said.add("armed")
            self.report("armed on the ground: waiting for the launch")

    def _fail(self, reason: str, message: str) -> None:
        """End the mission for `reason` (a TERMINATIONS entry) without flying on; `message` says why."""
        self.failures.append(message)
        self.report(message)
        self._end_search(reason)
        self._finish()

    @property
    def _launched(self) -> bool:
        """Flying the scan: an airborne start, or a ground start once airborne. Before it the planner
        decides nothing: the wait for arming is no search (its budget counts from the launch)."""
        return self._takeoff_alt_m is None or "airborne" in self._launch_said

    def _take_frames(self) -> None:
        for f in self.frames.frames_until(self._t_s):
            bad = frame_problem(f, self._t_s)
            if bad is not None:  # no radio hears this: a broken sniffer or capture (not a frame to keep)
                self.frames_invalid[bad] = self.frames_invalid.get(bad, 0) + 1
                continue
            pos = self.nav.position_at(f.t_s)
            doubt = "no_position_yet" if pos is None else self.trust.problem_at(f.t_s)
            if doubt is not None:
                # Heard, but where? Kept (position left empty), never given to the locator.
                self.frames_flagged[doubt] = self.frames_flagged.get(doubt, 0) + 1
                if self.logs is not None:
                    self.logs.packets.row((f"{f.t_s:.6f}", f.mac, f.rssi_dbm, f.seq, f.channel, "", "", ""))
                continue
            e, n, up = (float(v) for v in pos)
            key = f.mac if self.associator is None else self.associator.assign(f, (e, n, up))
            if self.phase in ("scan", "search", "failsafe"):
                self.planner.on_measurement(f.t_s, key, f.rssi_dbm, e, n, up)
            self.frames_kept[key] = self.frames_kept.get(key, 0) + 1
            pair = (f.mac, key)
            self.frames_by_address[pair] = self.frames_by_address.get(pair, 0) + 1
            self.placed_frames.setdefault(key, []).append((f.t_s, e, n, up))
            if self.logs is not None:
                row = (f"{f.t_s:.6f}", f.mac, f.rssi_dbm, f.seq, f.channel, f"{e:.2f}", f"{n:.2f}", f"{up:.2f}")
                self.logs.packets.row(row if self.associator is None else row + (key,))

    def _search_step(self) -> None:
        t = self._t_s
        if self.planner.phase == "search" and self.phase == "scan":
            self.phase = "search"
        battery = self.battery
        self.planner.on_flight_state(wind_en=self._wind_en, airspeed_mps=self.config.airspeed_mps,
                                     remaining_wh=battery.remaining_wh, power_w=battery.power_w,
                                     home_en=self._home_en, reserve_wh=self.reserve.reserve_wh)
        decision = self.planner.decide(t)
        self._record_estimates(t)
        if decision is not None and decision.kind == "circle":
            radius_m = decision.radius_m or self.config.loiter_radius_m
            center_en = self._fenced("reposition", decision.center_en, radius_m)
            if center_en is not None:
                lat, lon = self._latlon(*center_en)
                self._last_reposition = (lat, lon, self.config.alt_m, radius_m)
                self.link.reposition(lat, lon, self.config.alt_m, radius_m=radius_m)
            self.decisions += 1
        elif decision is not None and decision.kind == "done":
            self._snapshot(t, final=True)
            self._end_search(decision.reason)
            return
        self._snapshot(t)
        if self._position is None or battery.power_w is None:
            return
        # The rule is a pure function of these; telemetry changes them a few times a second.
        inputs = (battery.remaining_wh, self._position, self._home_en, self._wind_en, battery.power_w)
        if inputs == self._reserve_inputs:
            return
        self._reserve_inputs = inputs
        if self.reserve.must_return(battery.remaining_wh, self._position[:2], self._home_en,
                                    self.config.airspeed_mps, self._wind_en, battery.power_w):
            self._snapshot(t, final=True)
            self._end_search("battery_reserve")

    # ------------------------------------------------------------- geofence
    def _refresh_fence(self) -> None:
        """Take the vehicle's fence into the command fence once the link has downloaded it."""
        download = getattr(self.link, "fence", None)
        if download is None or download is self._vehicle_fence_seen or not download.done:
            return
        self._vehicle_fence_seen = download
        if download.error is not None:
            self.failures.append(download.error)
            self.report(f"{download.error}: holding commands to the search area + {self.config.fence_margin_m:g} m")
            return
        origin = self.config.origin
        self.fence.set_vehicle_fence(download.items, lambda lat, lon: origin.to_enu(lat, lon, origin.alt_m)[:2])
        self.report(f"the vehicle's fence ({len(download.items)} items) downloaded: commands are held inside it")

    def _fenced(self, command: str, center_en, radius_m: float):
        """The centre to send for a proposed circle (None: refused); logs and counts what is not sent as proposed."""
        v = self.fence.check(center_en, radius_m)
        if v.kind == "ok":
            return v.center_en
        self.geofence_counts[v.kind] += 1
        pe, pn = center_en
        if v.kind == "clipped":
            self.report(f"geofence: {command} ({pe:.0f}, {pn:.0f}) r {radius_m:g} m leaves {v.reason}: "
                        f"sent at ({v.center_en[0]:.0f}, {v.center_en[1]:.0f}) instead")
        else:
            self.report(f"geofence: {command} ({pe:.0f}, {pn:.0f}) r {radius_m:g} m leaves {v.reason} and no "
                        f"circle of that radius fits: not sent")
        if self.logs is not None:
            se, sn = ("", "") if v.center_en is None else (f"{v.center_en[0]:.2f}", f"{v.center_en[1]:.2f}")
            self.logs.geofence_row((f"{self._t_s:.3f}", command, v.kind, f"{pe:.2f}", f"{pn:.2f}", f"{radius_m:g}",
                                    se, sn, v.reason))
        return v.center_en

    def _end_search(self, reason: str) -> None:
        if self.terminated is None:
            self.terminated = reason
            self.t_end_search_s = self._t_s
        if reason not in STOPS and self.phase != "return":
            self.report(f"search ended: {reason} at {self._t_s:.0f} s (vehicle time); returning home (RTL)")
            self._pending_rtl = self.link.return_to_launch()
            self._t_return_s = self._t_s
            self.phase = "return"

    def _return_step(self) -> None:
        if self._pending_rtl is not None and self._pending_rtl.done and not self._pending_rtl.accepted:
            self.failures.append(f"RTL refused: {self._pending_rtl.error}")
            self.report(f"RTL refused: {self._pending_rtl.error}; asking again")
            self._pending_rtl = self.link.return_to_launch()
        if self._position is not None:
            d = math.hypot(self._position[0] - self._home_en[0], self._position[1] - self._home_en[1])
            if d <= self.config.loiter_radius_m + HOME_REACHED_MARGIN_M:
                self.t_home_s = self._t_s
                self.report(f"back over home at {self._t_s:.0f} s: mission done ({self.terminated})")
                self._finish()
                return
        if self._t_s - self._t_return_s > RETURN_TIMEOUT_S:
            self.failures.append("the aircraft did not reach home within the return timeout")
            self.report(f"the aircraft did not reach home within {RETURN_TIMEOUT_S:g} s: mission stopped")
            self._finish()

    def _finish(self) -> None:
        self.phase = "done"
        self.finished = True
        if self.logs is not None:
            self.logs.close()

    # ------------------------------------------------- the autopilot's failsafe
    def _enter_failsafe(self) -> None:
        """The autopilot flies a failsafe (RTL) it was not asked for: no commands until it is over."""
        self._failsafe_from, self.phase = self.phase, "failsafe"
        self._t_failsafe_home_s = None
        self.failsafes.append({"t_s": round(self._t_s, 3), "mode": self.link.mode, "outcome": None})
        self.report(f"the autopilot flies its failsafe ({self.link.mode}) at {self._t_s:.0f} s, in phase "
                    f"{self._failsafe_from}: waiting - the mission resumes if control comes back (AUTO or GUIDED), "
                    f"ends once the aircraft is home otherwise")

    def _failsafe_step(self) -> None:
        mode = self.link.mode
        if mode in CONTROL_MODES:
            self.failsafes[-1]["outcome"] = "resumed"
            self.phase = self._failsafe_from
            self.report(f"control back ({mode}) at {self._t_s:.0f} s: resuming the {self.phase}")
            if self.phase == "search" and self._last_reposition is not None:
                self.link.reposition(*self._last_reposition[:3], radius_m=self._last_reposition[3])
            return
        if self._position is None:
            return
        d = math.hypot(self._position[0] - self._home_en[0], self._position[1] - self._home_en[1])
        if d > self.config.loiter_radius_m + HOME_REACHED_MARGIN_M:
            return
        if self._t_failsafe_home_s is None:
            self._t_failsafe_home_s = self.t_home_s = self._t_s
            self.report(f"home in the failsafe at {self._t_s:.0f} s: waiting {FAILSAFE_WAIT_S:g} s for control back")
        elif self._t_s - self._t_failsafe_home_s >= FAILSAFE_WAIT_S:
            self.failsafes[-1]["outcome"] = "ended"
            self.failures.append(f"the autopilot's failsafe ({mode}) brought the aircraft home; control did not "
                                 f"come back within {FAILSAFE_WAIT_S:g} s")
            self.report(f"{self.failures[-1]}: mission ended")
            if self.terminated is None:
                self.terminated, self.t_end_search_s = "vehicle_failsafe", self._failsafe_t_s()
            self._finish()

    def _failsafe_t_s(self) -> float:
        return self.failsafes[-1]["t_s"] if self.failsafes else self._t_s

    # ------------------------------------------------------------ resuming
    def resume_from(self, out_dir) -> dict:
        """Pick up the mission a killed process left in its run folder `out_dir` (checkpoint.py):
        its frames, positions and estimates replayed; the phase taken up once the vehicle is found."""
        state = checkpoint.restore(self, out_dir)
        self._resume_state = state
        self.decisions = state.get("decisions", 0)
        return state

    def _resume(self) -> None:
        s, self._resume_state = self._resume_state, None
        phase = s.get("phase")
        if phase not in FLYING_PHASES:
            self.report(f"resuming: the mission was in phase {phase}: starting it again")
            return
        self.t_start_s = s.get("t_start_s")
        self._takeoff_alt_m = s.get("takeoff_alt_m")
        self._scan_last_seq = s.get("scan_last_seq")
        self._launch_said = set(s.get("launch_said", ()))
        self._scan_progressed = True  # the vehicle flies this mission: no rejection to watch for
        self.terminated = s.get("terminated")
        self.t_end_search_s = s.get("t_end_search_s")
        if s.get("last_reposition") is not None:
            self._last_reposition = tuple(s["last_reposition"])
        phase = "search" if phase == "failsafe" and s.get("failsafe_from") == "search" else phase
        phase = "scan" if phase == "failsafe" else phase
        self.phase = phase
        n = sum(self.frames_kept.values())
        self.report(f"resumed in phase {phase} ({n} frames, {self.decisions} decisions from the run folder), "
                    f"vehicle in {self.link.mode}")
        if phase == "return":
            self._pending_rtl = self.link.return_to_launch()
            self._t_return_s = self._t_s
        elif phase == "search" and self._last_reposition is not None and self.link.mode not in FAILSAFE_MODES:
            self.link.reposition(*self._last_reposition[:3], radius_m=self._last_reposition[3])

    def _checkpoint(self) -> None:
        """Write mission_state.json when the phase or a decision changes (logs only)."""
        if self.logs is None or self._resume_state is not None:
            return
        key = (self.phase, self.decisions, self.terminated, self.planner.phase, len(self._launch_said))
        if key == self._saved:
            return
        self._saved = key
        checkpoint.save_state(self.logs.out_dir, {
            "phase": self.phase, "failsafe_from": self._failsafe_from, "t_s": self._t_s,
            "t_start_s": self.t_start_s, "takeoff_alt_m": self._takeoff_alt_m, "scan_last_seq": self._scan_last_seq,
            "launch_said": sorted(self._launch_said), "decisions": self.decisions, "terminated": self.terminated,
            "t_end_search_s": self.t_end_search_s, "planner_phase": self.planner.phase,
            "t_budget0_s": getattr(self.planner, "_t0", None), "last_reposition": self._last_reposition})

    # ------------------------------------------------------------ estimates
    def _record_estimates(self, t_s: float) -> None:
        for mac, est in self.planner.estimates.items():
            key = (est.t_s, est.east_m, est.north_m, est.converged)
            if self._last_est.get(mac) == key:
                continue
            self._last_est[mac] = key
            self.estimate_history.append((t_s, mac, est.east_m, est.north_m))
            if est.converged and mac not in self.first_fix_t_s:
                self.first_fix_t_s[mac] = t_s
            if self.logs is not None:
                self.logs.estimates.row((f"{t_s:.3f}", mac, f"{est.east_m:.2f}", f"{est.north_m:.2f}",
                                         est.n_measurements, int(est.converged)))
                if est.region_m2 is not None and self.logs.regions is not None:
                    self.logs.regions.row((f"{t_s:.3f}", mac, f"{est.region_m2:.0f}",
                                           " ".join(f"{e:.1f},{n:.1f}" for e, n in est.region_polygon_en)))

    def focus_mac(self) -> str | None:
        if self.config.focus_mac is not None:
            return self.config.focus_mac
        macs = self.planner.device_macs()
        return macs[0] if macs else None

    def _snapshot(self, t_s: float, final: bool = False) -> None:
        times = self.config.snapshot_times_s
        if not final and (self._snap_next >= len(times) or t_s < times[self._snap_next]):
            return
        if not final:
            self._snap_next += 1
        mac = self.focus_mac()
        if mac is None or mac not in self.planner.device_macs() or mac not in self.planner.estimates:
            return
        g = self.config.snapshot_grid
        a = self.config.area
        xs = (np.arange(g) + 0.5) * a.width_m / g
        ys = (np.arange(g) + 0.5) * a.height_m / g
        grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        mean, std = self.planner.posterior_maps(mac, grid)
        est = self.planner.estimates[mac]
        self.snapshots.append(Snapshot(t_s, self.planner.n_measurements(mac), mean.reshape(g, g), std.reshape(g, g),
                                       (est.east_m, est.north_m), "rssi" if self.config.bayes is None else "position"))

    # ----------------------------------------------------------------- status
    @property
    def energy_used_wh(self) -> float:
        return self.battery.energy_used_wh

    @property
    def remaining_wh(self) -> float:
        return self.battery.remaining_wh

    @property
    def power_w(self) -> float | None:
        return self.battery.power_w

    @property
    def wind_en(self) -> tuple[float, float]:
        """The smoothed wind the reserve rule and planner use: (east, north) m/s it blows along."""
        return self._wind_en


def progress_line(m: Mission, t_s: float) -> str:
    """One line on where the mission is at vehicle time t_s."""
    parts = [f"{m.phase} at {t_s:.0f} s", f"mode {m.link.mode}"]
    if m.t_start_s is not None:
        parts[0] += f" (mission time {t_s - m.t_start_s:.0f} s)"
    if m.phase == "wait":
        left = m.config.ready_timeout_s - (t_s - (m._t_wait0_s if m._t_wait0_s is not None else t_s))
        parts.append(f"waiting: {m._wait_reason} ({left:.0f} s left)")
    elif m.phase == "rejected":
        left = m.config.rejected_timeout_s - (t_s - m._t_rejected_s)
        parts.append(f"the vehicle still rejects the scan: {m.rejection} ({left:.0f} s left for a parameter "
                     f"change or a restart)")
    elif m.phase == "scan":
        if m._mission_seq is not None:
            parts.append(f"mission item {m._mission_seq}")
        if m._t_moved_s is not None and t_s - m._t_moved_s >= STALL_S:
            parts.append(f"no progress for {t_s - m._t_moved_s:.0f} s (no new mission item, not {STALL_MOVE_M:g} m "
                         f"flown)" + (": the aircraft is disarmed" if m.link.armed is False else ""))
    n_frames = sum(m.frames_kept.values())
    parts.append(f"{n_frames} frames from {len(m.frames_kept)} device{'s' if len(m.frames_kept) != 1 else ''}")
    mac = m.focus_mac()
    est = m.planner.estimates.get(mac) if mac is not None else None
    if est is not None:
        parts.append(f"estimate {mac} at ({est.east_m:.0f}, {est.north_m:.0f}) m from {est.n_measurements} "
                     f"measurements" + (", converged" if est.converged else ""))
    parts.append(f"{m.energy_used_wh:.1f} Wh used")
    return ", ".join(parts)


def _quiet(_text: str) -> None:
    """The default report: say nothing (the lock-stepped co-simulation)."""
