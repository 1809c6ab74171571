#!/usr/bin/env python3
"""Make a (distance_m, rssi_dbm, t_s) survey CSV for the empirical channel, in simulation.

The paper's own simulation draws each frame's RSSI from the measured
distribution of its distance bin (20 bins over 0-600 m) and drops frames by
the survey's arrival rate per bin. We have no copy of the paper's field data,
so `scenarios/data/survey-phone.csv` is made here: one phone (the scenario's
first device profile) at the centre of a square, and an exhaustive lawnmower at
the scenario's altitude and airspeed over it, heard through the scenario's
log-distance channel (correlated shadowing, fast fading, frame loss). A real
survey in the same three columns drops in its place.

    python tools/make_survey.py scenarios/paper-single.yaml --out scenarios/data/survey-phone.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.errors import UserError  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.sim.radio.emitters import EmitterSpec, build_emitters  # noqa: E402
from cosim.sim.radio.sniffer_sim import SimulatedSniffer  # noqa: E402
from cosim.sim.radio.survey import Lawnmower, run_survey  # noqa: E402
from cosim.world import build_channel  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--out", required=True)
    ap.add_argument("--side-m", type=float, default=1400.0, help="side of the surveyed square, phone at its centre")
    ap.add_argument("--spacing-m", type=float, default=20.0, help="lawnmower line spacing")
    ap.add_argument("--probe-s", type=float, default=2.0, help="the surveyed phone's mean probe interval (s)")
    ap.add_argument("--seed", type=int, default=20151009)
    args = ap.parse_args(argv)
    try:
        scn = load_scenario(args.scenario)
        dev = scn.devices[0]
        side = args.side_m
        spec = EmitterSpec(mac=dev.mac, position_en=(side / 2, side / 2), eirp_dbm=dev.eirp_dbm, probe_model="paper",
                           dt_s=args.probe_s, eps_s=args.probe_s / 2, channel=scn.channel.wifi_channel)
        rng = np.random.default_rng(args.seed)
        emitters = build_emitters([spec], rng, (side, side))
        from dataclasses import replace

        channel = build_channel(replace(scn, area=replace(scn.area, width_m=side, height_m=side), devices=scn.devices[:1]), rng)
        sniffer = SimulatedSniffer(emitters, channel, scn.channel.wifi_channel)
        track = Lawnmower(side, side, scn.flight.alt_m, args.spacing_m, scn.flight.airspeed_mps)
        rec = run_survey(sniffer, track)
    except UserError as exc:
        print(f"make_survey: error: {exc}", file=sys.stderr)
        return 2
    h = rec.heard
    d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("distance_m", "rssi_dbm", "t_s"))
        for i in np.flatnonzero(h):
            w.writerow((f"{d[i]:.1f}", int(rec.rssi_dbm[i]), f"{rec.t_s[i]:.3f}"))
    print(json.dumps({"out": str(out), "survey_s": round(track.duration_s, 1), "transmissions": int(h.size),
                      "heard": int(h.sum()), "heard_within_600m": int(h[d < 600].sum()),
                      "channel": {k: getattr(scn.channel, k) for k in ("exponent", "loss_1m_db", "shadowing_sigma_db",
                                                                       "decorrelation_m", "fast_fading_sigma_db",
                                                                       "sensitivity_dbm")},
                      "eirp_dbm": dev.eirp_dbm, "alt_m": scn.flight.alt_m}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
