"""The user commands `cosim run | batch | check | vehicle | search` (see README)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from cosim.app.live import live_arguments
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
    _gcs_arg(p, "off")
    live_arguments(p)
    p.add_argument("--pace", type=float, default=None, metavar="X",
                   help="fly at most X simulated seconds per wall second (to watch --live; default: flat out)")


def _gcs_arg(p, default: str) -> None:
    p.add_argument("--gcs-report", choices=("off", "text", "marker"), default=default,
                   help="send each device's estimate to the ground station over MAVLink: text (STATUSTEXT lines), "
                        f"marker (also an ADSB_VEHICLE marker per device; docs/ground.md) or off (default {default})")


def _start_live(args, out: Path):
    """The live page's server on the run folder, or None without --live."""
    if args.live is None:
        return None
    from cosim.app.live import LiveServer, address

    server = LiveServer(out, address(args.live), args.tiles).start()
    print(f"cosim {args.command}: live map on {server.url}", file=sys.stderr, flush=True)
    return server


def _keep_serving(server, args, out: Path) -> None:
    if server is not None:
        from cosim.app.live import serve_until_interrupted

        serve_until_interrupted(server, f"cosim {args.command}: run finished, still serving its page")


def run_main(args) -> int:
    from cosim.cosim import run_mission

    scenario = _load(args)
    key = _signing_key(args)
    out = _out_dir(args, scenario)
    if args.pace is not None and not args.pace > 0:
        raise UserError(f"--pace {args.pace}: must be > 0")
    out.mkdir(parents=True, exist_ok=True)
    server = _start_live(args, out)
    try:
        summary = run_mission(scenario, out, plots=not args.no_plots, signing_key=key, gcs_report=args.gcs_report,
                              heatmaps=server is not None, pace=args.pace)
    except BaseException:
        if server is not None:
            server.stop()
        raise
    dev = summary["devices"][0]
    err = "no estimate" if dev["error_m"] is None else f"error {dev['error_m']:.1f} m"
    print(f"{scenario.name} seed {scenario.seed}: {summary['terminated']} after {summary['search_time_s'] / 60:.1f} min, "
          f"{err} from {dev['n_frames']} frames; {summary['energy']['remaining_pct']:.0f} % battery left; "
          f"{summary['realtime_factor']}x real time -> {out}", flush=True)
    _keep_serving(server, args, out)
    return 0


