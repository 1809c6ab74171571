"""Capture containers: classic pcap and pcapng, read without a library.

Classic pcap (https://www.tcpdump.org/manpages/pcap-savefile.5.html): a 24-byte
global header whose magic gives the byte order and the time resolution
(0xa1b2c3d4 microseconds, 0xa1b23c4d nanoseconds), the link type, then records
of a 16-byte header (seconds, fraction, captured length, original length) and
the bytes.

pcapng (IETF draft-ietf-opsawg-pcapng): blocks of (type u32, total length u32,
body, total length u32). A Section Header Block (0x0A0D0D0A) fixes the byte
order by its magic 0x1A2B3C4D; Interface Description Blocks give each
interface's link type and time resolution (option if_tsresol, code 9: 10^-v
or 2^-v s; if_tsoffset, code 14, s); Enhanced Packet Blocks (6) carry an
interface id and a 64-bit timestamp, Simple Packet Blocks (3) carry neither
(they belong to interface 0 and get the last timestamp seen, they have none),
obsolete Packet Blocks (2) are read like EPBs. Other blocks are skipped.

`records(buf, name)` yields (t_s, linktype, buf, start, end) per packet;
damage raises UserError naming the file, the byte offset and the record, after
every good record before it was yielded.
"""

from __future__ import annotations

import struct
from typing import Iterator

from cosim.errors import UserError

LINKTYPE_RADIOTAP = 127
LINKTYPE_NAMES = {1: "Ethernet", 101: "raw IP", 105: "802.11 without radiotap", 113: "Linux cooked",
                  119: "802.11 Prism", 163: "802.11 AVS", 192: "PPI", 127: "802.11 radiotap", 276: "Linux cooked v2"}
MAX_RECORD = 262144 * 4  # no sane snap length is longer; a bigger length means a corrupt file

_PCAP_MAGICS = {  # first four bytes -> (byte order, ticks per second)
    b"\xd4\xc3\xb2\xa1": ("<", 1_000_000),
    b"\x4d\x3c\xb2\xa1": ("<", 1_000_000_000),
    b"\xa1\xb2\xc3\xd4": (">", 1_000_000),
    b"\xa1\xb2\x3c\x4d": (">", 1_000_000_000),
}
PCAPNG_SHB = b"\x0a\x0d\x0d\x0a"


def linktype_name(lt: int) -> str:
    return LINKTYPE_NAMES.get(lt, "unknown")


def capture_kind(buf, name: str) -> str:
    """'pcap' or 'pcapng'; UserError for anything else."""
    head = bytes(buf[:4])
    if head in _PCAP_MAGICS:
        return "pcap"
    if head == PCAPNG_SHB:
        return "pcapng"
    if len(buf) == 0:
        raise UserError(f"{name}: empty file, not a pcap or pcapng capture")
    raise UserError(f"{name}: not a pcap or pcapng capture (starts with bytes {head.hex(' ')})")


def pcap_linktype(buf, name: str) -> int:
    if len(buf) < 24:
        raise UserError(f"{name}: truncated pcap global header ({len(buf)} of 24 bytes)")
    e, _ = _PCAP_MAGICS[bytes(buf[:4])]
    return struct.unpack_from(e + "I", buf, 20)[0] & 0xFFFF  # upper bits may carry FCS information


def records(buf, name: str) -> Iterator[tuple[float, int, bytes, int, int]]:
    """Packets of a pcap or pcapng capture in buf: (t_s, linktype, buf, start, end)."""
    if capture_kind(buf, name) == "pcap":
        return _pcap_records(buf, name)
    return _pcapng_records(buf, name)


def _pcap_records(buf, name):
    e, ticks = _PCAP_MAGICS[bytes(buf[:4])]
    lt = pcap_linktype(buf, name)
    rec = struct.Struct(e + "IIII")
    unpack = rec.unpack_from
    n = len(buf)
    off = 24
    i = 0
    while off < n:
        if off + 16 > n:
            raise UserError(f"{name}: truncated at byte {off}: record {i + 1} header has {n - off} of 16 bytes")
        sec, frac, incl, _orig = unpack(buf, off)
        start = off + 16
        if incl > MAX_RECORD:
            raise UserError(f"{name}: corrupt record {i + 1} at byte {off}: captured length {incl} is not plausible")
        if start + incl > n:
            raise UserError(f"{name}: truncated at byte {off}: record {i + 1} needs {incl} bytes, {n - start} left")
        # integer ticks / ticks-per-second: the same float as the writer's clock gives
        yield (sec * ticks + frac) / ticks, lt, buf, start, start + incl
        off = start + incl
        i += 1


