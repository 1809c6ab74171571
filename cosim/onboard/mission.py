"""The mission loop of the companion computer: link + sniffer + position filter + planner.

    mission = Mission(link, frames, config, logs)
    while not mission.finished:
        mission.tick()          # lock-step: once per co-simulation tick; real: in a loop

Everything is driven by the vehicle's clock (`link.vehicle_time_s`, from the
autopilot's `time_boot_ms`); nothing here reads the wall clock, so the same
code runs lock-stepped against the simulation and against a real autopilot.

Phases: connect (first HEARTBEAT; ask for the telemetry rates) -> wait (until
the vehicle is ready: past its boot, home known, a position seen; see
`Link.not_ready_for_mission`) -> setup (upload the scan as a mission - after a
NAV_TAKEOFF when the aircraft is on the ground -, retried while ArduPlane
answers MAV_MISSION_NO_SPACE; then AUTO) -> scan -> search (each planner
decision becomes a DO_REPOSITION circle) -> return (RTL, until the aircraft is
back over home) -> done. `terminated` says why it ended (`TERMINATIONS`): the
search ends converged | budget | battery_reserve (then RTL); the mission stops
without flying the search on link_lost (no HEARTBEAT for LINK_TIMEOUT_S),
not_ready (not ready within `ready_timeout_s`), mission_refused (the vehicle
answered the upload with an error, NO_SPACE after NO_SPACE_TRIES tries),
mission_timeout (it never finished the upload protocol) or mode_refused (AUTO
refused). `failures` keeps each problem's sentence.

`report(text)` (default: nothing) hears, as it happens, what the mission waits
for, what it uploads, each refusal and retry, the launch and every ending; the
commands pass one that prints to stderr.

Frames are placed where the position filter says the drone was at each frame's
own time, then handed to the planner. The reserve rule watches the energy the
autopilot reports (BATTERY_STATUS energy consumed, else SYS_STATUS remaining %)
against the cost of flying home into the reported wind (WIND, or PX4's WIND_COV)
plus the reserve. Battery values the telemetry finds impossible (PX4's own
simulated battery: negative current and charge) arrive as None, so such a
vehicle is treated as one without battery telemetry: no power estimate, no
reserve rule; `link.impossible` counts them for the run's summary.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cosim.geo import GeoOrigin
from cosim.onboard.mavlink import telemetry as tm
from cosim.onboard.energy import ReserveRule, wind_to_en
from cosim.frames import Frame
from cosim.onboard.mission_logs import MissionLogs
from cosim.onboard.navfilter import NavFilter
from cosim.onboard.locate.bayes_planner import BayesParams, BayesPlanner
from cosim.onboard.locate.planner import Area, Planner, PlannerParams

SEARCH_ENDINGS = ("converged", "budget", "battery_reserve")  # the search ran: the aircraft is sent home (RTL)
# The mission stops without an RTL: the link is gone, or the search never began.
STOPS = ("link_lost", "not_ready", "mission_refused", "mission_timeout", "mode_refused")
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
# STATUSTEXT at this severity or worse (MAV_SEVERITY_WARNING = 4) is reported before the launch
# (ArduPlane's "PreArm: ..." reasons, "Only 0 items are supported").
REPORT_SEVERITY = 4
# The reserve rule wants means, not one gust: the electrical power is the slope of the
# autopilot's energy counter (BATTERY_STATUS) over this window (a 1 Hz sample of V * I
# misses the current's spikes and read 20 % low), the wind an average over WIND_TAU_S.
POWER_WINDOW_S = 60.0
POWER_TAU_S = 30.0  # smoothing of V * I when the autopilot reports no energy counter
WIND_TAU_S = 60.0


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
                 rng: np.random.Generator, report: Callable[[str], None] | None = None):
        self.link = link
        self.report = report if report is not None else _quiet
        self.frames = frames
        self.config = config
        self.logs = logs
        self.planner = (Planner(config.area, config.planner, rng) if config.bayes is None
                        else BayesPlanner(config.area, config.planner, rng, config.bayes))
        self.nav = NavFilter()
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
        self._power_w: float | None = None
        self._energy_hist: deque[tuple[float, float]] = deque()  # (t_s, energy consumed J)
        self._t_power_s: float | None = None
        self._energy_used_wh = 0.0
        self._remaining_wh = config.capacity_wh
        self._battery_pct: float | None = None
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

    # ----------------------------------------------------------------- the tick
    def tick(self) -> None:
        if self.finished:
            return
        for event in self.link.poll():
            self._on_event(event)
        self._t_s = max(self._t_s, self.link.vehicle_time_s)
        if self.link.connected and self.link.seconds_since_heartbeat() > LINK_TIMEOUT_S:
            self._fail("link_lost", f"link lost: no HEARTBEAT from the vehicle for {LINK_TIMEOUT_S:g} s "
                                    f"(phase {self.phase})")
            return
        if self.phase == "connect" and self.link.connected:
            self._connect()
        if self.phase == "wait":
            self._wait_ready()
        elif self.phase == "setup":
            self._check_setup()
        elif self.phase in ("scan", "search"):
            if self._takeoff_alt_m is not None:
                self._watch_launch()
            self._take_frames()
            self._search_step()
        elif self.phase == "return":
            self._take_frames()
            self._return_step()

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
        elif isinstance(ev, tm.StatusText):
            before_launch = self.phase in ("connect", "wait", "setup") or (
                self._takeoff_alt_m is not None and "airborne" not in self._launch_said)
            if ev.severity <= REPORT_SEVERITY and before_launch:
                self.report(f"vehicle says: {ev.text}")

    def _on_position(self, ev: tm.Position) -> None:
        c = self.config
        e, n, _ = c.origin.to_enu(ev.lat_deg, ev.lon_deg, ev.alt_m)
        up = ev.relative_alt_m
        vn, ve, vd = ev.vel_ned_mps
        self.nav.add_fix(ev.t_s, (e, n, up), (ve, vn, -vd))
        self._position = (e, n, up)
        home = self.link.home
        if home is not None and home is not self._home_seen:
            he, hn, _ = c.origin.to_enu(*home)
            self._home_en, self._home_seen = (he, hn), home
        if self.phase in ("scan", "search", "return"):
            self.planner.on_position(ev.t_s, e, n, up)
        if self.logs is not None:
            gs = math.hypot(vn, ve)
            self.logs.track.row((f"{ev.t_s:.3f}", f"{ev.lat_deg:.7f}", f"{ev.lon_deg:.7f}", f"{ev.alt_m:.2f}",
                                 f"{e:.2f}", f"{n:.2f}", f"{up:.2f}", f"{gs:.2f}", f"{self._airspeed_mps:.2f}",
                                 self.link.mode or "", "" if self._battery_pct is None else f"{self._battery_pct:.0f}",
                                 f"{self._energy_used_wh:.4f}", self.phase))

    def _on_wind(self, ev: tm.Wind) -> None:
        w = wind_to_en(ev.speed_mps, ev.from_deg)
        if self._t_wind_s is None:
            self._wind_en = w
        else:
            a = min(1.0, max(0.0, ev.t_s - self._t_wind_s) / WIND_TAU_S)
            self._wind_en = tuple(old + a * (new - old) for old, new in zip(self._wind_en, w))
        self._t_wind_s = ev.t_s

    def _on_battery(self, ev: tm.Battery) -> None:
        if ev.energy_consumed_j is not None:
            hist = self._energy_hist
            hist.append((ev.t_s, ev.energy_consumed_j))
            while len(hist) > 2 and hist[1][0] <= ev.t_s - POWER_WINDOW_S:
                hist.popleft()
            span_s = hist[-1][0] - hist[0][0]
            if span_s >= POWER_WINDOW_S / 4:
                self._power_w = (hist[-1][1] - hist[0][1]) / span_s
        elif ev.voltage_v is not None and ev.current_a is not None and ev.source == "SYS_STATUS" \
                and not self._energy_hist:
            p = ev.voltage_v * ev.current_a
            if self._power_w is None:
                self._power_w = p
            else:
                a = min(1.0, max(0.0, ev.t_s - self._t_power_s) / POWER_TAU_S)
                self._power_w += a * (p - self._power_w)
            self._t_power_s = ev.t_s
        if ev.energy_consumed_j is not None:
            self._energy_used_wh = ev.energy_consumed_j / 3600.0
            self._remaining_wh = self.config.capacity_wh - self._energy_used_wh
        elif ev.remaining_pct is not None and ev.source == "SYS_STATUS":
            self._remaining_wh = self.config.capacity_wh * ev.remaining_pct / 100.0
            self._energy_used_wh = self.config.capacity_wh - self._remaining_wh
        if ev.remaining_pct is not None:
            self._battery_pct = ev.remaining_pct

    # ------------------------------------------------------------------ phases
    def _latlon(self, east_m: float, north_m: float) -> tuple[float, float]:
        lat, lon, _ = self.config.origin.to_geodetic(east_m, north_m, 0.0)
        return lat, lon

    def _connect(self) -> None:
        v = self.link.vehicle
        self.report(f"vehicle found: {v.flavour} (sysid {v.sysid}, component {v.compid}), mode {self.link.mode}")
        self.link.request_streams(self.config.stream_rates_hz)
        self.phase = "wait"

    def _wait_ready(self) -> None:
        """Upload the scan once the vehicle is ready; say what it waits for; give up after ready_timeout_s."""
        reason = self.link.not_ready_for_mission()
        if reason is None:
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

    def _upload(self) -> None:
        c = self.config
        waypoints = [(*self._latlon(e, n), c.alt_m) for e, n in self.planner.scan_waypoints()]
        takeoff = None if self.link.airborne else min(c.takeoff_alt_m, c.alt_m)
        self._pending_upload = self.link.upload_mission(waypoints, takeoff_alt_m=takeoff)
        self._takeoff_alt_m = takeoff
        self._upload_tries += 1
        # ArduPilot numbers the items from 1 after home at 0; PX4 from 0. A take-off comes first.
        first_seq = (0 if self.link.flavour == "px4" else 1) + (takeoff is not None)
        self._scan_last_seq = first_seq + len(waypoints) - 1
        if self._upload_tries == 1:
            lat, lon, alt = self.link.home
            how = (f"after a NAV_TAKEOFF to {takeoff:g} m (the aircraft is on the ground)" if takeoff is not None
                   else "no take-off (the aircraft is airborne)")
            self.report(f"vehicle ready (home {lat:.6f}, {lon:.6f}, {alt:.1f} m): uploading the scan, "
                        f"{len(waypoints)} waypoints at {c.alt_m:g} m, {how}")
        self.phase = "setup"

    def _check_setup(self) -> None:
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
        if start.done and start.accepted:
            self.phase = "scan"
            self.report("AUTO: flying the scan" + (" from its NAV_TAKEOFF" if self._takeoff_alt_m is not None else ""))
        elif start.done:
            self._fail("mode_refused", f"could not switch to AUTO for the scan: {start.error}")

    def _watch_launch(self) -> None:
        """Say, once each, that a ground start waits to be armed, and when it is airborne."""
        said = self._launch_said
        if "airborne" in said:
            return
        if self.link.airborne:
            said.add("airborne")
            self.report(f"airborne: climbing out to {self._takeoff_alt_m:g} m, then the scan")
        elif self.link.armed is False and "disarmed" not in said:
            said.add("disarmed")
            self.report("on the ground in AUTO but disarmed: arm the aircraft (e.g. MAVProxy `arm throttle`) "
                        "and ArduPlane launches on the NAV_TAKEOFF; the mission never arms it")
        elif self.link.armed and "armed" not in said:
            said.add("armed")
            self.report("armed on the ground: waiting for the launch")

    def _fail(self, reason: str, message: str) -> None:
        """End the mission for `reason` (a TERMINATIONS entry) without flying on; `message` says why."""
        self.failures.append(message)
        self.report(message)
        self._end_search(reason)
        self._finish()

    def _take_frames(self) -> None:
        for f in self.frames.frames_until(self._t_s):
            pos = self.nav.position_at(f.t_s)
            if pos is None:
                self.frames_dropped["no_position_yet"] = self.frames_dropped.get("no_position_yet", 0) + 1
                continue
            e, n, up = (float(v) for v in pos)
            if self.phase in ("scan", "search"):
                self.planner.on_measurement(f.t_s, f.mac, f.rssi_dbm, e, n, up)
            self.frames_kept[f.mac] = self.frames_kept.get(f.mac, 0) + 1
            self.placed_frames.setdefault(f.mac, []).append((f.t_s, e, n, up))
            if self.logs is not None:
                self.logs.packets.row((f"{f.t_s:.6f}", f.mac, f.rssi_dbm, f.seq, f.channel, f"{e:.2f}", f"{n:.2f}",
                                       f"{up:.2f}"))

    def _search_step(self) -> None:
        t = self._t_s
        if self.planner.phase == "search" and self.phase == "scan":
            self.phase = "search"
        self.planner.on_flight_state(wind_en=self._wind_en, airspeed_mps=self.config.airspeed_mps,
                                     remaining_wh=self._remaining_wh, power_w=self._power_w,
                                     home_en=self._home_en, reserve_wh=self.reserve.reserve_wh)
        decision = self.planner.decide(t)
        self._record_estimates(t)
        if decision is not None and decision.kind == "circle":
            lat, lon = self._latlon(*decision.center_en)
            self.link.reposition(lat, lon, self.config.alt_m, radius_m=decision.radius_m or self.config.loiter_radius_m)
            self.decisions += 1
        elif decision is not None and decision.kind == "done":
            self._snapshot(t, final=True)
            self._end_search(decision.reason)
            return
        self._snapshot(t)
        if self._position is None or self._power_w is None:
            return
        # The rule is a pure function of these; telemetry changes them a few times a second.
        inputs = (self._remaining_wh, self._position, self._home_en, self._wind_en, self._power_w)
        if inputs == self._reserve_inputs:
            return
        self._reserve_inputs = inputs
        if self.reserve.must_return(self._remaining_wh, self._position[:2], self._home_en, self.config.airspeed_mps,
                                    self._wind_en, self._power_w):
            self._snapshot(t, final=True)
            self._end_search("battery_reserve")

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
        return self._energy_used_wh

    @property
    def remaining_wh(self) -> float:
        return self._remaining_wh

    @property
    def power_w(self) -> float | None:
        return self._power_w

    @property
    def wind_en(self) -> tuple[float, float]:
        """The smoothed wind the reserve rule and planner use: (east, north) m/s it blows along."""
        return self._wind_en


def _quiet(_text: str) -> None:
    """The default report: say nothing (the lock-stepped co-simulation)."""
