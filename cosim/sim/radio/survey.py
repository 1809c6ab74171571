"""An exhaustive channel survey in simulation: a lawnmower over the area.

The track is kinematic (straight lines at constant speed and altitude, instant
turns), not flown by JSBSim: for a channel survey only the receiver positions
matter, and a straight-line track samples them evenly (the paper's exhaustive
scan took about an hour; so does this one at 15.8 m/s and 25 m line spacing
over 1 km^2).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.sim.radio.sniffer_sim import SimulatedSniffer, SurveyRecord


@dataclass(frozen=True)
class Lawnmower:
    """Boustrophedon lines along east, spaced spacing_m in north, starting at the
    south-west corner (offset by margin_m outside the area on every side)."""

    width_m: float
    height_m: float
    alt_m: float
    spacing_m: float
    speed_mps: float
    margin_m: float = 0.0

    @property
    def n_lines(self) -> int:
        return int(np.floor((self.height_m + 2 * self.margin_m) / self.spacing_m)) + 1

    @property
    def line_length_m(self) -> float:
        return self.width_m + 2 * self.margin_m

    @property
    def duration_s(self) -> float:
        # lines plus the short north legs between them
        return (self.n_lines * self.line_length_m + (self.n_lines - 1) * self.spacing_m) / self.speed_mps

    def __call__(self, t_s) -> np.ndarray:
        """Positions (N, 3) ENU m at times t_s (N,)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        s = np.clip(t * self.speed_mps, 0.0, self.duration_s * self.speed_mps)
        period = self.line_length_m + self.spacing_m  # one line + one north leg
        k = np.floor(s / period)
        r = s - k * period
        on_line = r < self.line_length_m
        along = np.where(on_line, r, self.line_length_m)
        east = np.where(k % 2 == 0, along, self.line_length_m - along) - self.margin_m
        north = k * self.spacing_m + np.where(on_line, 0.0, r - self.line_length_m) - self.margin_m
        return np.stack((east, north, np.full_like(east, self.alt_m)), axis=1)


def run_survey(sniffer: SimulatedSniffer, track: Lawnmower, chunk_s: float = 600.0) -> SurveyRecord:
    """Every transmission during the whole track, heard or not, in time order."""
    parts = []
    t = 0.0
    while t < track.duration_s:
        t1 = min(t + chunk_s, track.duration_s)
        parts.append(sniffer.survey(t, t1, track))
        t = t1
    return SurveyRecord(*(np.concatenate([getattr(p, f) for p in parts]) for f in SurveyRecord.__dataclass_fields__))


SURVEY_COLUMNS = ("t_s", "mac", "rssi_dbm", "east_m", "north_m", "up_m", "device_east_m", "device_north_m", "device_up_m", "eirp_dbm", "distance_m")


def write_survey_csv(path: str | Path, rec: SurveyRecord, eirp_dbm_by_device) -> int:
    """The heard frames with receiver and device positions (fit_channel.py's input). -> rows."""
    h = rec.heard
    d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
    eirp = np.asarray(eirp_dbm_by_device, dtype=float)[rec.device]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SURVEY_COLUMNS)
        for i in np.flatnonzero(h):
            rx, tx = rec.rx_enu[i], rec.tx_enu[i]
            w.writerow((f"{rec.t_s[i]:.6f}", rec.mac[i], int(rec.rssi_dbm[i]), f"{rx[0]:.2f}", f"{rx[1]:.2f}", f"{rx[2]:.2f}",
                        f"{tx[0]:.2f}", f"{tx[1]:.2f}", f"{tx[2]:.2f}", f"{eirp[i]:.1f}", f"{d[i]:.2f}"))
    return int(h.sum())
