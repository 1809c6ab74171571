"""Channel fitting: truncated MLE path loss, variogram, and recovery from a long simulated survey."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.onboard.radio.channel_fit import empirical_variogram, exponential_variogram, fit_channel, fit_path_loss, fit_variogram, load_survey_frames
from cosim.errors import UserError
from cosim.sim.radio.emitters import EmitterSpec, build_emitters
from cosim.sim.radio.channel import ChannelParams, LogDistanceChannel
from cosim.sim.radio.sniffer_sim import SimulatedSniffer
from cosim.sim.radio.survey import Lawnmower, run_survey, write_survey_csv

ROOT = Path(__file__).resolve().parents[1]


def test_truncated_mle_removes_the_bias_of_heard_only_frames():
    rng = np.random.default_rng(0)
    d = rng.uniform(75, 2500, 40000)
    y = np.rint(-40 - 22 * np.log10(d) + rng.normal(0, 5.4, d.size))
    t = -105.0
    a, n, s = fit_path_loss(y, d, t)
    assert n == pytest.approx(2.2, abs=0.06) and -a == pytest.approx(40.0, abs=1.5) and s == pytest.approx(5.4, abs=0.1)
    keep = y >= t
    x = 10 * np.log10(d[keep])
    ols_n = -np.polyfit(x, y[keep], 1)[0]
    assert ols_n < 2.0  # what ignoring the truncation would give


def test_variogram_fit_recovers_nugget_sill_and_range():
    lag = np.linspace(1, 400, 80)
    gam = exponential_variogram(lag, 4.0, 25.0, 50.0)
    c0, c1, r = fit_variogram(lag, gam, np.full(lag.size, 1000.0), 400.0)
    assert (c0, c1, r) == pytest.approx((4.0, 25.0, 50.0), rel=1e-3)


def test_empirical_variogram_of_white_noise_is_flat():
    rng = np.random.default_rng(1)
    en = rng.uniform(0, 500, (1500, 2))
    lag, gam, cnt = empirical_variogram(rng.normal(0, 2.0, 1500), en, np.zeros(1500, int), 20.0, 200.0)
    assert np.allclose(gam, 4.0, rtol=0.15) and cnt.sum() > 1e5


TRUE = ChannelParams(exponent=2.2, loss_1m_db=40.0, shadowing_sigma_db=5.0, decorrelation_m=50.0, fast_fading_sigma_db=2.0)


def long_survey(seed=1):
    """25 survey devices (20 dBm, a scan of 3 frames every 2 +- 1 s) on a 5 x 5 grid over
    2 x 2 km, a lawnmower at 75 m with 20 m line spacing (3.6 h of survey)."""
    w = 2000.0
    g = np.arange(5) * w / 5 + w / 10
    specs = [EmitterSpec(mac=f"02:00:00:00:00:{i:02x}", position_en=(x, y), eirp_dbm=20.0, probe_model="paper",
                         dt_s=2.0, eps_s=1.0, frames_per_scan=3) for i, (x, y) in enumerate((a, b) for a in g for b in g)]
    rng = np.random.default_rng(seed)
    ems = build_emitters(specs, rng, (w, w))
    ch = LogDistanceChannel(TRUE, (w, w), len(ems), rng)
    return run_survey(SimulatedSniffer(ems, ch), Lawnmower(w, w, 75.0, 20.0, 15.8)), ems


def test_fit_of_a_long_simulated_survey_recovers_the_channel():
    rec, _ = long_survey()
    h = rec.heard
    fit = fit_channel(rec.rssi_dbm[h], rec.rx_enu[h], rec.tx_enu[h], 20.0, rec.device[h], TRUE.sensitivity_dbm, TRUE.loss_curve_width_db)
    assert fit.exponent == pytest.approx(2.2, abs=0.1)
    assert fit.loss_1m_db == pytest.approx(40.0, abs=3.0)
    assert fit.shadowing_sigma_db == pytest.approx(5.0, abs=0.5)
    assert fit.decorrelation_m == pytest.approx(50.0, rel=0.3)
    assert fit.fast_fading_sigma_db == pytest.approx(2.0, abs=0.5)
    assert fit.total_sigma_db == pytest.approx(np.sqrt(25 + 4 + 1 / 12), abs=0.3)


def test_fit_channel_tool_reads_a_survey_csv(tmp_path):
    w = 1000.0
    specs = [EmitterSpec(mac=f"02:00:00:00:00:0{i}", position_en=p, eirp_dbm=18.0, dt_s=2.0, eps_s=1.0, frames_per_scan=3)
             for i, p in enumerate([(250.0, 250.0), (750.0, 750.0), (250.0, 750.0), (750.0, 250.0)])]
    rng = np.random.default_rng(2)
    ems = build_emitters(specs, rng, (w, w))
    rec = run_survey(SimulatedSniffer(ems, LogDistanceChannel(TRUE, (w, w), 4, rng)), Lawnmower(w, w, 75.0, 25.0, 15.8))
    csv_path = tmp_path / "survey.csv"
    n = write_survey_csv(csv_path, rec, [18.0] * 4)
    data = load_survey_frames(csv_path)
    assert data["rssi_dbm"].size == n and set(np.unique(data["device"])) == {0, 1, 2, 3}
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "fit_channel.py"), str(csv_path)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    import json

    doc = json.loads(out.stdout)
    assert 1.8 < doc["exponent"] < 2.6 and 3.0 < doc["shadowing_sigma_db"] < 7.0
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,rssi_dbm\n1,-50\n")
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "fit_channel.py"), str(bad)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 2 and "needs a 'east_m' column" in out.stderr and "Traceback" not in out.stderr


def test_load_survey_frames_errors(tmp_path):
    p = tmp_path / "f.csv"
    p.write_text("rssi_dbm,east_m,north_m,up_m,device_east_m,device_north_m\n-50,1,2,3,4,5\n")
    with pytest.raises(UserError, match="eirp_dbm"):
        load_survey_frames(p)
    assert load_survey_frames(p, default_eirp_dbm=15.0)["eirp_dbm"][0] == 15.0
    p.write_text("rssi_dbm,east_m,north_m,up_m,device_east_m,device_north_m,eirp_dbm\n-50,1,x,3,4,5,15\n")
    with pytest.raises(UserError, match="line 2"):
        load_survey_frames(p)


def test_channel_report_draws_the_figures_and_prints_the_fit(tmp_path):
    import json

    scenario = ROOT / "scenarios" / "paper-single.yaml"
    if not scenario.exists():
        pytest.skip("no shipped scenario")
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "channel_report.py"), str(scenario), "--out", str(tmp_path), "--seeds", "3"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert {Path(f).name for f in doc["figures"]} == {"fig2_rssi_map.png", "fig3_rssi_vs_distance.png", "fig4_arrival_rate.png"}
    assert all((tmp_path / Path(f).name).stat().st_size > 10_000 for f in doc["figures"])
    assert doc["heard"] > 0 and 1.5 < doc["fitted_channel"]["exponent"] < 3.5
    assert (tmp_path / "survey.csv").exists()
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "channel_report.py"), str(tmp_path / "none.yaml")], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
