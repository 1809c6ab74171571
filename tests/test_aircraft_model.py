"""The JSBSim model in aircraft/ebee loads with plain jsbsim from the repo root."""

import os
from pathlib import Path

import jsbsim
import pytest

REPO = Path(__file__).resolve().parents[1]
LB_KG = 0.45359237
FT_M = 0.3048


@pytest.fixture(scope="module")
def plain_fdm():
    jsbsim.FGJSBBase().debug_lvl = 0
    fdm = jsbsim.FGFDMExec(str(REPO), None)
    fdm.set_debug_level(0)
    assert fdm.load_model("ebee")
    return fdm


def test_plain_jsbsim_loads_ebee_with_its_mass_and_span(plain_fdm):
    assert 0.6 <= plain_fdm["inertia/weight-lbs"] * LB_KG <= 0.8
    assert 0.9 <= plain_fdm["metrics/bw-ft"] * FT_M <= 1.0
    assert plain_fdm["metrics/Sw-sqft"] * FT_M**2 == pytest.approx(0.25, rel=1e-3)


def test_model_has_brushless_motor_and_elevon_mixer(plain_fdm):
    # <brushless_dc_motor> ties current-amperes; the elevon system defines its outputs.
    assert plain_fdm.get_property_manager().hasNode("propulsion/engine/current-amperes")
    assert plain_fdm.get_property_manager().hasNode("fcs/elevator-sym-rad")
    assert plain_fdm.get_property_manager().hasNode("fcs/aileron-asym-rad")


def test_model_cites_the_x8_source():
    xml = (REPO / "aircraft" / "ebee" / "ebee.xml").read_text()
    assert "Gryte" in xml and "krisgry/x8" in xml
    assert "<output" not in xml  # no CSV output directive


def test_flying_the_plain_model_writes_nothing_in_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    jsbsim.FGJSBBase().debug_lvl = 0
    fdm = jsbsim.FGFDMExec(str(REPO), None)
    fdm.set_debug_level(0)
    assert fdm.load_model("ebee")
    fdm["ic/h-sl-ft"] = 300.0
    fdm["ic/vt-fps"] = 52.0
    fdm["fcs/throttle-cmd-norm"] = 0.6
    fdm.run_ic()
    for _ in range(240):
        fdm.run()
    assert fdm["propulsion/engine/propeller-rpm"] > 1000.0  # the propeller spun up
    assert os.listdir(tmp_path) == []


def test_cruise_initfile_with_trimmed_controls_holds_level_flight(plain_fdm):
    fdm = plain_fdm
    assert fdm.load_ic("cruise", True)
    fdm["fcs/elevator-cmd-norm"] = 0.177
    fdm["fcs/aileron-cmd-norm"] = 0.0165
    fdm["fcs/throttle-cmd-norm"] = 0.518
    fdm.run_ic()
    fdm.get_propulsion().init_running(-1)
    h0 = fdm["position/h-sl-ft"] * FT_M
    for _ in range(5 * 120):
        fdm.run()
    # The propeller spins up from rest, so the first second loses a little height.
    assert abs(fdm["position/h-sl-ft"] * FT_M - h0) < 3.0
    assert fdm["velocities/vt-fps"] * FT_M == pytest.approx(15.8, abs=1.0)


def test_jsbsim_command_line_flies_the_model_and_writes_nothing(tmp_path):
    import shutil
    import subprocess
    import sys

    exe = shutil.which("jsbsim") or str(Path(sys.executable).with_name("jsbsim"))
    if not Path(exe).exists():
        pytest.skip("the jsbsim command line program is not installed")
    out = subprocess.run([exe, f"--root={REPO}", "--aircraft=ebee", "--initfile=cruise", "--end=5",
                          "--property=fcs/throttle-cmd-norm=0.518"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Execution beginning" in out.stdout
    assert os.listdir(tmp_path) == []


def _ic_fdm(alpha_rad=0.0, p_radps=0.0, q_radps=0.0):
    """Fresh plain FDM at 15.8 m/s, 100 m, with the given alpha and body rates (controls neutral)."""
    jsbsim.FGJSBBase().debug_lvl = 0
    fdm = jsbsim.FGFDMExec(str(REPO), None)
    fdm.set_debug_level(0)
    assert fdm.load_model("ebee")
    fdm["ic/h-sl-ft"] = 100.0 / FT_M
    fdm["ic/vt-fps"] = 15.8 / FT_M
    fdm["ic/alpha-rad"] = alpha_rad
    fdm["ic/p-rad_sec"] = p_radps
    fdm["ic/q-rad_sec"] = q_radps
    fdm.run_ic()
    return fdm


def _qs(fdm):
    return fdm["aero/qbar-psf"] * fdm["metrics/Sw-sqft"]


def test_lift_curve_is_the_x8_one_below_the_stall_with_clmax_051():
    cl = {a: _ic_fdm(alpha_rad=a)["aero/force/lift_alpha"] / _qs(_ic_fdm(alpha_rad=a)) for a in (0.0, 0.05, 0.12, 0.2)}
    assert cl[0.0] == pytest.approx(0.0867, abs=1e-3)  # Gryte et al. CL0
    assert (cl[0.05] - cl[0.0]) / 0.05 == pytest.approx(4.02, rel=0.01)  # CL_alpha
    assert cl[0.12] == pytest.approx(0.51, abs=0.01)  # CLmax of the stall break
    assert cl[0.2] < cl[0.12]  # lift falls past the stall


def test_roll_and_pitch_damping_are_the_x8_derivatives():
    fdm = _ic_fdm(p_radps=1.0)
    b_ft, bi2vel = fdm["metrics/bw-ft"], fdm["aero/bi2vel"]
    clp = fdm["aero/moment/roll"] / (_qs(fdm) * b_ft) / (bi2vel * fdm["velocities/p-aero-rad_sec"])
    assert clp == pytest.approx(-0.404, rel=0.02)
    fdm = _ic_fdm(q_radps=1.0)
    c_ft, ci2vel = fdm["metrics/cbarw-ft"], fdm["aero/ci2vel"]
    m0 = 0.0227 - 0.463 * fdm["aero/alpha-rad"]  # static part at this alpha, neutral elevons
    cmq = (fdm["aero/moment/pitch"] / (_qs(fdm) * c_ft) - m0) / (ci2vel * fdm["velocities/q-aero-rad_sec"])
    assert cmq == pytest.approx(-1.3012, rel=0.02)
