"""Telemetry log (.tlog) writer: every MAVLink packet both ways, as MAVProxy writes it.

Format (the one `mavutil.mavlink_connection('x.tlog')`, MAVProxy and MAVExplorer
read): a plain concatenation of records, each

    8-byte big-endian unsigned microseconds since the UNIX epoch | raw MAVLink packet

The timestamps are not wall time: they are the vehicle's clock (seconds since
boot) plus a fixed epoch, so the same run writes the same bytes. Each record is
flushed to the OS as it is written, so a crash or Ctrl-C loses nothing written
so far.

    with TlogWriter(run_dir / "flight.tlog") as tlog:
        link.add_hook(tlog.record)        # record(direction, raw, t_s)
"""

from __future__ import annotations

import struct
from pathlib import Path

# 2024-01-01T00:00:00Z: a fixed, plausible date for the log's clock (not wall time).
DEFAULT_EPOCH_S = 1_704_067_200.0

_STAMP = struct.Struct(">Q")


def encode_record(t_us: int, raw: bytes) -> bytes:
    """One tlog record: big-endian uint64 microseconds + the packet bytes."""
    return _STAMP.pack(t_us) + raw


class TlogWriter:
    """Append-only .tlog file. `record(direction, raw, t_s)` matches `Link.add_hook`."""

    def __init__(self, path: str | Path, epoch_s: float = DEFAULT_EPOCH_S, append: bool = False):
        self.path = Path(path)
        self.epoch_s = epoch_s
        self.records = 0
        self._last_us = 0
        self._file = open(self.path, "ab" if append else "wb")  # append: a resumed mission carries on its log

    def write(self, t_s: float, raw: bytes) -> None:
        """Write one packet stamped with vehicle time `t_s` (s since boot)."""
        t_us = int(round((self.epoch_s + t_s) * 1e6))
        # Keep the stamps non-decreasing: readers such as MAVExplorer expect it.
        t_us = max(t_us, self._last_us)
        self._last_us = t_us
        self._file.write(encode_record(t_us, raw))
        self._file.flush()
        self.records += 1

    def record(self, direction: str, raw: bytes, t_s: float) -> None:
        """Hook form (`Link.add_hook(tlog.record)`); both directions go in the one file."""
        self.write(t_s, raw)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _packet_length(buf: bytes, i: int) -> int | None:
    """Bytes of the MAVLink packet starting at buf[i] (v1 0xFE, v2 0xFD incl. its signature), or None."""
    if i >= len(buf):
        return None
    if buf[i] == 0xFE and i + 1 < len(buf):
        return 6 + buf[i + 1] + 2
    if buf[i] == 0xFD and i + 2 < len(buf):
        return 10 + buf[i + 1] + 2 + (13 if buf[i + 2] & 0x01 else 0)
    return None


def read_tlog(path: str | Path) -> list[tuple[int, bytes]]:
    """The records of a .tlog: (microseconds since the UNIX epoch, raw packet), in file order.
    Reading stops at the first record that is not a MAVLink packet (a truncated or foreign tail)."""
    buf = Path(path).read_bytes()
    out, i = [], 0
    while i + 8 < len(buf):
        n = _packet_length(buf, i + 8)
        if n is None or i + 8 + n > len(buf):
            break
        out.append((_STAMP.unpack_from(buf, i)[0], buf[i + 8:i + 8 + n]))
        i += 8 + n
    return out
