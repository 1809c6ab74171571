"""The `cosim` command: one sub-command per user task (see README)."""

from __future__ import annotations

import argparse
import importlib
import sys

from cosim.errors import UserError

# name -> (module, help). Each module has add_arguments(parser) and main(args) -> int.
COMMANDS = {
    "sniff": ("cosim.sniff_cli", "print the probe requests of a pcap/pcapng capture as CSV"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except UserError as exc:
        print(f"cosim {args.command}: error: {exc}", file=sys.stderr)
        return UserError.exit_code
    except KeyboardInterrupt:
        print(f"cosim {args.command}: interrupted; logs written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
