"""`cosim replay TLOG PCAP`: the onboard locator, offline, on a flight that was flown.

The very mission of the companion computer (`cosim.onboard.mission.Mission`,
with the scenario's locator settings, or others through `--set`) is run again
over what the flight recorded: the vehicle's messages from the telemetry log,
handed to its link tick by tick (10 Hz, the co-simulation's and the companion's
pace) in the order and at the vehicle time they arrived, and the probe
requests of the capture, placed on the vehicle's clock and handed over every
HEAR_PERIOD_S as the co-simulation's sniffer does. What the mission sends goes
nowhere (counted): the flight is what it was. The run folder it writes is a
live one's - track.csv, packets.csv, estimates.csv (regions.csv), summary.json,
site.json, estimates.geojson, mission.kml - so `cosim view` and `cosim export`
take it as they take any other.

Matching the capture's times to the log's. A capture is stamped with UNIX
time; the vehicle's messages carry its boot clock. The vehicle's SYSTEM_TIME
gives both (time_unix_usec, time_boot_ms); without it the log's own record
stamps (UNIX time where MAVProxy wrote it) stand in. A log without the
vehicle's positions (GLOBAL_POSITION_INT) or a capture whose frames fall
outside the logged flight is refused with a message saying so (exit 2).

With the scenario and seed of a `cosim run`, its flight.tlog and its frames
written back as a pcap (`cosim export DIR --format pcap`) give the run's
estimates again (tests/test_replay.py).
"""

from __future__ import annotations

import json
import math
import statistics
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.cosim import HEAR_PERIOD_S, mission_config
from cosim.errors import UserError
from cosim.exports import write_exports, write_site
from cosim.frames import Frame
from cosim.onboard.locate.bayes_planner import BayesPlanner
from cosim.onboard.mavlink.link import ONBOARD_COMPID, ONBOARD_SYSID, Link
from cosim.onboard.mavlink.tlog import read_tlog
from cosim.onboard.mission import Mission
from cosim.onboard.mission_logs import MissionLogs
from cosim.onboard.radio.sniffer import open_source
from cosim.scenario import Scenario, load_scenario
from cosim.world import seed_streams

TICK_S = 0.1  # the companion's tick (the co-simulation's 10 Hz MAVLink exchange)


class _Recorded:
    """The link's transport during a replay: reads what the log says arrived by now; writes go nowhere."""

    def __init__(self):
        self.t_s = 0.0
        self.inbox = b""
        self.discarded = 0

    def clock(self) -> float:
        return self.t_s

    def read(self) -> bytes:
        data, self.inbox = self.inbox, b""
        return data

    def write(self, data: bytes) -> None:
        self.discarded += 1

    def close(self) -> None:
        pass


class PacedFrames:
    """Frames on the vehicle's clock, handed over every period_s as the co-simulation's sniffer does
    (cosim.cosim.WorldFrames): at a call at t, those with t_s < t not handed over yet."""

    def __init__(self, frames: list[Frame], period_s: float = HEAR_PERIOD_S):
        self._frames = frames
        self._i = 0
        self._next_s = 0.0
        self.period_s = period_s

    def frames_until(self, t_s: float) -> list[Frame]:
        if t_s < self._next_s:
            return []
        self._next_s = t_s + self.period_s
        j = self._i
        while j < len(self._frames) and self._frames[j].t_s < t_s:
            j += 1
        out, self._i = self._frames[self._i:j], j
        return out


