"""tools/hil_check.py: its checks on small synthetic run folders (summary.json, track.csv, a
flight.tlog written with pymavlink), a pass and a fail for each; its bad-input exits; and one
end-to-end flight each against real ArduPlane and PX4 SITL builds, skipped unless COSIM_ARDUPILOT /
COSIM_PX4 names one."""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
import struct
import subprocess
import types
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("hil_check", REPO / "tools" / "hil_check.py")
hc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hc)

DP = mav2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
ARMED = mav2.MAV_MODE_FLAG_SAFETY_ARMED | mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
AUTO = 10  # ArduPlane custom mode

SUMMARY = {
    "scenario": "paper-single", "firmware": "ardupilot", "ended": "duration", "error": None, "launched": True,
    "launches": 1, "resets": 0,
    "mission": {"connect": "tcp:127.0.0.1:5760", "error": None, "terminated": "budget", "phase": "done",
                "vehicle_time_s": 100.2, "clock_offset_s": 0.2, "mission_start_vehicle_s": 10.0,
                "airspeed_command": "accepted", "rejection": None, "reuploads": 0,
                "energy": {"used_wh": 3.4, "remaining_wh": 20.6, "source": "scenario battery", "capacity_wh": 24.0},
                "telemetry_impossible": {}, "failures": []},
}


def write_tlog(path: Path, n: int = 40, airspeed=15.8, dp_health=True, wind=True, mission_ack=0, arm_at=5):
    """A tlog as MAVProxy/cosim write it: 8-byte big-endian microseconds, then the MAVLink packet."""
    path.parent.mkdir(parents=True, exist_ok=True)
    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    with path.open("wb") as f:
        def put(msg, t_us):
            f.write(struct.pack(">Q", t_us) + msg.pack(mav))
        t = 1_700_000_000_000_000
        put(mav2.MAVLink_mission_ack_message(255, 190, mission_ack, 0), t)
        for i in range(n):
            t += 1_000_000
            armed = i >= arm_at
            put(mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_FIXED_WING, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                               ARMED if armed else mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO,
                                               mav2.MAV_STATE_ACTIVE, 3), t)
            a = airspeed(i) if callable(airspeed) else airspeed
            put(mav2.MAVLink_vfr_hud_message(a, a, 90, 55, 480.0, 0.0), t)
            health = DP if (dp_health(i) if callable(dp_health) else dp_health) else 0
            put(mav2.MAVLink_sys_status_message(DP, DP, health, 200, 12000, 300, 90, 0, 0, 0, 0, 0, 0), t)
            if wind:
                put(mav2.MAVLink_wind_message(250.0, 4.0, 0.0), t)


