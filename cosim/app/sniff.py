"""`cosim sniff FILE`: the probe requests of a capture, as CSV.

stdout: `t_s,mac,rssi_dbm,seq,channel`, one row per probe request, in capture
order. stderr: a per-MAC summary. `--devices`: the frames grouped into devices
as the onboard association does it (onboard/radio/associate.py), a `device`
column in the CSV and a per-device table (frames, addresses, whether they are
random, the element fingerprint); `--anonymised` treats every address as
possibly random (a capture whose addresses were rewritten). When most frames
fail the FCS check, one line says so and names --no-fcs-check. `--json`: instead of the CSV, one summary
object {frames, probe_requests, distinct_sources, rssi_min_dbm, rssi_max_dbm,
skipped: {reason: count}, sources: {mac: {...}}} on stdout. A damaged capture
prints what was read before the damage, then the error (exit 2).

    cosim sniff capture.pcapng
    cosim sniff --json --deny 90:a4:de:c0:46:11 capture.pcap
    cosim sniff iface:wlan1mon          # live, until Ctrl-C (needs CAP_NET_RAW)
    cosim sniff --devices --no-fcs-check --anonymised iPhone11-B_anonymized.pcap
"""

from __future__ import annotations

import json
import sys

from cosim.errors import UserError
from cosim.onboard.radio.associate import Associator
from cosim.onboard.radio.sniffer import CaptureSource, LiveSource, SnifferStats, fcs_hint, open_source


def add_arguments(parser) -> None:
    parser.add_argument("capture", help="pcap / pcapng file (or pcap:FILE, iface:NAME)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary instead of the CSV")
    parser.add_argument("--allow", action="append", metavar="MAC", help="keep only these source MACs (repeatable)")
    parser.add_argument("--deny", action="append", metavar="MAC", help="drop these source MACs (repeatable)")
    parser.add_argument("--no-fcs-check", action="store_true", help="do not verify the FCS CRC-32 (trust the capture)")
    parser.add_argument("--devices", action="store_true",
                        help="group the frames into devices (random addresses linked by their elements)")
    parser.add_argument("--anonymised", action="store_true",
                        help="with --devices: every address may be random (the capture's addresses were rewritten)")


def _describe(ies) -> str:
    """A short, readable fingerprint: element ids and vendor OUIs."""
    if ies is None:
        return "-"
    ids = ",".join(str(i) if i < 256 else f"255.{i - 65280}" for i in ies.ids)
    vendors = " ".join(f"{o:06x}/{t}" for o, t in ies.vendors)
    return ids + (f" vendors {vendors}" if vendors else "") + (" wps-uuid" if ies.wps_uuid else "")


class _Devices:
    """Per-device counts as the association assigns frames."""

    def __init__(self, anonymised: bool):
        self.assoc = Associator(trust_global=not anonymised)
        self.by_id: dict[str, dict] = {}

    def add(self, f) -> str:
        dev = self.assoc.assign(f)
        s = self.by_id.get(dev)
        if s is None:
            s = self.by_id[dev] = {"frames": 0, "addresses": set(), "randomised": f.randomised,
                                   "ssids": set(), "fingerprint": _describe(f.ies), "first_t_s": f.t_s}
        s["frames"] += 1
        s["addresses"].add(f.mac)
        s["last_t_s"] = f.t_s
        if f.ies is not None:
            s["ssids"].update(x.decode("utf-8", "replace") for x in f.ies.ssids)
        return dev

    def table(self) -> dict:
        return {d: {"frames": s["frames"], "addresses": len(s["addresses"]), "randomised": s["randomised"],
                    "first_t_s": s["first_t_s"], "last_t_s": s["last_t_s"], "fingerprint": s["fingerprint"],
                    "ssids": sorted(s["ssids"])}
                for d, s in sorted(self.by_id.items(), key=lambda kv: -kv[1]["frames"])}

    def print_table(self, out) -> None:
        t = self.table()
        print(f"{sum(s['frames'] for s in t.values())} probe requests from {len(t)} devices "
              f"({sum(s['addresses'] for s in t.values())} addresses)", file=out)
        if t:
            print(f"{'device':17}  {'frames':>6}  {'addrs':>5}  random  elements", file=out)
            for d, s in t.items():
                print(f"{d:17}  {s['frames']:6d}  {s['addresses']:5d}  {'yes' if s['randomised'] else 'no ':6}  "
                      f"{s['fingerprint']}", file=out)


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
    if args.anonymised and not args.devices:
        raise UserError("--anonymised goes with --devices (it changes how addresses are grouped)")
    if spec.startswith(("pcap:", "iface:", "sim:")):
        source = open_source(spec, args.allow, args.deny, verify_fcs=not args.no_fcs_check)
    else:
        source = CaptureSource(spec, args.allow, args.deny, verify_fcs=not args.no_fcs_check)
    summary = _Summary()
    devices = _Devices(args.anonymised) if args.devices else None
    out = sys.stdout
    live = isinstance(source, LiveSource)  # rows as they arrive, not when a buffer fills
    error = None
    if not args.json:
        out.write("t_s,mac,rssi_dbm,seq,channel" + (",device\n" if devices else "\n"))
    try:
        for f in source:
            summary.add(f)
            dev = devices.add(f) if devices is not None else None
            if not args.json:
                row = f"{f.t_s:.6f},{f.mac},{f.rssi_dbm},{f.seq},{f.channel}"
                out.write(row + (f",{dev}\n" if devices is not None else "\n"))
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
        doc = summary.summary(source.stats)
        if devices is not None:
            doc["devices"] = devices.table()
        json.dump(doc, out, indent=2)
        out.write("\n")
        out.flush()
    else:
        summary.print_table(source.stats, sys.stderr)
        if devices is not None:
            devices.print_table(sys.stderr)
    hint = fcs_hint(source.stats)
    if hint is not None:
        print(f"{spec}: {hint}", file=sys.stderr)
    if error is not None:
        raise error
    return 0
