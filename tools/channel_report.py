#!/usr/bin/env python3
"""Channel report of a scenario: an exhaustive survey in simulation, the paper's Figures 2-4, the fitted channel.

    python tools/channel_report.py scenarios/paper-single.yaml [--out DIR] [--spacing-m 25]

The survey is a lawnmower over the whole area at the scenario's altitude and
airspeed (cosim/sim/radio/survey.py: a straight-line kinematic track, not a JSBSim
flight - for a channel survey only the receiver positions matter). Devices:
the scenario's, plus a "laptop" profile (EIRP +5 dB, a scan every 2 +- 1 s)
at the first device's place, as the paper compares a smartphone with a laptop.

Writes into DIR: fig2_rssi_map.png (RSSI over the area), fig3_rssi_vs_distance.png
(two device profiles), fig4_arrival_rate.png (1/(t_{i+1} - t_i) vs distance),
survey.csv (input for tools/fit_channel.py). Prints JSON: the fitted channel
(cosim/onboard/radio/channel_fit.py), the heard fraction per 100 m of distance, and the
frames heard in the first 5 minutes of a quick scan over 20 seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cosim.onboard.radio.channel_fit import fit_channel  # noqa: E402
from cosim.errors import UserError  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.sim.radio.emitters import EmitterSpec, build_emitters  # noqa: E402
from cosim.sim.radio.channel import ChannelParams, EmpiricalChannel, LogDistanceChannel  # noqa: E402
from cosim.sim.radio.sniffer_sim import SimulatedSniffer  # noqa: E402
from cosim.sim.radio.survey import Lawnmower, run_survey, write_survey_csv  # noqa: E402

LAPTOP_MAC = "02:1a:70:00:00:01"


def emitter_specs(scn) -> list[EmitterSpec]:
    """The scenario's devices as EmitterSpecs on the scenario's WiFi channel."""
    ch = scn.channel.wifi_channel
    return [EmitterSpec(mac=d.mac, position_en=d.position_en, eirp_dbm=d.eirp_dbm, probe_model=d.probe.model,
                        dt_s=d.probe.dt_s, eps_s=d.probe.eps_s, mac_randomisation=d.probe.mac_randomisation,
                        walk_speed_mps=d.walk_speed_mps, channel=ch) for d in scn.devices]


def make_channel(scn, n_devices: int, rng: np.random.Generator):
    c = scn.channel
    if c.model == "empirical":
        return EmpiricalChannel(c.survey_csv, rng, n_devices=n_devices), None
    params = ChannelParams(exponent=c.exponent, loss_1m_db=c.loss_1m_db, shadowing_sigma_db=c.shadowing_sigma_db,
                           decorrelation_m=c.decorrelation_m, fast_fading_sigma_db=c.fast_fading_sigma_db,
                           sensitivity_dbm=c.sensitivity_dbm, loss_curve_width_db=c.loss_curve_width_db)
    return LogDistanceChannel(params, (scn.area.width_m, scn.area.height_m), n_devices, rng), params


def build(scn, seed: int, with_laptop: bool):
    rng = np.random.default_rng(seed)
    area = (scn.area.width_m, scn.area.height_m)
    specs = emitter_specs(scn)
    ems = build_emitters(specs, rng, area)  # random positions drawn here
    if with_laptop:
        home = ems[0].home_en
        laptop = EmitterSpec(mac=LAPTOP_MAC, position_en=home, eirp_dbm=min(specs[0].eirp_dbm + 5.0, 30.0), probe_model="paper",
                             dt_s=2.0, eps_s=1.0, frames_per_scan=3, channel=specs[0].channel)
        ems += build_emitters([laptop], rng, area)
    channel, params = make_channel(scn, len(ems), rng)
    return ems, SimulatedSniffer(ems, channel, channel_number=scn.channel.wifi_channel), params


def first_five_minutes(scn, seeds: int, spacing_m: float) -> list[int]:
    """Frames of the first device heard in 300 s of a quick lawnmower scan, per seed."""
    track = Lawnmower(scn.area.width_m, scn.area.height_m, scn.flight.alt_m, spacing_m, scn.flight.airspeed_mps)
    out = []
    for s in range(seeds):
        _, sn, _ = build(scn, scn.seed * 1000 + s, with_laptop=False)
        rec = sn.survey(0.0, 300.0, track)
        out.append(int(rec.heard[rec.device == 0].sum()))
    return out


def figures(rec, ems, out: Path, area) -> None:
    d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
    h = rec.heard
    # Fig. 2: RSSI over the area (first device), point size ~ signal strength
    m = h & (rec.device == 0)
    fig, ax = plt.subplots(figsize=(6.4, 6))
    r = rec.rssi_dbm[m]
    sc = ax.scatter(rec.rx_enu[m, 0], rec.rx_enu[m, 1], s=2 + 40 * (r - r.min()) / max(np.ptp(r), 1), c=r, cmap="viridis")
    ax.axvline(ems[0].home_en[0], color="r", lw=0.8)
    ax.axhline(ems[0].home_en[1], color="r", lw=0.8)
    ax.set(xlim=(0, area[0]), ylim=(0, area[1]), xlabel="east (m)", ylabel="north (m)", title="RSSI during an exhaustive scan (device at the cross)")
    fig.colorbar(sc, label="RSSI (dBm)")
    fig.savefig(out / "fig2_rssi_map.png", dpi=110)
    plt.close(fig)
    # Fig. 3: RSSI vs distance, two profiles
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for dev, colour, size, label in [(len(ems) - 1, "tab:blue", 3, f"laptop profile {ems[-1].mac}"), (0, "tab:red", 9, f"phone {ems[0].mac}")]:
        mm = h & (rec.device == dev)  # the sparse phone drawn last, on top
        ax.scatter(d[mm], rec.rssi_dbm[mm], s=size, alpha=0.6, color=colour, label=label)
    ax.set(xlabel="distance (m)", ylabel="RSSI (dBm)", title="RSSI as a function of the distance")
    ax.legend()
    fig.savefig(out / "fig3_rssi_vs_distance.png", dpi=110)
    plt.close(fig)
    # Fig. 4: arrival rate 1/(t_{i+1} - t_i) vs distance (first device)
    t, dd = rec.t_s[m], d[m]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if t.size > 2:
        rate = 1.0 / np.maximum(np.diff(t), 1e-3)
        ax.scatter(dd[:-1], rate, s=4, alpha=0.5)
        edges = np.arange(0, dd.max() + 100, 100)
        mid, med = [], []
        for a in edges[:-1]:
            k = (dd[:-1] >= a) & (dd[:-1] < a + 100)
            if k.sum() >= 3:
                mid.append(a + 50)
                med.append(np.median(rate[k]))
        ax.plot(mid, med, "k-o", ms=3, label="median per 100 m")
        ax.set_yscale("log")
        ax.legend()
    ax.set(xlabel="distance (m)", ylabel="arrival rate 1/(t_{i+1}-t_i) (1/s)", title="Measurement arrival rate vs distance")
    fig.savefig(out / "fig4_arrival_rate.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario")
    p.add_argument("--out", default=None, help="output folder (default: channel_report_<scenario name>)")
    p.add_argument("--spacing-m", type=float, default=25.0, help="lawnmower line spacing of the survey (m)")
    p.add_argument("--scan-spacing-m", type=float, default=150.0, help="line spacing of the quick scan for the 5-minute count (m)")
    p.add_argument("--seeds", type=int, default=20, help="seeds for the 5-minute count")
    args = p.parse_args(argv)
    try:
        scn = load_scenario(args.scenario)
        out = Path(args.out or f"channel_report_{scn.name}")
        out.mkdir(parents=True, exist_ok=True)
        ems, sniffer, params = build(scn, scn.seed, with_laptop=True)
        area = (scn.area.width_m, scn.area.height_m)
        track = Lawnmower(area[0], area[1], scn.flight.alt_m, args.spacing_m, scn.flight.airspeed_mps)
        rec = run_survey(sniffer, track)
        write_survey_csv(out / "survey.csv", rec, [e.eirp_dbm for e in ems])
        figures(rec, ems, out, area)
        d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
        heard_by_100m = {f"{a}-{a + 100}": round(float(rec.heard[(d >= a) & (d < a + 100)].mean()), 3)
                         for a in range(0, int(d.max()) + 1, 100) if ((d >= a) & (d < a + 100)).sum() >= 20}
        report = {"scenario": scn.name, "survey_duration_s": round(track.duration_s, 1), "transmissions": int(rec.t_s.size),
                  "heard": int(rec.heard.sum()), "heard_fraction_by_distance_m": heard_by_100m,
                  "heard_fraction_beyond_600m": round(float(rec.heard[d >= 600].mean()), 3) if (d >= 600).any() else None}
        if params is not None:
            h = rec.heard
            fit = fit_channel(rec.rssi_dbm[h], rec.rx_enu[h], rec.tx_enu[h], np.array([e.eirp_dbm for e in ems])[rec.device[h]],
                              rec.device[h], params.sensitivity_dbm, params.loss_curve_width_db)
            report["fitted_channel"] = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in fit.to_dict().items() if not k.startswith("variogram")}
            report["true_channel"] = {k: getattr(params, k) for k in ("exponent", "loss_1m_db", "shadowing_sigma_db", "decorrelation_m", "fast_fading_sigma_db")}
            report["fit_note"] = ("one place surveyed: under correlated shadowing the exponent and d_c are loosely pinned; "
                                  "tests/test_channel_fit.py shows +-0.1 / +-30 % from 25 places")
        counts = first_five_minutes(scn, args.seeds, args.scan_spacing_m)
        report["frames_first_300s_quick_scan"] = {"spacing_m": args.scan_spacing_m, "median": float(np.median(counts)),
                                                  "min": min(counts), "max": max(counts)}
        report["figures"] = sorted(str(q) for q in out.glob("fig*.png"))
    except UserError as exc:
        print(f"channel_report: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