def write_track(path: Path, radius=64.0, t_end=200.0, t_loiter=100.0, top=82.0, points=None):
    """track.csv: a climb and straight legs, then (from t_loiter) a circle of `radius` at 16 m/s."""
    cols = ["t_s", "east_m", "north_m", "up_m", "airspeed_mps", "segment"]
    rows = []
    for t in np.arange(0.0, t_end, 0.1):
        if points is not None:
            e, n = points(t)
        elif t < t_loiter:
            e, n = 16.0 * t, 1000.0
        else:
            a = 16.0 / radius * (t - t_loiter)
            e, n = radius * math.cos(a), 1000.0 + radius * math.sin(a)
        rows.append((t, e, n, min(top, 2.0 + 3.0 * t), 16.0, 0))
    with path.open("w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(f"{v:.4f}" for v in r[:-1]) + f",{r[-1]}\n")


def make_run(tmp_path: Path, summary=None, **tlog_kw) -> Path:
    (tmp_path / "summary.json").write_text(json.dumps(summary or SUMMARY))
    write_track(tmp_path / "track.csv")
    write_tlog(tmp_path / "mission" / "flight.tlog", **tlog_kw)
    return tmp_path


def with_mission(**changes):
    s = copy.deepcopy(SUMMARY)
    s["mission"].update(changes)
    return s


# ----------------------------------------------------------------------------- the tlog reader

def test_read_tlog_sees_arming_airspeed_health_wind_and_the_mission_ack(tmp_path):
    write_tlog(tmp_path / "f.tlog", n=10, arm_at=4)
    t = hc.read_tlog(tmp_path / "f.tlog")
    assert t["counts"]["VFR_HUD"] == 10 and t["counts"]["WIND"] == 10 and t["mission_acks"] == [0]
    assert t["armed"] and [a for a, _ in t["vfr"]] == [False] * 4 + [True] * 6
    assert all(h & DP for *_, h in t["sys_status"])


# ----------------------------------------------------------------------------- one pass and one fail per check

def test_mission_accepted(tmp_path):
    tl = make_run(tmp_path) / "mission" / "flight.tlog"
    assert hc.check_mission_accepted(SUMMARY, hc.read_tlog(tl))["pass"]
    c = hc.check_mission_accepted(with_mission(terminated="mission_refused", failures=["NO_SPACE after 10 tries"]),
                                  None)
    assert not c["pass"] and "mission_refused" in c["detail"] and "NO_SPACE" in c["detail"]
    assert not hc.check_mission_accepted({"launched": True}, None)["pass"]  # no --mission
    assert not hc.check_mission_accepted(with_mission(mission_start_vehicle_s=None, terminated="stopped"), None)["pass"]


def test_mission_accepted_fails_without_an_accepting_mission_ack(tmp_path):
    write_tlog(tmp_path / "f.tlog", mission_ack=mav2.MAV_MISSION_NO_SPACE)
    c = hc.check_mission_accepted(SUMMARY, hc.read_tlog(tmp_path / "f.tlog"))
    assert not c["pass"] and "MISSION_ACK" in c["detail"]


def test_took_off(tmp_path):
    write_track(tmp_path / "t.csv")
    track = hc.read_track(tmp_path / "t.csv")
    assert hc.check_took_off(SUMMARY, track, 80.0)["pass"]
    c = hc.check_took_off(dict(SUMMARY, launched=False), track, 80.0)
    assert not c["pass"] and "never launched" in c["detail"]
    write_track(tmp_path / "low.csv", top=40.0)
    c = hc.check_took_off(SUMMARY, hc.read_track(tmp_path / "low.csv"), 80.0)
    assert not c["pass"] and "40.0 m" in c["detail"]


def test_airspeed_valid_whole_flight(tmp_path):
    write_tlog(tmp_path / "ok.tlog")
    assert hc.check_airspeed_valid(hc.read_tlog(tmp_path / "ok.tlog"))["pass"]
    # a NaN before arming does not count; one after does
    write_tlog(tmp_path / "nan_before.tlog", airspeed=lambda i: float("nan") if i == 1 else 15.8)
    assert hc.check_airspeed_valid(hc.read_tlog(tmp_path / "nan_before.tlog"))["pass"]
    write_tlog(tmp_path / "nan.tlog", airspeed=lambda i: float("nan") if i == 20 else 15.8)
    c = hc.check_airspeed_valid(hc.read_tlog(tmp_path / "nan.tlog"))
    assert not c["pass"] and "not finite" in c["detail"]
    write_tlog(tmp_path / "sick.tlog", dp_health=lambda i: i != 30)
    c = hc.check_airspeed_valid(hc.read_tlog(tmp_path / "sick.tlog"))
    assert not c["pass"] and "unhealthy in 1" in c["detail"]
    write_tlog(tmp_path / "never.tlog", arm_at=10_000)
    assert not hc.check_airspeed_valid(hc.read_tlog(tmp_path / "never.tlog"))["pass"]
    assert not hc.check_airspeed_valid(None)["pass"]


def test_loiter_radius(tmp_path):
    write_track(tmp_path / "ok.csv", radius=64.6)
    c = hc.check_loiter_radius(SUMMARY, hc.read_track(tmp_path / "ok.csv"), 60.0)
    assert c["pass"], c
    assert "fitted R 64.6 m" in c["detail"]
    write_track(tmp_path / "wide.csv", radius=75.0)  # +25 %
    c = hc.check_loiter_radius(SUMMARY, hc.read_track(tmp_path / "wide.csv"), 60.0)
    assert not c["pass"] and "fitted R 75.0 m" in c["detail"]
    # flying straight on after the mission: no circle
    write_track(tmp_path / "line.csv", points=lambda t: (16.0 * t, 1000.0))
    c = hc.check_loiter_radius(SUMMARY, hc.read_track(tmp_path / "line.csv"), 60.0)
    assert not c["pass"] and "not a loiter" in c["detail"]
    # the run ended too soon after the mission
    write_track(tmp_path / "short.csv", t_end=120.0)
    c = hc.check_loiter_radius(SUMMARY, hc.read_track(tmp_path / "short.csv"), 60.0)
    assert not c["pass"] and "--duration" in c["detail"]
    c = hc.check_loiter_radius(with_mission(terminated="stopped", phase="scan"), hc.read_track(tmp_path / "ok.csv"),
                               60.0)
    assert not c["pass"] and "no RTL loiter" in c["detail"]


def test_fit_circle_recovers_centre_and_radius():
    a = np.linspace(0, 2 * math.pi, 50)
    cx, cy, r = hc.fit_circle(10 + 60 * np.cos(a), -5 + 60 * np.sin(a))
    assert (round(cx, 6), round(cy, 6), round(r, 6)) == (10.0, -5.0, 60.0)


def test_reserve_rule_alive():
    assert hc.check_reserve_rule(SUMMARY)["pass"]
    assert not hc.check_reserve_rule(with_mission(energy=None))["pass"]
    c = hc.check_reserve_rule(with_mission(energy={"used_wh": None, "remaining_wh": 20.0, "capacity_wh": 24.0}))
    assert not c["pass"] and "not finite" in c["detail"]
    c = hc.check_reserve_rule(with_mission(energy={"used_wh": 0.0, "remaining_wh": 24.0, "capacity_wh": 24.0}))
    assert not c["pass"] and "no energy counted" in c["detail"]
    c = hc.check_reserve_rule(with_mission(telemetry_impossible={"BATTERY_STATUS.current_battery: negative": 12}))
    assert not c["pass"] and "impossible" in c["detail"] and "negative" in c["detail"]


def write_battery_tlog(path: Path, currents_ca, consumed_mah=None, arm_at=3):
    """HEARTBEAT + SYS_STATUS + BATTERY_STATUS of the vehicle, one second apart, with these currents (cA)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    with path.open("wb") as f:
        t = 1_700_000_000_000_000
        for i, c in enumerate(currents_ca):
            t += 1_000_000
            used = consumed_mah(i) if consumed_mah else 10 * i
            for msg in (mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_FIXED_WING, mav2.MAV_AUTOPILOT_PX4,
                                                       ARMED if i >= arm_at else 1, 0, mav2.MAV_STATE_ACTIVE, 3),
                        mav2.MAVLink_sys_status_message(DP, DP, DP, 200, 12000, c, 90, 0, 0, 0, 0, 0, 0),
                        mav2.MAVLink_battery_status_message(254, 0, 0, 32767, [4000] * 3 + [65535] * 7, c, used, -1,
                                                            90)):
                f.write(struct.pack(">Q", t) + msg.pack(mav))


def test_reserve_rule_alive_judges_the_battery_telemetry_in_flight(tmp_path):
    # As PX4 SITL after docs/hil.md's steps: its own simulated battery (-100 cA, negative charge)
    # until the restart SIM_BAT_ENABLE 0 needs, then our pack, whose windmilling motor sometimes
    # charges it (a negative current: read as unknown, one V * I sample lost).
    before = [-100] * 3
    def run(name, currents, consumed=None):
        write_battery_tlog(tmp_path / name, before + currents, consumed, arm_at=3)
        return hc.check_reserve_rule(SUMMARY, hc.read_tlog(tmp_path / name))
    c = run("ok.tlog", [800] * 30 + [-40] + [700] * 10)
    assert c["pass"], c
    assert "before arming (not flown on)" in c["detail"] and "negative currents read as unknown" in c["detail"]
    c = run("fake.tlog", [800] * 30, consumed=lambda i: -63 if i > 10 else 5)   # a simulator in flight
    assert not c["pass"] and "impossible battery values in flight" in c["detail"]
    assert "BATTERY_STATUS.current_consumed: negative" in c["detail"]
    c = run("regen.tlog", [800] * 10 + [-40] * 5)                               # 1/3 of the currents unusable
    assert not c["pass"] and "under 90%" in c["detail"]
    write_battery_tlog(tmp_path / "never.tlog", [800] * 5, arm_at=100)
    c = hc.check_reserve_rule(SUMMARY, hc.read_tlog(tmp_path / "never.tlog"))
    assert not c["pass"] and "after arming" in c["detail"]


def test_wind_received(tmp_path):
    write_tlog(tmp_path / "w.tlog")
    c = hc.check_wind(hc.read_tlog(tmp_path / "w.tlog"))
    assert c["pass"] and "40 WIND" in c["detail"]
    write_tlog(tmp_path / "calm.tlog", wind=False)
    c = hc.check_wind(hc.read_tlog(tmp_path / "calm.tlog"))
    assert not c["pass"] and "no WIND" in c["detail"]


def test_terminated():
    assert hc.check_terminated(SUMMARY)["pass"]
    assert hc.check_terminated(with_mission(terminated="converged"))["pass"]
    for bad in ("battery_reserve", "stopped", "link_lost", None):
        c = hc.check_terminated(with_mission(terminated=bad))
        assert not c["pass"] and "want one of converged, budget" in c["detail"]


# ----------------------------------------------------------------------------- the command

def test_analyse_mode_prints_one_json_object_and_exits_0_when_all_pass(tmp_path, capsys):
    run = make_run(tmp_path)
    assert hc.main(["--analyse", str(run)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pass"] is True
    assert [c["name"] for c in out["checks"]] == ["mission_accepted", "took_off", "airspeed_valid_whole_flight",
                                                  "loiter_radius", "reserve_rule_alive", "wind_received", "terminated"]
    assert all(set(c) == {"name", "pass", "detail"} for c in out["checks"])


def test_analyse_mode_exits_1_when_a_check_fails(tmp_path, capsys):
    run = make_run(tmp_path, wind=False)
    assert hc.main(["--analyse", str(run)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in out["checks"] if not c["pass"]] == ["wind_received"]


def test_a_missing_px4_build_exits_2_naming_the_path(tmp_path, capsys):
    assert hc.main(["--px4", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "build" / "px4_sitl_default" / "bin" / "px4") in err and err.count("\n") == 1
    binary = tmp_path / "build" / "px4_sitl_default" / "bin" / "px4"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    assert hc.main(["--px4", str(tmp_path)]) == 2
    assert "init.d-posix/rcS" in capsys.readouterr().err


def test_the_px4_command_is_make_px4_sitl_nones_binary_in_its_own_rootfs(tmp_path):
    # `make px4_sitl none` runs build/px4_sitl_default/bin/px4 in .../rootfs with the build's etc
    # (platforms/posix/CMakeLists.txt, main.cpp); the check gives it the run folder's rootfs instead.
    b = Path("/px4/build/px4_sitl_default")
    assert hc.px4_command(b / "bin" / "px4", b / "etc", tmp_path / "px4") == [
        "/px4/build/px4_sitl_default/bin/px4", "-d", "-w", str(tmp_path / "px4"), "/px4/build/px4_sitl_default/etc"]
    assert hc.PX4_ENV == {"PX4_SYS_AUTOSTART": "1030", "PX4_SIM_MODEL": "plane"}


def test_speed_paces_the_bridge_and_stretches_px4s_timeouts_together(tmp_path, capsys):
    # docs/hil.md pairs `cosim hil px4 --speed X` with PX4_SIM_SPEED_FACTOR=X; the check runs the pair.
    args = types.SimpleNamespace(scenario="s.yaml", search_s=240.0, duration=480.0, set=[], speed=4.0)
    cmd = hc.bridge_command("px4", args, tmp_path)
    assert cmd[cmd.index("--speed") + 1] == "4"
    assert "--speed" not in hc.bridge_command("px4", types.SimpleNamespace(**{**vars(args), "speed": None}), tmp_path)
    for argv in (["--ardupilot", str(tmp_path), "--speed", "4"], ["--px4", str(tmp_path), "--speed", "0"],
                 ["--px4", str(tmp_path), "--speed", "nan"]):
        assert hc.main(argv) == 2
        err = capsys.readouterr().err
        assert "--speed" in err and err.count("\n") == 1, argv


def test_px4_parameter_rows_are_what_the_documented_awk_line_reads():
    awk = subprocess.run(["awk", "-F\t", "!/^#/ && NF == 5 {print $3, $4}", str(hc.PX4_PARAMS)],
                         capture_output=True, text=True, check=True).stdout.split("\n")
    rows = hc.read_px4_params()
    assert [f"{n} {v}" for n, v in rows] == [ln for ln in awk if ln]
    assert ("MIS_TKO_LAND_REQ", "0") in rows and ("SIM_BAT_ENABLE", "0") in rows and len(rows) > 40


def test_a_missing_binary_exits_2_naming_the_path(tmp_path, capsys):
    assert hc.main(["--ardupilot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "build" / "sitl" / "bin" / "arduplane") in err and err.count("\n") == 1
    assert hc.main(["--arduplane", str(tmp_path / "arduplane")]) == 2
    assert str(tmp_path / "arduplane") in capsys.readouterr().err


def test_a_missing_plane_parm_exits_2(tmp_path, capsys):
    binary = tmp_path / "build" / "sitl" / "bin" / "arduplane"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    assert hc.main(["--ardupilot", str(tmp_path)]) == 2
    assert "plane.parm" in capsys.readouterr().err


def test_the_sitl_command_line_is_the_documented_one():
    from cosim.geo import GeoOrigin

    cmd = hc.sitl_command(Path("/ap/build/sitl/bin/arduplane"), Path("/ap/Tools/autotest/models/plane.parm"),
                          GeoOrigin(46.518, 6.566, 400.0), 90.0)
    assert cmd == ["/ap/build/sitl/bin/arduplane", "--model", "JSON:127.0.0.1", "-w", "--serial0", "tcp:0",
                   "--defaults", f"/ap/Tools/autotest/models/plane.parm,{REPO}/aircraft/ebee/ardupilot.parm",
                   "--home", "46.518000,6.566000,400,90", "-I0"]


# ----------------------------------------------------------------------------- end to end, real firmware

def _hil_check(firmware_args: list[str], out: Path) -> dict:
    """tools/hil_check.py's short flight, as docs/benchmarks.md runs it; its report, all checks passed."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "hil_check.py"), *firmware_args,
                        "--search-s", "240", "--duration", "480", "--out", str(out)],
                       capture_output=True, text=True, timeout=1400)
    report = json.loads(r.stdout)
    assert r.returncode == 0, json.dumps(report["checks"], indent=1) + r.stderr[-3000:]
    assert report["pass"] and len(report["checks"]) == 7
    return report


