"""The `cosim` command: one sub-command per user task (see README)."""

from __future__ import annotations

import argparse
import importlib
import sys

from cosim.errors import UserError

# name -> (module, add-arguments function, main function, help). Modules are
# imported only when the parser is built, so `import cosim` stays cheap.
COMMANDS = {
    "run": ("cosim.app.commands", "run_arguments", "run_main", "fly one closed-loop mission and write a run folder"),
    "batch": ("cosim.app.commands", "batch_arguments", "batch_main", "Monte Carlo over seeds: batch.json and figures"),
    "compare": ("cosim.app.compare", "add_arguments", "main",
                "both methods on the same seeds: a paired table and one error-vs-time figure"),
    "check": ("cosim.app.commands", "check_arguments", "check_main", "validate a scenario and run the endurance budget"),
    "vehicle": ("cosim.app.commands", "vehicle_arguments", "vehicle_main",
                "serve the simulated aircraft as an ArduPlane-compatible MAVLink vehicle in real time"),
    "search": ("cosim.app.commands", "search_arguments", "search_main",
               "run the onboard mission against any MAVLink vehicle"),
    "view": ("cosim.app.live", "view_arguments", "view_main", "replay a finished run folder on the live map page"),
    "export": ("cosim.app.commands", "export_arguments", "export_main",
               "a run folder's track, estimates and regions as GeoJSON, KML or GPX (or its frames as a pcap)"),
    "replay": ("cosim.app.replay", "add_arguments", "main",
               "the onboard locator offline on a flight's tlog and pcap: the run folder it would have written"),
    "sniff": ("cosim.app.sniff", "add_arguments", "main", "print the probe requests of a pcap/pcapng capture as CSV"),
    "hil": ("cosim.app.hil", "add_arguments", "main",
            "a real autopilot (PX4 HIL / ArduPilot SITL JSON) flies the JSBSim eBee"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, add_name, main_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        getattr(module, add_name)(p)
        p.set_defaults(_main=getattr(module, main_name))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except UserError as exc:
        print(f"cosim {args.command}: error: {exc}", file=sys.stderr)
        return UserError.exit_code
    except KeyboardInterrupt as exc:  # Ctrl-C; a command may raise a subclass for SIGTERM (cosim hil)
        what = getattr(exc, "message", "interrupted")
        print(f"cosim {args.command}: {what}; logs written so far are kept", file=sys.stderr)
        return getattr(exc, "exit_code", 130)


if __name__ == "__main__":
    sys.exit(main())
