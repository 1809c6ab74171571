"""Devices, not addresses (issue 14): scenario keys, `cosim sniff --devices`, `pcap:` with
--no-fcs-check, and the closed loop with phones that randomise."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from cosim.app.cli import main
from cosim.cosim import run_mission
from cosim.errors import UserError
from cosim.onboard.radio.sniffer import open_source
from cosim.scenario import load_scenario
from cosim.sim.radio.emitters import Emitter, EmitterSpec
from cosim.sim.radio.pcap_writer import frame_packet, write_pcap, write_pcap_packets
from cosim.frames import Frame

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

BASE = """\
name: ident
seed: 5
area:
  origin: {lat_deg: 46.5180, lon_deg: 6.5660, alt_m: 400.0}
  width_m: 700
  height_m: 600
flight: {alt_m: 80, airspeed_mps: 15.8, loiter_radius_m: 60, start_en: [0, 600], start_heading_deg: 90}
wind: {speed_mps: 3, from_deg: 230, turbulence: light}
devices:
  - mac: "3c:28:6d:00:00:01"
    position: [480, 170]
    eirp_dbm: 14
    probe: {model: paper, dt_s: 5, eps_s: 2, phone: iphone-11, mac_randomisation: RAND}
  - mac: "3c:28:6d:00:00:02"
    position: [150, 420]
    eirp_dbm: 14
    probe: {model: paper, dt_s: 7, eps_s: 3, phone: galaxy-s21, mac_randomisation: RAND}
