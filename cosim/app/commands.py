"""The user commands `cosim run | batch | check | vehicle | search` (see README)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from cosim.errors import UserError
from cosim.scenario import load_scenario


def _scenario_args(p, seed: bool = True) -> None:
    p.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value, e.g. --set wind.speed_mps=8 (repeatable)")
    if seed:
        p.add_argument("--seed", type=int, default=None, help="replace the scenario's seed")


def _load(args):
    scenario = load_scenario(args.scenario, args.set)
    if getattr(args, "seed", None) is not None:
        if args.seed < 0:
            raise UserError(f"--seed {args.seed}: must be >= 0")
        scenario = scenario.with_seed(args.seed)
    return scenario


def _signing_arg(p, who: str) -> None:
    p.add_argument("--signing-key", metavar="FILE", default=None,
                   help=f"MAVLink 2 signing: {who}; FILE holds the passphrase, the key is its SHA-256 as "
                        "MAVProxy's `signing setup` makes it (docs/security.md). Default: unsigned")


def _signing_key(args) -> bytes | None:
    from cosim.signing import read_key_file

    return None if args.signing_key is None else read_key_file(args.signing_key)


def _out_dir(args, scenario, default_root: str = "runs") -> Path:
    if args.out:
        return Path(args.out)
    return Path(default_root) / f"{scenario.name}-seed{scenario.seed}"


# ---------------------------------------------------------------------- run
def run_arguments(p) -> None:
    _scenario_args(p)
    p.add_argument("--out", help="run folder (default runs/NAME-seedN)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    _signing_arg(p, "the in-memory link is signed both ways")


def run_main(args) -> int:
    from cosim.cosim import run_mission

    scenario = _load(args)
    key = _signing_key(args)
    out = _out_dir(args, scenario)
    summary = run_mission(scenario, out, plots=not args.no_plots, signing_key=key)
    dev = summary["devices"][0]
    err = "no estimate" if dev["error_m"] is None else f"error {dev['error_m']:.1f} m"
    print(f"{scenario.name} seed {scenario.seed}: {summary['terminated']} after {summary['search_time_s'] / 60:.1f} min, "
          f"{err} from {dev['n_frames']} frames; {summary['energy']['remaining_pct']:.0f} % battery left; "
          f"{summary['realtime_factor']}x real time -> {out}")
    return 0


# -------------------------------------------------------------------- batch
def batch_arguments(p) -> None:
    _scenario_args(p, seed=False)
    p.add_argument("--runs", type=int, default=100, help="number of seeds (default 100)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed0", type=int, default=None, help="first seed (default: the scenario's)")
    p.add_argument("--out", help="batch folder (default runs/NAME-batch)")
    p.add_argument("--full-logs", action="store_true", help="also write every run's flight.tlog and flush its CSV logs row by row")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def batch_main(args) -> int:
    from cosim.app.batch import run_batch

    if args.runs < 1 or args.jobs < 1:
        raise UserError(f"--runs {args.runs} --jobs {args.jobs}: both must be >= 1")
    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-batch"
    b = run_batch(args.scenario, out, args.runs, args.jobs, tuple(args.set), args.seed0, args.full_logs,
                  progress=not args.quiet)
    keys = ("runs", "median_error_5min_m", "mean_error_15min_m", "median_final_error_m", "p90_final_error_m",
            "converged_fraction", "reserve_violations", "wall_time_s")
    print(json.dumps({k: b[k] for k in keys}))
    return 0


# -------------------------------------------------------------------- check
def check_arguments(p) -> None:
    _scenario_args(p, seed=False)
    p.add_argument("--json", action="store_true", help="print the budget as JSON")


def check_main(args) -> int:
    from cosim.endurance import budget, describe

    scenario = load_scenario(args.scenario, args.set)
    b = budget(scenario)
    print(json.dumps(b.as_dict()) if args.json else describe(b, scenario))
    return 0 if b.verdict == "ok" else 1


# ------------------------------------------------------------------ vehicle
def vehicle_arguments(p) -> None:
    _scenario_args(p)
    p.add_argument("--listen", default="udpin:127.0.0.1:14550",
                   help="MAVLink URL to serve on (udpin:, udpout:, tcpin:, tcp:, serial)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    _signing_arg(p, "refuse unsigned, wrongly signed and replayed packets, sign all we send")
    p.add_argument("--accept-from", action="append", default=[], metavar="SYSID[:COMPID]",
                   help="only this system (component) may command (repeatable; ArduPilot's SYSID_ENFORCE); "
                        "others are ignored and counted. Default: anyone")


def _sources(items: list[str]) -> list[tuple[int, int | None]]:
    out = []
    for item in items:
        sysid, _, comp = item.partition(":")
        try:
            pair = (int(sysid), int(comp) if comp else None)
        except ValueError:
            raise UserError(f"--accept-from {item!r}: expected SYSID or SYSID:COMPID, e.g. 255:190") from None
        if not 0 <= pair[0] <= 255 or not (pair[1] is None or 0 <= pair[1] <= 255):
            raise UserError(f"--accept-from {item!r}: ids are 0..255")
        out.append(pair)
    return out


def vehicle_main(args) -> int:
    from cosim.onboard.mavlink.transport import open_url, parse_url
    from cosim.sim.mavlink.endpoint import run_realtime
    from cosim.world import World

    scenario = _load(args)
    parse_url(args.listen)  # a bad URL is an error before anything is started
    if not args.speedup > 0:
        raise UserError(f"--speedup {args.speedup}: must be > 0")
    key = _signing_key(args)
    sources = _sources(args.accept_from)
    world = World(scenario)
    if key is not None:
        world.mav.require_signing(key, unix_clock=time.time)  # a real link: real timestamps, as MAVProxy's
    if sources:
        world.mav.accept_commands_from(sources)
    lock = (" (signed)" if key is not None else "") + (f", commands from {args.accept_from} only" if sources else "")
    print(f"cosim vehicle: {scenario.name} as an ArduPlane on {args.listen}{lock} at {args.speedup:g}x real time "
          f"(Ctrl-C to stop)", file=sys.stderr)
    try:
        run_realtime(world.mav, open_url(args.listen), speedup=args.speedup, duration_s=args.duration)
    finally:
        if key is not None or sources:
            print(f"cosim vehicle: refused at the door: {json.dumps(world.mav.refused)}", file=sys.stderr)
    return 0


# ------------------------------------------------------------------- search
def search_arguments(p) -> None:
    p.add_argument("--connect", required=True, help="the vehicle's MAVLink URL, e.g. tcp:127.0.0.1:5760")
    p.add_argument("--sniffer", required=True, help="sim:SCENARIO | pcap:FILE | iface:NAME")
    p.add_argument("--scenario", help="scenario with the area and the parameters (default: the sim: one)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scenario value")
    p.add_argument("--out", help="run folder (default runs/search-NAME)")
    p.add_argument("--connect-timeout", type=float, default=60.0,
                   help="seconds to keep trying to open the link (a TCP port nobody listens on yet: start the "
                        "SITL) and then to wait for the vehicle's HEARTBEAT (default 60)")
    p.add_argument("--max-wall", type=float, default=None, help="stop after this many wall seconds")
    p.add_argument("--no-fcs-check", action="store_true",
                   help="a pcap: or iface: sniffer keeps frames whose FCS fails (captures with rewritten addresses)")
    _signing_arg(p, "sign every command, ignore telemetry not signed with the key")


def search_main(args) -> int:
    from cosim.app.search import run_search

    path = args.scenario
    if path is None:
        kind, _, rest = args.sniffer.partition(":")
        if kind != "sim":
            raise UserError("--scenario is needed with a pcap: or iface: sniffer (it gives the area and parameters)")
        path = rest
    scenario = load_scenario(path, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"search-{scenario.name}"
    summary = run_search(scenario, args.connect, args.sniffer, out, args.connect_timeout, args.max_wall,
                         signing_key=_signing_key(args), verify_fcs=not args.no_fcs_check)
    if summary["terminated"] == "home_far":  # the vehicle and the scenario are not at one place: the user's to fix
        raise UserError(f"{summary['failures'][-1]} ({out / 'summary.json'} written)")
    print(json.dumps({k: summary[k] for k in ("terminated", "sim_time_s", "devices")}))
    return 0
