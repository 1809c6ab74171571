"""The mission loop of the companion computer: link + sniffer + position filter + planner.

    mission = Mission(link, frames, config, logs)
    while not mission.finished:
        mission.tick()          # lock-step: once per co-simulation tick; real: in a loop

Everything is driven by the vehicle's clock (`link.vehicle_time_s`, from the
autopilot's `time_boot_ms`); nothing here reads the wall clock, so the same
code runs lock-stepped against the simulation and against a real autopilot.

Phases: connect (first HEARTBEAT) -> setup (telemetry rates, upload the scan
as a mission) -> scan (AUTO) -> search (each planner decision becomes a
DO_REPOSITION circle) -> return (RTL, until the aircraft is back over home)
-> done. The mission ends the search with `terminated` = converged | budget |
battery_reserve | link_lost.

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

TERMINATIONS = ("converged", "budget", "battery_reserve", "link_lost")

# Seconds without a vehicle HEARTBEAT (on the link clock) before the link counts as lost.
LINK_TIMEOUT_S = 5.0
# Back home when this close to the home point (beyond the RTL circle's radius).
HOME_REACHED_MARGIN_M = 40.0
# Give up waiting for the aircraft to come home after this long (s of vehicle time).
RETURN_TIMEOUT_S = 600.0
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
                 rng: np.random.Generator):
        self.link = link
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

    # ----------------------------------------------------------------- the tick
    def tick(self) -> None:
        if self.finished:
            return
        for event in self.link.poll():
            self._on_event(event)
        self._t_s = max(self._t_s, self.link.vehicle_time_s)
        if self.link.connected and self.link.seconds_since_heartbeat() > LINK_TIMEOUT_S:
            self._end_search("link_lost")
            self._finish()
            return
        if self.phase == "connect":
            if self.link.connected:
                self._setup()
        elif self.phase == "setup":
            self._check_setup()
        elif self.phase in ("scan", "search"):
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

    def _setup(self) -> None:
        self.link.request_streams(self.config.stream_rates_hz)
        waypoints = [(*self._latlon(e, n), self.config.alt_m) for e, n in self.planner.scan_waypoints()]
        self._pending_upload = self.link.upload_mission(waypoints)
        # ArduPilot numbers the scan 1..n after home at 0; PX4 0..n-1.
        self._scan_last_seq = len(waypoints) - (1 if self.link.flavour == "px4" else 0)
        self.phase = "setup"

    def _check_setup(self) -> None:
        up = self._pending_upload
        if self._pending_start is None:
            if up.done and up.accepted:
                self._pending_start = self.link.start_mission()
            elif up.done:
                self._fail(f"scan mission upload failed: {up.error}")
            return
        start = self._pending_start
        if start.done and start.accepted:
            self.phase = "scan"
        elif start.done:
            self._fail(f"could not switch to AUTO for the scan: {start.error}")

    def _fail(self, message: str) -> None:
        self.failures.append(message)
        self._end_search("link_lost")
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
        if reason != "link_lost" and self.phase != "return":
            self._pending_rtl = self.link.return_to_launch()
            self._t_return_s = self._t_s
            self.phase = "return"

    def _return_step(self) -> None:
        if self._pending_rtl is not None and self._pending_rtl.done and not self._pending_rtl.accepted:
            self.failures.append(f"RTL refused: {self._pending_rtl.error}")
            self._pending_rtl = self.link.return_to_launch()
        if self._position is not None:
            d = math.hypot(self._position[0] - self._home_en[0], self._position[1] - self._home_en[1])
            if d <= self.config.loiter_radius_m + HOME_REACHED_MARGIN_M:
                self.t_home_s = self._t_s
                self._finish()
                return
        if self._t_s - self._t_return_s > RETURN_TIMEOUT_S:
            self.failures.append("the aircraft did not reach home within the return timeout")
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
