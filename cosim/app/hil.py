"""`cosim hil px4|ardupilot SCENARIO`: a real autopilot flies the JSBSim eBee of a scenario.

Writes a run folder as `cosim run` does: summary.json (bridge counters, flight,
energy, and the mission's summary with --mission), track.csv (the true state at
10 Hz of simulated time, flushed as it goes). A bridge that must stop (a silent
or vanished autopilot, a port in use) still writes what it has, then reports a
one-line error (exit status 2).
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from cosim.bridges.errors import BridgeError
from cosim.bridges.links import DEFAULT_BUSY_POLL_US
from cosim.bridges.mapping import default_mapping, load_mapping
from cosim.bridges.world import LAUNCH_RAIL_UP_M
from cosim.errors import UserError

TRACK_PERIOD_S = 0.1
TRACK_COLUMNS = ("t_s", "east_m", "north_m", "up_m", "airspeed_mps", "groundspeed_mps", "roll_deg", "pitch_deg",
                 "yaw_deg", "left_elevon", "right_elevon", "throttle", "battery_v", "battery_a", "battery_pct")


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
                       help="seconds of silence from the autopilot before giving up (default 10)")
        p.add_argument("--busy-poll-us", type=float, default=DEFAULT_BUSY_POLL_US, metavar="US",
                       help=f"poll for the autopilot's answer this long before sleeping (default {DEFAULT_BUSY_POLL_US}); "
                            "keeps lock-step fast at the cost of a busy core, 0 when cores are scarce")
        if fw == "px4":
            p.add_argument("--serial", metavar="DEVICE[:BAUD]", help="HITL: the board's USB serial port (SYS_HITL=1)")
            p.add_argument("--rate", type=int, default=250, help="HIL_SENSOR rate, Hz of simulated time (default 250)")
            p.add_argument("--ground-truth", type=float, default=0.0, metavar="HZ",
                           help="send HIL_STATE_QUATERNION at this rate even if PX4 does not ask (default 0)")
            p.add_argument("--connect-timeout", type=float, default=120.0,
                           help="seconds to wait for PX4 to connect (default 120)")


def _validate(args) -> None:
    if args.instance < 0 or args.instance > 100:
        raise UserError(f"--instance {args.instance}: must be 0..100")
    if args.port is not None and not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be 0..65535")
    for name in ("duration", "timeout", "launch_alt", "mission_connect_timeout"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UserError(f"--{name.replace('_', '-')} {v}: must be a positive number")
    if not (math.isfinite(args.busy_poll_us) and 0 <= args.busy_poll_us <= 1e6):
        raise UserError(f"--busy-poll-us {args.busy_poll_us}: must be 0..1000000 microseconds")
    if args.firmware == "px4" and not 20 <= args.rate <= 1000:
        raise UserError(f"--rate {args.rate}: must be 20..1000 Hz")


class TrackLog:
    """track.csv at TRACK_PERIOD_S of simulated time, flushed every second of it."""

    def __init__(self, path: Path):
        self.f = path.open("w", buffering=1)
        self.f.write(",".join(TRACK_COLUMNS) + "\n")
        self.next_t = 0.0
        self.rows = 0
        self.distance_m = 0.0
        self.max_up_m = 0.0
        self._last_en = None

    def __call__(self, world, demand) -> None:
        st = world.state
        if world.t_s + 1e-9 < self.next_t:
            return
        self.next_t += TRACK_PERIOD_S
        if self._last_en is not None:
            self.distance_m += math.hypot(st.east_m - self._last_en[0], st.north_m - self._last_en[1])
        self._last_en = (st.east_m, st.north_m)
        self.max_up_m = max(self.max_up_m, st.up_m)
        b = world.battery
        bv, ba, bp = (b.voltage_v, b.current_a, b.remaining_pct) if b is not None else (float("nan"),) * 3
        row = (world.t_s, st.east_m, st.north_m, st.up_m, st.airspeed_mps, st.groundspeed_mps,
               math.degrees(st.roll_rad), math.degrees(st.pitch_rad), math.degrees(st.yaw_rad),
               demand.left_elevon, demand.right_elevon, demand.throttle, bv, ba, bp)
        self.f.write(",".join(f"{v:.4f}" for v in row) + "\n")
        self.rows += 1

    def close(self):
        self.f.close()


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
        return ArduPilotJsonBridge(world, mapping, host=args.host, port=port, busy_poll_us=args.busy_poll_us)
    from cosim.bridges.links import PX4_BASE_PORT, SerialLink, TcpServerLink
    from cosim.bridges.px4_hil import Px4HilBridge
    from cosim.bridges.sensors import SensorConfig, SensorSuite

    if mapping.input != "normalized":
        raise UserError(f"--mapping {mapping.source}: PX4 sends normalised controls, so input must be 'normalized'")
    if args.serial:
        link, lockstep = SerialLink(args.serial), False  # BridgeError -> UserError in main()
    else:
        port = args.port if args.port is not None else PX4_BASE_PORT + args.instance
        link, lockstep = TcpServerLink(args.host, port, busy_poll_us=args.busy_poll_us), True
    # The sensor suite draws from its own stream of the scenario seed, so adding HIL
    # never shifts the phones or the channel.
    from cosim.world import seed_streams

    rng = np.random.default_rng(seed_streams(scenario.seed)["hil_sensors"])
    sensors = SensorSuite(scenario.area.origin, SensorConfig(gps_rate_hz=scenario.gps.rate_hz,
                                                             gps_sigma_m=scenario.gps.sigma_m), rng)
    return Px4HilBridge(world, mapping, sensors, link, rate_hz=args.rate, ground_truth_hz=args.ground_truth,
                        lockstep=lockstep, timeout_s=args.timeout)


def main(args) -> int:
    from cosim.bridges.world import world_from_scenario
    from cosim.scenario import load_scenario

    _validate(args)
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
    if args.mission:
        from cosim.app.hil_mission import start_mission

        url = args.mission_connect or _default_mission_url(args.firmware, args.instance)
        mission = start_mission(world, url, out / "mission", scenario, open_timeout_s=args.mission_connect_timeout)
    ended, error = "duration", None
    wall0 = time.monotonic()
    print(f"cosim hil {args.firmware}: {scenario.name} waiting for the autopilot on "
          f"{_where(args, bridge)}; run folder {out}", flush=True)

    def on_frame(w):
        track(w, bridge.demand)
        if mission is not None:
            mission.record(w)

    try:
        if args.firmware == "ardupilot":
            bridge.serve(duration_s=args.duration, idle_timeout_s=args.timeout, on_frame=on_frame)
        else:
            bridge.serve(duration_s=args.duration, connect_timeout_s=args.connect_timeout, on_frame=on_frame,
                         reconnect=not args.serial)  # a restarted PX4 SITL reconnects; a board's USB does not
    except BridgeError as exc:
        ended, error = "error", str(exc)
    except KeyboardInterrupt:
        ended = "interrupted"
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
    else:
        bridge.close()


def _summary(args, scenario, world, bridge, track, wall_s, ended, error, mission_summary) -> dict:
    stats = {k: v for k, v in vars(bridge.stats).items() if not k.endswith("_ns")}
    frames = max(bridge.stats.frames, 1)
    stats["overhead_us_per_frame"] = round((bridge.stats.total_ns - bridge.stats.world_ns) / frames / 1e3, 2)
    stats["world_us_per_frame"] = round(bridge.stats.world_ns / frames / 1e3, 2)
    b = world.battery
    summary = {
        "scenario": scenario.name, "seed": scenario.seed, "firmware": args.firmware, "ended": ended,
        "error": error, "sim_time_s": round(world.t_s, 3), "wall_time_s": round(wall_s, 3),
        "realtime_factor": round(world.t_s / wall_s, 2) if wall_s > 0 else None,
        "launched": world.airborne, "resets": world.resets,
        "flight": {"distance_m": round(track.distance_m, 1), "max_up_m": round(track.max_up_m, 1),
                   "final_enu_m": [round(world.state.east_m, 2), round(world.state.north_m, 2),
                                   round(world.state.up_m, 2)]},
        "energy": None if b is None else {"used_wh": round(b.consumed_wh, 4), "remaining_pct": round(b.remaining_pct, 2)},
        "bridge": stats,
    }
    if mission_summary is not None:
        summary["mission"] = mission_summary
    return summary
