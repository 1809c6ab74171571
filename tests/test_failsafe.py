"""Vehicle failsafes over real MAVLink bytes: a pymavlink client on UDP, as a ground station.

The simulated ArduPlane runs in a thread (`run_realtime`, SPEEDUP x real time);
the client configures each failsafe with PARAM_SET by its ArduPlane name, then
hurts the aircraft the way a fault would (stops heartbeating, or calls one of the
endpoint's fault hooks, run inside the vehicle's thread between two ticks), and
checks what ArduPlane would show: the STATUSTEXT, the mode in HEARTBEAT, its
system_status and the SYS_STATUS health bits, with the timing measured on the
vehicle's clock (time_boot_ms). Bounded by a wall-clock guard only against hangs.
"""

from __future__ import annotations

import math
import queue
import socket
import threading
import time

import numpy as np
import pytest

from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.transport import open_url
from cosim.sim.flight.vehicle import Vehicle
from cosim.sim.mavlink.endpoint import MavlinkVehicle, run_realtime

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)
SPEEDUP = 30.0
SIM_SECONDS = 400.0
GUARD_WALL_S = 120.0

MODE_CIRCLE, MODE_AUTO, MODE_RTL, MODE_LOITER, MODE_GUIDED = 1, 10, 11, 12, 15


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A pymavlink GCS (sysid 255) on UDP to the served vehicle; remembers every message."""

    def __init__(self, port: int, actions: queue.Queue, vehicle, mv):
        from pymavlink import mavutil
        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="ardupilotmega")
        self.mav = self.conn.mav
        self.actions = actions
        self.vehicle, self.mv = vehicle, mv
        self.heartbeating = True
        self.texts: list[tuple[float, str]] = []      # (vehicle time s, text)
        self.t_s = 0.0                                # vehicle time of the latest message
        self.last_hb_sent_s = 0.0                     # vehicle time when we last heartbeated
        self.deadline = time.monotonic() + GUARD_WALL_S

    def in_vehicle(self, fn) -> None:
        """Run fn() in the vehicle's thread before its next tick (a fault hook, as an injector would)."""
        done = threading.Event()
        self.actions.put((fn, done))
        assert done.wait(timeout=20.0), "the vehicle thread did not run the action"

    def pump(self, until=None, sim_s: float | None = None):
        """Receive (heartbeating at 1 Hz if on) until `until(msg)` or sim_s vehicle seconds pass."""
        t_end = self.t_s + sim_s if sim_s is not None else math.inf
        next_hb = 0.0
        while time.monotonic() < self.deadline:
            if self.heartbeating and time.monotonic() >= next_hb:
                self.mav.heartbeat_send(self.mavutil.mavlink.MAV_TYPE_GCS, self.mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                        0, 0, 0)
                self.last_hb_sent_s = self.t_s
                next_hb = time.monotonic() + 1.0 / SPEEDUP
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if hasattr(m, "time_boot_ms"):
                self.t_s = m.time_boot_ms / 1000.0
            if m.get_type() == "STATUSTEXT":
                self.texts.append((self.t_s, m.text))
            if until is not None and until(m):
                return m
            if self.t_s >= t_end:
                return None
        raise AssertionError("wall-clock guard hit: the vehicle stopped answering")

    def heartbeat(self):
        return self.pump(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)

    def set_param(self, name: str, value: float) -> float:
        self.mav.param_set_send(1, 1, name.encode(), float(value), self.mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        m = self.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)
        return m.param_value

    def command(self, cmd: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)

    def wait_mode(self, mode: int, sim_s: float):
        return self.pump(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                         and m.custom_mode == mode, sim_s=sim_s)

    def wait_text(self, part: str, sim_s: float):
        m = self.pump(lambda m: m.get_type() == "STATUSTEXT" and part in m.text, sim_s=sim_s)
        return None if m is None else self.t_s

    def sys_status(self):
        return self.pump(lambda m: m.get_type() == "SYS_STATUS")


@pytest.fixture
def client(monkeypatch):
    monkeypatch.setenv("MAVLINK20", "1")
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=5)
    mv = MavlinkVehicle(vehicle, None, np.random.default_rng(5))
    port = free_udp_port()
    stop = threading.Event()
    actions: queue.Queue = queue.Queue()
    errors = []

    def between_ticks() -> bool:
        while not actions.empty():
            fn, done = actions.get()
            fn()
            done.set()
        return stop.is_set()

    def serve():
        try:
            run_realtime(mv, open_url(f"udpin:127.0.0.1:{port}"), speedup=SPEEDUP, duration_s=SIM_SECONDS,
                         stop=between_ticks)
        except Exception as exc:  # surfaced below
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    c = Client(port, actions, vehicle, mv)
    assert c.heartbeat() is not None
    yield c
    stop.set()
    thread.join(timeout=10.0)
    c.conn.close()
    assert not errors, errors


