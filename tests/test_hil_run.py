"""`cosim hil`'s run folder and command line, end to end with a peer playing ArduPilot SITL over
real UDP: segments across an autopilot restart, SIGTERM, the first-packet wait, --speed."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from cosim.app.cli import main as cosim_main
from tests.test_ardupilot_json import SitlPeer, _free_udp_port

REPO = Path(__file__).resolve().parents[1]
SCENARIO = str(REPO / "scenarios" / "paper-single.yaml")
RATE = 400
PWM = [1500, 1500, 1550] + [1500] * 13


def first_contact(sitl: SitlPeer, tries: int = 300) -> dict:
    """Frame 0, resent as SITL does until the bridge is up (bounded: tries x 0.1 s)."""
    sitl.sock.settimeout(0.1)
    try:
        for _ in range(tries):
            try:
                return sitl.exchange(0, PWM)[0]
            except socket.timeout:
                continue
    finally:
        sitl.sock.settimeout(3.0)
    raise AssertionError("the bridge never answered")


def _track(out: Path) -> list[dict]:
    lines = (out / "track.csv").read_text().splitlines()
    head = lines[0].split(",")
    return [dict(zip(head, map(float, line.split(",")))) for line in lines[1:]]


def test_an_autopilot_restart_starts_a_segment_and_the_track_goes_on_from_the_new_clock(tmp_path):
    port = _free_udp_port()
    out = tmp_path / "run"
    rc: list[int] = []
    argv = ["hil", "ardupilot", SCENARIO, "--set", "wind.turbulence=none", "--airborne", "--port", str(port),
            "--timeout", "1.0", "--out", str(out)]
    thread = threading.Thread(target=lambda: rc.append(cosim_main(argv)), daemon=True)
    thread.start()
    sitl = SitlPeer(port)
    first = first_contact(sitl)
    for k in range(1, RATE):  # 1 s of flight ...
        sitl.exchange(k, PWM)
    again = sitl.exchange(0, PWM)[0]  # ... then SITL restarts: frame_count back to 0
    for k in range(1, RATE // 2):  # 0.5 s more, then it stops for good
        sitl.exchange(k, PWM)
    thread.join(timeout=30.0)
    sitl.close()
    assert rc == [2] and again["timestamp"] == first["timestamp"]
    summary = json.loads((out / "summary.json").read_text())
    segs = summary["segments"]
    assert [s["segment"] for s in segs] == [0, 1] and summary["resets"] == 1
    assert [s["sim_time_s"] for s in segs] == pytest.approx([1.0, 0.5])
    assert [s["frames"] for s in segs] == [RATE, RATE // 2] and summary["bridge"]["frames"] == 3 * RATE // 2
    assert segs[0]["ended"] == "autopilot restarted" and segs[1]["ended"] == "error" == summary["ended"]
    # honest totals: both runs' time, energy and distance; the pack left is the one flying now
    assert summary["sim_time_s"] == pytest.approx(1.5)
    assert summary["energy"]["used_wh"] == pytest.approx(segs[0]["energy_wh"] + segs[1]["energy_wh"], abs=2e-4)
    assert segs[0]["energy_wh"] > segs[1]["energy_wh"] > 0
    assert summary["energy"]["remaining_pct"] == segs[1]["remaining_pct"]
    assert summary["flight"]["distance_m"] == pytest.approx(segs[0]["distance_m"] + segs[1]["distance_m"], abs=0.2)
    assert segs[1]["distance_m"] == pytest.approx(0.5 * segs[0]["distance_m"], rel=0.1)  # half as long a flight
    assert summary["launched"] and all(s["launched"] for s in segs)
    # track.csv: one file, rows at 10 Hz from each clock, the segment column telling the runs apart
    rows = _track(out)
    t0 = [r["t_s"] for r in rows if r["segment"] == 0]
    t1 = [r["t_s"] for r in rows if r["segment"] == 1]
    assert t0 == pytest.approx([1 / RATE] + [k / 10 for k in range(1, 11)], abs=1e-4)
    assert t1 == pytest.approx([1 / RATE] + [k / 10 for k in range(1, 6)], abs=1e-4)
    assert [s["track_rows"] for s in segs] == [len(t0), len(t1)]
    assert rows[len(t0)]["east_m"] == pytest.approx(rows[0]["east_m"], abs=0.1)  # back at the start


def test_no_sitl_waits_for_the_connect_timeout_and_names_the_serial0_wait(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cosim_main(["hil", "ardupilot", SCENARIO, "--airborne", "--port", str(_free_udp_port()),
                     "--connect-timeout", "0.3", "--timeout", "60", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "within 0.3 s (--connect-timeout)" in err and "--serial0 tcp:0" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "error" and summary["segments"][0]["frames"] == 0


def test_sigterm_writes_the_run_folder_as_ctrl_c_does(tmp_path):
    port = _free_udp_port()
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "hil", "ardupilot", SCENARIO, "--set",
                             "wind.turbulence=none", "--airborne", "--port", str(port), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sitl = SitlPeer(port)
    try:
        first_contact(sitl)
        for k in range(1, RATE // 2 + 1):  # 0.5 s, and one frame whose answer says the 0.5 s row is logged
            sitl.exchange(k, PWM)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        sitl.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM
    assert "terminated (SIGTERM); logs written so far are kept" in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "terminated" and summary["bridge"]["frames"] == RATE // 2 + 1
    assert summary["sim_time_s"] == pytest.approx(0.5 + 1 / RATE, abs=1e-3)
    assert len(_track(out)) == 6  # t = 1/400, 0.1 .. 0.5


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_bad_speed_is_one_clear_error(value, tmp_path, capsys):
    for fw in ("ardupilot", "px4"):
        rc = cosim_main(["hil", fw, SCENARIO, f"--speed={value}", "--out", str(tmp_path / "run")])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "--speed" in err and "positive" in err
    assert not (tmp_path / "run").exists()


def test_speed_with_a_hitl_board_is_refused(tmp_path, capsys):
    rc = cosim_main(["hil", "px4", SCENARIO, "--serial", "/dev/ttyACM0", "--speed", "1", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--speed" in err and "real time" in err


def test_sigterm_while_the_mission_starts_still_writes_the_summary(tmp_path, monkeypatch, capsys):
    import cosim.app.hil_mission as hil_mission
    from cosim.app.hil import Terminated

    def terminated_while_connecting(*args, **kwargs):
        raise Terminated()  # what sigterm_as_interrupt raises in the main thread

    monkeypatch.setattr(hil_mission, "start_mission", terminated_while_connecting)
    out = tmp_path / "run"
    rc = cosim_main(["hil", "ardupilot", SCENARIO, "--airborne", "--mission", "--port", str(_free_udp_port()),
                     "--out", str(out)])
    assert rc == 128 + signal.SIGTERM
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "terminated" and summary["bridge"]["frames"] == 0


@pytest.mark.parametrize("firmware, extra, link_timeout_s", [("px4", ["--connect-timeout", "77"], 77.0),
                                                             ("ardupilot", [], None)])
def test_px4_sitl_mission_waits_out_a_restart_as_long_as_the_bridge(tmp_path, monkeypatch, firmware, extra,
                                                                      link_timeout_s):
    # A PX4 SITL restart silences the mission's UDP link while the bridge waits --connect-timeout for
    # the new PX4: the mission is given the same wait before it calls the link lost.
    import cosim.app.hil_mission as hil_mission
    from cosim.app.hil import Terminated

    seen = {}

    def capture(*args, **kwargs):
        seen.update(kwargs)
        raise Terminated()

    monkeypatch.setattr(hil_mission, "start_mission", capture)
    port = _free_udp_port()
    rc = cosim_main(["hil", firmware, SCENARIO, "--airborne", "--mission", "--port", str(port), *extra,
                     "--out", str(tmp_path / "run")])
    assert rc == 128 + signal.SIGTERM and seen["link_timeout_s"] == link_timeout_s
