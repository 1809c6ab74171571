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
