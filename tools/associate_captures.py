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
  mix phones;
- the floor for phones that send the same fingerprint (same model and OS): what
  is left to tell them apart is when and how loud each frame was heard, so an
  oracle that knows each phone's RSSI distribution on each sniffer beforehand
  (its whole capture's histogram) labels each address with the likelier phone.
  The frames it puts with the wrong phone are mixing that no association
  working from these frames can avoid on RSSI (the overlay's timing between
  phones is arbitrary: the captures were made on different days).

    python tools/associate_captures.py [--dir tests/data/probe_captures] [--md]
"""

from __future__ import annotations

import argparse
import json
import sys
import math
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.frames import Frame  # noqa: E402
from cosim.onboard.radio.associate import Associator, association_key, grouping_scores  # noqa: E402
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
    floor = rssi_oracle_floor(per_phone)
    return {"phones": len(per_phone), "probe_requests": len(rows), "precision": round(g["precision"], 4),
            "recall": round(g["recall"], 4), "groups": g["groups"], "mixed_groups": g["mixed_groups"],
            "min_largest_share": round(min(g["largest_group_share"].values()), 4), **floor}


def rssi_oracle_floor(per_phone: dict[str, list[Frame]]) -> dict:
    """Phones sharing a fingerprint, and the frames an RSSI oracle gives the wrong one of them.

    Two phones share a fingerprint when most frames of each carry one association key. Among such
    phones the oracle scores each address (its frames together: one address is one phone) by
    log P(phone) + sum log P(RSSI | phone, channel), from 1-dB histograms of each phone's whole
    capture per channel (one sniffer per channel in this dataset; add-one smoothed)."""
    main_key = {p: Counter(association_key(f.ies) for f in fr).most_common(1)[0][0] for p, fr in per_phone.items()}
    alike = defaultdict(list)
    for p, k in main_key.items():
        alike[k].append(p)
    groups = [sorted(g) for g in alike.values() if len(g) > 1]
    wrong = 0
    for group in groups:
        hist = {p: defaultdict(lambda: [1] * 129) for p in group}
        for p in group:
            for f in per_phone[p]:
                hist[p][f.channel][min(128, max(0, -f.rssi_dbm))] += 1
        logp = {p: {ch: [math.log(c / sum(h)) for c in h] for ch, h in hist[p].items()} for p in group}
        flat = [-math.log(129)] * 129
        prior = {p: math.log(len(per_phone[p])) for p in group}
        for p in group:
            by_address = defaultdict(list)
            for f in per_phone[p]:
                by_address[f.mac].append(f)
            for fr in by_address.values():
                score = {q: prior[q] + sum(logp[q].get(f.channel, flat)[min(128, max(0, -f.rssi_dbm))] for f in fr)
                         for q in group}
                wrong += len(fr) * (max(score, key=score.get) != p)
    return {"same_fingerprint": groups, "oracle_misplaced_frames": wrong}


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
                  "smallest largest-group share | phones sending one fingerprint | RSSI oracle's misplaced frames |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for name, r in res["merged"].items():
        alike = "; ".join(" = ".join(g) for g in r["same_fingerprint"]) or "none"
        lines.append(f"| {name} | {r['phones']} | {r['probe_requests']} | {r['precision']:.4f} | {r['recall']:.4f} | "
                     f"{r['groups']} | {r['mixed_groups']} | {100 * r['min_largest_share']:.1f} % | {alike} | "
                     f"{r['oracle_misplaced_frames']} |")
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
