"""Fetch the public single-phone probe-request captures that association is measured on.

Source: the "Probe Request Open Dataset" of Baccichet, Palmese, Redondi and Cesana
(Politecnico di Milano), github.com/GiovanniBaccichet/ProbingPatternsDataset,
folder PCAP/, commit d47d04a442611b7270959e98cffdb6ff8adcdd4c ("Anonymized PCAPs").
Licence: GNU GPL v3 (the repository's LICENSE) - so the files are fetched, never
committed here. Each file holds the probe requests of one known phone (iPhone 7 /
XR / 11 / 12 / 12 Pro on iOS 15-16, Galaxy S21 Ultra and Oppo Find X3 Neo on
Android 13), heard by three sniffers on channels 1, 6 and 11 and merged. The
authors rewrote every address (one random address per original one, the local
bit at random) and hashed the SSIDs, keeping the old FCS: read them with
verify_fcs=False (`cosim sniff --no-fcs-check --devices --anonymised`).

    python tools/fetch_probe_captures.py                 # into tests/data/probe_captures/
    python tools/fetch_probe_captures.py --from DIR      # copy from a clone (DIR/PCAP/*.pcap)

Every file is checked against its SHA-256 below. Tests that use them skip when
the folder is absent (tests/test_associate_captures.py; COSIM_PROBE_CAPTURES
names another folder).
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import sys
import urllib.request
from pathlib import Path

REPO = "GiovanniBaccichet/ProbingPatternsDataset"
COMMIT = "d47d04a442611b7270959e98cffdb6ff8adcdd4c"
URL = f"https://raw.githubusercontent.com/{REPO}/{COMMIT}/PCAP/{{name}}"
DEFAULT_DIR = Path(__file__).resolve().parents[1] / "tests" / "data" / "probe_captures"
# file -> (phone, OS, SHA-256)
CAPTURES = {
    "iPhone11-B_anonymized.pcap": ("iPhone 11", "iOS 16.4.1", "416af01e71ccd919d44b9b5384ebe20907391cf8b105ba5b72da36a2508e3a51"),
    "iPhone11-C_anonymized.pcap": ("iPhone 11", "iOS 16.4.1", "b6cda76db5cd9e39a901f85abc6d10422f2cd6196581399e8cddafcbafe8165b"),
    "iPhone11-F_anonymized.pcap": ("iPhone 11", "iOS 16.4.1", "2241d3fb4a90d0095fdbe9858bd16b5e09a42028d50fb61a247347980a0ca0c2"),
    "iPhone11-M_anonymized.pcap": ("iPhone 11", "iOS 16.4.1", "b21be42540897c0d87984cbbd367a9e9818b4efa3baa13b3eb093edc3a8dabda"),
    "iPhone12-M_anonymized.pcap": ("iPhone 12", "iOS 16.4.1", "9f11171250c9b701dfec60abdf431ad16498b139fbd483d1685847cb8e9988ab"),
    "iPhone12Pro-C_anonymized.pcap": ("iPhone 12 Pro", "iOS 16.4.1", "b6dd69449d9b026c9069472b077d6ce4f7e8aa66a70d3210c9347128937fe71f"),
    "iPhone7-F_anonymized.pcap": ("iPhone 7", "iOS 15.5", "ccc17319da0e63aebc667e575f9e92cbdd8c3198cda499d708ac691250f8c618"),
    "iPhoneXR-A_anonymized.pcap": ("iPhone XR", "iOS 16.4.1", "dde6e107d83006f478e533648777bd9eb2da66f100bc8ed59781bd3045074f5f"),
    "iPhoneXR-L_anonymized.pcap": ("iPhone XR", "iOS 16.4.1", "b919d08025e7d81a10678df3db0d3d309f6062f9ea7aad73209e571d92129d74"),
    "S21Ultra-M_anonymized.pcap": ("Galaxy S21 Ultra", "Android 13", "7dd10ac53a029301c822ce7f8abf173f20983f0d543f765ca55399cbaa99584c"),
    "OppoFindX3Neo-A_anonymized.pcap": ("Oppo Find X3 Neo", "Android 13", "8cb1610f43e4011822eb1e648a3ff83831e1ac899e7204ca6d6a4fcfe5283929"),
}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fetch(out_dir: Path, source_dir: Path | None = None) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    done = []
    for name, (_phone, _os, digest) in CAPTURES.items():
        dest = out_dir / name
        if not (dest.is_file() and _sha256(dest) == digest):
            if source_dir is not None:
                shutil.copyfile(source_dir / "PCAP" / name, dest)
            else:
                with urllib.request.urlopen(URL.format(name=name), timeout=60) as r, open(dest, "wb") as fh:
                    shutil.copyfileobj(r, fh)
        if _sha256(dest) != digest:
            dest.unlink()
            raise SystemExit(f"{name}: SHA-256 does not match the pinned commit's file")
        done.append(dest)
    return done


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_DIR, help=f"folder (default {DEFAULT_DIR})")
    p.add_argument("--from", dest="source", type=Path, help="a clone of the dataset repository to copy from")
    args = p.parse_args(argv)
    files = fetch(args.out, args.source)
    print(f"{len(files)} captures in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
