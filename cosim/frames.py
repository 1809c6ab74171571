"""The one record every frame source yields: a probe request as the sniffer heard it."""

from __future__ import annotations

from dataclasses import dataclass, field

from cosim.probe_ies import ProbeIEs, is_randomised


@dataclass(frozen=True, slots=True)
class Frame:
    """An 802.11 probe request heard by the UAV.

    t_s: reception time on the vehicle's clock (s). mac: source address (addr2),
    lower-case 'aa:bb:cc:dd:ee:ff'. rssi_dbm: antenna signal, whole dBm as drivers
    report it. seq: 802.11 sequence number (0-4095). channel: 2.4 GHz channel number.
    """

    t_s: float
    mac: str
    rssi_dbm: int
    seq: int
    channel: int
    ies: ProbeIEs | None = field(default=None, compare=False)

    @property
    def randomised(self) -> bool:
        """The source address is locally administered (a random address, not the maker's)."""
        return is_randomised(self.mac)
