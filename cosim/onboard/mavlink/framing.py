"""Cutting a read into MAVLink 2 packets for pymavlink's decoder, without its byte-by-byte parser.

pymavlink's `parse_buffer` finds each packet through `parse_char`, which re-slices its
buffer and re-reads the header of every packet in Python: about a quarter of what
parsing a 10 Hz tick's telemetry costs. A read from the in-memory pipe (and most UDP
datagrams) is a run of whole packets, so `parse_packets` cuts it at the lengths the
headers give and hands each packet to pymavlink's own `decode` (CRC, signature,
fields), as `parse_char` would with robust parsing on. Anything else - a partial packet
left from an earlier read, a MAVLink 1 or unknown start byte, a packet cut short, an
incompatibility flag other than signing, a callback set - goes to `parse_buffer`
whole, so every message, BAD_DATA and counter is what pymavlink alone would give.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_STX_V2 = mavlink2.PROTOCOL_MARKER_V2
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_FRAME_BYTES = mavlink2.HEADER_LEN_V2 + 2       # header + checksum around the payload
_SIGNATURE_BYTES = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN


def parse_packets(mav: mavlink2.MAVLink, data: bytes) -> list:
    """The messages in `data`, as `mav.parse_buffer(data) or []` gives them (robust parsing on)."""
    n = len(data)
    if not mav.robust_parsing or mav.callback is not None or mav.buf_len():
        return mav.parse_buffer(data) or []
    if not n:
        return []
    cuts = []
    i = 0
    while i < n:
        if data[i] != _STX_V2 or i + 3 > n or data[i + 2] & ~_SIGNED:
            return mav.parse_buffer(data) or []
        end = i + data[i + 1] + _FRAME_BYTES + (_SIGNATURE_BYTES if data[i + 2] & _SIGNED else 0)
        if end > n:
            return mav.parse_buffer(data) or []
        cuts.append((i, end))
        i = end
    mav.total_bytes_received += n
    out = []
    decode = mav.decode
    for a, b in cuts:
        packet = bytearray(data[a:b])
        try:
            msg = decode(packet)
        except mavlink2.MAVError as reason:
            msg = mavlink2.MAVLink_bad_data(packet, reason.message)
            mav.total_receive_errors += 1
        out.append(msg)
    mav.total_packets_received += len(out)
    return out
