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
from cosim.sim.mavlink_vehicle import MavlinkVehicle, run_realtime
from cosim.sim.vehicle import Vehicle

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
    errors = []

    def serve():
        try:
            run_realtime(mv, f"udpin:127.0.0.1:{port}", speedup=SPEEDUP, duration_s=SIM_SECONDS, stop=stop.is_set)
        except Exception as exc:  # surfaced by the test below
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield port, vehicle
    stop.set()
    thread.join(timeout=10.0)
    assert not errors, errors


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
