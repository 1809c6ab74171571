"""Radiotap and 802.11 probe-request parsing, written here on purpose.

Why not a library: dpkt and scapy would be new dependencies for the aircraft's
companion computer; scapy builds a Python object per layer of every packet,
far too slow for the 100,000-frames-per-second budget we hold ourselves to,
and neither documents how it treats every radiotap corner (vendor namespaces,
fields after an unknown bit). Radiotap is small and well
specified (https://www.radiotap.org; Linux net/wireless/radiotap.c is the
reference walker), and we need four fields of it.

Radiotap (always little-endian): it_version u8 (0), it_pad u8, it_len u16,
then one or more u32 `present` bitmaps chained by bit 31 (Ext). Bits 29
(Radiotap Namespace) and 30 (Vendor Namespace) switch the namespace of the
*next* bitmap; without them a chained bitmap continues the current namespace at
bit + 32. Field data follow the bitmaps in bit order, each aligned to its
natural alignment relative to the start of the header. A vendor namespace
field (align 2: OUI[3], sub-namespace u8, skip_length u16) says how many bytes
of vendor data follow, so they can be skipped without knowing them. An unknown
radiotap field stops the walk (its size is unknowable); what was read before it
is kept.

802.11 (IEEE 802.11-2020, clause 9.2 MAC frame format, 9.3.3 management
frames): frame control u16 (protocol version bits 0-1, type bits 2-3, subtype
bits 4-7), duration u16, addr1, addr2, addr3, sequence control u16 (fragment
bits 0-3, sequence bits 4-15). A probe request
is type 0 (management), subtype 4: first byte 0x40. Its source is addr2.
"""

from __future__ import annotations

import struct
import zlib

# bit -> (alignment, size) in the radiotap namespace (radiotap.org "Defined fields").
FIELDS = {
    0: (8, 8),    # TSFT
    1: (1, 1),    # Flags
    2: (1, 1),    # Rate
    3: (2, 4),    # Channel: u16 MHz, u16 flags
    4: (2, 2),    # FHSS
    5: (1, 1),    # dBm antenna signal (s8)
    6: (1, 1),    # dBm antenna noise
    7: (2, 2),    # lock quality
    8: (2, 2),    # TX attenuation
    9: (2, 2),    # dB TX attenuation
    10: (1, 1),   # dBm TX power
    11: (1, 1),   # antenna
    12: (1, 1),   # dB antenna signal
    13: (1, 1),   # dB antenna noise
    14: (2, 2),   # RX flags
    15: (2, 2),   # TX flags
    16: (1, 1),   # RTS retries
    17: (1, 1),   # data retries
    18: (4, 8),   # XChannel: u32 flags, u16 MHz, u8 channel, u8 max power
    19: (1, 3),   # MCS
    20: (4, 8),   # A-MPDU status
    21: (2, 12),  # VHT
    22: (8, 12),  # timestamp
    23: (2, 12),  # HE
    24: (2, 12),  # HE-MU
    25: (2, 6),   # HE-MU-other-user
    26: (1, 1),   # 0-length PSDU
    27: (2, 4),   # L-SIG
}
BIT_TLV, BIT_RADIOTAP_NS, BIT_VENDOR_NS, BIT_EXT = 28, 29, 30, 31
FLAG_FCS = 0x10  # Flags: frame includes FCS
FLAG_BAD_FCS = 0x40  # Flags: frame failed FCS check

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_VENDOR = struct.Struct("<3sBH")


class RadiotapError(ValueError):
    """A radiotap header that cannot be walked; args[0] is the skip reason."""


def mhz_to_channel(mhz: int) -> int:
    """Centre frequency (MHz) -> IEEE channel number (2.4, 5 and 6 GHz); 0 if unknown."""
    if mhz == 2484:
        return 14
    if 2412 <= mhz <= 2472:
        return (mhz - 2407) // 5
    if 5955 <= mhz <= 7115:
        return (mhz - 5950) // 5
    if 4910 <= mhz <= 5895:
        return (mhz - 5000) // 5
    return 0


