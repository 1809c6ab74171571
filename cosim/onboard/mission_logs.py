"""The mission's run-folder logs, written as they happen and flushed row by row.

`track.csv` (the vehicle as it reports itself), `packets.csv` (every frame kept,
placed where the position filter says the drone was; with device association a
last column, `device`, the id of the device the frame was put with), `estimates.csv` (each new
estimate of each device), and `flight.tlog` through the link's message hook. A
crash or Ctrl-C loses at most the row being written. With flush_rows=False (the
runs of a batch) rows are buffered and written when the logs close.
"""

from __future__ import annotations

import csv
from pathlib import Path

TRACK_COLUMNS = ("t_s", "lat_deg", "lon_deg", "alt_m", "east_m", "north_m", "up_m", "groundspeed_mps",
                 "airspeed_mps", "mode", "battery_pct", "energy_used_wh", "phase")
PACKET_COLUMNS = ("t_s", "mac", "rssi_dbm", "seq", "channel", "east_m", "north_m", "up_m")
ESTIMATE_COLUMNS = ("t_s", "mac", "east_m", "north_m", "n_measurements", "converged")
REGION_COLUMNS = ("t_s", "mac", "region90_m2", "polygon_en")  # polygon: "e,n e,n ..." counter-clockwise


class _CsvLog:
    def __init__(self, path: Path, columns: tuple[str, ...], flush_rows: bool = True):
        self._fh = open(path, "w", newline="")
        self._writer = csv.writer(self._fh)
        self._writer.writerow(columns)
        self._fh.flush()
        self._flush_rows = flush_rows

    def row(self, values) -> None:
        self._writer.writerow(values)
        if self._flush_rows:
            self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class MissionLogs:
    """Opens the CSV logs in `out_dir`; `close()` is idempotent. regions: also `regions.csv`, the 90 %
    credible region of every estimate (a locator that gives one). device_column: packets.csv
    also says each frame's device id (the mission associates addresses into devices)."""

    def __init__(self, out_dir: Path, flush_rows: bool = True, regions: bool = False, device_column: bool = False):
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        self.out_dir = out_dir
        self.track = _CsvLog(out_dir / "track.csv", TRACK_COLUMNS, flush_rows)
        self.packets = _CsvLog(out_dir / "packets.csv", PACKET_COLUMNS + (("device",) if device_column else ()),
                               flush_rows)
        self.estimates = _CsvLog(out_dir / "estimates.csv", ESTIMATE_COLUMNS, flush_rows)
        self.regions = _CsvLog(out_dir / "regions.csv", REGION_COLUMNS, flush_rows) if regions else None

    def close(self) -> None:
        for log in (self.track, self.packets, self.estimates, self.regions):
            if log is not None:
                log.close()
