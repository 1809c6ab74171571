"""`cosim sniff FILE`: the probe requests of a capture, as CSV.

stdout: `t_s,mac,rssi_dbm,seq,channel`, one row per probe request, in capture
order. stderr: a per-MAC summary. `--json`: instead of the CSV, one summary
object {frames, probe_requests, distinct_sources, rssi_min_dbm, rssi_max_dbm,
skipped: {reason: count}, sources: {mac: {...}}} on stdout. A damaged capture
prints what was read before the damage, then the error (exit 2).

    cosim sniff capture.pcapng
    cosim sniff --json --deny 90:a4:de:c0:46:11 capture.pcap
    cosim sniff iface:wlan1mon          # live, until Ctrl-C (needs CAP_NET_RAW)
"""

from __future__ import annotations

import json
import sys

from cosim.errors import UserError
from cosim.onboard.radio.sniffer import CaptureSource, LiveSource, SnifferStats, open_source


def add_arguments(parser) -> None:
    parser.add_argument("capture", help="pcap / pcapng file (or pcap:FILE, iface:NAME)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary instead of the CSV")
    parser.add_argument("--allow", action="append", metavar="MAC", help="keep only these source MACs (repeatable)")
    parser.add_argument("--deny", action="append", metavar="MAC", help="drop these source MACs (repeatable)")
    parser.add_argument("--no-fcs-check", action="store_true", help="do not verify the FCS CRC-32 (trust the capture)")


class _Summary:
    """Per-MAC counts and RSSI range, accumulated as frames stream by."""

    def __init__(self):
        self.by_mac: dict[str, dict] = {}

    def add(self, f) -> None:
        s = self.by_mac.get(f.mac)
        if s is None:
            self.by_mac[f.mac] = {"frames": 1, "rssi_min_dbm": f.rssi_dbm, "rssi_max_dbm": f.rssi_dbm,
                                  "rssi_sum": f.rssi_dbm, "first_t_s": f.t_s, "last_t_s": f.t_s}
            return
        s["frames"] += 1
        s["rssi_min_dbm"] = min(s["rssi_min_dbm"], f.rssi_dbm)
        s["rssi_max_dbm"] = max(s["rssi_max_dbm"], f.rssi_dbm)
        s["rssi_sum"] += f.rssi_dbm
        s["last_t_s"] = f.t_s

    def sources(self) -> dict:
        out = {}
        for mac, s in sorted(self.by_mac.items(), key=lambda kv: -kv[1]["frames"]):
            d = {k: v for k, v in s.items() if k != "rssi_sum"}
            d["rssi_mean_dbm"] = round(s["rssi_sum"] / s["frames"], 2)
            out[mac] = d
        return out

    def summary(self, stats: SnifferStats) -> dict:
        mins = [s["rssi_min_dbm"] for s in self.by_mac.values()]
        maxs = [s["rssi_max_dbm"] for s in self.by_mac.values()]
        return {
            "frames": stats.frames,
            "probe_requests": stats.probe_requests,
            "distinct_sources": len(self.by_mac),
            "rssi_min_dbm": min(mins) if mins else None,
            "rssi_max_dbm": max(maxs) if maxs else None,
            "skipped": dict(sorted(stats.skipped.items())),
            "sources": self.sources(),
        }

    def print_table(self, stats: SnifferStats, out) -> None:
        print(f"{stats.frames} frames, {stats.probe_requests} probe requests from {len(self.by_mac)} sources", file=out)
        if self.by_mac:
            print(f"{'mac':17}  {'frames':>6}  {'min':>4}  {'mean':>6}  {'max':>4}  dBm", file=out)
            for mac, s in self.sources().items():
                print(f"{mac:17}  {s['frames']:6d}  {s['rssi_min_dbm']:4d}  {s['rssi_mean_dbm']:6.1f}  {s['rssi_max_dbm']:4d}", file=out)
        if stats.skipped:
            print("skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(stats.skipped.items())), file=out)


def main(args) -> int:
    spec = args.capture
    if spec.startswith(("pcap:", "iface:", "sim:")):
        source = open_source(spec, args.allow, args.deny)
    else:
        source = CaptureSource(spec, args.allow, args.deny, verify_fcs=not args.no_fcs_check)
    summary = _Summary()
    out = sys.stdout
    live = isinstance(source, LiveSource)  # rows as they arrive, not when a buffer fills
    error = None
    if not args.json:
        out.write("t_s,mac,rssi_dbm,seq,channel\n")
    try:
        for f in source:
            summary.add(f)
            if not args.json:
                out.write(f"{f.t_s:.6f},{f.mac},{f.rssi_dbm},{f.seq},{f.channel}\n")
                if live:
                    out.flush()
    except UserError as exc:
        error = exc
    except KeyboardInterrupt:
        pass  # live capture: Ctrl-C ends it; print what was heard
    finally:
        out.flush()
        close = getattr(source, "close", None)
        if close:
            close()
    if args.json:
        json.dump(summary.summary(source.stats), out, indent=2)
        out.write("\n")
        out.flush()
    else:
        summary.print_table(source.stats, sys.stderr)
    if error is not None:
        raise error
    return 0
