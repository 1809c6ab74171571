"""parse_packets gives what pymavlink's parse_buffer gives, read by read, whatever arrives."""

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v10 import ardupilotmega as mavlink1

from cosim.onboard.mavlink.framing import parse_packets


class _Bytes:
    def __init__(self):
        self.out = []

    def write(self, b):
        self.out.append(bytes(b))


def _packets(rng, n, v1_and_flags=True):
    """n real packets: telemetry, a text, some signed, some MAVLink 1, some with a bad CRC or flag."""
    sink = _Bytes()
    v2 = mavlink2.MAVLink(sink, 1, 1)
    signer = mavlink2.MAVLink(sink, 1, 1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    v1 = mavlink1.MAVLink(sink, 1, 1)
    for _ in range(n):
        kind = rng.integers(8)
        if kind == 1 and not v1_and_flags:
            kind = 2
        if kind == 0:
            signer.send(signer.attitude_encode(int(rng.integers(1e6)), 0.1, -0.2, 0.3, 0.0, 0.0, 0.01))
        elif kind == 1:
            v1.send(v1.heartbeat_encode(1, 3, 0, 0, 4))
        elif kind == 2:
            v2.send(v2.statustext_encode(4, b"battery low"))
        else:
            v2.send(v2.global_position_int_encode(int(rng.integers(1e6)), 465180000, 65660000, 480000, 80000,
                                                  int(rng.integers(-500, 500)), 20, -3, 9000))
        p = bytearray(sink.out[-1])
        if rng.random() < 0.05:
            p[-3] ^= 0x55            # a corrupted byte: CRC error
        if rng.random() < 0.03 and p[0] == 0xFD and v1_and_flags:
            p[2] |= 0x04             # an unknown incompatibility flag
        sink.out[-1] = bytes(p)
    return sink.out


def _reads(rng, packets, cut):
    """The packets' bytes in reads: whole packets, or (cut) anywhere, with some garbage in between."""
    blob = bytearray()
    for p in packets:
        if cut and rng.random() < 0.05:
            blob += bytes(rng.integers(0, 256, int(rng.integers(1, 6)), dtype=np.uint8))
        blob += p
    if not cut:
        reads, i = [], 0
        while i < len(packets):
            k = int(rng.integers(0, 4))
            reads.append(b"".join(packets[i:i + k]))
            i += k
        return reads
    edges = sorted(set(rng.integers(0, len(blob), len(packets) // 2).tolist()))
    return [bytes(blob[a:b]) for a, b in zip([0] + edges, edges + [len(blob)])]


def _same(reads, fast_only=False):
    ours, theirs = mavlink2.MAVLink(None, 255, 190), mavlink2.MAVLink(None, 255, 190)
    ours.robust_parsing = theirs.robust_parsing = True
    if fast_only:  # every read is whole MAVLink 2 packets: pymavlink's parser is not needed
        ours.parse_buffer = None
    got, want = [], []
    for data in reads:
        got += [(m.get_type(), bytes(m.get_msgbuf()), getattr(m, "reason", None)) for m in parse_packets(ours, data)]
        want += [(m.get_type(), bytes(m.get_msgbuf()), getattr(m, "reason", None))
                 for m in theirs.parse_buffer(data) or ()]
    counters = ("total_packets_received", "total_bytes_received", "total_receive_errors")
    assert [getattr(ours, c) for c in counters] == [getattr(theirs, c) for c in counters]
    return got, want


def test_whole_packet_reads_give_pymavlinks_messages():
    rng = np.random.default_rng(3)
    got, want = _same(_reads(rng, _packets(rng, 600), cut=False))
    assert got == want
    kinds = {k for k, _, _ in want}
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "STATUSTEXT", "HEARTBEAT", "BAD_DATA"} <= kinds


def test_reads_cut_anywhere_with_garbage_give_pymavlinks_messages():
    rng = np.random.default_rng(4)
    got, want = _same(_reads(rng, _packets(rng, 600), cut=True))
    assert got == want and len(want) > 500


def test_whole_mavlink2_packets_are_cut_without_pymavlinks_parser():
    rng = np.random.default_rng(5)
    got, want = _same(_reads(rng, _packets(rng, 400, v1_and_flags=False), cut=False), fast_only=True)
    assert got == want
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "STATUSTEXT", "BAD_DATA"} <= {k for k, _, _ in want}
