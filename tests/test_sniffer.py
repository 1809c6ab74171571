"""The onboard sniffer: pcap / pcapng / radiotap reading, filters, damage, live replay."""

from __future__ import annotations

import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import UserError
from cosim.frames import Frame
from cosim.onboard.radio.radiotap import mhz_to_channel
from cosim.onboard.radio.sniffer import CaptureSource, LiveSource, open_source, read_capture

FIX = Path(__file__).parent / "fixtures"
REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pcap" / "tcpdump_ieee802.11_exthdr.pcap"

# Literal expectations (tests/fixtures/make_captures.py builds the files).
PROBES = [
    Frame(1000.000001, "aa:bb:cc:00:00:01", -40, 100, 6),
    Frame(1000.5, "aa:bb:cc:00:00:01", -55, 101, 6),
    Frame(1001.25, "02:11:22:33:44:02", -80, 7, 6),
    Frame(1002.0, "02:11:22:33:44:02", -90, 8, 6),
    Frame(1003.75, "aa:bb:cc:00:00:01", -19, 4095, 6),
]
OTHERS = {"other_management": 1, "control": 1, "data": 1}


@pytest.mark.parametrize("name", ["probes_le_fcs.pcap", "probes_be_nofcs_ns.pcap", "probes_le.pcapng", "probes_be_tsresol9.pcapng"])
def test_fixture_captures_give_counts_addresses_and_dbm(name):
    r = read_capture(FIX / name)
    assert r.error is None
    assert r.frames == PROBES
    assert r.stats.frames == 8 and r.stats.probe_requests == 5
    assert dict(r.stats.skipped) == OTHERS


def test_a_source_can_be_read_twice():
    src = CaptureSource(FIX / "probes_le.pcapng")
    assert list(src) == PROBES and list(src) == PROBES
    assert src.stats.frames == 8


def test_frames_equal_probe_requests_plus_skipped():
    r = read_capture(FIX / "radiotap_ext_vendor.pcap")
    assert r.stats.frames == r.stats.probe_requests + sum(r.stats.skipped.values())


def test_chained_present_words_vendor_namespace_and_unknown_fields():
    r = read_capture(FIX / "radiotap_ext_vendor.pcap")
    assert r.error is None
    # combined signal (not a chain's), channel 11; signal after a vendor namespace (skip_length);
    # signal before an unknown field kept, no channel field -> 0
    assert r.frames == [
        Frame(2000.0, "aa:bb:cc:00:00:09", -55, 42, 11),
        Frame(2000.5, "aa:bb:cc:00:00:0a", -66, 43, 1),
        Frame(2002.0, "aa:bb:cc:00:00:0d", -33, 46, 0),
    ]
    assert dict(r.stats.skipped) == {"bad_fcs": 1, "no_antenna_signal": 1}


def test_fcs_check_can_be_turned_off():
    r = read_capture(FIX / "radiotap_ext_vendor.pcap", verify_fcs=False)
    assert Frame(2001.0, "aa:bb:cc:00:00:0b", -70, 44, 1) in r.frames


@pytest.mark.skipif(not REAL.exists(), reason="shared sample capture not present")
def test_real_tcpdump_capture():
    r = read_capture(REAL)
    assert r.error is None
    assert len(r.frames) == 6
    assert {f.mac for f in r.frames} == {"90:a4:de:c0:46:11"}
    assert min(f.rssi_dbm for f in r.frames) == -72 and max(f.rssi_dbm for f in r.frames) == -19
    assert r.stats.frames == 26
    assert [f.seq for f in r.frames] == sorted(f.seq for f in r.frames)
    assert all(f.channel == 1 for f in r.frames)


def test_allow_and_deny_lists():
    deny = read_capture(FIX / "probes_le_fcs.pcap", deny_macs=["02:11:22:33:44:02"])
    assert [f.mac for f in deny.frames] == ["aa:bb:cc:00:00:01"] * 3
    assert deny.stats.skipped["denied_mac"] == 2
    allow = read_capture(FIX / "probes_le_fcs.pcap", allow_macs=["02-11-22-33-44-02"])
    assert [f.seq for f in allow.frames] == [7, 8]
    assert allow.stats.skipped["not_in_allow_list"] == 3
    with pytest.raises(UserError, match="allow list: 'nonsense' is not a MAC"):
        CaptureSource(FIX / "probes_le_fcs.pcap", allow_macs=["nonsense"])


def test_truncated_capture_delivers_earlier_frames_then_clear_error():
    src = CaptureSource(FIX / "truncated.pcap")
    got = []
    with pytest.raises(UserError, match=r"truncated at byte \d+: record 7"):
        for f in src:
            got.append(f)
    assert got == PROBES[:3]
    r = read_capture(FIX / "truncated.pcap")
    assert r.frames == PROBES[:3] and "truncated" in r.error and "3 probe requests before it" in r.error


def test_truncated_pcapng_delivers_earlier_frames(tmp_path):
    data = (FIX / "probes_le.pcapng").read_bytes()
    p = tmp_path / "cut.pcapng"
    p.write_bytes(data[:-50])
    r = read_capture(p)
    assert r.frames == PROBES[:4]
    assert "truncated" in r.error


