"""Emitters: probe schedules (paper, Android, iOS), MAC randomisation, walks, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.sim.radio.emitters import Emitter, EmitterSpec, build_emitters

AREA = (1000.0, 1000.0)


def make(seed=3, **kw) -> Emitter:
    spec = EmitterSpec(mac="02:00:00:00:00:01", **kw)
    return Emitter(spec, np.random.default_rng(seed), AREA)


def test_paper_intervals_uniform_in_dt_pm_eps():
    tx = make(probe_model="paper", dt_s=20.0, eps_s=5.0).transmissions(0.0, 20000.0)
    dt = np.diff(tx.t_s)
    assert dt.min() >= 15.0 and dt.max() <= 25.0
    assert abs(dt.mean() - 20.0) < 0.2
    assert abs(dt.std() - 10.0 / np.sqrt(12.0)) < 0.15  # std of U(15, 25)
    assert np.all(np.diff(tx.seq) % 4096 == 1)  # one frame per transmission, counter +1


def test_window_slicing_does_not_change_the_schedule():
    a = make(probe_model="android")
    whole = a.transmissions(0.0, 3000.0)
    b = make(probe_model="android")
    parts = [b.transmissions(t, t + 137.0) for t in np.arange(0.0, 3000.0, 137.0)]
    t = np.concatenate([p.t_s for p in parts])
    seq = np.concatenate([p.seq for p in parts])
    keep = t < 3000.0
    assert np.array_equal(t[keep], whole.t_s) and np.array_equal(seq[keep], whole.seq)
    assert np.all(np.diff(whole.t_s) > 0)
    assert np.all((whole.t_s >= 0) & (whole.t_s < 3000.0))


def test_same_seed_same_schedule_other_seed_other():
    a, b, c = make(seed=1, probe_model="ios"), make(seed=1, probe_model="ios"), make(seed=2, probe_model="ios")
    ta, tb, tc = (e.transmissions(0, 1000).t_s for e in (a, b, c))
    assert np.array_equal(ta, tb) and not np.array_equal(ta[:5], tc[:5])


def _scans(t, gap_s=0.5):
    """Split frame times into scans (bursts separated by more than gap_s)."""
    starts = np.concatenate(([0], np.flatnonzero(np.diff(t) > gap_s) + 1))
    return starts


def test_android_bursts_intervals_and_back_off():
    tx = make(probe_model="android").transmissions(0.0, 40000.0)
    starts = _scans(tx.t_s)
    sizes = np.diff(np.concatenate((starts, [tx.t_s.size])))
    assert set(np.unique(sizes)) <= {1, 2, 3} and len(set(sizes)) == 3
    # frames of one burst are tens of ms apart
    within = np.diff(tx.t_s)[np.diff(tx.t_s) <= 0.5]
    assert within.min() >= 0.005 and within.max() <= 0.030 + 1e-9
    gaps = np.diff(tx.t_s[starts])
    on = (gaps >= 15.0) & (gaps <= 20.0)
    assert on.mean() > 0.3  # screen on: every 15-20 s
    assert gaps.max() <= 160 * 1.1 + 1e-9 and (gaps > 140).sum() > 10  # back-off reaches 160 s
    # sequence numbers jump over the other channels' probes between scans
    seq_jump = (tx.seq[starts[1:]] - tx.seq[starts[1:] - 1]) % 4096
    assert seq_jump.min() >= 13


def test_ios_intervals_peak_at_30_and_45_s():
    tx = make(probe_model="ios").transmissions(0.0, 100000.0)
    gaps = np.diff(tx.t_s[_scans(tx.t_s)])
    assert (gaps < 60).mean() > 0.8
    near30 = np.mean(np.abs(gaps - 30) < 4)
    near45 = np.mean(np.abs(gaps - 45) < 4)
    elsewhere = np.mean((np.abs(gaps - 37.5) < 2))  # the valley between the peaks
    assert near30 > 0.3 and near45 > 0.15 and elsewhere < near45 / 2


def test_mac_randomisation_per_scan_with_continuing_sequence_numbers():
    tx = make(probe_model="android", mac_randomisation=True, phone=None).transmissions(0.0, 3000.0)
    starts = _scans(tx.t_s)
    for s, e in zip(starts, np.concatenate((starts[1:], [tx.t_s.size]))):
        assert len(set(tx.mac[s:e])) == 1  # one address per scan
    macs = list(dict.fromkeys(tx.mac[starts]))
    assert len(macs) == len(starts)  # a fresh one every scan
    first = np.array([int(m[:2], 16) for m in macs])
    assert np.all(first & 0x02) and not np.any(first & 0x01)  # locally administered, unicast
    assert "02:00:00:00:00:01" not in macs
    assert np.all((np.diff(tx.seq) % 4096) >= 1) and np.all((np.diff(tx.seq) % 4096) <= 40)  # the counter links them


def test_static_and_random_positions():
    e = make(position_en=(120.0, 340.0))
    p = e.position_at(np.array([0.0, 500.0, 9999.0]))
    assert p.shape == (3, 3) and np.allclose(p, [[120.0, 340.0, 1.5]] * 3)
    r1, r2 = make(seed=7), make(seed=7)
    assert r1.home_en == r2.home_en and 0 <= r1.home_en[0] <= 1000 and 0 <= r1.home_en[1] <= 1000
    homes = np.array([Emitter(EmitterSpec(mac="02:00:00:00:00:01"), g, AREA).home_en for g in np.random.default_rng(0).spawn(400)])
    assert abs(homes.mean() - 500) < 30 and homes.min() >= 0 and homes.max() <= 1000


def test_walk_speed_and_area():
    e = make(position_en=(500.0, 500.0), walk_speed_mps=1.4)
    t = np.arange(0.0, 3600.0, 1.0)
    p = e.position_at(t)
    step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    assert step.max() <= 1.4 + 1e-9 and step.mean() > 1.3  # walks at its speed (slower only at waypoints)
    assert p[:, :2].min() >= 0 and p[:, :2].max() <= 1000
    assert np.allclose(e.position_at(np.array([1234.5])), make(position_en=(500.0, 500.0), walk_speed_mps=1.4).position_at(np.array([1234.5])))


def test_build_emitters_gives_independent_streams():
    specs = [EmitterSpec(mac=f"02:00:00:00:00:0{i}") for i in range(3)]
    ems = build_emitters(specs, np.random.default_rng(5), AREA)
    firsts = [em.transmissions(0, 100).t_s[0] for em in ems]
    assert len(set(firsts)) == 3


@pytest.mark.parametrize("kw, msg", [
    ({"mac": "AA:BB"}, "mac must look like"),
    ({"probe_model": "nokia"}, "probe_model must be one of"),
    ({"dt_s": 10.0, "eps_s": 12.0}, "0 <= eps_s < dt_s"),
    ({"eirp_dbm": 50.0}, "eirp_dbm"),
    ({"walk_speed_mps": 9.0}, "walk_speed_mps"),
    ({"channel": 40}, "channel"),
])
def test_bad_specs_are_user_errors(kw, msg):
    args = {"mac": "02:00:00:00:00:01", **kw}
    with pytest.raises(UserError, match=msg):
        EmitterSpec(**args)


# ------------------------------------------------------------------ phone models (issue 14)
def _address_changes(tx):
    return np.flatnonzero(tx.mac[1:] != tx.mac[:-1]) + 1


@pytest.mark.parametrize("phone, jump_small", [("iphone-11", False), ("galaxy-s21", False), ("iphone-7", True)])
def test_the_counter_restarts_or_goes_on_at_an_address_change_as_the_model_does(phone, jump_small):
    os_model = "ios" if phone.startswith("iphone") else "android"
    tx = make(probe_model=os_model, mac_randomisation=True, phone=phone).transmissions(0.0, 20000.0)
    at = _address_changes(tx)
    assert len(at) > 100
    jumps = (tx.seq[at] - tx.seq[at - 1]) % 4096
    if jump_small:
        assert np.all(jumps <= 40)  # iOS 15: the counter links the addresses
    else:
        assert np.mean(jumps > 64) > 0.9 and abs(np.median(jumps) - 2048) < 400  # iOS 16 / Android 13: random restart
    inside = np.setdiff1d(np.arange(1, tx.seq.size), at)
    assert np.all((tx.seq[inside] - tx.seq[inside - 1]) % 4096 <= 40)  # within an address it counts on


def test_an_older_android_keeps_an_address_for_minutes():
    tx = make(probe_model="android", mac_randomisation=True, phone="galaxy-s9").transmissions(0.0, 20000.0)
    at = np.concatenate(([0], _address_changes(tx), [tx.t_s.size]))
    lifetimes = tx.t_s[at[1:] - 1] - tx.t_s[at[:-1]]
    assert 100 < np.median(lifetimes) < 600 and np.all(lifetimes < 700)
    assert len(set(tx.mac)) == len(at) - 1  # an address never comes back


def test_randomisation_does_not_move_the_schedule_and_draws_the_phone_from_the_seed():
    on = make(probe_model="ios", mac_randomisation=True).transmissions(0.0, 5000.0)
    off = make(probe_model="ios").transmissions(0.0, 5000.0)
    assert np.array_equal(on.t_s, off.t_s)  # paired: on and off differ in addresses only
    assert set(off.mac) == {"02:00:00:00:00:01"} and len(set(on.mac)) > 50
    phones = {make(seed=s, probe_model="ios").phone.model.name for s in range(30)}
    assert phones == {"iphone-11", "iphone-7"}
    assert make(seed=5, probe_model="android").phone == make(seed=5, probe_model="android").phone
    assert make(probe_model="paper").phone is None  # the paper's abstract phone has no elements


def test_directed_probes_carry_the_saved_networks_after_the_wildcard_one():
    found = None
    for seed in range(40):
        e = make(seed=seed, probe_model="android", phone="find-x3", mac_randomisation=True)
        if e.phone.directed:
            found = e
            break
    assert found is not None
    tx = found.transmissions(0.0, 3000.0)
    ies = [found.phone.ies[k] for k in tx.ies_idx]
    starts = np.flatnonzero(np.diff(tx.t_s, prepend=-1.0) > 1.0)
    assert all(not ies[i].ssids for i in starts)  # each scan opens with the wildcard probe
    saved = {s for x in ies for s in x.ssids}
    assert 1 <= len(saved) <= 3 and {x.fingerprint for x in ies} == {found.phone.ies[0].fingerprint}


def test_an_unknown_phone_is_refused():
    with pytest.raises(UserError, match="phone must be one of"):
        make(probe_model="ios", phone="nokia-3310")