# -------------------------------------------------------------------- batch
def engine_arguments(p) -> None:
    """--jobs and --scheduler: where a batch's (or a sweep's) runs execute."""
    p.add_argument("--jobs", type=int, default=2,
                   help="worker processes on this machine without a scheduler (default 2)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="send the runs to this Dask scheduler (default: $DASK_SCHEDULER_ADDRESS if set, else "
                        "an embedded process pool); 'local' starts a Dask cluster of --jobs workers here")


def scheduler_address(args) -> str | None:
    import os

    return args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


def batch_arguments(p) -> None:
    _scenario_args(p, seed=False)
    p.add_argument("--runs", type=int, default=100, help="number of seeds (default 100)")
    engine_arguments(p)
    p.add_argument("--seed0", type=int, default=None, help="first seed (default: the scenario's)")
    p.add_argument("--out", help="batch folder (default runs/NAME-batch)")
    p.add_argument("--resume", metavar="DIR", default=None,
                   help="finish the batch in DIR: fly only the seeds without a summary there")
    p.add_argument("--full-logs", action="store_true", help="also write every run's flight.tlog and flush its CSV logs row by row")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def batch_main(args) -> int:
    from cosim.app.batch import run_batch

    if args.runs < 1 or args.jobs < 1:
        raise UserError(f"--runs {args.runs} --jobs {args.jobs}: both must be >= 1")
    scenario = load_scenario(args.scenario, args.set)
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise UserError(f"--out {args.out} and --resume {args.resume}: a resumed batch stays in its folder")
    out = Path(args.resume or args.out or Path("runs") / f"{scenario.name}-batch")
    if args.resume and not out.is_dir():
        raise UserError(f"--resume {out}: no such folder")
    b = run_batch(args.scenario, out, args.runs, args.jobs, tuple(args.set), args.seed0, args.full_logs,
                  progress=not args.quiet, scheduler=scheduler_address(args), resume=bool(args.resume))
    keys = ("runs", "median_error_5min_m", "mean_error_15min_m", "median_final_error_m", "p90_final_error_m",
            "converged_fraction", "reserve_violations", "retries", "wall_time_s")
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
    world.mav.route_broadcasts = True  # a companion's STATUSTEXT / ADSB_VEHICLE reach the ground station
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
    p.add_argument("--connect", help="the vehicle's MAVLink URL, e.g. tcp:127.0.0.1:5760 (required unless --resume)")
    p.add_argument("--sniffer", help="sim:SCENARIO | pcap:FILE | iface:NAME (required unless --resume)")
    p.add_argument("--resume", metavar="DIR", help="pick up the mission a stopped or killed `cosim search` left in "
                                                   "its run folder DIR (same link, sniffer and scenario unless given)")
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
    _gcs_arg(p, "text")
    live_arguments(p)


SEARCH_ARGS_FILE = "search_args.json"  # how a run folder's mission was started, for --resume


def _resume_args(args) -> None:
    """Fill the arguments --resume DIR leaves out from how DIR's mission was started."""
    folder = Path(args.resume)
    try:
        saved = json.loads((folder / SEARCH_ARGS_FILE).read_text())
    except FileNotFoundError:
        raise UserError(f"--resume {folder}: no {SEARCH_ARGS_FILE} there (not the run folder of a cosim search)") from None
    except (json.JSONDecodeError, OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--resume {folder}: {SEARCH_ARGS_FILE} cannot be read ({exc})") from None
    for key in ("connect", "sniffer", "scenario"):
        if getattr(args, key) is None:
            setattr(args, key, saved.get(key))
    args.set = args.set or list(saved.get("set", []))
    args.out = str(folder)


def _absolute_source(spec: str) -> str:
    """sim:/pcap: with the file's absolute path, so --resume works from any directory."""
    kind, sep, rest = spec.partition(":")
    return f"{kind}:{Path(rest).resolve()}" if kind in ("sim", "pcap") and sep else spec


def search_main(args) -> int:
    from cosim.app.search import run_search

    if args.resume is not None:
        _resume_args(args)
    if args.connect is None or args.sniffer is None:
        raise UserError("--connect and --sniffer are needed (or --resume DIR of an earlier search)")
    path = args.scenario
    if path is None:
        kind, _, rest = args.sniffer.partition(":")
        if kind != "sim":
            raise UserError("--scenario is needed with a pcap: or iface: sniffer (it gives the area and parameters)")
        path = rest
    scenario = load_scenario(path, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"search-{scenario.name}"
    key = _signing_key(args)
    out.mkdir(parents=True, exist_ok=True)
    if args.resume is None:
        (out / SEARCH_ARGS_FILE).write_text(json.dumps({
            "connect": args.connect, "sniffer": _absolute_source(args.sniffer), "set": list(args.set),
            "scenario": None if args.scenario is None else str(Path(args.scenario).resolve())}) + "\n")
    server = _start_live(args, out)
    try:
        summary = run_search(scenario, args.connect, args.sniffer, out, args.connect_timeout, args.max_wall,
                             signing_key=key, gcs_report=args.gcs_report, heatmaps=server is not None,
                             resume=args.resume is not None, verify_fcs=not args.no_fcs_check)
    except BaseException:
        if server is not None:
            server.stop()
        raise
    if summary["terminated"] == "home_far":  # the vehicle and the scenario are not at one place: the user's to fix
        raise UserError(f"{summary['failures'][-1]} ({out / 'summary.json'} written)")
    print(json.dumps({k: summary[k] for k in ("terminated", "sim_time_s", "devices")}), flush=True)
    _keep_serving(server, args, out)
    return 0


# ------------------------------------------------------------------- export
def export_arguments(p) -> None:
    from cosim.exports import FORMATS

    p.add_argument("run_dir", metavar="DIR", help="a run folder (cosim run / search / replay)")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="geojson (estimates and 90 %% regions), kml (track, estimates, regions), gpx (waypoints, "
                        "region routes, track) or pcap (the frames kept, as a radiotap capture)")
    p.add_argument("--out", default=None, help="output file (default: in DIR)")


def export_main(args) -> int:
    from cosim.exports import export

    print(export(Path(args.run_dir), args.format, args.out))
    return 0
