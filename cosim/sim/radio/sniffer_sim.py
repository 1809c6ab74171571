"""The simulated sniffer: the probe requests the UAV would hear on one channel.

For each device on the monitored channel: its transmissions in [t0, t1), the
device's and the drone's true positions at those instants, one channel draw
per frame; the heard frames become `Frame`s. Times are quantised to whole
microseconds, as a capture clock stamps them, so a pcap written from the frames
reads back to the very same Frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from cosim.frames import Frame
from cosim.sim.radio.emitters import Emitter
from cosim.sim.radio.pcap_writer import write_pcap, write_pcapng  # noqa: F401  (re-exported: the sniffer's writer)

PositionAt = Callable[[np.ndarray], np.ndarray]  # times (N,) s -> drone ENU positions (N, 3) m


@dataclass(frozen=True)
class SurveyRecord:
    """Every transmission of a window, heard or not (arrays of length N).

    t_s, device (index), mac, seq, rssi_dbm (what would be reported), heard,
    tx_enu (N,3), rx_enu (N,3), ies_idx (which of the device's element lists).
    """

    t_s: np.ndarray
    device: np.ndarray
    mac: np.ndarray
    seq: np.ndarray
    rssi_dbm: np.ndarray
    heard: np.ndarray
    tx_enu: np.ndarray
    rx_enu: np.ndarray
    ies_idx: np.ndarray


def _empty_record() -> SurveyRecord:
    e = np.empty(0)
    return SurveyRecord(e, e.astype(int), e.astype("<U17"), e.astype(int), e.astype(int), e.astype(bool), np.empty((0, 3)), np.empty((0, 3)),
                        e.astype(int))


class SimulatedSniffer:
    """emitters: the devices (index i uses the channel's device i);
    channel: LogDistanceChannel or EmpiricalChannel; channel_number: monitored channel."""

    def __init__(self, emitters: Sequence[Emitter], channel, channel_number: int = 6):
        self.emitters = list(emitters)
        self.channel = channel
        self.channel_number = int(channel_number)
        # address -> index of the device that sent it (the truth association is scored against)
        self.owner_of_mac: dict[str, int] = {}

    def survey(self, t0_s: float, t1_s: float, rx_position_at: PositionAt) -> SurveyRecord:
        """All transmissions on the monitored channel in [t0_s, t1_s), heard or not, in time order."""
        parts = []
        for i, em in enumerate(self.emitters):
            if em.channel != self.channel_number or em.count_in(t0_s, t1_s) == 0:
                continue
            tx = em.transmissions(t0_s, t1_s)
            if len(tx) == 0:
                continue
            t_us = np.rint(tx.t_s * 1e6).astype(np.int64)
            t = t_us / 1e6  # the capture clock's microseconds
            rx = np.asarray(rx_position_at(t), dtype=float).reshape(-1, 3)
            txp = em.position_at(t)
            rssi, heard = self.channel.receive(i, txp, rx, em.eirp_dbm)
            ies_idx = tx.ies_idx if tx.ies_idx is not None else np.zeros(t.size, dtype=np.int64)
            parts.append((t, np.full(t.size, i), tx.mac, tx.seq, rssi, heard, txp, rx, ies_idx))
        if not parts:
            return _empty_record()
        cols = [np.concatenate(c) for c in zip(*parts)]
        order = np.lexsort((cols[1], cols[0]))  # by time, then device
        return SurveyRecord(*(c[order] for c in cols))

    def frames(self, t0_s: float, t1_s: float, rx_position_at: PositionAt) -> list[Frame]:
        """The frames heard in [t0_s, t1_s), in time order."""
        if not any(em.channel == self.channel_number and em.count_in(t0_s, t1_s) for em in self.emitters):
            return []  # the common case when polled at a high rate: nothing sent in the window
        s = self.survey(t0_s, t1_s, rx_position_at)
        h = s.heard
        ch = self.channel_number
        phones = [em.phone for em in self.emitters]
        owners = self.owner_of_mac
        out = []
        for t, m, r, q, d, k in zip(s.t_s[h].tolist(), s.mac[h].tolist(), s.rssi_dbm[h].tolist(), s.seq[h].tolist(),
                                    s.device[h].tolist(), s.ies_idx[h].tolist()):
            owners[m] = d
            p = phones[d]
            out.append(Frame(t, m, r, q, ch, None if p is None else p.ies[k]))
        return out