planner: {n_init: 1, multi: max}
budget: {search_s: 300}
"""


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------ scenario keys
def test_identity_defaults_to_device_when_a_device_randomises(tmp_path):
    on = load_scenario(write(tmp_path, BASE.replace("RAND", "true")))
    off = load_scenario(write(tmp_path, BASE.replace("RAND", "false")))
    assert on.planner.identity == "device" and off.planner.identity == "mac"
    assert on.devices[1].probe.phone == "galaxy-s21" and on.target == 0
    assert load_scenario(SCENARIOS / "paper-single.yaml").planner.identity == "mac"
    rp = load_scenario(SCENARIOS / "randomised-phones.yaml")
    assert rp.planner.identity == "device" and all(d.probe.mac_randomisation for d in rp.devices)
    assert len({d.probe.phone for d in rp.devices}) == 3
    named = load_scenario(write(tmp_path, BASE.replace("RAND", "true") + "target: {phone: galaxy-s21}\n"))
    assert named.target == 1


@pytest.mark.parametrize("edit, where", [
    (("phone: iphone-11", "phone: nokia-3310"), "devices[0].probe.phone (s.yaml, line 13)"),
    (("model: paper, dt_s: 7, eps_s: 3, phone: galaxy-s21", "model: ios, phone: galaxy-s21"), "devices[1].probe.phone (s.yaml, line 17): galaxy-s21 is an android phone"),
    (("planner: {n_init: 1, multi: max}", "planner: {n_init: 1, multi: max, identity: phone}"), "planner.identity"),
    (("budget:", "target: {phone: iphone-7}\nbudget:"), "target.phone"),
    (("budget:", "target: {device: 5}\nbudget:"), "target.device"),
])
def test_bad_identity_keys_name_the_key_and_line(tmp_path, edit, where):
    text = BASE.replace("RAND", "true").replace(*edit)
    with pytest.raises(UserError, match=re.escape(where)):
        load_scenario(write(tmp_path, text))


# ------------------------------------------------------------------ cosim sniff --devices, pcap: --no-fcs-check
def _randomising_capture(path, phones=("iphone-11", "galaxy-s21", "find-x3"), t1_s=900.0, stale_fcs=False):
    rows = []
    for i, (name, g) in enumerate(zip(phones, np.random.default_rng(2).spawn(len(phones)))):
        em = Emitter(EmitterSpec(mac=f"3c:28:6d:00:00:{i + 1:02x}", probe_model="paper", dt_s=9.0, eps_s=4.0,
                                 mac_randomisation=True, phone=name), g, (1000.0, 1000.0))
        tx = em.transmissions(0.0, t1_s)
        rows += [Frame(float(np.rint(t * 1e6) / 1e6), m, -60 - i, int(q), 6, em.phone.ies[k])
                 for t, m, q, k in zip(tx.t_s, tx.mac, tx.seq, tx.ies_idx)]
    rows.sort(key=lambda f: f.t_s)
    if not stale_fcs:
        write_pcap(path, rows)
        return rows
    pkts = []
    for f in rows:
        p = bytearray(frame_packet(f, fcs=True))
        p[24 + 11] ^= 0x0F  # the address rewritten, the checksum kept
        pkts.append((f.t_s, bytes(p)))
    write_pcap_packets(path, pkts)
    return rows


def test_sniff_devices_finds_three_phones_behind_hundreds_of_addresses(tmp_path, capsys):
    rows = _randomising_capture(tmp_path / "three.pcap")
    assert main(["sniff", "--devices", "--json", str(tmp_path / "three.pcap")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["distinct_sources"] == len({f.mac for f in rows}) > 200
    devs = doc["devices"]
    per_phone = {}
    for f in rows:
        per_phone[f.ies.ids] = per_phone.get(f.ies.ids, 0) + 1  # the three models' element ids differ
    assert len(devs) == 3 and sorted(d["frames"] for d in devs.values()) == sorted(per_phone.values())
    assert main(["sniff", "--devices", str(tmp_path / "three.pcap")]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[0] == "t_s,mac,rssi_dbm,seq,channel,device"
    assert len({line.rsplit(",", 1)[1] for line in out.splitlines()[1:]}) == 3
    assert f"{len(rows)} probe requests from 3 devices ({len({f.mac for f in rows})} addresses)" in err


def test_a_stale_fcs_capture_says_so_and_no_fcs_check_keeps_it_also_as_pcap_source(tmp_path, capsys):
    rows = _randomising_capture(tmp_path / "anon.pcap", phones=("iphone-11",), t1_s=300.0, stale_fcs=True)
    spec = f"pcap:{tmp_path / 'anon.pcap'}"
    assert main(["sniff", spec]) == 0
    err = capsys.readouterr().err
    assert f"{len(rows)} of {len(rows)} frames failed the FCS check" in err and "--no-fcs-check" in err
    assert main(["sniff", "--no-fcs-check", "--json", spec]) == 0
    assert json.loads(capsys.readouterr().out)["probe_requests"] == len(rows)
    assert len(list(open_source(spec, verify_fcs=False))) == len(rows)  # what cosim search --no-fcs-check uses


def test_anonymised_without_devices_is_refused(tmp_path, capsys):
    assert main(["sniff", "--anonymised", str(tmp_path / "x.pcap")]) == 2
    assert "--anonymised goes with --devices" in capsys.readouterr().err


# ------------------------------------------------------------------ the closed loop
@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ident")
    sc = load_scenario(write(tmp, BASE.replace("RAND", "true"), "device.yaml"))
    return run_mission(sc, tmp / "run", full_logs=False, plots=False), tmp / "run"


def test_the_closed_loop_groups_randomised_addresses_into_the_phones(loop):
    summary, folder = loop
    a = summary["association"]
    assert a["identity"] == "device" and a["addresses"] > 50
    assert a["devices_found"] == 2 and a["pairwise_precision"] == 1.0 and min(a["largest_group_share"]) >= 0.95
    with open(folder / "packets.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t_s", "mac", "rssi_dbm", "seq", "channel", "east_m", "north_m", "up_m", "device"]
    keys = {d["device_key"] for d in summary["devices"]}
    assert {r["device"] for r in rows} == keys and len({r["mac"] for r in rows}) == a["addresses"]
    assert all(d["n_measurements"] > 20 for d in summary["devices"])
    assert sum(d["n_frames"] for d in summary["devices"]) == summary["frames"]["kept"]
    # one address carries one or two frames: per-address tracking would see that many "devices"
    assert a["addresses"] > summary["frames"]["kept"] / 3
