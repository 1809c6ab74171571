"""Writing what the simulated sniffer heard as a capture Wireshark / tshark open.

Each frame becomes an 802.11 probe request (management type 0, subtype 4;
IEEE 802.11-2020 clause 9.3.3) behind a radiotap header (https://www.radiotap.org),
in a classic pcap (link type 127, LINKTYPE_IEEE802_11_RADIOTAP) or a pcapng file.

Radiotap layout written (little-endian, as radiotap always is), 24 bytes:
    it_version u8 = 0, it_pad u8, it_len u16 = 24, it_present u32 = 0x0000082f
    @8  TSFT u64 (us)            bit 0, aligned to 8
    @16 Flags u8                 bit 1 (0x10: FCS at the end of the frame)
    @17 Rate u8 (500 kb/s units) bit 2 (2 = 1 Mb/s, what probe requests use)
    @18 Channel u16 MHz, u16 flags bit 3 (0x00a0: 2 GHz, CCK)
    @22 dBm antenna signal s8    bit 5
    @23 Antenna u8               bit 11
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Iterable

from cosim.frames import Frame
from cosim.sim.radio.phones import ies_bytes

LINKTYPE_RADIOTAP = 127
RADIOTAP_PRESENT = (1 << 0) | (1 << 1) | (1 << 2) | (1 << 3) | (1 << 5) | (1 << 11)
FLAG_FCS = 0x10
CHAN_2GHZ_CCK = 0x0080 | 0x0020
_RT = struct.Struct("<BBHIQBBHHbB")  # 24 bytes, see the module docstring
_BROADCAST = b"\xff" * 6
# SSID (wildcard), supported rates 1-18 Mb/s, extended rates 24-54 Mb/s
_IES = bytes([0, 0, 1, 8, 0x02, 0x04, 0x0B, 0x16, 0x0C, 0x12, 0x18, 0x24, 50, 4, 0x30, 0x48, 0x60, 0x6C])


def channel_to_mhz(channel: int) -> int:
    """2.4 GHz channel number -> centre frequency (MHz); 5 GHz numbers too."""
    if channel == 14:
        return 2484
    if 1 <= channel <= 13:
        return 2407 + 5 * channel
    return 5000 + 5 * channel


def mac_bytes(mac: str) -> bytes:
    return bytes.fromhex(mac.replace(":", ""))


def probe_request_mpdu(mac: str, seq: int, channel: int, fcs: bool = True, ies=None) -> bytes:
    """The 802.11 probe request MPDU: header, body, optional FCS. The body: the phone's elements
    (ies, a ProbeIEs), or without them a generic one (SSID, rates, DS parameter)."""
    header = struct.pack("<BBH6s6s6sH", 0x40, 0x00, 0, _BROADCAST, mac_bytes(mac), _BROADCAST, (seq & 0x0FFF) << 4)
    if ies is not None:
        body = ies_bytes(ies, channel)
    else:
        body = _IES + bytes([3, 1, channel & 0xFF])  # DS parameter set: the channel the phone is on
    mpdu = header + body
    if fcs:
        mpdu += struct.pack("<I", zlib.crc32(mpdu) & 0xFFFFFFFF)  # FCS: CRC-32 over header and body
    return mpdu


def radiotap_header(t_s: float, rssi_dbm: int, channel: int, fcs: bool = True) -> bytes:
    tsft_us = int(round(t_s * 1e6)) & 0xFFFFFFFFFFFFFFFF
    rssi = max(-128, min(127, int(rssi_dbm)))
    return _RT.pack(0, 0, _RT.size, RADIOTAP_PRESENT, tsft_us, FLAG_FCS if fcs else 0, 2, channel_to_mhz(channel), CHAN_2GHZ_CCK, rssi, 0)


def frame_packet(frame: Frame, fcs: bool = True) -> bytes:
    """One Frame -> radiotap + probe request bytes."""
    return radiotap_header(frame.t_s, frame.rssi_dbm, frame.channel, fcs) + probe_request_mpdu(frame.mac, frame.seq, frame.channel, fcs, frame.ies)


def _split_time(t_s: float, ticks_per_s: int) -> tuple[int, int]:
    ticks = int(round(t_s * ticks_per_s))
    return divmod(ticks, ticks_per_s)


def write_pcap_packets(path: str | Path, packets: Iterable[tuple[float, bytes]], linktype: int = LINKTYPE_RADIOTAP,
                       big_endian: bool = False, nanosecond: bool = False, snaplen: int = 65535) -> int:
    """Classic pcap: packets are (t_s, bytes). -> number written. Byte order and
    time resolution as asked (magic 0xa1b2c3d4 us, 0xa1b23c4d ns)."""
    e = ">" if big_endian else "<"
    magic = 0xA1B23C4D if nanosecond else 0xA1B2C3D4
    ticks = 1_000_000_000 if nanosecond else 1_000_000
    rec = struct.Struct(e + "IIII")
    n = 0
    with open(path, "wb") as fh:
        fh.write(struct.pack(e + "IHHiIII", magic, 2, 4, 0, 0, snaplen, linktype))
        for t_s, data in packets:
            sec, frac = _split_time(t_s, ticks)
            fh.write(rec.pack(sec, frac, len(data), len(data)))
            fh.write(data)
            n += 1
    return n


def write_pcap(path: str | Path, frames: Iterable[Frame], fcs: bool = True, big_endian: bool = False, nanosecond: bool = False) -> int:
    """Frames -> radiotap pcap of probe requests. -> number written."""
    return write_pcap_packets(path, ((f.t_s, frame_packet(f, fcs)) for f in frames), big_endian=big_endian, nanosecond=nanosecond)


def _pad4(b: bytes) -> bytes:
    return b + b"\x00" * (-len(b) % 4)


def _block(e: str, block_type: int, body: bytes) -> bytes:
    total = 12 + len(body)
    return struct.pack(e + "II", block_type, total) + body + struct.pack(e + "I", total)


def write_pcapng_packets(path: str | Path, packets: Iterable[tuple[float, bytes]], linktype: int = LINKTYPE_RADIOTAP,
                         big_endian: bool = False, tsresol_exp10: int = 6, simple: bool = False) -> int:
    """pcapng: one section, one interface (if_tsresol = 10^-tsresol_exp10 s),
    Enhanced Packet Blocks (or Simple Packet Blocks if simple). -> number written."""
    e = ">" if big_endian else "<"
    shb = struct.pack(e + "IHHq", 0x1A2B3C4D, 1, 0, -1) + struct.pack(e + "HH", 0, 0)
    opts = b""
    if tsresol_exp10 != 6:
        opts += struct.pack(e + "HH", 9, 1) + _pad4(bytes([tsresol_exp10]))  # if_tsresol
    opts += struct.pack(e + "HH", 0, 0)  # opt_endofopt
    idb = struct.pack(e + "HHI", linktype, 0, 0) + opts
    ticks = 10 ** tsresol_exp10
    n = 0
    with open(path, "wb") as fh:
        fh.write(_block(e, 0x0A0D0D0A, shb))
        fh.write(_block(e, 0x00000001, idb))
        for t_s, data in packets:
            if simple:
                fh.write(_block(e, 0x00000003, struct.pack(e + "I", len(data)) + _pad4(data)))
            else:
                tk = int(round(t_s * ticks))
                body = struct.pack(e + "IIIII", 0, (tk >> 32) & 0xFFFFFFFF, tk & 0xFFFFFFFF, len(data), len(data)) + _pad4(data)
                fh.write(_block(e, 0x00000006, body))
            n += 1
    return n


def write_pcapng(path: str | Path, frames: Iterable[Frame], fcs: bool = True, big_endian: bool = False) -> int:
    """Frames -> radiotap pcapng of probe requests (us resolution). -> number written."""
    return write_pcapng_packets(path, ((f.t_s, frame_packet(f, fcs)) for f in frames), big_endian=big_endian)
