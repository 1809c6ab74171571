"""Association on real captures: devices found per single-phone capture, and grouping of merged ones.

Reads the public captures `tools/fetch_probe_captures.py` fetches (one known phone
each) with the onboard reader (FCS not checked: the dataset rewrote the addresses
and kept the old checksum) and the onboard association, every address treated as
possibly random (the rewriting set the local bit at random). Prints JSON:

- per capture: probe requests, addresses, devices found, the share of the
  phone's frames in its largest device;
- per merged set (the captures overlaid, each shifted to start at t = 0 as if
  the phones had been heard together, then taken in time order): pairwise
  precision and recall, each phone's share in its largest group, groups that
  mix phones.

    python tools/associate_captures.py [--dir tests/data/probe_captures] [--md]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.frames import Frame  # noqa: E402
from cosim.onboard.radio.associate import Associator, grouping_scores  # noqa: E402
from cosim.onboard.radio.sniffer import read_capture  # noqa: E402
from tools.fetch_probe_captures import CAPTURES, DEFAULT_DIR  # noqa: E402

# Merged sets: phones of different models (what association can tell apart), and phones of one
# model and OS (iOS 16 restarts its counter at each address: nothing but place tells two apart).
MERGES = {
    "five models": ("iPhone11-B", "iPhone7-F", "iPhoneXR-L", "S21Ultra-M", "OppoFindX3Neo-A"),
    "three models": ("iPhone12-M", "S21Ultra-M", "OppoFindX3Neo-A"),
    "two iPhone 11 (same model)": ("iPhone11-B", "iPhone11-C"),
    "all eleven": tuple(n.replace("_anonymized.pcap", "") for n in CAPTURES),
}


def load(folder: Path, label: str) -> list[Frame]:
    r = read_capture(folder / f"{label}_anonymized.pcap", verify_fcs=False)
    if r.error:
        raise SystemExit(r.error)
    return r.frames


def single(frames: list[Frame]) -> dict:
    a = Associator(trust_global=False)
    ids = Counter(a.assign(f) for f in frames)
    return {"probe_requests": len(frames), "addresses": len({f.mac for f in frames}), "devices": len(ids),
            "largest_share": round(ids.most_common(1)[0][1] / len(frames), 4)}


def merged(per_phone: dict[str, list[Frame]]) -> dict:
    rows = []
    for label, frames in per_phone.items():
        t0 = min(f.t_s for f in frames)
        rows += [(f.t_s - t0, label, f) for f in frames]
    rows.sort(key=lambda r: r[0])
    a = Associator(trust_global=False)
    found = [a.assign(Frame(t, f.mac, f.rssi_dbm, f.seq, f.channel, f.ies)) for t, _, f in rows]
    g = grouping_scores([label for _, label, _ in rows], found)
    return {"phones": len(per_phone), "probe_requests": len(rows), "precision": round(g["precision"], 4),
            "recall": round(g["recall"], 4), "groups": g["groups"], "mixed_groups": g["mixed_groups"],
            "min_largest_share": round(min(g["largest_group_share"].values()), 4)}


def evaluate(folder: Path) -> dict:
    frames = {n.replace("_anonymized.pcap", ""): load(folder, n.replace("_anonymized.pcap", "")) for n in CAPTURES}
    out = {"single": {}, "merged": {}}
    for label, fr in frames.items():
        phone, os_name, _ = CAPTURES[f"{label}_anonymized.pcap"]
        out["single"][label] = {"phone": phone, "os": os_name, **single(fr)}
    for name, labels in MERGES.items():
        out["merged"][name] = {"captures": list(labels), **merged({k: frames[k] for k in labels})}
    return out


def markdown(res: dict) -> str:
    lines = ["| capture | phone | probe requests | addresses | devices found | largest group |",
             "|---|---|---:|---:|---:|---:|"]
    for label, r in res["single"].items():
        lines.append(f"| {label} | {r['phone']} ({r['os']}) | {r['probe_requests']} | {r['addresses']} | "
                     f"{r['devices']} | {100 * r['largest_share']:.1f} % |")
    lines += ["", "| merged set | phones | frames | pairwise precision | pairwise recall | groups | mixed groups | "
                  "smallest largest-group share |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in res["merged"].items():
        lines.append(f"| {name} | {r['phones']} | {r['probe_requests']} | {r['precision']:.4f} | {r['recall']:.4f} | "
                     f"{r['groups']} | {r['mixed_groups']} | {100 * r['min_largest_share']:.1f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dir", type=Path, default=DEFAULT_DIR)
    p.add_argument("--md", action="store_true", help="print markdown tables instead of JSON")
    args = p.parse_args(argv)
    if not args.dir.is_dir():
        raise SystemExit(f"{args.dir}: no captures (python tools/fetch_probe_captures.py)")
    res = evaluate(args.dir)
    print(markdown(res) if args.md else json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