class Layout:
    """Where the fields we need sit in one radiotap layout (offsets from the header start; -1 if absent)."""

    __slots__ = ("length", "flags", "signal", "channel", "xchannel", "tsft", "cacheable")

    def __init__(self, length, flags=-1, signal=-1, channel=-1, xchannel=-1, tsft=-1, cacheable=True):
        self.length, self.flags, self.signal = length, flags, signal
        self.channel, self.xchannel, self.tsft, self.cacheable = channel, xchannel, tsft, cacheable


def walk(buf, start: int, end: int) -> Layout:
    """Walk the radiotap header at buf[start:end] (bytes-like). -> Layout.

    The first dBm antenna signal found is kept: with per-chain signals
    (several bitmaps in the radiotap namespace) the first is the combined one.
    Raises RadiotapError(reason) for a header that cannot be read."""
    if end - start < 8:
        raise RadiotapError("short_radiotap")
    if buf[start] != 0:
        raise RadiotapError("bad_radiotap_version")
    rt_len = _U16.unpack_from(buf, start + 2)[0]
    if rt_len < 8 or start + rt_len > end:
        raise RadiotapError("bad_radiotap_length")
    hdr_end = start + rt_len
    # The chain of present words.
    words = []
    p = start + 4
    while True:
        if p + 4 > hdr_end:
            raise RadiotapError("bad_radiotap_length")
        w = _U32.unpack_from(buf, p)[0]
        words.append(w)
        p += 4
        if not w >> 31:
            break
    lay = Layout(rt_len)
    off = p - start  # data offset relative to the header start
    ns = "radiotap"  # namespace of the current bitmap
    base_bit = 0  # bit number of bit 0 of the current bitmap in its namespace
    vendor_end = -1
    stop = False
    for w in words:
        if ns == "radiotap" and not stop:
            bits = w & 0x1FFFFFFF
            b = 0
            while bits and not stop:
                if bits & 1:
                    bit = base_bit + b
                    if bit == BIT_TLV or bit not in FIELDS:
                        stop = True  # TLVs or an unknown field: nothing after it can be located
                        break
                    align, size = FIELDS[bit]
                    off = (off + align - 1) & ~(align - 1)
                    if off + size > rt_len:
                        raise RadiotapError("bad_radiotap_length")
                    if bit == 5 and lay.signal < 0:
                        lay.signal = off
                    elif bit == 1 and lay.flags < 0:
                        lay.flags = off
                    elif bit == 3 and lay.channel < 0:
                        lay.channel = off
                    elif bit == 18 and lay.xchannel < 0:
                        lay.xchannel = off
                    elif bit == 0 and lay.tsft < 0:
                        lay.tsft = off
                    off += size
                b += 1
                bits >>= 1
        # (in a vendor namespace every field is covered by the vendor's skip_length)
        # Namespace switches take effect for the next bitmap.
        if w & (1 << BIT_RADIOTAP_NS) or w & (1 << BIT_VENDOR_NS):
            if ns == "vendor" and vendor_end >= 0:
                off = vendor_end  # leave the vendor data behind
            if w & (1 << BIT_VENDOR_NS):
                off = (off + 1) & ~1
                if off + 6 > rt_len:
                    raise RadiotapError("bad_radiotap_length")
                _oui, _subns, skip = _VENDOR.unpack_from(buf, start + off)
                off += 6
                vendor_end = off + skip
                if vendor_end > rt_len:
                    raise RadiotapError("bad_radiotap_length")
                ns = "vendor"
                lay.cacheable = False  # offsets now depend on data, not only on the bitmaps
            else:
                ns, vendor_end = "radiotap", -1
            base_bit = 0
        else:
            base_bit += 32
    return lay


def layout_key(buf, start: int) -> bytes:
    """The bytes that fix a radiotap layout when no vendor namespace is used:
    it_len and every present word."""
    p = start + 4
    while _U32.unpack_from(buf, p)[0] >> 31:
        p += 4
    return bytes(buf[start + 2 : p + 4])


def fcs_ok(buf, start: int, end: int) -> bool:
    """Does the trailing 4-byte FCS match CRC-32 over buf[start:end-4]?"""
    return zlib.crc32(buf[start : end - 4]) & 0xFFFFFFFF == _U32.unpack_from(buf, end - 4)[0]
