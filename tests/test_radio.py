"""The channel: correlated shadowing, path loss, loss curve, sensitivity, empirical model."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.sim.radio.emitters import EmitterSpec, build_emitters
from cosim.sim.radio.channel import ChannelParams, EmpiricalChannel, LogDistanceChannel, decode_probability, path_loss_db
from cosim.sim.radio.shadowing import ShadowingField
from cosim.sim.radio.sniffer_sim import SimulatedSniffer
from cosim.sim.radio.survey import Lawnmower, run_survey

AREA = (1000.0, 1000.0)


def test_shadowing_same_place_same_value():
    ch = LogDistanceChannel(ChannelParams(), AREA, 2, np.random.default_rng(1))
    tx = np.array([[500.0, 500.0, 1.5]])
    rx = np.random.default_rng(2).uniform(0, 1000, (50, 3))
    a = ch.shadowing_db(0, tx, rx)
    b = ch.shadowing_db(0, tx, rx[::-1])[::-1]  # other order, other batch
    assert np.array_equal(a, b)
    assert not np.allclose(a, ch.shadowing_db(1, tx, rx))  # each device its own map
    # and the altitude does not matter (a map over the ground position)
    rx2 = rx.copy()
    rx2[:, 2] += 30
    assert np.array_equal(a, ch.shadowing_db(0, tx, rx2))


def _pair_correlation(fields, lag_m, rng, n=4000):
    vals = []
    for f in fields:
        x = rng.uniform(-2000, 2000, (n, 2))
        th = rng.uniform(0, 2 * np.pi, n)
        y = x + lag_m * np.stack((np.cos(th), np.sin(th)), axis=1)
        vals.append(np.mean(f(x) * f(y)))
    return float(np.mean(vals)) / fields[0].sigma_db ** 2


def test_shadowing_correlation_is_exponential_one_over_e_at_decorrelation_distance():
    rng = np.random.default_rng(11)
    fields = [ShadowingField(5.0, 50.0, g) for g in rng.spawn(20)]
    assert _pair_correlation(fields, 50.0, rng) == pytest.approx(np.exp(-1.0), abs=0.04)
    assert _pair_correlation(fields, 10.0, rng) == pytest.approx(np.exp(-0.2), abs=0.04)
    assert _pair_correlation(fields, 150.0, rng) == pytest.approx(np.exp(-3.0), abs=0.04)
    x = rng.uniform(0, 1000, (20000, 2))
    assert np.std(fields[0](x)) == pytest.approx(5.0, rel=0.08)


def test_path_loss_and_loss_curve():
    assert path_loss_db(np.array([1.0, 10.0, 100.0]), 2.2, 40.0) == pytest.approx([40.0, 62.0, 84.0])
    p = decode_probability(np.array([-90.0, -88.5, -87.0]), -90.0, 3.0)
    assert p == pytest.approx([0.1, 0.5, 0.9])


def test_heard_fraction_follows_the_loss_curve_and_nothing_below_sensitivity():
    params = ChannelParams(shadowing_sigma_db=0.0, fast_fading_sigma_db=0.0, exponent=2.0, loss_1m_db=40.0)
    ch = LogDistanceChannel(params, AREA, 1, np.random.default_rng(3))
    tx = np.zeros((1, 3))
    for target, frac in [(-89.0, None), (-87.0, 0.9), (-86.0, 0.97), (-95.0, 0.0)]:
        # EIRP 0: P = -40 - 20 log10 d  ->  d for the target power
        d = 10 ** ((-40.0 - target) / 20.0)
        rx = np.tile([d, 0.0, 0.0], (20000, 1))
        rssi, heard = ch.receive(0, tx, rx, 0.0)
        if frac is not None:
            assert heard.mean() == pytest.approx(frac, abs=0.02)
        assert np.all(rssi[heard] >= params.sensitivity_dbm)
    # with fading and shadowing, over a whole survey: no frame below sensitivity either
    ch2 = LogDistanceChannel(ChannelParams(), AREA, 1, np.random.default_rng(4))
    rx = np.random.default_rng(5).uniform(-500, 1500, (50000, 3))
    rx[:, 2] = 80.0
    rssi, heard = ch2.receive(0, np.array([[500.0, 500.0, 1.5]]), rx, 15.0)
    assert 0.05 < heard.mean() < 0.95
    assert rssi[heard].min() >= -90
    assert rssi.dtype.kind == "i"


def test_fast_fading_independent_per_frame_and_batch_invariant():
    ch_a = LogDistanceChannel(ChannelParams(), AREA, 1, np.random.default_rng(8))
    ch_b = LogDistanceChannel(ChannelParams(), AREA, 1, np.random.default_rng(8))
    tx = np.array([[0.0, 0.0, 1.5]])
    rx = np.tile([100.0, 0.0, 80.0], (1000, 1))
    r_all, h_all = ch_a.receive(0, tx, rx, 15.0)
    parts = [ch_b.receive(0, tx, rx[i : i + 77], 15.0) for i in range(0, 1000, 77)]
    assert np.array_equal(r_all, np.concatenate([p[0] for p in parts]))
    assert np.array_equal(h_all, np.concatenate([p[1] for p in parts]))
    assert np.std(r_all) == pytest.approx(2.0, abs=0.2)  # fast fading only: the place is fixed


def _paper_survey(params, eirp_dbm, seed=21, model="paper", dt_s=4.0):
    w = 2000.0
    spec = EmitterSpec(mac="02:00:00:00:00:01", position_en=(1000.0, 1000.0), eirp_dbm=eirp_dbm, probe_model=model, dt_s=dt_s, eps_s=dt_s / 2)
    rng = np.random.default_rng(seed)
    ems = build_emitters([spec], rng, (w, w))
    ch = LogDistanceChannel(params, (w, w), 1, rng)
    return run_survey(SimulatedSniffer(ems, ch), Lawnmower(w, w, 80.0, 50.0, 15.8))


def test_arrival_rate_falls_with_distance_and_frames_beyond_600_m_are_rare():
    # A phone (EIRP 12 dBm) on a channel with exponent 2.5 (measured UAV links: 2.0-3.0).
    params = ChannelParams(exponent=2.5)
    rec = _paper_survey(params, 12.0)
    d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
    edges = np.arange(0.0, 1000.0, 100.0)
    heard_frac = np.array([rec.heard[(d >= a) & (d < a + 100)].mean() for a in edges])
    assert heard_frac[0] > 0.9
    assert np.all(np.diff(heard_frac) < 0.05)  # falls with distance (within sampling noise)
    assert rec.heard[d >= 600].mean() < 0.1  # rare beyond ~600 m: under 1 transmission in 10 is heard
    assert rec.heard[d >= 900].mean() < 0.03
    # the paper's arrival rate 1/(t_{i+1} - t_i) of heard frames, against distance
    t, dh = rec.t_s[rec.heard], d[rec.heard]
    rate = 1.0 / np.diff(t)
    near, far = dh[:-1] < 250, (dh[:-1] >= 400) & (dh[:-1] < 600)
    assert np.median(rate[near]) > 1.5 * np.median(rate[far])


def test_default_channel_hears_far_frames(capsys):
    # REFERENCE.md defaults (n 2.2, L1m 40 dB) with a 15 dBm phone: frames beyond 600 m are NOT rare.
    rec = _paper_survey(ChannelParams(), 15.0)
    d = np.linalg.norm(rec.rx_enu - rec.tx_enu, axis=1)
    assert rec.heard[(d >= 600) & (d < 800)].mean() > 0.5


def _survey_rows(rng, n=4000):
    d = rng.uniform(0, 700, n)
    rssi = np.rint(-30 - 0.08 * d + rng.normal(0, 3, n))
    gap = np.where(d < 300, 1.0, 4.0)  # after a frame beyond 300 m the next comes 4x later
    t = np.concatenate(([0.0], np.cumsum(gap[:-1])))
    return {"distance_m": d, "rssi_dbm": rssi, "t_s": t}


def test_empirical_channel_draws_from_the_bin_and_loses_far_frames(tmp_path):
    rows = _survey_rows(np.random.default_rng(0))
    path = tmp_path / "survey.csv"
    with open(path, "w") as fh:
        fh.write("distance_m,rssi_dbm,t_s\n")
        for d, r, t in zip(rows["distance_m"], rows["rssi_dbm"], rows["t_s"]):
            fh.write(f"{d:.1f},{int(r)},{t:.1f}\n")
    ch = EmpiricalChannel(path, np.random.default_rng(1))
    assert ch.edges_m[1] == 30.0 and ch.n_bins == 20
    tx = np.zeros((1, 3))
    for dist in (45.0, 455.0):
        rx = np.tile([dist, 0.0, 0.0], (3000, 1))
        rssi, heard = ch.receive(0, tx, rx)
        b = int(dist // 30)
        in_bin = rows["rssi_dbm"][(rows["distance_m"] >= b * 30) & (rows["distance_m"] < b * 30 + 30)]
        assert set(np.unique(rssi[heard])) <= set(np.unique(in_bin))
        assert np.mean(rssi[heard]) == pytest.approx(np.mean(in_bin), abs=0.5)
    _, h_near = ch.receive(0, tx, np.tile([100.0, 0, 0], (4000, 1)))
    _, h_far = ch.receive(0, tx, np.tile([400.0, 0, 0], (4000, 1)))
    assert h_near.mean() > 0.85 and h_far.mean() == pytest.approx(0.25, abs=0.06)
    _, h_out = ch.receive(0, tx, np.tile([650.0, 0, 0], (100, 1)))
    assert not h_out.any()  # beyond the 600 m of the survey's bins


def test_empirical_survey_errors_name_file_and_line(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("distance_m,rssi_dbm\n" + "10,-50\n" * 30 + "12,loud\n")
    with pytest.raises(UserError, match=r"bad.csv, line 32: not a number"):
        EmpiricalChannel(p, np.random.default_rng(0))
    p.write_text("d,rssi\n1,2\n")
    with pytest.raises(UserError, match="needs a 'distance_m' column"):
        EmpiricalChannel(p, np.random.default_rng(0))
    with pytest.raises(UserError, match="survey CSV"):
        EmpiricalChannel(tmp_path / "missing.csv", np.random.default_rng(0))
    p.write_text("distance_m,rssi_dbm\n" + "900,-88\n" * 30)
    with pytest.raises(UserError, match="no rows within 0-600 m"):
        EmpiricalChannel(p, np.random.default_rng(0))


def test_channel_params_validation():
    with pytest.raises(UserError, match="channel.exponent"):
        ChannelParams(exponent=9.0)
    with pytest.raises(UserError, match="noise_floor_dbm"):
        ChannelParams(noise_floor_dbm=-80.0, sensitivity_dbm=-85.0)
