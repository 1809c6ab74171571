"""Each device's posterior as a heat map, every few seconds of the mission, for the live page.

    maps = PosteriorMaps(run_dir / "heatmaps.jsonl", area)
    mission = Mission(..., observers=[maps])

One JSON line per device and moment: {"t_s", "mac", "kind", "nx", "ny",
"values"}, values row by row from the south-west corner, scaled to 0..255
(kind "position": the Bayesian locator's position density, 255 at its peak;
kind "rssi": the paper GP's mean RSSI from its lowest to its highest value on
the grid). Written and flushed as it goes, like the other logs, so the live
page (cosim/app/live.py) reads it while the mission runs and `cosim view`
replays it later. Only `--live` asks for it: a map costs a posterior over the
grid, which a plain run does not need.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

PERIOD_S = 10.0   # vehicle seconds between two maps of a device
GRID = 40         # cells per side


class PosteriorMaps:
    def __init__(self, path: Path, area, period_s: float = PERIOD_S, grid: int = GRID):
        self.path = Path(path)
        self.period_s = period_s
        self.grid = grid
        xs = (np.arange(grid) + 0.5) * area.width_m / grid
        ys = (np.arange(grid) + 0.5) * area.height_m / grid
        self._points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        self._t_last_s: float | None = None
        self._seen: dict[str, int] = {}  # mac -> measurements at its last map
        self._fh = open(self.path, "w")
        self.written = 0

    def on_tick(self, mission) -> None:
        if mission.phase not in ("scan", "search", "return", "done") or self._fh.closed:
            return
        t = mission.link.vehicle_time_s
        if self._t_last_s is not None and t - self._t_last_s < self.period_s and not mission.finished:
            return
        self._t_last_s = t
        planner = mission.planner
        for mac in planner.device_macs():
            n = planner.n_measurements(mac)
            if mac not in planner.estimates or self._seen.get(mac) == n:
                continue  # nothing new heard: the map has not changed
            self._seen[mac] = n
            # The Bayesian locator's maps are read from its estimate's posterior (no evaluation: the
            # mission must fly the same with and without the live page); the GP's posterior is pure.
            reader = getattr(planner, "estimate_maps", None)
            maps = reader(mac, self._points) if reader is not None else planner.posterior_maps(mac, self._points)
            if maps is None:
                continue
            mean = maps[0]
            kind = "rssi" if mission.config.bayes is None else "position"
            self._write(t, mac, kind, np.asarray(mean, float))
        if mission.finished:
            self.close()

    def _write(self, t_s: float, mac: str, kind: str, values: np.ndarray) -> None:
        lo, hi = (0.0, float(values.max())) if kind == "position" else (float(values.min()), float(values.max()))
        scaled = np.zeros_like(values) if hi <= lo else np.clip((values - lo) / (hi - lo), 0.0, 1.0) * 255.0
        line = {"t_s": round(t_s, 3), "mac": mac, "kind": kind, "nx": self.grid, "ny": self.grid,
                "values": [int(v) for v in np.rint(scaled)]}
        self._fh.write(json.dumps(line, separators=(",", ":")) + "\n")
        self._fh.flush()
        self.written += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
