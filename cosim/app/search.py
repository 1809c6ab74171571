"""`cosim search`: the onboard mission against any MAVLink vehicle, in real time.

The vehicle can be ours (`cosim vehicle`), ArduPlane SITL, or the real
aircraft. Frames come from `pcap:FILE` (replayed on the vehicle's clock),
`iface:NAME` (a live monitor-mode interface) or `sim:SCENARIO`: the scenario's
phones and channel, heard at the position the vehicle *reports*, so a search can
be flown against SITL or a vehicle with no radio at all.

The mission commands the scenario's airspeed (`search_config`), says what it
does on stderr as it happens (with a progress line every 30 s of vehicle time),
and refuses a vehicle whose home is not at the scenario's area (termination
home_far; the command exits with status 2). Times in summary.json are mission
time - seconds since the scan started (`mission_start_vehicle_s`, on the
autopilot's boot clock) - and with a `sim:` sniffer, whose truth is known, each
device carries its error_m and time_to_fix_s as in `cosim run`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cosim.cosim import device_keys, error_vs_time, ground_observers, mission_config
from cosim.exports import write_exports, write_site
from cosim.onboard.locate.bayes_planner import BayesPlanner
from cosim.errors import UserError
from cosim.onboard.radio.frame_sources import LiveFrames, ReplayFrames
from cosim.frames import Frame
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mission import Mission, MissionConfig
from cosim.onboard.mission_logs import MissionLogs
from cosim.onboard.radio.sniffer import fcs_hint, open_source
from cosim.onboard.mavlink.tlog import TlogWriter
from cosim.onboard.mavlink.transport import open_url
from cosim.scenario import Scenario
from cosim.world import seed_streams

POLL_PERIOD_S = 0.01


class ReportedPositionFrames:
    """Simulated phones heard from where the vehicle says it is (GLOBAL_POSITION_INT)."""

    def __init__(self, scenario: Scenario, link: Link):
        from cosim.world import TrackBuffer, build_radio

        self.emitters, self.sniffer = build_radio(scenario)
        self.origin = scenario.area.origin
        self.link = link
        self.track = TrackBuffer()
        self._last_fix_t = -math.inf
        self._heard_until_s: float | None = None

    def frames_until(self, t_s: float) -> list[Frame]:
        p = self.link.last_position
        if p is None:
            return []
        if p.t_s > self._last_fix_t:
            e, n, _ = self.origin.to_enu(p.lat_deg, p.lon_deg, p.alt_m)
            self.track.add(p.t_s, e, n, p.relative_alt_m)
            self._last_fix_t = p.t_s
        if self._heard_until_s is None:
            self._heard_until_s = p.t_s
        t1 = min(t_s, self._last_fix_t)
        if t1 <= self._heard_until_s:
            return []
        frames = self.sniffer.frames(self._heard_until_s, t1, self.track.position_at)
        self._heard_until_s = t1
        return frames


def make_frame_source(spec: str, scenario: Scenario, link: Link, verify_fcs: bool = True):
    """verify_fcs=False: --no-fcs-check (a pcap: or iface: source trusts every frame's FCS)."""
    kind, _, rest = spec.partition(":")
    if kind == "sim":
        return ReportedPositionFrames(scenario, link)
    if kind == "pcap":
        return ReplayFrames(open_source(spec, verify_fcs=verify_fcs))
    if kind == "iface":
        return LiveFrames(open_source(spec, clock=lambda: link.vehicle_time_s, verify_fcs=verify_fcs))
    raise UserError(f"--sniffer {spec!r}: expected sim:SCENARIO, pcap:FILE or iface:NAME")


def search_config(scenario: Scenario) -> MissionConfig:
    """The mission's configuration against a vehicle that is not our lock-stepped one:
    `cosim run`'s, with the scenario's airspeed commanded (DO_CHANGE_SPEED)."""
    return dataclasses.replace(mission_config(scenario), command_airspeed=True)


def device_summaries(mission: Mission, scenario: Scenario, truth_enu=None,
                     owner_of_mac: dict | None = None) -> tuple[list[dict], list | None]:
    """summary.json's devices, and the first device's error_vs_time, on mission time.

    truth_enu: the scenario devices' true (east, north, up) m (a `sim:` sniffer), or None (unknown:
    the devices estimated, without errors; error_vs_time None). Mission time is vehicle seconds
    since the scan started (`mission.t_start_s`); a mission that never started has no fix times."""
    t0 = mission.t_start_s
    t_end = mission.t_end_search_s if mission.t_end_search_s is not None else mission.link.vehicle_time_s
    ests = mission.planner.estimates
    if truth_enu is None:
        return [{"mac": mac, "estimate_enu_m": [round(e.east_m, 2), round(e.north_m, 2), 0.0],
                 "n_measurements": e.n_measurements, "converged": e.converged,
                 "n_frames": mission.frames_kept.get(mac, 0)} for mac, e in ests.items()], None
    area_m = (scenario.area.width_m, scenario.area.height_m)
    history = [] if t0 is None else [(t - t0, mac, e, n) for t, mac, e, n in mission.estimate_history]
    devices = []
    keys = device_keys(scenario, mission, owner_of_mac or {})
    for spec, true, key in zip(scenario.devices, truth_enu, keys):
        est = ests.get(key)
        fix_t = mission.first_fix_t_s.get(key)
        evt = None if t0 is None else error_vs_time(history, key, true, area_m, t_end - t0)
        devices.append({
            "mac": spec.mac, "true_enu_m": [round(float(v), 2) for v in true],
            "estimate_enu_m": None if est is None else [round(est.east_m, 2), round(est.north_m, 2), 0.0],
            "error_m": None if est is None else round(math.hypot(est.east_m - true[0], est.north_m - true[1]), 2),
            "time_to_fix_s": None if fix_t is None or t0 is None else round(fix_t - t0, 2),
            "n_measurements": 0 if est is None else est.n_measurements,
            "converged": None if est is None else est.converged,
            "n_frames": mission.frames_kept.get(key, 0), "error_vs_time": evt})
    return devices, devices[0]["error_vs_time"] if devices else None


def mission_status(mission: Mission) -> dict:
    """What summary.json says about how the mission met the vehicle (both `search` and `hil --mission`)."""
    t0 = mission.t_start_s
    return {
        "mission_start_vehicle_s": None if t0 is None else round(t0, 3),
        "airspeed_command": mission.airspeed_command,   # None: not sent; 'accepted' or the refusal
        "rejection": mission.rejection, "reuploads": mission.reuploads, "vehicle_restarts": mission.link.restarts,
        "energy": {"used_wh": round(mission.energy_used_wh, 4), "remaining_wh": round(mission.remaining_wh, 4),
                   "source": mission.battery.source, "capacity_wh": round(mission.battery.capacity_wh, 2)},
    }


def stderr_report(prefix: str) -> Callable[[str], None]:
    """A mission `report` that prints each line to stderr as it happens, after `prefix`."""
    def report(text: str) -> None:
        print(f"{prefix}: {text}", file=sys.stderr, flush=True)
    return report


class ReopenableTransport:
    """A real link that outlives a failing socket (a TCP peer that dropped us, a network gone):
    while broken it reads nothing and drops what is written, so the mission sees a silent link
    and waits (onboard/link_watch.py), and `reopen()` - the mission's reconnect, with backoff -
    opens the URL again. `failures` counts the transport errors met."""

    def __init__(self, url: str, transport, opener=open_url):
        self.url = url
        self.description = url
        self._t = transport
        self._open = opener
        self.failures = 0
        self.reopened = 0

    def read(self) -> bytes:
        try:
            return self._t.read()
        except UserError:
            self.failures += 1
            return b""

    def write(self, data: bytes) -> None:
        try:
            self._t.write(data)
        except UserError:
            self.failures += 1

    def reopen(self) -> None:
        new = self._open(self.url)  # a UserError when it cannot be opened: the watch tries again later
        self._t.close()
        self._t = new
        self.reopened += 1

    def close(self) -> None:
        self._t.close()

    def clock(self) -> float:
        return self._t.clock()


def run_search(scenario: Scenario, connect: str, sniffer: str, out_dir: Path, connect_timeout_s: float = 60.0,
               max_wall_s: float | None = None, report: Callable[[str], None] | None = None,
               signing_key: bytes | None = None, gcs_report: str = "text", heatmaps: bool = False,
               resume: bool = False, verify_fcs: bool = True) -> dict:
    """Fly the onboard mission against the vehicle at `connect`; write the run folder; return the summary.

    connect_timeout_s: how long to keep trying to open a TCP link nobody listens on yet,
    then how long to wait for the vehicle's first HEARTBEAT. report: hears the mission's
    progress and failures as they happen (default: printed to stderr). signing_key: sign the
    link (cosim.signing), wall-clock timestamps; the summary then counts what was refused.
    gcs_report: the estimates to the ground station (cosim.onboard.ground_report; "off", "text",
    "marker"). heatmaps: heatmaps.jsonl for the live page.
    resume: pick up the mission a killed `cosim search` left in `out_dir` (its frames, positions,
    estimates and phase: onboard/checkpoint.py), its logs carried on rather than started afresh.
    verify_fcs=False: a pcap: / iface: sniffer keeps frames whose FCS fails (--no-fcs-check).
    """
    say = report if report is not None else stderr_report("cosim search")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_site(out_dir, scenario.area.origin, (scenario.area.width_m, scenario.area.height_m), scenario.planner.method)
    say(f"connecting to {connect}")
    transport = ReopenableTransport(connect, open_url(connect, connect_timeout_s=connect_timeout_s, report=say))
    link = Link(transport)
    if signing_key is not None:
        link.require_signing(signing_key)
    tlog = TlogWriter(out_dir / "flight.tlog", append=resume)
    link.add_hook(tlog.record)
    logs = MissionLogs(out_dir, regions=scenario.planner.method == "bayes", append=resume,
                       device_column=scenario.planner.identity == "device")
    wall0 = time.monotonic()
    config = search_config(scenario)
    observers = ground_observers(link, config, out_dir, gcs_report, heatmaps)

    wall_stopped = False
    try:
        link.wait_vehicle(connect_timeout_s)
        frames = make_frame_source(sniffer, scenario, link, verify_fcs)
        onboard_seed = seed_streams(scenario.seed)["onboard"]
        rng = np.random.default_rng(onboard_seed.spawn(1)[0] if resume else onboard_seed)
        mission = Mission(link, frames, config, logs, rng, report=say, observers=observers,
                          reconnect=transport.reopen)
        if resume:
            state = mission.resume_from(out_dir)
            say(f"resuming the mission of {out_dir}: phase {state.get('phase')}, "
                f"{sum(mission.frames_kept.values())} frames placed, {mission.decisions} decisions")
        while not mission.finished:
            mission.tick()
            if max_wall_s is not None and time.monotonic() - wall0 > max_wall_s:
                mission.failures.append(f"stopped after --max-wall {max_wall_s:g} s (phase {mission.phase})")
                say(mission.failures[-1])
                wall_stopped = True
                break
            time.sleep(POLL_PERIOD_S)
    finally:
        logs.close()
        tlog.close()
        transport.close()
        for o in observers:
            getattr(o, "close", lambda: None)()
    stats = getattr(getattr(frames, "source", None), "stats", None)
    hint = None if stats is None else fcs_hint(stats)
    if hint is not None:
        say(f"{sniffer}: {hint}")
    truth = None
    if sniffer.startswith("sim:") and isinstance(frames, ReportedPositionFrames):
        truth = [tuple(float(v) for v in np.asarray(em.position_at(np.array([0.0]))).reshape(-1)[:3])
                 for em in frames.emitters]
    devices, evt = device_summaries(mission, scenario, truth,
                                    frames.sniffer.owner_of_mac if truth is not None else None)
    summary = {
        "scenario": scenario.name, "connect": connect, "sniffer": sniffer, "vehicle": link.flavour,
        "sim_time_s": round(link.vehicle_time_s, 3), "wall_time_s": round(time.monotonic() - wall0, 3),
        # max_wall: the wall clock (--max-wall) ended the run before the mission finished, whatever
        # ended the search itself (search_ended: converged, budget, ... or None if it was still on).
        "terminated": "max_wall" if wall_stopped else mission.terminated,
        "search_ended": mission.terminated,
        "devices": devices,
        **mission_status(mission),
        "mavlink": {"sent": link.sent, "received": link.received},
        "telemetry_impossible": dict(sorted(link.impossible.items())),  # battery values read as unknown
        "failures": mission.failures,
    }
    if signing_key is not None:
        summary["signing"] = {"refused": link.refused, "other_sources": link.other_sources}
    if truth is not None:
        summary["error_vs_time"] = evt  # [mission time s, error m] of the first device
    if isinstance(mission.planner, BayesPlanner):
        for d in summary["devices"]:
            est = mission.planner.estimates.get(d["mac"])
            d["region90_m2"] = None if est is None or est.region_m2 is None else round(est.region_m2, 1)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    write_exports(out_dir)
    return summary
