"""The failsafe checks of tests/test_failsafe.py against real ArduPlane SITL, where its parameters exist.

Skipped without a binary: COSIM_ARDUPLANE names one, else the default
/work/fw/ardupilot/build/sitl/bin/arduplane (with Tools/autotest/models/plane.parm
three folders up). ArduPlane flies its own built-in `plane` model here (no bridge:
these are the autopilot's failsafes, not our airframe), at SPEEDUP x real time,
from a fresh eeprom (-w). The same pymavlink client as a ground station (sysid 255,
ArduPlane's MAV_GCS_SYSID) takes off with a NAV_TAKEOFF mission, loiters, then
checks in turn, with the same parameter names and the same expected STATUSTEXTs
and modes as our vehicle:

- GCS heartbeat loss (FS_GCS_ENABL, FS_LONG_TIMEOUT, FS_LONG_ACTN): "GCS Failsafe
  On: switched to RTL" after FS_LONG_TIMEOUT, then "GCS Failsafe Cleared". (The
  short stage is RC-only in ArduPlane: not checked here.)
- battery low then critical (BATT_LOW_VOLT, BATT_FS_LOW_ACT, BATT_CRT_VOLT,
  BATT_FS_CRT_ACT, BATT_LOW_TIMER): "Battery 1 is low", mode kept; "Battery 1 is
  critical", RTL.
- GPS loss (SIM_GPS1_ENABLE 0): GPS_RAW_INT without a fix, SYS_STATUS GPS unhealthy.
- fence (FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION, FENCE_ALT_MAX, a polygon uploaded as
  MAV_MISSION_TYPE_FENCE): "Max Alt fence breached" -> RTL; the polygon downloads back.

Run it (docs/hil.md): COSIM_ARDUPLANE=~/ardupilot/build/sitl/bin/arduplane \
    python -m pytest -q tests/test_failsafe_sitl.py
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

DEFAULT_BINARY = Path("/work/fw/ardupilot/build/sitl/bin/arduplane")
SPEEDUP = 5
HOME = (46.5180, 6.5660, 400.0, 90.0)
GUARD_WALL_S = 240.0
MODE_AUTO, MODE_RTL, MODE_LOITER = 10, 11, 12


def _binary() -> Path | None:
    p = Path(os.environ.get("COSIM_ARDUPLANE", DEFAULT_BINARY)).expanduser()
    return p if p.is_file() and os.access(p, os.X_OK) else None


pytestmark = pytest.mark.skipif(_binary() is None, reason="no ArduPlane SITL binary (set COSIM_ARDUPLANE)")


class Sitl:
    def __init__(self, conn, mavutil):
        self.conn, self.mavutil, self.M = conn, mavutil, mavutil.mavlink
        self.heartbeating = True
        self.texts: list[str] = []
        self.t_s = 0.0
        self._next_hb = 0.0
        self.deadline = time.monotonic() + GUARD_WALL_S

    def pump(self, until=None, sim_s: float | None = None):
        t_end = None if sim_s is None else self.t_s + sim_s
        while time.monotonic() < self.deadline:
            if self.heartbeating and time.monotonic() >= self._next_hb:
                self.conn.mav.heartbeat_send(self.M.MAV_TYPE_GCS, self.M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self._next_hb = time.monotonic() + 0.5 / SPEEDUP
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if m.get_srcSystem() != 1:
                continue
            if hasattr(m, "time_boot_ms"):
                self.t_s = m.time_boot_ms / 1000.0
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
            if until is not None and until(m):
                return m
            if t_end is not None and self.t_s >= t_end:
                return None
        raise AssertionError(f"wall-clock guard hit; last texts: {self.texts[-8:]}")

    def text(self, part: str, sim_s: float):
        m = self.pump(lambda m: m.get_type() == "STATUSTEXT" and part in m.text, sim_s)
        return None if m is None else self.t_s

    def mode(self, mode: int, sim_s: float):
        return self.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == mode, sim_s)

    def set_param(self, name: str, value: float):
        for _ in range(5):
            self.conn.mav.param_set_send(1, 1, name.encode(), float(value), self.M.MAV_PARAM_TYPE_REAL32)
            m = self.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, sim_s=2.0 * SPEEDUP)
            if m is not None:
                return m.param_value
        return None

    def command(self, cmd: int, *p: float):
        p = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, sim_s=5.0 * SPEEDUP)

    def set_mode(self, mode: int) -> None:
        ack = self.command(self.M.MAV_CMD_DO_SET_MODE, 1, mode)
        assert ack is not None and ack.result == self.M.MAV_RESULT_ACCEPTED, (ack, self.texts[-6:])
        assert self.mode(mode, 5.0) is not None

    def upload(self, items, mission_type) -> int:
        """items: (frame, command, p1, lat_deg, lon_deg, z); MISSION_ACK type."""
        self.conn.mav.mission_count_send(1, 1, len(items), mission_type)
        while True:
            m = self.pump(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                          and getattr(m, "mission_type", 0) == mission_type, sim_s=10.0 * SPEEDUP)
            assert m is not None, "upload stalled"
            if m.get_type() == "MISSION_ACK":
                return m.type
            frame, cmd, p1, lat, lon, z = items[m.seq]
            self.conn.mav.mission_item_int_send(1, 1, m.seq, frame, cmd, 0, 1, p1, 0, 0, 0, int(lat * 1e7),
                                                int(lon * 1e7), z, mission_type)


@pytest.fixture(scope="module")
def sitl():
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    from cosim.geo import GeoOrigin

    binary = _binary()
    parm = binary.parents[3] / "Tools" / "autotest" / "models" / "plane.parm"
    instance = 20 + os.getpid() % 30
    port = 5760 + 10 * instance
    work = tempfile.TemporaryDirectory()
    cmd = [str(binary), "--model", "plane", "-w", "--serial0", "tcp:0", "--defaults", str(parm),
           "--home", ",".join(f"{v:g}" for v in HOME), "-I", str(instance), "--speedup", str(SPEEDUP)]
    proc = subprocess.Popen(cmd, cwd=work.name, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        conn = None
        for _ in range(100):
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                                  dialect="ardupilotmega", autoreconnect=False)
                break
            except OSError:
                time.sleep(0.2)
        assert conn is not None, f"no SITL on TCP {port}"
        s = Sitl(conn, mavutil)
        M = s.M
        assert s.pump(lambda m: m.get_type() == "HEARTBEAT") is not None
        # Ready: a 3D fix and home set (ArduPlane says so), then take off from a mission.
        assert s.pump(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3, sim_s=120) is not None
        s.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_SYS_STATUS, 200000,
                                     0, 0, 0, 0, 0)
        o = GeoOrigin(*HOME[:3])
        lat, lon, _ = o.to_geodetic(0.0, 0.0, 0.0)
        wp = [o.to_geodetic(e, n, 0.0)[:2] for e, n in ((600.0, 0.0), (600.0, 600.0), (0.0, 600.0), (0.0, 0.0))]
        rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        items = [(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0, lat, lon, HOME[2]),
                 (rel, M.MAV_CMD_NAV_TAKEOFF, 12, lat, lon, 60.0)]
        items += [(rel, M.MAV_CMD_NAV_WAYPOINT, 0, la, lo, 80.0) for la, lo in wp]
        for _ in range(30):   # ArduPlane answers NO_SPACE / DENIED while it initialises
            if s.upload(items, M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_ACCEPTED:
                break
            s.pump(sim_s=2.0)
        s.set_mode(MODE_AUTO)
        for _ in range(60):
            ack = s.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)     # forced: no RC in this SITL
            if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
                break
            s.pump(sim_s=2.0)
        assert s.pump(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 50_000,
                      sim_s=180) is not None, s.texts[-10:]
        s.set_mode(MODE_LOITER)
        s.origin = o
        yield s
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        work.cleanup()


def _back_to_loiter(s: Sitl) -> None:
    """LOITER again (ArduPlane refuses a mode change for a moment after a fence recovery)."""
    s.deadline = time.monotonic() + GUARD_WALL_S
    s.heartbeating = True
    for _ in range(10):
        ack = s.command(s.M.MAV_CMD_DO_SET_MODE, 1, MODE_LOITER)
        if ack is not None and ack.result == s.M.MAV_RESULT_ACCEPTED:
            assert s.mode(MODE_LOITER, 5.0) is not None
            return
        s.pump(sim_s=2.0)
    raise AssertionError(f"LOITER refused: {s.texts[-8:]}")


def test_sitl_gcs_heartbeat_loss_flies_rtl_after_fs_long_timeout(sitl):
    s = sitl
    _back_to_loiter(s)
    for name, value in (("FS_GCS_ENABL", 1), ("FS_LONG_TIMEOUT", 10), ("FS_LONG_ACTN", 1)):
        assert s.set_param(name, value) == value
    s.pump(sim_s=3.0)
    s.heartbeating = False
    t0 = s.t_s
    t_fs = s.text("GCS Failsafe On: switched to RTL", 30.0)
    # Counted by ArduPlane from the last heartbeat it read; on a loaded machine SITL can drop or
    # read late part of its serial input, so the window is a second wider than the timeout.
    assert t_fs is not None and 8.5 <= t_fs - t0 <= 13.0, s.texts[-6:]
    print(f"\nSITL: GCS failsafe {t_fs - t0:.2f} s after the last heartbeat (FS_LONG_TIMEOUT 10)")
    assert s.mode(MODE_RTL, 3.0) is not None
    s.heartbeating = True
    assert s.text("GCS Failsafe Cleared", 10.0) is not None
    assert s.set_param("FS_GCS_ENABL", 0) == 0


def test_sitl_max_altitude_fence_breach_flies_rtl_and_a_polygon_downloads_back(sitl):
    s = sitl
    M = s.M
    _back_to_loiter(s)
    o = s.origin
    square = [o.to_geodetic(e, n, 0.0)[:2] for e, n in ((-2000, -2000), (2000, -2000), (2000, 2000), (-2000, 2000))]
    inc = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    assert s.upload([(M.MAV_FRAME_GLOBAL, inc, 4, la, lo, 0) for la, lo in square],
                    M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
    s.conn.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    count = s.pump(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == M.MAV_MISSION_TYPE_FENCE, 10.0)
    assert count is not None and count.count == 4
    for name, value in (("FENCE_ACTION", 1), ("FENCE_ALT_MAX", 40), ("FENCE_TYPE", 5)):
        assert s.set_param(name, value) == value
    assert s.set_param("FENCE_ENABLE", 1) == 1                     # at ~60-80 m: above 40 m
    assert s.text("Max Alt fence breached", 10.0) is not None, s.texts[-6:]
    assert s.mode(MODE_RTL, 3.0) is not None
    st = s.pump(lambda m: m.get_type() == "SYS_STATUS", 5.0)
    assert st.onboard_control_sensors_enabled & M.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert s.set_param("FENCE_ENABLE", 0) == 0


def test_sitl_gps_loss_clears_the_fix_and_the_health_bit(sitl):
    s = sitl
    M = s.M
    _back_to_loiter(s)
    assert s.set_param("SIM_GPS1_ENABLE", 0) == 0
    gps = s.pump(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type < M.GPS_FIX_TYPE_2D_FIX, 15.0)
    assert gps is not None
    st = s.pump(lambda m: m.get_type() == "SYS_STATUS" and not m.onboard_control_sensors_health
                & M.MAV_SYS_STATUS_SENSOR_GPS, 15.0)
    assert st is not None
    assert s.set_param("SIM_GPS1_ENABLE", 1) == 1
    assert s.pump(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3, 60.0) is not None


def test_sitl_battery_low_warns_then_critical_flies_rtl(sitl):
    s = sitl
    _back_to_loiter(s)
    for name, value in (("BATT_LOW_TIMER", 3), ("BATT_FS_LOW_ACT", 0), ("BATT_FS_CRT_ACT", 1)):
        assert s.set_param(name, value) == value
    assert s.set_param("BATT_LOW_VOLT", 20.0) == 20.0             # the SITL pack is 12.6 V
    assert s.text("Battery 1 is low", 10.0) is not None, s.texts[-6:]
    assert s.pump(lambda m: m.get_type() == "HEARTBEAT", 2.0).custom_mode == MODE_LOITER   # warn only
    assert s.set_param("BATT_CRT_VOLT", 19.0) == 19.0
    t0 = s.t_s
    t_crit = s.text("Battery 1 is critical", 10.0)
    assert t_crit is not None, s.texts[-6:]
    print(f"\nSITL: battery critical {t_crit - t0:.2f} s after BATT_CRT_VOLT was set (BATT_LOW_TIMER 3)")
    hb = s.mode(MODE_RTL, 3.0)
    assert hb is not None and hb.system_status == s.M.MAV_STATE_CRITICAL