def test_not_a_capture_and_no_radiotap_are_clear_errors(tmp_path):
    with pytest.raises(UserError, match="not a pcap or pcapng capture"):
        CaptureSource(FIX / "not_a_capture.txt")
    with pytest.raises(UserError, match=r"link type 1 \(Ethernet\), not 127"):
        CaptureSource(FIX / "ethernet.pcap")
    empty = tmp_path / "empty.pcap"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="empty file"):
        CaptureSource(empty)
    with pytest.raises(UserError, match="cannot open"):
        CaptureSource(tmp_path / "missing.pcap")


def _blk(t, body):
    return struct.pack("<II", t, 12 + len(body)) + body + struct.pack("<I", 12 + len(body))


def test_pcapng_two_interfaces_simple_packets_and_no_radiotap(tmp_path):
    from cosim.sim.radio.pcap_writer import frame_packet

    shb = _blk(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    idb_eth = _blk(1, struct.pack("<HHI", 1, 0, 0))
    idb_rt = _blk(1, struct.pack("<HHI", 127, 0, 0) + struct.pack("<HHB3xHH", 9, 1, 3, 0, 0))  # ms resolution
    pkt = frame_packet(PROBES[0])
    pkt += b"\x00" * (-len(pkt) % 4)
    n = len(frame_packet(PROBES[0]))
    epb_rt = _blk(6, struct.pack("<IIIII", 1, 0, 1_234_567, n, n) + pkt)  # 1234.567 s in ms ticks
    eth = b"\x00" * 16
    epb_eth = _blk(6, struct.pack("<IIIII", 0, 0, 5, 16, 16) + eth)
    p = tmp_path / "two.pcapng"
    p.write_bytes(shb + idb_eth + idb_rt + epb_eth + epb_rt)
    r = read_capture(p)
    assert r.error is None
    assert r.frames == [Frame(1234.567, PROBES[0].mac, -40, 100, 6)]
    assert r.stats.skipped == {"not_radiotap": 1}
    only_eth = tmp_path / "eth.pcapng"
    only_eth.write_bytes(shb + idb_eth + epb_eth)
    assert "no interface of link type 127" in read_capture(only_eth).error


def test_pcapng_simple_packet_blocks(tmp_path):
    from cosim.sim.radio.pcap_writer import frame_packet, write_pcapng_packets

    p = tmp_path / "spb.pcapng"
    write_pcapng_packets(p, [(f.t_s, frame_packet(f)) for f in PROBES], simple=True)
    r = read_capture(p)
    assert [(f.mac, f.rssi_dbm, f.seq) for f in r.frames] == [(f.mac, f.rssi_dbm, f.seq) for f in PROBES]
    assert all(f.t_s == 0.0 for f in r.frames)  # SPBs carry no time stamp


def test_live_source_replay_through_a_socket_gives_the_same_frames():
    # A pcap replayed packet by packet into a SEQPACKET socket: the same bytes an
    # AF_PACKET socket on a monitor interface delivers (radiotap + 802.11).
    from cosim.onboard.radio import pcap as pcapfile

    buf = (FIX / "probes_le_fcs.pcap").read_bytes()
    recs = list(pcapfile.records(buf, "replay"))
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    times = iter([r[0] for r in recs])
    live = LiveSource("replay", clock=lambda: next(times), sock=b)
    for _t, _lt, bb, s, e in recs:
        a.send(bb[s:e])
    got = live.poll(timeout_s=1.0)
    a.close()
    assert got == PROBES
    assert dict(live.stats.skipped) == OTHERS
    assert list(live) == [] and live.closed
    live.close()


def test_open_source_specs(tmp_path):
    src = open_source(f"pcap:{FIX / 'probes_le.pcapng'}")
    assert list(src) == PROBES
    for bad, msg in [("wlan0", "expected pcap:FILE"), ("sim:x.yaml", "co-simulation"), ("ftp:x", "unknown kind")]:
        with pytest.raises(UserError, match=msg):
            open_source(bad)
    with pytest.raises(UserError, match="iface:nonexistent0"):
        open_source("iface:nonexistent0")
    # a real raw socket on the loopback interface: not radiotap (or no privilege) -> one clear message
    with pytest.raises(UserError, match=r"iface:lo: (not a monitor-mode interface|opening a raw socket needs root)"):
        open_source("iface:lo")


def test_channel_numbers_from_frequency():
    assert [mhz_to_channel(f) for f in (2412, 2437, 2462, 2472, 2484, 5180, 5955, 1000)] == [1, 6, 11, 13, 14, 36, 1, 0]


def test_onboard_sniffer_never_imports_the_simulation():
    code = "import sys, cosim.onboard.radio.sniffer, cosim.app.sniff; print([m for m in sys.modules if m.startswith('cosim.sim')])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=Path(__file__).parents[1])
    assert out.stdout.strip() == "[]"


def test_damaged_captures_never_crash_the_reader(tmp_path):
    # 600 seeded random corruptions (byte changes, cuts) of every fixture: the reader
    # either reads or reports one message; no other exception escapes.
    import numpy as np

    rng = np.random.default_rng(0)
    files = sorted(p for p in FIX.iterdir() if p.suffix in (".pcap", ".pcapng"))
    p = tmp_path / "damaged.bin"
    errors = 0
    for i in range(600):
        b = bytearray(files[i % len(files)].read_bytes())
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            b = b[: int(rng.integers(0, len(b)))]
        p.write_bytes(bytes(b))
        r = read_capture(p)
        assert r.stats.frames == r.stats.probe_requests + sum(r.stats.skipped.values())
        errors += r.error is not None
    assert 0 < errors < 600
