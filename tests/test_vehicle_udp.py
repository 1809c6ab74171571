"""`run_realtime`: the simulated ArduPlane over real UDP on 127.0.0.1, driven by a plain pymavlink client.

The vehicle runs in a thread at 40x real time; the client is an ordinary
`mavutil` connection, as a ground-station script would use. It sets GUIDED,
sends DO_REPOSITION with a radius, and checks from the GLOBAL_POSITION_INT it
receives that the aircraft circles that point at that radius. Bounded: the
vehicle stops after a fixed amount of simulated time, the client after a
fixed number of simulated seconds (with a generous wall-clock guard so a
broken build cannot hang the suite).
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.transport import open_url
from cosim.sim.mavlink.endpoint import MavlinkVehicle, run_realtime
from cosim.sim.flight.vehicle import Vehicle
from tests.threads import CheckedThread

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)
SPEEDUP = 40.0
SIM_SECONDS = 240.0
GUARD_WALL_S = 90.0   # only a hang guard; the test asserts nothing about wall time


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def served_vehicle():
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=9)
    mv = MavlinkVehicle(vehicle, None, np.random.default_rng(9))
    port = free_udp_port()
    stop = threading.Event()
    thread = CheckedThread(run_realtime, mv, open_url(f"udpin:127.0.0.1:{port}"), speedup=SPEEDUP,
                           duration_s=SIM_SECONDS, stop=stop.is_set)
    thread.start()
    yield port, vehicle
    stop.set()
    thread.join_checked(10.0)   # an error in the vehicle thread fails the test


def test_pymavlink_client_over_udp_sets_guided_and_the_aircraft_circles(served_vehicle, monkeypatch):
    port, vehicle = served_vehicle
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                     dialect="ardupilotmega")
    mav = gcs.mav
    wall_deadline = time.monotonic() + GUARD_WALL_S

    def recv(kind, until=None):
        """Next message of `kind` (heartbeating as a GCS does); None past the guard."""
        while time.monotonic() < wall_deadline:
            mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = gcs.recv_match(type=kind, blocking=True, timeout=0.2)
            if m is not None and (until is None or until(m)):
                return m
        return None

    hb = recv("HEARTBEAT", until=lambda m: m.get_srcComponent() == 1)
    assert hb is not None and hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING and hb.custom_mode == 12

    mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
    ack = recv("COMMAND_ACK", until=lambda m: m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    hb = recv("HEARTBEAT", until=lambda m: m.get_srcComponent() == 1 and m.custom_mode == 15)
    assert hb is not None                                            # GUIDED

    centre_e, centre_n, radius = 520.0, 430.0, 75.0
    lat, lon, _ = ORIGIN.to_geodetic(centre_e, centre_n, 0.0)
    mav.command_int_send(1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavutil.mavlink.MAV_CMD_DO_REPOSITION,
                         0, 0, -1, mavutil.mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, radius, 0,
                         int(round(lat * 1e7)), int(round(lon * 1e7)), 85.0)
    ack = recv("COMMAND_ACK", until=lambda m: m.command == mavutil.mavlink.MAV_CMD_DO_REPOSITION)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    t_cmd_s = vehicle.t_s

    track = []
    while time.monotonic() < wall_deadline:
        m = recv("GLOBAL_POSITION_INT")
        if m is None:
            break
        t_s = m.time_boot_ms / 1000.0
        if t_s > t_cmd_s + 100.0:
            track.append(ORIGIN.to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))
        if t_s > t_cmd_s + 160.0:
            break
    gcs.close()
    track = np.array(track)
    assert len(track) > 100, len(track)                             # ~4 Hz over a simulated minute
    r = np.hypot(track[:, 0] - centre_e, track[:, 1] - centre_n)
    assert abs(r.mean() - radius) < 6.0, r.mean()
    assert r.std() < 5.0
    assert abs(track[:, 2].mean() - 85.0) < 5.0
    bearing = np.unwrap(np.arctan2(track[:, 0] - centre_e, track[:, 1] - centre_n))
    assert bearing[-1] - bearing[0] > np.pi                          # clockwise, more than half a turn


def test_mavproxy_sets_guided_and_repositions_with_a_radius(tmp_path):
    """MAVProxy, the ArduPilot ground station, drives the simulated aircraft over UDP."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    if not Path(mavproxy).exists():
        pytest.skip("MAVProxy is not installed")
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=4)
    mv = MavlinkVehicle(vehicle, None, np.random.default_rng(4))
    parser = mavlink2.MAVLink(None)
    seen = {"modes": [], "ack_t": None, "track": []}

    def watch(direction, raw, t_s):               # runs in the vehicle thread
        if direction != "out":
            return
        m = parser.decode(bytearray(raw))
        kind = m.get_type()
        if kind == "HEARTBEAT":
            seen["modes"].append(m.custom_mode)
        elif kind == "COMMAND_ACK" and m.command == mavlink2.MAV_CMD_DO_REPOSITION and m.result == 0:
            seen["ack_t"] = seen["ack_t"] or t_s
        elif kind == "GLOBAL_POSITION_INT" and seen["ack_t"] is not None:
            seen["track"].append((t_s - seen["ack_t"], m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))

    mv.add_hook(watch)
    port = free_udp_port()
    stop = threading.Event()
    thread = CheckedThread(run_realtime, mv, open_url(f"udpin:127.0.0.1:{port}"),
                           speedup=SPEEDUP, duration_s=1200.0, stop=stop.is_set)
    thread.start()
    deadline = time.monotonic() + GUARD_WALL_S
    while mv.transport is None and time.monotonic() < deadline:
        time.sleep(0.01)                           # the socket is bound before MAVProxy talks
    centre_e, centre_n, radius = 480.0, 420.0, 80.0
    lat, lon, _ = ORIGIN.to_geodetic(centre_e, centre_n, 0.0)
    cmds = (f"mode GUIDED; command_int GLOBAL_RELATIVE_ALT_INT DO_REPOSITION 0 0 -1 1 {radius:g} 0 "
            f"{round(lat * 1e7)} {round(lon * 1e7)} 85;")
    proc = subprocess.Popen([mavproxy, f"--master=udpout:127.0.0.1:{port}", "--non-interactive", f"--cmd={cmds}"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        while time.monotonic() < deadline and not (seen["track"] and seen["track"][-1][0] > 160.0):
            time.sleep(0.05)
    finally:
        stop.set()
        proc.terminate()
        out = proc.communicate(timeout=20)[0].decode(errors="replace")
        thread.join_checked(10.0)                  # an error in the vehicle thread (or its hook) fails here
    assert "DO_REPOSITION: ACCEPTED" in out, out[-2000:]
    assert f"Received {len(vehicle.autopilot.params)} parameters" in out      # the parameter protocol
    assert "FTP: request timed out" not in out                           # answered, not ignored
    assert 15 in seen["modes"]                                            # GUIDED
    track = np.array([ORIGIN.to_enu(la, lo, al) for t, la, lo, al in seen["track"] if t > 100.0])
    assert len(track) > 100
    r = np.hypot(track[:, 0] - centre_e, track[:, 1] - centre_n)
    assert abs(r.mean() - radius) < 6.0 and r.std() < 5.0, (r.mean(), r.std())
    assert abs(track[:, 2].mean() - 85.0) < 5.0


def test_onboard_link_over_tcp_with_the_blocking_helpers():
    """The onboard Link against the served vehicle over TCP, as `cosim search --connect tcp:...` does."""
    from cosim.onboard.mavlink.link import Link

    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=2)
    mv = MavlinkVehicle(vehicle, None, np.random.default_rng(2))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    stop = threading.Event()
    thread = CheckedThread(run_realtime, mv, open_url(f"tcpin:127.0.0.1:{port}"),
                           speedup=10.0, duration_s=600.0, stop=stop.is_set)
    thread.start()
    deadline = time.monotonic() + GUARD_WALL_S
    while mv.transport is None and time.monotonic() < deadline:
        time.sleep(0.01)
    link = Link(open_url(f"tcp:127.0.0.1:{port}"))
    try:
        info = link.wait_vehicle(timeout_s=10.0)
        assert info.flavour == "ardupilot" and (info.sysid, info.compid) == (1, 1)
        assert link.wait(link.set_mode("GUIDED")).accepted
        lat, lon, _ = ORIGIN.to_geodetic(400.0, 400.0, 0.0)
        cmd = link.wait(link.reposition(lat, lon, 90.0, radius_m=65.0))
        assert cmd.accepted and cmd.tries == 1
        assert link.wait(link.get_param("WP_LOITER_RAD")).accepted
        link.wait(link.home_request)
        assert link.home is not None
        # The ACK leaves before the autopilot's next step applies the command: on a loaded machine
        # that step can come after the last reply, so wait for it rather than race it.
        deadline = time.monotonic() + GUARD_WALL_S
        while np.hypot(*np.subtract(mv.autopilot.target_en, (400.0, 400.0))) > 0.1 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        link.close()
        stop.set()
        thread.join_checked(10.0)
    assert mv.autopilot.target_en == pytest.approx((400.0, 400.0), abs=0.1)
    assert int(mv.autopilot.mode) == 15                                   # GUIDED
