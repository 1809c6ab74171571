"""The .tlog writer: standard record format, readable by pymavlink, deterministic stamps."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.tlog import DEFAULT_EPOCH_S, TlogWriter, encode_record
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.sim.mavlink.endpoint import MavlinkVehicle
from cosim.sim.flight.vehicle import Vehicle

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)


def fly_and_log(path, seed=2, seconds=8.0):
    vehicle = Vehicle(ORIGIN, (100.0, 100.0, 80.0, 0.0), seed=seed)
    a, b = memory_pipe(lambda: vehicle.t_s)
    mav = MavlinkVehicle(vehicle, b, np.random.default_rng(seed))
    link = Link(a)
    tlog = TlogWriter(path)
    link.add_hook(tlog.record)
    cmd = None
    while vehicle.t_s < seconds:
        vehicle.step(2)
        mav.tick()
        link.poll()
        if link.connected and cmd is None:
            lat, lon, _ = ORIGIN.to_geodetic(300.0, 300.0, 0.0)
            cmd = link.reposition(lat, lon, 80.0, radius_m=60.0)
    return tlog, link, cmd


def read_all(path, monkeypatch):
    # As MAVProxy / MAVExplorer open it: no MAVLINK20 switch; mavutil sees the v2 magic byte.
    monkeypatch.delenv("MAVLINK20", raising=False)
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        msgs.append(m)
    log.close()
    return msgs


def test_record_is_big_endian_microseconds_then_the_packet():
    raw = b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00"
    rec = encode_record(1_704_067_200_123_456, raw)
    assert rec[:8] == struct.pack(">Q", 1_704_067_200_123_456) and rec[8:] == raw


def test_tlog_opens_with_pymavlink_and_holds_both_directions(tmp_path, monkeypatch):
    path = tmp_path / "flight.tlog"
    tlog, link, cmd = fly_and_log(path)
    assert cmd.accepted
    # Flushed as it goes: readable before close (a crash loses nothing written).
    msgs = read_all(path, monkeypatch)
    tlog.close()
    assert len(msgs) == tlog.records == link.sent + link.received
    by = {}
    for m in msgs:
        by.setdefault((m.get_type(), m.get_srcComponent()), []).append(m)
    vehicle, onboard = 1, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    assert by[("HEARTBEAT", vehicle)] and by[("HEARTBEAT", onboard)]
    assert by[("GLOBAL_POSITION_INT", vehicle)]
    assert by[("COMMAND_INT", onboard)][0].command == mavlink2.MAV_CMD_DO_REPOSITION
    acks = {m.command: m.result for m in by[("COMMAND_ACK", vehicle)]}
    assert acks[mavlink2.MAV_CMD_DO_REPOSITION] == mavlink2.MAV_RESULT_ACCEPTED
    # Stamps: fixed epoch + vehicle time, never decreasing, within the flight.
    stamps = np.array([m._timestamp for m in msgs])
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[0] >= DEFAULT_EPOCH_S and stamps[-1] <= DEFAULT_EPOCH_S + 8.1
    gpi = by[("GLOBAL_POSITION_INT", vehicle)][-1]
    assert gpi._timestamp == pytest.approx(DEFAULT_EPOCH_S + gpi.time_boot_ms / 1000.0, abs=1e-3)


def test_same_seed_writes_the_same_bytes(tmp_path):
    a, _, _ = fly_and_log(tmp_path / "a.tlog", seed=4, seconds=4.0)
    b, _, _ = fly_and_log(tmp_path / "b.tlog", seed=4, seconds=4.0)
    a.close()
    b.close()
    assert (tmp_path / "a.tlog").read_bytes() == (tmp_path / "b.tlog").read_bytes()
    c, _, _ = fly_and_log(tmp_path / "c.tlog", seed=5, seconds=4.0)
    c.close()
    assert (tmp_path / "c.tlog").read_bytes() != (tmp_path / "a.tlog").read_bytes()
