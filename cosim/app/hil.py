"""`cosim hil px4|ardupilot SCENARIO`: a real autopilot flies the JSBSim eBee of a scenario.

Writes a run folder as `cosim run` does: summary.json (bridge counters, flight,
energy, and the mission's summary with --mission), track.csv (the true state at
10 Hz of simulated time, flushed as it goes). A bridge that must stop (a silent
or vanished autopilot, a port in use) still writes what it has, then reports a
one-line error (exit status 2); Ctrl-C and SIGTERM write it too.

An autopilot that restarts (PX4 SITL reconnecting, ArduPilot SITL's frame count
going back) resets the world to the start, with a fresh battery and a clock from
0: each such run is a *segment*. track.csv goes on in one file from the new clock,
its `segment` column telling the runs apart; summary.json lists each segment
(`segments`: its simulated time, frames, launch, energy, distance) and gives
totals over all of them, so nothing of an earlier run is lost or mixed with the
reset world. (One file with a segment column rather than a folder per run: the
mission, when there is one, flies on across the restart with one set of logs.)
"""

from __future__ import annotations

import json
import logging
import math
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.bridges.errors import BridgeError
from cosim.bridges.links import DEFAULT_BUSY_POLL_US
from cosim.bridges.mapping import default_mapping, load_mapping
from cosim.bridges.pacing import Pacer
from cosim.bridges.world import LAUNCH_RAIL_UP_M
from cosim.errors import UserError

TRACK_PERIOD_S = 0.1
TRACK_COLUMNS = ("t_s", "east_m", "north_m", "up_m", "airspeed_mps", "groundspeed_mps", "roll_deg", "pitch_deg",
                 "yaw_deg", "left_elevon", "right_elevon", "throttle", "battery_v", "battery_a", "battery_pct",
                 "segment")


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="firmware", required=True, metavar="{px4,ardupilot}")
    for fw, help_text in (("px4", "PX4 simulator MAVLink API (SITL on TCP 4560+i, or HITL on --serial)"),
                          ("ardupilot", "ArduPilot SITL JSON physics backend (UDP 9002+10i)")):
        p = sub.add_parser(fw, help=help_text, description=help_text)
        p.add_argument("scenario", help="scenario YAML (area, wind, battery, phones, channel, seed)")
        p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scenario value")
        p.add_argument("--port", type=int, default=None,
                       help="port to listen on (default 4560+instance for px4, 9002+10*instance for ardupilot)")
        p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; 0.0.0.0 for remote)")
        p.add_argument("--instance", type=int, default=0, help="SITL instance number (sets the default ports)")
        p.add_argument("--mapping", help="actuator mapping YAML (default aircraft/ebee/hil/<firmware>_mapping.yaml)")
        p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
        p.add_argument("--out", help="run folder (default runs/hil-<firmware>-NAME)")
        p.add_argument("--mission", action="store_true",
                       help="also run the onboard mission against the autopilot's MAVLink port")
        p.add_argument("--mission-connect", metavar="URL", default=None,
                       help="that port (default tcp:127.0.0.1:5760+10i for ardupilot, udpin:0.0.0.0:14540+i for px4)")
        p.add_argument("--mission-connect-timeout", type=float, default=60.0, metavar="S",
                       help="seconds the mission keeps trying to open that port while nobody listens yet "
                            "(start SITL after the bridge; default 60)")
        p.add_argument("--airborne", action="store_true",
                       help="start in flight at the scenario altitude instead of at rest on the ground")
        p.add_argument("--launch-alt", type=float, default=LAUNCH_RAIL_UP_M, metavar="M",
                       help=f"height of the catapult rail above the ground, m (default {LAUNCH_RAIL_UP_M:g}): the "
                            "aircraft waits on it and leaves it at the scenario airspeed after a 4 g stroke")
        p.add_argument("--timeout", type=float, default=10.0,
                       help="seconds of silence from the autopilot, once started, before giving up (default 10)")
        p.add_argument("--connect-timeout", type=float, default=120.0,
                       help="seconds to wait for the autopilot's first frame (default 120)" + (
                           "; SITL sends none until a MAVLink client is on its SERIAL0 (tcp:0:wait by default): "
                           "start it with --serial0 tcp:0" if fw == "ardupilot" else ""))
        p.add_argument("--speed", type=float, default=None, metavar="X",
                       help="pace the run: simulated time advances at most X times the wall clock (1 = real time; "
                            "default: as fast as the autopilot answers). Real-time peers (ground station, mission "
                            "heartbeats) need it against PX4's loss timeouts; see PX4_SIM_SPEED_FACTOR in docs/hil.md")
        p.add_argument("--busy-poll-us", type=float, default=DEFAULT_BUSY_POLL_US, metavar="US",
                       help=f"poll for the autopilot's answer this long before sleeping (default {DEFAULT_BUSY_POLL_US}); "
                            "keeps lock-step fast at the cost of a busy core, 0 when cores are scarce")
        if fw == "px4":
            p.add_argument("--serial", metavar="DEVICE[:BAUD]", help="HITL: the board's USB serial port (SYS_HITL=1)")
            p.add_argument("--rate", type=int, default=250, help="HIL_SENSOR rate, Hz of simulated time (default 250)")
            p.add_argument("--ground-truth", type=float, default=0.0, metavar="HZ",
                           help="send HIL_STATE_QUATERNION at this rate even if PX4 does not ask (default 0)")
            p.add_argument("--battery-port", type=int, default=None, metavar="PORT",
                           help="send our battery as BATTERY_STATUS to PX4's MAVLink UDP port PORT (default "
                                "14280+instance, SITL's onboard payload link; with --serial it goes over the board's "
                                "link); 0 = do not send. PX4 SITL needs SIM_BAT_ENABLE 0")