def _parse(records):
    """(stamp s, raw, message) of every record pymavlink can decode."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for t_us, raw in records:
        try:
            msgs = mav.parse_buffer(raw) or []
        except mavlink2.MAVError:
            continue
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                out.append((t_us / 1e6, raw, m))
    return out


def _vehicle(msgs, tlog: str) -> tuple[int, int]:
    for _, _, m in msgs:
        if (m.get_type() == "HEARTBEAT" and m.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
                and m.type != mavlink2.MAV_TYPE_GCS):
            return m.get_srcSystem(), m.get_srcComponent()
    raise UserError(f"{tlog}: no vehicle in this telemetry log (no autopilot HEARTBEAT among {len(msgs)} messages)")


def _utc(t: float) -> str:
    return datetime.fromtimestamp(t, timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def load_flight(tlog: str, pcap: str) -> tuple[list, tuple[int, int], list[Frame], float]:
    """The log's messages, the vehicle's (sysid, compid), the capture's frames on the vehicle's clock
    (s since boot), and the log stamps' offset (UNIX s at vehicle time 0). UserError for a log without
    positions or a capture that does not overlap it."""
    if not Path(tlog).is_file():
        raise UserError(f"{tlog}: no such telemetry log")
    msgs = _parse(read_tlog(tlog))
    if not msgs:
        raise UserError(f"{tlog}: not a telemetry log (no MAVLink records)")
    vid = _vehicle(msgs, tlog)
    own = [(t, m) for t, _, m in msgs if (m.get_srcSystem(), m.get_srcComponent()) == vid]
    fixes = [m.time_boot_ms / 1000.0 for _, m in own if m.get_type() == "GLOBAL_POSITION_INT"]
    if not fixes:
        raise UserError(f"{tlog}: the vehicle (system {vid[0]}) sent no positions (GLOBAL_POSITION_INT) in this log: "
                        f"nothing to place the frames at")
    timed = [(t, m.time_boot_ms / 1000.0) for t, m in own if hasattr(m, "time_boot_ms")]
    stamp_offset = statistics.median(t - boot for t, boot in timed)
    unix = [m.time_unix_usec / 1e6 - m.time_boot_ms / 1000.0 for _, m in own
            if m.get_type() == "SYSTEM_TIME" and m.time_unix_usec > 0]
    unix_offset = statistics.median(unix) if unix else stamp_offset
    source = open_source(f"pcap:{pcap}")
    frames = sorted((Frame(f.t_s - unix_offset, f.mac, f.rssi_dbm, f.seq, f.channel) for f in source),
                    key=lambda f: f.t_s)
    if source.error:
        raise UserError(f"{pcap}: {source.error}")
    if not frames:
        raise UserError(f"{pcap}: no probe requests in this capture")
    t0, t1 = min(fixes), max(fixes)
    inside = sum(t0 <= f.t_s <= t1 for f in frames)
    if inside == 0:
        raise UserError(f"{pcap}: its frames ({_utc(frames[0].t_s + unix_offset)} to {_utc(frames[-1].t_s + unix_offset)}) "
                        f"do not overlap the flight in {tlog} ({_utc(t0 + unix_offset)} to {_utc(t1 + unix_offset)}, "
                        f"from the vehicle's {'SYSTEM_TIME' if unix else 'log stamps'}): not the same flight, or a clock "
                        f"set wrong")
    return msgs, vid, frames, stamp_offset


def _ticks(msgs, vid, stamp_offset: float) -> list[tuple[int, bytes]]:
    """(tick number, raw) of what the link heard, in order. A message arrived at the tick of its log
    stamp (the link's vehicle time when it was read), never before a message the companion sent ahead
    of it in the log (an ACK comes after its command)."""
    out, floor = [], -math.inf
    for t, raw, m in msgs:
        src = (m.get_srcSystem(), m.get_srcComponent())
        k = int(round((t - stamp_offset) / TICK_S))
        if src == (ONBOARD_SYSID, ONBOARD_COMPID):
            floor = max(floor, k + 1)
            continue
        out.append((max(k, floor), raw))
    return out


def replay(scenario: Scenario, tlog: str, pcap: str, out_dir: Path) -> dict:
    """Run the onboard mission over a recorded flight; write the run folder; return its summary."""
    msgs, vid, frames, stamp_offset = load_flight(tlog, pcap)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_site(out_dir, scenario.area.origin, (scenario.area.width_m, scenario.area.height_m),
               scenario.planner.method, epoch_s=stamp_offset)
    transport = _Recorded()
    link = Link(transport)
    logs = MissionLogs(out_dir, regions=scenario.planner.method == "bayes")
    mission = Mission(link, PacedFrames(frames), mission_config(scenario), logs,
                      np.random.default_rng(seed_streams(scenario.seed)["onboard"]))
    arrivals = _ticks(msgs, vid, stamp_offset)
    try:
        i, k = 0, arrivals[0][0] if arrivals else 0
        last = arrivals[-1][0] if arrivals else -1
        while k <= last and not mission.finished:
            chunk = []
            while i < len(arrivals) and arrivals[i][0] <= k:
                chunk.append(arrivals[i][1])
                i += 1
            transport.t_s = k * TICK_S
            transport.inbox = b"".join(chunk)
            mission.tick()
            k += 1
    finally:
        logs.close()
    ests = mission.planner.estimates
    devices = []
    for mac, e in ests.items():
        d = {"mac": mac, "estimate_enu_m": [round(e.east_m, 2), round(e.north_m, 2), 0.0],
             "n_measurements": e.n_measurements, "converged": e.converged, "n_frames": mission.frames_kept.get(mac, 0)}
        if isinstance(mission.planner, BayesPlanner):
            d["region90_m2"] = None if e.region_m2 is None else round(e.region_m2, 1)
        devices.append(d)
    summary = {"scenario": scenario.name, "seed": scenario.seed, "tlog": str(tlog), "pcap": str(pcap),
               "vehicle": list(vid), "sim_time_s": round(link.vehicle_time_s, 3),
               "terminated": mission.terminated or "log_end", "devices": devices,
               "frames": {"in_capture": len(frames), "kept": sum(mission.frames_kept.values()),
                          "dropped": dict(sorted(mission.frames_dropped.items()))},
               "commands_not_sent": transport.discarded, "failures": mission.failures}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    write_exports(out_dir)
    return summary


def add_arguments(p) -> None:
    p.add_argument("tlog", metavar="TLOG", help="the flight's telemetry log (flight.tlog, or MAVProxy's)")
    p.add_argument("pcap", metavar="PCAP", help="the probe requests heard on that flight (pcap / pcapng, radiotap)")
    p.add_argument("--scenario", required=True, help="scenario with the area and the locator's parameters")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value (other locator settings), e.g. --set planner.method=bayes")
    p.add_argument("--seed", type=int, default=None, help="replace the scenario's seed (the onboard generator's)")
    p.add_argument("--out", default=None, help="run folder (default runs/replay-NAME)")


def main(args) -> int:
    scenario = load_scenario(args.scenario, args.set)
    if args.seed is not None:
        if args.seed < 0:
            raise UserError(f"--seed {args.seed}: must be >= 0")
        scenario = scenario.with_seed(args.seed)
    out = Path(args.out) if args.out else Path("runs") / f"replay-{scenario.name}"
    summary = replay(scenario, args.tlog, args.pcap, out)
    print(json.dumps({k: summary[k] for k in ("terminated", "sim_time_s", "devices")}))
    return 0