def _ticks_from_tsresol(v: int) -> int:
    return 2 ** (v & 0x7F) if v & 0x80 else 10 ** v


def _pcapng_records(buf, name):
    n = len(buf)
    off = 0
    e = "<"
    interfaces: list[tuple[int, int, float]] = []  # (linktype, ticks per s, offset s)
    last_t = 0.0
    i = 0
    while off < n:
        if off + 12 > n:
            raise UserError(f"{name}: truncated at byte {off}: block {i + 1} header has {n - off} of 12 bytes")
        btype = struct.unpack_from("<I", buf, off)[0]
        if btype == 0x0A0D0D0A:  # a Section Header Block (palindromic type): its magic sets the byte order
            bom = bytes(buf[off + 8 : off + 12])
            if bom == b"\x4d\x3c\x2b\x1a":
                e = "<"
            elif bom == b"\x1a\x2b\x3c\x4d":
                e = ">"
            else:
                raise UserError(f"{name}: corrupt pcapng section header at byte {off} (byte-order magic {bom.hex()})")
            interfaces = []  # interface ids are per section
        btype, blen = struct.unpack_from(e + "II", buf, off)
        if blen < 12 or blen % 4 or blen > MAX_RECORD + 64:
            raise UserError(f"{name}: corrupt pcapng block {i + 1} at byte {off}: length {blen}")
        if off + blen > n:
            raise UserError(f"{name}: truncated at byte {off}: block {i + 1} needs {blen} bytes, {n - off} left")
        if struct.unpack_from(e + "I", buf, off + blen - 4)[0] != blen:
            raise UserError(f"{name}: corrupt pcapng block {i + 1} at byte {off}: trailing length does not match")
        body = off + 8
        bend = off + blen - 4
        if btype == 1:  # Interface Description Block
            lt = struct.unpack_from(e + "H", buf, body)[0]
            ticks, tsoff = 1_000_000, 0.0
            p = body + 8
            while p + 4 <= bend:
                code, olen = struct.unpack_from(e + "HH", buf, p)
                if code == 0:
                    break
                if code == 9 and olen >= 1:
                    ticks = _ticks_from_tsresol(buf[p + 4])
                elif code == 14 and olen >= 8:
                    tsoff = float(struct.unpack_from(e + "q", buf, p + 4)[0])
                p += 4 + olen + (-olen % 4)
            interfaces.append((lt, ticks, tsoff))
        elif btype in (6, 2):  # Enhanced Packet Block, obsolete Packet Block
            if btype == 6:
                iface, hi, lo, cap, _orig = struct.unpack_from(e + "IIIII", buf, body)
            else:
                iface, _drops, hi, lo, cap, _orig = struct.unpack_from(e + "HHIIII", buf, body)
            if iface >= len(interfaces):
                raise UserError(f"{name}: pcapng block {i + 1} at byte {off} names interface {iface}, only {len(interfaces)} described")
            start = body + 20
            if start + cap > bend:
                raise UserError(f"{name}: corrupt pcapng block {i + 1} at byte {off}: captured length {cap} exceeds the block")
            lt, ticks, tsoff = interfaces[iface]
            last_t = ((hi << 32) | lo) / ticks + tsoff
            yield last_t, lt, buf, start, start + cap
        elif btype == 3:  # Simple Packet Block: interface 0, no timestamp
            if not interfaces:
                raise UserError(f"{name}: pcapng simple packet block at byte {off} before any interface description")
            orig = struct.unpack_from(e + "I", buf, body)[0]
            start = body + 4
            cap = min(orig, bend - start)
            yield last_t, interfaces[0][0], buf, start, start + cap
        off += blen
        i += 1