_AP = os.environ.get("COSIM_ARDUPILOT")


@pytest.mark.skipif(not (_AP and (Path(_AP) / "build" / "sitl" / "bin" / "arduplane").is_file()),
                    reason="needs a real ArduPlane SITL build: set COSIM_ARDUPILOT to an ArduPilot checkout "
                           "with build/sitl/bin/arduplane (./waf configure --board sitl && ./waf plane); "
                           "flies ~8 min of real time")
@pytest.mark.timeout(1500)
def test_end_to_end_against_real_arduplane_sitl(tmp_path):
    _hil_check(["--ardupilot", _AP], tmp_path / "run")


_PX4 = os.environ.get("COSIM_PX4")


@pytest.mark.skipif(not (_PX4 and (Path(_PX4) / "build" / "px4_sitl_default" / "bin" / "px4").is_file()),
                    reason="needs a real PX4 SITL build: set COSIM_PX4 to a PX4-Autopilot checkout with "
                           "build/px4_sitl_default/bin/px4 (make px4_sitl_default); flies ~2 min of real time "
                           "and uses PX4 instance 0 (/tmp/px4-sock-0) and UDP 14550")
@pytest.mark.timeout(1500)
def test_end_to_end_against_real_px4_sitl(tmp_path):
    assert _hil_check(["--px4", _PX4], tmp_path / "run")["params_after_restart"] == "all kept"