def go_guided(c: Client, east_m: float, north_m: float) -> None:
    lat, lon, _ = ORIGIN.to_geodetic(east_m, north_m, 0.0)
    M = c.mavutil.mavlink
    c.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                           M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 80.0, 0, int(lat * 1e7), int(lon * 1e7), 80.0)
    ack = c.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_REPOSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_heartbeat_loss_short_action_then_long_rtl_then_cleared(client):
    c = client
    M = c.mavutil.mavlink
    for name, value in (("FS_GCS_ENABL", 1), ("FS_SHORT_ACTN", 1), ("FS_SHORT_TIMEOUT", 2),
                        ("FS_LONG_ACTN", 1), ("FS_LONG_TIMEOUT", 20)):
        assert c.set_param(name, value) == value
    go_guided(c, 400.0, 300.0)
    assert c.wait_mode(MODE_GUIDED, 5.0) is not None
    c.pump(sim_s=5.0)                                  # heartbeats flowing: nothing happens
    assert not [t for _, t in c.texts if "Failsafe" in t]
    c.heartbeating = False
    silent_from = c.last_hb_sent_s
    t_short = c.wait_text("GCS Short Failsafe: switched to CIRCLE", 10.0)
    assert t_short is not None and 2.0 <= t_short - silent_from <= 3.5
    hb = c.wait_mode(MODE_CIRCLE, 2.0)
    assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL
    t_long = c.wait_text("GCS Failsafe On: switched to RTL", 30.0)
    assert t_long is not None and 20.0 <= t_long - silent_from <= 21.5
    assert c.wait_mode(MODE_RTL, 2.0) is not None
    c.heartbeating = True                              # the link is back: cleared, RTL kept
    assert c.wait_text("GCS Failsafe Cleared", 5.0) is not None
    hb = c.heartbeat()
    assert hb.custom_mode == MODE_RTL
    hb = c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                and m.system_status == M.MAV_STATE_ACTIVE, sim_s=3.0)
    assert hb is not None


def test_heartbeat_loss_with_the_failsafe_off_changes_nothing(client):
    c = client
    go_guided(c, 400.0, 300.0)
    c.heartbeating = False
    c.pump(sim_s=12.0)                                 # past the default FS_LONG_TIMEOUT of 5 s
    assert c.heartbeat().custom_mode == MODE_GUIDED
    assert not [t for _, t in c.texts if "Failsafe" in t]


def test_battery_low_by_capacity_warns_then_critical_by_voltage_flies_home(client):
    c = client
    M = c.mavutil.mavlink
    bit = M.MAV_SYS_STATUS_SENSOR_BATTERY
    go_guided(c, 400.0, 300.0)
    used = c.mv.vehicle.battery.consumed_mah
    for name, value in (("BATT_CAPACITY", 2000), ("BATT_LOW_MAH", 2000 - used - 15), ("BATT_FS_LOW_ACT", 0),
                        ("BATT_CRT_VOLT", 10.6), ("BATT_LOW_TIMER", 3), ("BATT_FS_CRT_ACT", 1)):
        assert c.set_param(name, value) == pytest.approx(value, abs=1e-3)
    s = c.sys_status()
    assert s.onboard_control_sensors_present & bit and s.onboard_control_sensors_health & bit
    assert c.wait_text("Battery 1 is low", 120.0) is not None     # 15 mAh more used
    assert c.heartbeat().custom_mode == MODE_GUIDED                # BATT_FS_LOW_ACT 0: warn only
    s = c.sys_status()
    assert not s.onboard_control_sensors_health & bit
    sagged_at = []
    # a failing cell, ~12.4 V -> ~10.4 V; its time read in the vehicle's thread, as the client's
    # latest message can trail the vehicle by more than the window below on a loaded machine
    c.in_vehicle(lambda: (c.mv.set_battery_sag(2.0), sagged_at.append(c.vehicle.t_s)))
    t_sag = sagged_at[0]
    t_crit = c.wait_text("Battery 1 is critical", 10.0)
    # held BATT_LOW_TIMER (3.117 s in tools/bench_failsafe.py); STATUSTEXT has no time of its own, so
    # t_crit is the latest stamped message before it, up to one telemetry period early
    assert t_crit is not None and 2.5 <= t_crit - t_sag <= 4.5
    hb = c.wait_mode(MODE_RTL, 2.0)
    assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL


