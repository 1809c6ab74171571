"""Probe-request elements and online device association (issue 14): one phone behind many addresses."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.frames import Frame
from cosim.onboard.radio.associate import Associator, association_key, grouping_scores
from cosim.onboard.radio.sniffer import fcs_hint, read_capture
from cosim.probe_ies import BadIEs, ProbeIEs, is_randomised, parse_ies
from cosim.sim.radio.emitters import Emitter, EmitterSpec
from cosim.sim.radio.pcap_writer import frame_packet, write_pcap, write_pcap_packets
from cosim.sim.radio.phones import MODELS, ies_bytes, make_phone

AREA = (1000.0, 1000.0)
FUZZ = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def phone_frames(phones, seed=4, t1_s=3600.0, dt_s=8.0, stagger_s=0.0):
    """Frames of several randomising phones, interleaved in time: (frames, true index of each).
    Phone i is heard from i * stagger_s on."""
    rows = []
    for i, (name, g) in enumerate(zip(phones, np.random.default_rng(seed).spawn(len(phones)))):
        spec = EmitterSpec(mac=f"3c:28:6d:00:00:{i + 1:02x}", probe_model="paper", dt_s=dt_s, eps_s=dt_s / 2,
                           mac_randomisation=True, phone=name)
        em = Emitter(spec, g, AREA)
        tx = em.transmissions(i * stagger_s, t1_s)
        t_us = np.rint(tx.t_s * 1e6).astype(np.int64) / 1e6  # a capture clock's microseconds
        rows += [(t, i, Frame(t, m, -70, int(q), 6, em.phone.ies[k]))
                 for t, m, q, k in zip(t_us.tolist(), tx.mac.tolist(), tx.seq.tolist(), tx.ies_idx.tolist())]
    rows.sort(key=lambda r: (r[0], r[1]))
    return [r[2] for r in rows], [r[1] for r in rows]


# ------------------------------------------------------------------ elements
def test_every_phone_model_writes_elements_that_read_back_to_the_same_record():
    for name in MODELS:
        for v in make_phone(name, np.random.default_rng(2)).ies:
            b = ies_bytes(v, 11)
            assert parse_ies(b, 0, len(b)) == v
    wps = make_phone("galaxy-s9", np.random.default_rng(2)).ies[0]
    assert len(wps.wps_uuid) == 16 and wps.wps_uuid != make_phone("galaxy-s9", np.random.default_rng(3)).ies[0].wps_uuid


def test_the_sniffer_reads_the_elements_of_a_simulated_capture(tmp_path):
    frames, _ = phone_frames(("iphone-11", "find-x3", "galaxy-s9"), t1_s=600.0)
    write_pcap(tmp_path / "p.pcap", frames)
    back = read_capture(tmp_path / "p.pcap")
    assert back.error is None and back.stats.skipped == {} and back.frames == frames
    assert [f.ies for f in back.frames] == [f.ies for f in frames]
    assert all(f.randomised for f in back.frames)


def test_a_truncated_or_malformed_element_skips_the_frame_as_bad_ie(tmp_path):
    good = frame_packet(Frame(1.0, "02:00:00:00:00:01", -60, 5, 6, MODELS["iphone-11"].ies), fcs=False)
    cut = good[:-3]  # the last element (HE capabilities) loses its tail
    bad_len = good[:24 + 24] + bytes([0, 40]) + good[24 + 26:]  # an SSID of 40 bytes: more than 32
    write_pcap_packets(tmp_path / "bad.pcap", [(1.0, good), (2.0, cut), (3.0, bad_len)])
    r = read_capture(tmp_path / "bad.pcap")
    assert r.error is None and len(r.frames) == 1 and r.stats.skipped == {"bad_ie": 2}
    with pytest.raises(BadIEs):
        parse_ies(bytes([221, 2, 0, 0x50]), 0, 4)  # a vendor element too short for OUI and type


@FUZZ
@given(st.binary(max_size=300))
def test_any_element_bytes_give_a_record_or_bad_ie(body):
    try:
        ies = parse_ies(body, 0, len(body))
    except BadIEs as exc:
        assert exc.args[0] == "bad_ie"
        return
    assert isinstance(ies, ProbeIEs) and len(ies.ids) <= len(body) // 2
    hash(ies.fingerprint)


@FUZZ
@given(st.sampled_from(sorted(MODELS)), st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4),
       st.integers(0, 120))
def test_damaged_elements_never_crash_the_reader_and_are_counted(tmp_path_factory, name, flips, cut):
    pkt = bytearray(frame_packet(Frame(1.0, "02:00:00:00:00:01", -60, 5, 6, MODELS[name].ies), fcs=False))
    for pos, value in flips:
        if 48 <= pos < len(pkt):  # the elements (behind 24 bytes of radiotap and 24 of 802.11 header)
            pkt[pos] = value
    pkt = bytes(pkt[: max(48, len(pkt) - cut)])
    path = tmp_path_factory.mktemp("fz") / "f.pcap"
    write_pcap_packets(path, [(1.0, pkt)])
    r = read_capture(path)
    assert r.error is None
    assert len(r.frames) + sum(r.stats.skipped.values()) == r.stats.frames == 1
    assert set(r.stats.skipped) <= {"bad_ie"}


def test_the_fcs_hint_names_the_option_when_most_frames_fail(tmp_path):
    frames, _ = phone_frames(("iphone-11",), t1_s=300.0)
    pkts = []
    for f in frames:
        p = bytearray(frame_packet(f, fcs=True))
        p[24 + 10] ^= 0x55  # rewrite the source address, keep the old FCS (as anonymised datasets do)
        pkts.append((f.t_s, bytes(p)))
    write_pcap_packets(tmp_path / "anon.pcap", pkts)
    r = read_capture(tmp_path / "anon.pcap")
    assert r.frames == [] and r.stats.skipped == {"bad_fcs": len(frames)}
    assert "--no-fcs-check" in fcs_hint(r.stats)
    kept = read_capture(tmp_path / "anon.pcap", verify_fcs=False)
    assert len(kept.frames) == len(frames) and fcs_hint(kept.stats) is None


# ------------------------------------------------------------------ association
def test_one_address_is_one_device_and_a_makers_address_keeps_its_own_id():
    a = Associator()
    ies = MODELS["iphone-11"].ies
    assert a.assign(Frame(0.0, "3c:28:6d:00:00:01", -60, 1, 6, ies)) == "3c:28:6d:00:00:01"
    # a random address with the same elements is not the global one's phone
    d = a.assign(Frame(1.0, "02:aa:00:00:00:01", -60, 9, 6, ies))
    assert d != "3c:28:6d:00:00:01" and is_randomised("02:aa:00:00:00:01")
    assert a.assign(Frame(2.0, "02:aa:00:00:00:01", -60, 10, 6, None)) == d
    assert a.assign(Frame(9.0, "06:bb:00:00:00:02", -61, 3000, 6, ies)) == d  # new address, same phone
    assert a.assign(Frame(9.5, "0a:cc:00:00:00:03", -61, 12, 6, MODELS["galaxy-s21"].ies)) != d


def test_phones_of_different_models_are_found_as_one_device_each():
    frames, truth = phone_frames(("iphone-11", "galaxy-s21", "find-x3", "iphone-7", "galaxy-s9"))
    a = Associator()
    found = [a.assign(f) for f in frames]
    g = grouping_scores(truth, found)
    assert len({f.mac for f in frames}) > 1000
    assert g["precision"] == 1.0 and g["mixed_groups"] == 0
    assert min(g["largest_group_share"].values()) >= 0.95 and g["groups"] == 5


def test_a_counter_that_goes_on_tells_two_phones_of_one_model_apart():
    frames, truth = phone_frames(("iphone-7", "iphone-7"), seed=8, stagger_s=60.0)  # the second comes later
    assert len({association_key(f.ies) for f in frames}) == 1  # the elements cannot tell them apart
    a = Associator()
    g = grouping_scores(truth, [a.assign(f) for f in frames])
    assert g["precision"] > 0.95 and min(g["largest_group_share"].values()) > 0.9


def test_two_phones_of_one_model_that_restart_their_counters_mix_without_positions():
    """The limit the docstring states: iOS 16 phones of one model look alike to elements and counters."""
    frames, truth = phone_frames(("iphone-11", "iphone-11"), seed=8)
    a = Associator()
    g = grouping_scores(truth, [a.assign(f) for f in frames])
    assert g["mixed_groups"] >= 1 and g["precision"] < 0.7


def test_an_rssi_the_drone_could_not_have_heard_from_that_phone_starts_another_device():
    ies = MODELS["iphone-11"].ies
    a = Associator()
    d = a.assign(Frame(0.0, "02:00:00:00:00:01", -45, 1, 6, ies), rx_enu=(0.0, 0.0, 80.0))
    # 10 m further on, a -89 dBm frame: the phone would have to be ~20x farther away
    far = a.assign(Frame(5.0, "02:00:00:00:00:02", -89, 7, 6, ies), rx_enu=(10.0, 0.0, 80.0))
    assert far != d
    # after a 900 m leg the same reading fits
    near = a.assign(Frame(60.0, "02:00:00:00:00:03", -89, 9, 6, ies), rx_enu=(900.0, 0.0, 80.0))
    assert near in (d, far)


def test_the_rssi_rule_weighs_the_latest_reading_against_the_drones_movement():
    ies = MODELS["iphone-11"].ies
    a = Associator()
    d = a.assign(Frame(0.0, "02:00:00:00:00:01", -89, 1, 6, ies), rx_enu=(0.0, 0.0, 80.0))
    # the same address, now loud: the phone is within ~40 m of (0, 0) (nominal law, 15 dB margin)
    assert a.assign(Frame(2.0, "02:00:00:00:00:01", -45, 2, 6, ies), rx_enu=(0.0, 0.0, 80.0)) == d
    # 10 m on, -89 dBm would put it beyond ~170 m: another phone, on the latest reading, not the first
    assert a.assign(Frame(4.0, "02:00:00:00:00:02", -89, 900, 6, ies), rx_enu=(10.0, 0.0, 80.0)) != d
    b = Associator()
    d = b.assign(Frame(0.0, "02:00:00:00:00:03", -45, 1, 6, ies), rx_enu=(0.0, 0.0, 80.0))
    # 300 m on, the same reading fits: 40 m + 300 m of flight reach past 170 m
    assert b.assign(Frame(20.0, "02:00:00:00:00:04", -89, 900, 6, ies), rx_enu=(300.0, 0.0, 80.0)) == d


def test_an_address_with_two_element_lists_merges_the_devices_it_bridges():
    a = Associator()
    x, y = MODELS["find-x3"].ies, MODELS["galaxy-s21"].ies
    d1 = a.assign(Frame(0.0, "02:00:00:00:00:01", -60, 1, 6, x))
    d2 = a.assign(Frame(5.0, "02:00:00:00:00:02", -60, 2, 6, y))
    assert d1 != d2
    assert a.assign(Frame(9.0, "02:00:00:00:00:02", -60, 3, 6, x)) == d1  # the address shows both lists
    assert a.resolve(d2) == d1 and a.assign(Frame(12.0, "02:00:00:00:00:09", -60, 4, 6, y)) == d1


def test_directed_probes_link_addresses_through_the_saved_networks():
    a = Associator()
    base = MODELS["find-x3"].ies
    d = a.assign(Frame(0.0, "02:00:00:00:00:01", -60, 1, 6, ProbeIEs(**{**_fields(base), "ssids": (b"home-net",)})))
    other = ProbeIEs(**{**_fields(MODELS["galaxy-s21"].ies), "ssids": (b"home-net",)})
    assert a.assign(Frame(5.0, "02:00:00:00:00:02", -60, 2, 6, other)) == d


def _fields(ies: ProbeIEs) -> dict:
    return {k: getattr(ies, k) for k in ProbeIEs.__slots__}


def test_memory_stays_bounded_over_hours_of_random_addresses():
    a = Associator(address_ttl_s=600.0, max_devices=50)
    rng = np.random.default_rng(1)
    models = list(MODELS.values())
    for i in range(60_000):  # 2 h of frames; every frame a fresh address, a thousand element lists
        t = i * 0.12
        ies = ProbeIEs(**{**_fields(models[i % 5].ies), "rates": bytes([i % 1000 // 5 % 256, i % 1000 // 256])})
        a.assign(Frame(t, "02:" + rng.bytes(5).hex(":"), -70, i % 4096, 6, ies))
    assert a.addresses_remembered <= 600.0 / 0.12 + 4096 + 1
    assert len(a.devices) <= 50 and a.forgotten_devices > 0
    assert sum(len(v) for v in a._by_key.values()) <= 50


def test_grouping_scores_count_pairs():
    g = grouping_scores([0, 0, 0, 1, 1], ["a", "a", "b", "b", "b"])
    # pairs in one group: a-a (1), b-b (3) -> 4; of them from one device: 1 + 1 = 2
    assert g["precision"] == pytest.approx(2 / 4) and g["recall"] == pytest.approx(2 / 4)
    assert g["largest_group_share"] == {0: pytest.approx(2 / 3), 1: 1.0} and g["mixed_groups"] == 1


def test_the_radiotap_fixture_frames_still_carry_their_elements():
    r = read_capture("tests/fixtures/probes_le_fcs.pcap")
    assert r.frames and all(f.ies is not None and f.ies.ids[:2] == (0, 1) for f in r.frames)
    assert struct.calcsize("<I") == 4


def test_a_new_element_list_every_frame_cannot_grow_memory_without_bound(monkeypatch):
    from cosim.onboard.radio import associate

    monkeypatch.setattr(associate, "MAX_KEYS", 100)
    a = Associator(max_devices=20)
    for i in range(1000):
        ies = ProbeIEs(ids=(0, 1), rates=i.to_bytes(2, "big"))
        a.assign(Frame(float(i), f"02:00:00:00:{i // 256:02x}:{i % 256:02x}", -70, i, 6, ies))
    assert len(a._key_ids) <= 100 and a.keys_forgotten >= 9 and len(a.devices) <= 20


def test_the_phone_fixture_reads_back_wps_uuid_directed_ssid_and_he():
    r = read_capture("tests/fixtures/probes_phone_ies.pcap")  # tests/fixtures/make_captures.py: phone_packets
    assert r.error is None and len(r.frames) == 5 and r.stats.skipped == {}
    assert sum(bool(f.ies.wps_uuid) for f in r.frames) == 1 and r.frames[-1].ies.ssids == (b"home-net",)
    assert any(65315 in f.ies.ids and f.ies.he_cap for f in r.frames)


def test_the_rssi_oracle_floor_counts_what_levels_cannot_tell_apart():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tools/ is not installed
    from tools.associate_captures import rssi_oracle_floor

    rng = np.random.default_rng(3)
    ies = MODELS["iphone-11"].ies

    def phone(tag, level, n=200):
        return [Frame(float(i), f"0{tag}:00:00:00:{i // 256:02x}:{i % 256:02x}", int(level + rng.normal(0, 3)), i, 6, ies)
                for i in range(n)]

    apart = rssi_oracle_floor({"a": phone(2, -40), "b": phone(6, -80)})
    assert apart == {"same_fingerprint": [["a", "b"]], "oracle_misplaced_frames": 0}
    alike = rssi_oracle_floor({"a": phone(2, -60), "b": phone(6, -60)})
    assert 100 < alike["oracle_misplaced_frames"] < 300  # a coin toss per frame: about half of 400
    other = rssi_oracle_floor({"a": phone(2, -60), "b": [Frame(0.0, "06:00:00:00:00:01", -60, 1, 6, MODELS["galaxy-s21"].ies)]})
    assert other == {"same_fingerprint": [], "oracle_misplaced_frames": 0}
