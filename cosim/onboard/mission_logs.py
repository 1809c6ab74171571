"""The mission's run-folder logs, written as they happen and flushed row by row.

`track.csv` (the vehicle as it reports itself), `packets.csv` (every frame kept,
placed where the position filter says the drone was; with device association a
last column, `device`, the id of the device the frame was put with), `estimates.csv` (each new
estimate of each device), `geofence.csv` (each command the geofence clipped or
refused; written from the first one on, so a run without one has no such file),
and `flight.tlog` through the link's message hook. A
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
GEOFENCE_COLUMNS = ("t_s", "command", "verdict", "proposed_east_m", "proposed_north_m", "radius_m",
                    "sent_east_m", "sent_north_m", "fence")


class _CsvLog:
    def __init__(self, path: Path, columns: tuple[str, ...], flush_rows: bool = True, append: bool = False):
        append = append and path.is_file() and path.stat().st_size > 0
        if append:
            _cut_partial_row(path)
        self._fh = open(path, "a" if append else "w", newline="")
        self._writer = csv.writer(self._fh)
        if not append:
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


def _cut_partial_row(path: Path) -> None:
    """A process killed mid-row leaves a line without its newline: drop it before appending."""
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


class MissionLogs:
    """Opens the CSV logs in `out_dir`; `close()` is idempotent. regions: also `regions.csv`, the 90 %
    credible region of every estimate (a locator that gives one). append: carry on the logs already
    there (a resumed mission, `cosim search --resume`), else start them afresh. device_column:
    packets.csv also says each frame's device id (the mission associates addresses into devices)."""

    def __init__(self, out_dir: Path, flush_rows: bool = True, regions: bool = False, append: bool = False,
                 device_column: bool = False):
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        self.out_dir = out_dir
        self.track = _CsvLog(out_dir / "track.csv", TRACK_COLUMNS, flush_rows, append)
        self.packets = _CsvLog(out_dir / "packets.csv", PACKET_COLUMNS + (("device",) if device_column else ()),
                               flush_rows, append)
        self.estimates = _CsvLog(out_dir / "estimates.csv", ESTIMATE_COLUMNS, flush_rows, append)
        self.regions = _CsvLog(out_dir / "regions.csv", REGION_COLUMNS, flush_rows, append) if regions else None
        self._flush_rows = flush_rows
        self._append = append
        self.geofence: _CsvLog | None = None   # opened by the first geofence_row

    def geofence_row(self, values) -> None:
        if self.geofence is None:
            self.geofence = _CsvLog(self.out_dir / "geofence.csv", GEOFENCE_COLUMNS, self._flush_rows, self._append)
        self.geofence.row(values)

    def close(self) -> None:
        for log in (self.track, self.packets, self.estimates, self.regions, self.geofence):
            if log is not None:
                log.close()
