"""The simulated sniffer and its pcap writer: frames in order, deterministic, read back identically."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from cosim.onboard.radio.sniffer import read_capture
from cosim.sim.radio.emitters import EmitterSpec, build_emitters
from cosim.sim.radio.pcap_writer import frame_packet, write_pcap, write_pcapng
from cosim.sim.radio.channel import ChannelParams, LogDistanceChannel
from cosim.sim.radio.sniffer_sim import SimulatedSniffer
from cosim.sim.radio.survey import Lawnmower

AREA = (1000.0, 1000.0)
TRACK = Lawnmower(1000.0, 1000.0, 80.0, 100.0, 15.8)


def make_sniffer(seed=1, models=("paper", "android", "ios", "paper", "android"), randomise=False, channel_of=lambda i: 6):
    specs = [EmitterSpec(mac=f"02:00:00:00:00:{i:02x}", eirp_dbm=15.0, probe_model=m, dt_s=10.0, eps_s=5.0,
                         mac_randomisation=randomise, channel=channel_of(i)) for i, m in enumerate(models)]
    rng = np.random.default_rng(seed)
    ems = build_emitters(specs, rng, AREA)
    ch = LogDistanceChannel(ChannelParams(), AREA, len(ems), rng)
    return SimulatedSniffer(ems, ch, channel_number=6)


def test_frames_in_time_order_inside_the_window_and_above_sensitivity():
    frames = make_sniffer().frames(0.0, 900.0, TRACK)
    t = np.array([f.t_s for f in frames])
    assert len(frames) > 50
    assert np.all(np.diff(t) >= 0) and t.min() >= 0.0 and t.max() < 900.0
    assert min(f.rssi_dbm for f in frames) >= -90
    assert all(isinstance(f.rssi_dbm, int) and isinstance(f.seq, int) and f.channel == 6 for f in frames)
    assert np.allclose(t * 1e6, np.rint(t * 1e6))  # microsecond capture clock


def test_same_seed_same_frames_and_slicing_does_not_matter():
    a = make_sniffer(seed=4).frames(0.0, 900.0, TRACK)
    s = make_sniffer(seed=4)
    b = s.frames(0.0, 300.0, TRACK) + s.frames(300.0, 600.0, TRACK) + s.frames(600.0, 900.0, TRACK)
    assert a == b
    assert a != make_sniffer(seed=5).frames(0.0, 900.0, TRACK)


def test_polling_at_20_hz_gives_the_same_frames():
    a = make_sniffer(seed=6).frames(0.0, 300.0, TRACK)
    s = make_sniffer(seed=6)
    b = [f for k in range(6000) for f in s.frames(k / 20, (k + 1) / 20, TRACK)]
    assert a == b and len(a) > 20


def test_only_the_monitored_channel_is_heard():
    frames = make_sniffer(channel_of=lambda i: 6 if i % 2 == 0 else 11).frames(0.0, 900.0, TRACK)
    assert {f.mac for f in frames} <= {"02:00:00:00:00:00", "02:00:00:00:00:02", "02:00:00:00:00:04"}


def test_the_paper_budget_10_to_30_frames_in_5_minutes():
    # One phone, paper probe model dT = 10 s, eps = 5 s, over the 1 km^2 area at 80 m: the
    # paper reports 10-30 measurements in the first 5 minutes.
    counts = []
    for seed in range(20):
        s = make_sniffer(seed=seed, models=("paper",))
        counts.append(len(s.frames(0.0, 300.0, Lawnmower(1000.0, 1000.0, 80.0, 150.0, 15.8))))
    assert 10 <= np.median(counts) <= 30


@pytest.mark.parametrize("writer, fcs, kw", [(write_pcap, True, {}), (write_pcap, False, {"big_endian": True}),
                                            (write_pcap, True, {"nanosecond": True}), (write_pcapng, True, {}),
                                            (write_pcapng, False, {"big_endian": True})])
def test_written_capture_reads_back_identically(tmp_path, writer, fcs, kw):
    frames = make_sniffer(randomise=True).frames(0.0, 900.0, TRACK)
    path = tmp_path / "sim.cap"
    assert writer(path, frames, fcs=fcs, **kw) == len(frames)
    back = read_capture(path)
    assert back.error is None
    assert back.frames == frames
    assert back.stats.skipped == {}


def test_probe_request_bytes_are_well_formed():
    f = next(f for f in make_sniffer().frames(0.0, 300.0, TRACK) if f.ies is None or not f.ies.ssids)  # a wildcard one
    pkt = frame_packet(f, fcs=True)
    version, _pad, rt_len, present = struct.unpack_from("<BBHI", pkt, 0)
    assert version == 0 and rt_len == 24 and present == 0x82F
    tsft, flags, rate, mhz, chflags, signal, antenna = struct.unpack_from("<QBBHHbB", pkt, 8)
    assert tsft == round(f.t_s * 1e6) and flags == 0x10 and rate == 2 and mhz == 2437 and signal == f.rssi_dbm
    mpdu = pkt[rt_len:]
    fc, _dur, a1, a2, a3, sc = struct.unpack_from("<HH6s6s6sH", mpdu, 0)
    assert fc == 0x0040 and a1 == a3 == b"\xff" * 6 and a2.hex(":") == f.mac and sc >> 4 == f.seq
    assert mpdu[24:26] == b"\x00\x00"  # wildcard SSID
    assert mpdu[26] == 1  # supported rates
    assert struct.unpack("<I", mpdu[-4:])[0] == zlib.crc32(mpdu[:-4]) & 0xFFFFFFFF