def _validate(args) -> None:
    if args.instance < 0 or args.instance > 100:
        raise UserError(f"--instance {args.instance}: must be 0..100")
    if args.port is not None and not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be 0..65535")
    for name in ("duration", "timeout", "connect_timeout", "launch_alt", "speed", "mission_connect_timeout"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UserError(f"--{name.replace('_', '-')} {v}: must be a positive number")
    if args.firmware == "px4" and args.serial and args.speed is not None:
        raise UserError(f"--speed {args.speed:g}: a board in HITL (--serial) runs on its own clock, in real time; "
                        "drop --speed")
    if args.firmware == "px4" and args.battery_port is not None and not 0 <= args.battery_port <= 65535:
        raise UserError(f"--battery-port {args.battery_port}: must be 0..65535 (0 = do not send the battery)")
    if not (math.isfinite(args.busy_poll_us) and 0 <= args.busy_poll_us <= 1e6):
        raise UserError(f"--busy-poll-us {args.busy_poll_us}: must be 0..1000000 microseconds")
    if args.firmware == "px4" and not 20 <= args.rate <= 1000:
        raise UserError(f"--rate {args.rate}: must be 20..1000 Hz")


@dataclass
class TrackSegment:
    """What track.csv saw of one segment (one autopilot run)."""

    rows: int = 0
    distance_m: float = 0.0  # horizontal, between logged rows
    max_up_m: float = 0.0


class TrackLog:
    """track.csv at TRACK_PERIOD_S of simulated time, line-buffered (each row is on disk as written).

    A world reset (the autopilot restarted) starts a new segment: the next row is due at
    once on the new clock, and distance and height are counted afresh for it.
    """

    def __init__(self, path: Path):
        self.f = path.open("w", buffering=1)
        self.f.write(",".join(TRACK_COLUMNS) + "\n")
        self.next_t = 0.0
        self.segments = [TrackSegment()]
        self._last_en = None

    @property
    def rows(self) -> int:
        return sum(s.rows for s in self.segments)

    @property
    def distance_m(self) -> float:
        return sum(s.distance_m for s in self.segments)

    @property
    def max_up_m(self) -> float:
        return max(s.max_up_m for s in self.segments)

    def __call__(self, world, demand) -> None:
        while len(self.segments) <= world.resets:  # the autopilot restarted: its clock starts from 0
            self.segments.append(TrackSegment())
            self.next_t = 0.0
            self._last_en = None
        seg = self.segments[-1]
        st = world.state
        if world.t_s + 1e-9 < self.next_t:
            return
        self.next_t += TRACK_PERIOD_S
        if self._last_en is not None:
            seg.distance_m += math.hypot(st.east_m - self._last_en[0], st.north_m - self._last_en[1])
        self._last_en = (st.east_m, st.north_m)
        seg.max_up_m = max(seg.max_up_m, st.up_m)
        b = world.battery
        bv, ba, bp = (b.voltage_v, b.current_a, b.remaining_pct) if b is not None else (float("nan"),) * 3
        row = (world.t_s, st.east_m, st.north_m, st.up_m, st.airspeed_mps, st.groundspeed_mps,
               math.degrees(st.roll_rad), math.degrees(st.pitch_rad), math.degrees(st.yaw_rad),
               demand.left_elevon, demand.right_elevon, demand.throttle, bv, ba, bp)
        self.f.write(",".join(f"{v:.4f}" for v in row) + f",{len(self.segments) - 1}\n")
        seg.rows += 1

    def close(self):
        self.f.close()


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: the run folder is written, then the command ends."""

    exit_code = 128 + signal.SIGTERM
    message = "terminated (SIGTERM)"


@contextmanager
def sigterm_as_interrupt():
    """Within the block, the first SIGTERM raises `Terminated` (a KeyboardInterrupt) in the main
    thread, so the `finally` that writes summary.json runs; a second one, while it does, is ignored.
    Off the main thread (a test calling main() in a thread) signals cannot be handled: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = []

    def handler(signum, frame):
        if not fired:
            fired.append(signum)
            raise Terminated()
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _default_mission_url(firmware: str, instance: int) -> str:
    if firmware == "ardupilot":
        return f"tcp:127.0.0.1:{5760 + 10 * instance}"
    return f"udpin:0.0.0.0:{14540 + instance}"


def build_bridge(args, scenario, world):
    """The bridge for args.firmware around `world` (raises BridgeError if its port cannot be bound)."""
    fw = args.firmware
    mapping = load_mapping(args.mapping) if args.mapping else default_mapping(fw)
    if fw == "ardupilot":
        from cosim.bridges.ardupilot_json import BASE_PORT, PORT_STEP, ArduPilotJsonBridge

        if mapping.input != "pwm":
            raise UserError(f"--mapping {mapping.source}: ArduPilot sends PWM, so input must be 'pwm'")
        port = args.port if args.port is not None else BASE_PORT + PORT_STEP * args.instance
        return ArduPilotJsonBridge(world, mapping, host=args.host, port=port, busy_poll_us=args.busy_poll_us,
                                   pacer=Pacer(args.speed))
    from cosim.bridges.links import PX4_BASE_PORT, PX4_BATTERY_BASE_PORT, SerialLink, TcpServerLink, UdpSender
    from cosim.bridges.px4_hil import Px4HilBridge
    from cosim.bridges.sensors import SensorConfig, SensorSuite

    if mapping.input != "normalized":
        raise UserError(f"--mapping {mapping.source}: PX4 sends normalised controls, so input must be 'normalized'")
    if args.serial:
        link, lockstep = SerialLink(args.serial), False  # BridgeError -> UserError in main()
        battery_out = link if args.battery_port != 0 else None  # HITL: the board's MAVLink link takes it
    else:
        port = args.port if args.port is not None else PX4_BASE_PORT + args.instance
        link, lockstep = TcpServerLink(args.host, port, busy_poll_us=args.busy_poll_us), True
        battery_port = args.battery_port if args.battery_port is not None else PX4_BATTERY_BASE_PORT + args.instance
        # aimed at the host PX4 connects from once it does
        battery_out = UdpSender("127.0.0.1", battery_port) if battery_port != 0 else None
    # The sensor suite draws from its own stream of the scenario seed, so adding HIL
    # never shifts the phones or the channel.
    from cosim.world import seed_streams

    rng = np.random.default_rng(seed_streams(scenario.seed)["hil_sensors"])
    sensors = SensorSuite(scenario.area.origin, SensorConfig(gps_rate_hz=scenario.gps.rate_hz,
                                                             gps_sigma_m=scenario.gps.sigma_m), rng)
    # PX4 SITL instance i has MAV_SYS_ID 1 + i (init.d-posix/rcS); its receiver takes BATTERY_STATUS only from it
    return Px4HilBridge(world, mapping, sensors, link, rate_hz=args.rate, ground_truth_hz=args.ground_truth,
                        lockstep=lockstep, timeout_s=args.timeout, battery_out=battery_out,
                        battery_sysid=1 + args.instance, pacer=Pacer(args.speed))


def main(args) -> int:
    _validate(args)
    with sigterm_as_interrupt():
        return _run(args)


def _run(args) -> int:
    from cosim.bridges.world import world_from_scenario
    from cosim.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"hil-{args.firmware}-{scenario.name}"
    out.mkdir(parents=True, exist_ok=True)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    world = world_from_scenario(scenario, airborne=args.airborne, launch_up_m=args.launch_alt)
    try:
        bridge = build_bridge(args, scenario, world)
    except BridgeError as exc:
        raise UserError(str(exc)) from None
    track = TrackLog(out / "track.csv")
    mission = None
    ended, error = "duration", None
    wall0 = time.monotonic()

    def on_frame(w):
        track(w, bridge.demand)
        if mission is not None:
            mission.record(w)

    # From here on, however the run ends (a SIGTERM while the mission still connects, too),
    # summary.json is written.
    try:
        if args.mission:
            from cosim.app.hil_mission import start_mission

            url = args.mission_connect or _default_mission_url(args.firmware, args.instance)
            # A restarted PX4 SITL is waited for (--connect-timeout) by the bridge and by the mission,
            # whose UDP link outlives it: the restart (shutdown, start, boot) is no link loss.
            restarts = args.firmware == "px4" and not args.serial
            mission = start_mission(world, url, out / "mission", scenario,
                                    open_timeout_s=args.mission_connect_timeout,
                                    link_timeout_s=args.connect_timeout if restarts else None)
        print(f"cosim hil {args.firmware}: {scenario.name} waiting for the autopilot on "
              f"{_where(args, bridge)}; run folder {out}", flush=True)
        if args.firmware == "ardupilot":
            bridge.serve(duration_s=args.duration, idle_timeout_s=args.timeout, on_frame=on_frame,
                         connect_timeout_s=args.connect_timeout)
        else:
            bridge.serve(duration_s=args.duration, connect_timeout_s=args.connect_timeout, on_frame=on_frame,
                         reconnect=not args.serial)  # a restarted PX4 SITL reconnects; a board's USB does not
    except BridgeError as exc:
        ended, error = "error", str(exc)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated)
        ended = "terminated" if isinstance(exc, Terminated) else "interrupted"
        raise
    finally:
        track.close()
        mission_summary = mission.stop() if mission is not None else None
        summary = _summary(args, scenario, world, bridge, track, time.monotonic() - wall0, ended, error,
                           mission_summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        _close(bridge)
    if error is not None:
        raise UserError(f"{error} (run folder {out} has what was flown)")
    print(f"cosim hil {args.firmware}: {summary['sim_time_s']:.1f} s simulated, {summary['bridge']['frames']} frames "
          f"-> {out}")
    return 0


def _where(args, bridge) -> str:
    if args.firmware == "ardupilot":
        return f"UDP {args.host}:{bridge.port}"
    return bridge.link.describe()


def _close(bridge) -> None:
    if hasattr(bridge, "link"):
        bridge.link.close()
        if bridge.battery_out is not None and bridge.battery_out is not bridge.link:
            bridge.battery_out.close()
    else:
        bridge.close()


def _round(v, nd):
    return None if v is None else round(v, nd)


def _segments(world, track, ended) -> list[dict]:
    """One entry per autopilot run, oldest first; the last is the one flying when the run ended."""
    records = [*world.past_segments, world.segment()]
    out = []
    for rec in records:
        tr = track.segments[rec.index] if rec.index < len(track.segments) else None
        out.append({
            "segment": rec.index, "ended": ended if rec is records[-1] else "autopilot restarted",
            "sim_time_s": round(rec.sim_time_s, 3), "frames": rec.frames, "launched": rec.launched,
            "energy_wh": _round(rec.energy_wh, 4), "remaining_pct": _round(rec.remaining_pct, 2),
            "distance_m": round(tr.distance_m, 1) if tr else 0.0, "max_up_m": round(tr.max_up_m, 1) if tr else 0.0,
            "track_rows": tr.rows if tr else 0, "final_enu_m": [round(v, 2) for v in rec.final_enu_m],
        })
    return out


def _summary(args, scenario, world, bridge, track, wall_s, ended, error, mission_summary) -> dict:
    stats = {k: round(v, 3) if isinstance(v, float) else v for k, v in vars(bridge.stats).items()
             if not k.endswith("_ns")}
    frames = max(bridge.stats.frames, 1)
    stats["overhead_us_per_frame"] = round((bridge.stats.total_ns - bridge.stats.world_ns) / frames / 1e3, 2)
    stats["world_us_per_frame"] = round(bridge.stats.world_ns / frames / 1e3, 2)
    segments = _segments(world, track, ended)
    # Totals over every segment; what only the current one has (its pack, its position) comes from it.
    records = (*world.past_segments, world.segment())
    sim_s = sum(rec.sim_time_s for rec in records)
    b = world.battery
    summary = {
        "scenario": scenario.name, "seed": scenario.seed, "firmware": args.firmware, "ended": ended,
        "error": error, "sim_time_s": round(sim_s, 3), "wall_time_s": round(wall_s, 3),
        "realtime_factor": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        "speed": args.speed,
        "launched": any(seg["launched"] for seg in segments), "launches": world.launches, "resets": world.resets,
        "flight": {"distance_m": round(track.distance_m, 1), "max_up_m": round(track.max_up_m, 1),
                   "final_enu_m": segments[-1]["final_enu_m"]},
        "energy": None if b is None else {
            "used_wh": round(sum(rec.energy_wh for rec in records), 4),  # every segment's pack
            "remaining_pct": round(b.remaining_pct, 2)},  # the pack flying at the end
        "segments": segments,
        "bridge": stats,
    }
    if mission_summary is not None:
        summary["mission"] = mission_summary
    return summary