def test_gps_loss_dead_reckons_then_takes_the_long_action_and_recovers(client):
    c = client
    M = c.mavutil.mavlink
    for name, value in (("FS_LONG_ACTN", 1), ("FS_LONG_TIMEOUT", 10)):
        assert c.set_param(name, value) == value
    go_guided(c, 400.0, 300.0)
    c.pump(sim_s=3.0)
    c.in_vehicle(lambda: c.mv.set_gps_available(False))
    t_lost = c.t_s
    assert c.wait_text("GPS 1: lost fix", 2.0) is not None
    gps = c.pump(lambda m: m.get_type() == "GPS_RAW_INT")
    assert gps.fix_type < M.GPS_FIX_TYPE_2D_FIX and gps.satellites_visible == 0
    s = c.sys_status()
    assert s.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    t_fs = c.wait_text("GPS Failsafe On: switched to RTL", 15.0)
    assert t_fs is not None and 10.0 <= t_fs - t_lost <= 11.5
    assert c.wait_mode(MODE_RTL, 2.0) is not None
    # Dead reckoning: the reported position has drifted from the truth by about drift x time.
    pos = c.pump(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
    e, n, _ = ORIGIN.to_enu(pos.lat * 1e-7, pos.lon * 1e-7, ORIGIN.alt_m)
    err_e, err_n = c.mv.vehicle.nav_error_en_m
    assert math.hypot(err_e, err_n) > 2.5                          # > 10 s x 0.28 m/s
    c.in_vehicle(lambda: c.mv.set_gps_available(True))
    assert c.wait_text("GPS Failsafe Cleared", 2.0) is not None
    s = c.sys_status()
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert c.mv.vehicle.nav_error_en_m == (0.0, 0.0)


def upload_fence(c: Client, polygon_en: list[tuple[float, float]], mission_type=None):
    M = c.mavutil.mavlink
    mission_type = M.MAV_MISSION_TYPE_FENCE if mission_type is None else mission_type
    c.mav.mission_count_send(1, 1, len(polygon_en), mission_type)
    while True:
        m = c.pump(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
        if m.get_type() == "MISSION_ACK":
            return m
        assert m.mission_type == mission_type
        e, n = polygon_en[m.seq]
        lat, lon, _ = ORIGIN.to_geodetic(e, n, 0.0)
        c.mav.mission_item_int_send(1, 1, m.seq, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                    0, 1, len(polygon_en), 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 0, mission_type)


def test_polygon_fence_breach_flies_rtl_and_reports_it(client):
    c = client
    M = c.mavutil.mavlink
    square = [(-300.0, -300.0), (600.0, -300.0), (600.0, 600.0), (-300.0, 600.0)]
    ack = upload_fence(c, square)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_FENCE
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)        # downloads as uploaded
    assert c.pump(lambda m: m.get_type() == "MISSION_COUNT").count == 4
    c.mav.mission_request_int_send(1, 1, 2, M.MAV_MISSION_TYPE_FENCE)
    item = c.pump(lambda m: m.get_type() == "MISSION_ITEM_INT")
    lat, lon, _ = ORIGIN.to_geodetic(600.0, 600.0, 0.0)
    assert item.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION and item.x == int(lat * 1e7)
    for name, value in (("FENCE_ENABLE", 1), ("FENCE_TYPE", 4), ("FENCE_ACTION", 1)):
        assert c.set_param(name, value) == value
    s = c.sys_status()
    fence_bit = M.MAV_SYS_STATUS_GEOFENCE
    assert s.onboard_control_sensors_enabled & fence_bit and s.onboard_control_sensors_health & fence_bit
    go_guided(c, 1000.0, 200.0)                      # a circle beyond the east edge
    t_breach = c.wait_text("Polygon fence breached", 90.0)
    assert t_breach is not None
    east_at_breach = c.mv.vehicle.position_enu()[0]
    assert 590.0 < east_at_breach < 640.0           # caught at the edge (10 Hz check)
    assert c.wait_mode(MODE_RTL, 2.0) is not None
    s = c.sys_status()
    assert not s.onboard_control_sensors_health & fence_bit
    assert c.wait_text("Fence breach cleared", 90.0) is not None   # home is inside


def test_a_fence_that_is_not_a_polygon_is_refused_and_the_old_one_kept(client):
    c = client
    M = c.mavutil.mavlink
    assert upload_fence(c, [(0.0, 0.0), (100.0, 0.0), (0.0, 100.0)]).type == M.MAV_MISSION_ACCEPTED
    assert upload_fence(c, [(0.0, 0.0), (100.0, 0.0)]).type == M.MAV_MISSION_INVALID
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert c.pump(lambda m: m.get_type() == "MISSION_COUNT").count == 3
    assert c.set_param("FENCE_ACTION", 3) == 1       # 3 is no Plane action: refused, value kept
    assert any("FENCE_ACTION = 3 not supported" in t for _, t in c.texts)


def test_max_altitude_fence_guided_action_goes_to_the_return_point_band(client):
    c = client
    for name, value in (("FENCE_ACTION", 6), ("FENCE_ALT_MIN", 20), ("FENCE_ALT_MAX", 60), ("FENCE_TYPE", 1),
                        ("FENCE_ENABLE", 1)):
        assert c.set_param(name, value) == value
    assert c.wait_text("Max Alt fence breached", 3.0) is not None    # at 80 m, above 60 m
    assert c.wait_mode(MODE_GUIDED, 2.0) is not None
    ap = c.mv.autopilot
    assert ap.target_en == pytest.approx(ap.home_en, abs=1.0) and ap.up_dem_m == pytest.approx(40.0)


# ---- the fault hooks and the sag-compensated voltage, in memory (no UDP needed) ----

def test_gps_glitch_moves_the_fix_and_the_estimate_by_the_offset():
    from tests.test_mavlink_vehicle import Gcs
    g = Gcs(seed=3)
    g.run(2.0)

    def east_of(kind):
        m = g.of(kind, g.run(1.0))[-1]
        e, _, _ = ORIGIN.to_enu(m.lat * 1e-7, m.lon * 1e-7, ORIGIN.alt_m)
        return e - g.vehicle.position_enu()[0]

    before = east_of("GPS_RAW_INT"), east_of("GLOBAL_POSITION_INT")
    g.mv.set_gps_glitch(40.0, 0.0)
    after = east_of("GPS_RAW_INT"), east_of("GLOBAL_POSITION_INT")
    assert after[0] - before[0] == pytest.approx(40.0, abs=6.0)     # GPS noise: ~1 m
    assert after[1] - before[1] == pytest.approx(40.0, abs=2.0)
    assert g.vehicle.nav_error_en_m == (40.0, 0.0)
    g.mv.set_gps_glitch(0.0, 0.0)
    assert g.vehicle.nav_error_en_m == (0.0, 0.0)
    with pytest.raises(Exception, match="finite"):
        g.mv.set_gps_glitch(float("inf"), 0.0)


def test_lost_capacity_lowers_the_charge_and_the_voltage():
    from cosim.sim.flight.battery import Battery
    b = Battery(soc=0.8)
    b.step(5.0, 0.1)
    v0 = b.voltage_v
    b.lose_capacity(0.5)
    b.step(5.0, 0.1)
    assert b.soc == pytest.approx(0.4, abs=1e-3) and b.voltage_v < v0 - 0.3
    with pytest.raises(Exception, match="0..1"):
        b.lose_capacity(1.5)


def test_sag_compensated_voltage_source_ignores_a_load_sag():
    from cosim.sim.flight.battery import Battery
    from cosim.sim.flight.modes import Mode
    from cosim.sim.mavlink.failsafe import BATT_LOW, Failsafes
    from cosim.sim.mavlink.failsafe_params import FailsafeParams

    class Ap:
        mode = Mode.LOITER
        home_en = (0.0, 0.0)

        def set_mode(self, m):
            self.mode = m
            return True

    def low_after(voltsrc: int) -> int:
        b = Battery(soc=0.9, internal_resistance_ohm=0.1)
        b.step(20.0, 0.1)                     # 20 A through 0.1 ohm: 2 V below the resting voltage
        p = FailsafeParams(BATT_LOW_VOLT=b.voltage_v + 1.0, BATT_LOW_TIMER=1, BATT_FS_VOLTSRC=voltsrc)
        fs = Failsafes(Ap(), b, p, lambda sev, text: None)
        for k in range(30):
            fs.update(0.1 * k, 0.0, 0.0, 50.0)
        return fs.battery_level

    assert low_after(0) == BATT_LOW           # raw: below the level for > 1 s
    assert low_after(1) == 0                  # resting: 1 V above it
