"""A phone's probe rhythm, inferred from the frames heard from it.

Silence is evidence only where the phone should have probed. A phone scans
now and then (the paper's model every dT +- eps; Android every 15-20 s with the
screen on, backing off to minutes; iOS mostly every 30-45 s), each scan putting
a short burst of frames on the monitored channel. So the frames heard are
grouped into scans (frames closer than `burst_s` are one), and the interval is
read from the gaps between consecutive scans heard while the link was strong
(both ends at least `strong_db` above the sniffer's sensitivity: a scan in
between would almost surely have been heard, so the gap is one interval). The
median of those gaps is the estimate. Until `min_gaps` such gaps exist, the
gaps that can be one interval are used: those at most twice the shortest
(missed scans make a gap a multiple of the interval), and their median is the
estimate; with a single gap, `prior_s` (one gap is a whole number of jittered
intervals: taking the larger of it and the prior once read 678 s for a 6 s
phone from two frames heard eleven minutes apart, and the silence of a whole
flight vanished; taking the smaller read jittered short gaps as the rhythm and
lost ten points of coverage on paper-single). Missed scans
lengthen gaps, so a steady rhythm is read long or right; a jittered one is
read short by this fallback (uniform 3-9 s reads about 4.7 s, so silence then
counts a quarter more scans than were sent), until strong gaps take over.
"""

from __future__ import annotations

import numpy as np


class ProbeRhythm:
    def __init__(self, sensitivity_dbm: float, prior_s: float = 30.0, burst_s: float = 1.0, strong_db: float = 8.0,
                 min_gaps: int = 3):
        self.sensitivity_dbm = float(sensitivity_dbm)
        self.prior_s = float(prior_s)
        self.burst_s = float(burst_s)
        self.strong_db = float(strong_db)
        self.min_gaps = int(min_gaps)
        self._scan_t: list[float] = []  # first frame of each scan
        self._scan_peak: list[float] = []  # its strongest frame, dBm
        self._last_t = -np.inf

    def add(self, t_s: float, rssi_dbm: float) -> None:
        """A frame heard at t_s (in time order)."""
        if t_s - self._last_t > self.burst_s:
            self._scan_t.append(float(t_s))
            self._scan_peak.append(float(rssi_dbm))
        else:
            self._scan_peak[-1] = max(self._scan_peak[-1], float(rssi_dbm))
        self._last_t = float(t_s)

    @property
    def scan_times_s(self) -> np.ndarray:
        return np.asarray(self._scan_t)

    @property
    def n_scans(self) -> int:
        return len(self._scan_t)

    def interval_s(self) -> float:
        """The estimated time between scans (s)."""
        t = np.asarray(self._scan_t)
        if t.size < 2:
            return self.prior_s
        gaps = np.diff(t)
        peak = np.asarray(self._scan_peak)
        strong = (peak[:-1] >= self.sensitivity_dbm + self.strong_db) & (peak[1:] >= self.sensitivity_dbm + self.strong_db)
        if strong.sum() >= self.min_gaps:
            return float(np.median(gaps[strong]))
        if gaps.size == 1:
            # One gap is a whole number of intervals, each of them jittered: it says too little.
            return self.prior_s
        return float(np.median(gaps[gaps <= 2.0 * gaps.min()]))
