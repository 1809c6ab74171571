"""Figures of a run folder and of a batch (matplotlib, no screen needed).

Per run: the trajectory over the area with devices and estimates, error vs time,
posterior mean / std maps at three moments (the paper's last figure), energy vs
time. Per batch: the paper's error-bar figure (mean +- std of error vs time) and
ten trajectories (the paper's trajectories figure).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV with a header -> columns; numeric columns as float arrays, the rest as str arrays."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        values = [r[i] for r in body if len(r) > i]
        try:
            cols[name] = np.array(values, dtype=float)
        except ValueError:
            cols[name] = np.array(values, dtype=str)
    return cols


def _area_axes(ax, summary: dict) -> None:
    w, h = summary["area_m"]
    ax.set_xlim(-0.05 * w, 1.05 * w)
    ax.set_ylim(-0.05 * h, 1.05 * h)
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.6", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def plot_run(run_dir: Path) -> list[Path]:
    """Draw the figures of one run folder; returns the files written."""
    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    track = read_csv(run_dir / "track.csv")
    packets = read_csv(run_dir / "packets.csv")
    estimates = read_csv(run_dir / "estimates.csv")
    written = []

    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    _area_axes(ax, summary)
    if track:
        ax.plot(track["east_m"], track["north_m"], lw=0.7, color="tab:blue", label="UAV track")
        ax.plot(track["east_m"][:1], track["north_m"][:1], "o", color="tab:blue", ms=7, label="start")
    if packets and len(packets.get("rssi_dbm", [])):
        rssi = packets["rssi_dbm"]
        size = 4 + 60 * (rssi - rssi.min()) / max(1.0, np.ptp(rssi))
        ax.scatter(packets["east_m"], packets["north_m"], s=size, facecolors="none", edgecolors="tab:cyan",
                   lw=0.8, label="frames heard (size ~ RSSI)")
    for i, dev in enumerate(summary["devices"]):
        e, n = dev["true_enu_m"][:2]
        ax.axhline(n, color="0.8", lw=0.6)
        ax.axvline(e, color="0.8", lw=0.6)
        ax.plot(e, n, "x", color="k", ms=10, mew=2, label="device" if i == 0 else None)
        if dev["estimate_enu_m"] is not None:
            ax.plot(*dev["estimate_enu_m"][:2], "*", color="tab:red", ms=13, label="final estimate" if i == 0 else None)
    if estimates and len(estimates.get("east_m", [])):
        ax.plot(estimates["east_m"], estimates["north_m"], ".", color="tab:red", ms=3, alpha=0.5, label="estimates")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"{summary['scenario']} seed {summary['seed']}: {summary['terminated']}")
    written.append(_save(fig, run_dir / "trajectory.png"))

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    evt = np.array(summary["error_vs_time"], dtype=float)
    if evt.size:
        ax.plot(evt[:, 0] / 60.0, evt[:, 1], color="tab:red")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("localisation error (m)")
    ax.grid(alpha=0.3)
    ax.set_title("error of the current estimate, first device")
    written.append(_save(fig, run_dir / "error_vs_time.png"))

    maps = run_dir / "posterior.npz"
    if maps.exists():
        data = np.load(maps)
        times = data["t_s"]
        fig, axes = plt.subplots(len(times), 2, figsize=(7.0, 3.2 * len(times)), squeeze=False)
        w, h = summary["area_m"]
        true = summary["devices"][0]["true_enu_m"]
        # The paper's GP maps RSSI (mean, std); the Bayesian locator maps where the phone is
        # (its density, and the 90 % credible region drawn on it).
        position = "kind" in data and str(data["kind"]) == "position"
        panels = ((("mean", "position density (1/m^2)"), ("std", "90 % credible region")) if position
                  else (("mean", "posterior mean (dB)"), ("std", "posterior std (dB)")))
        for k, t in enumerate(times):
            for j, (name, label) in enumerate(panels):
                a = axes[k, j]
                im = a.imshow(data[name][k], origin="lower", extent=(0, w, 0, h),
                              cmap="Greys" if position and name == "std" else "viridis")
                if position:
                    a.contour(data["std"][k], levels=[0.5], origin="lower", extent=(0, w, 0, h), colors="tab:orange")
                a.plot(true[0], true[1], "+", color="k" if position and name == "std" else "w", ms=12, mew=2)
                if name == "mean" or position:
                    a.plot(*data["estimate"][k], "*", color="tab:red", ms=11)
                a.set_title(f"{label}, n={int(data['n'][k])}, t={int(t) // 60}:{int(t) % 60:02d}", fontsize=8)
                fig.colorbar(im, ax=a, fraction=0.046)
        written.append(_save(fig, run_dir / "posterior_maps.png"))

    if track and "energy_used_wh" in track:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        ax.plot(track["t_s"] / 60.0, track["energy_used_wh"], color="tab:green", label="energy used")
        cap = summary["energy"]["capacity_wh"]
        ax.axhline(cap * (1 - summary["energy"]["reserve_pct"] / 100.0), color="tab:red", ls="--", label="reserve line")
        ax.set_ylim(0, cap)
        ax.set_xlabel("time (min)")
        ax.set_ylabel("energy (Wh)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        written.append(_save(fig, run_dir / "energy.png"))
    return written


def plot_batch(batch: dict, run_dirs: list[Path], out_dir: Path) -> list[Path]:
    """The paper's error-bar figure and a figure of ten trajectories."""
    out_dir = Path(out_dir)
    written = []
    t = np.asarray(batch["t_s"], float) / 60.0
    mean = np.asarray(batch["mean_error_m"], float)
    std = np.asarray(batch["std_error_m"], float)
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.errorbar(t, mean, yerr=std, fmt="-", color="tab:blue", ecolor="tab:blue", alpha=0.8, capsize=2,
                label=f"cosim, {batch['runs']} runs (mean +- std)")
    if batch.get("median_error_m"):
        ax.plot(t, batch["median_error_m"], "--", color="tab:orange", label="median")
    ax.axvline(5.0, color="0.7", lw=0.8)
    ax.axhline(100.0, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("localisation error (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(batch["scenario"])
    written.append(_save(fig, out_dir / "error_bar.png"))

    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    shown = 0
    for run_dir in run_dirs:
        if shown == 10:
            break
        try:
            summary = json.loads((run_dir / "summary.json").read_text())
            track = read_csv(run_dir / "track.csv")
        except (OSError, ValueError):
            continue
        if shown == 0:
            _area_axes(ax, summary)
        color = plt.cm.tab10(shown)
        ax.plot(track["east_m"], track["north_m"], lw=0.6, color=color)
        ax.plot(track["east_m"][0], track["north_m"][0], "o", color=color)
        ax.plot(track["east_m"][-1], track["north_m"][-1], "^", color=color)
        e, n = summary["devices"][0]["true_enu_m"][:2]
        ax.plot(e, n, "x", color=color, ms=9, mew=2)
        shown += 1
    ax.set_title("trajectories of ten runs (o start, ^ end, x device)")
    written.append(_save(fig, out_dir / "trajectories.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
