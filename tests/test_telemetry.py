"""Telemetry decoding (cosim.onboard.mavlink.telemetry) from real MAVLink bytes: battery values
that are unknown or impossible, and the wind PX4 reports in WIND_COV."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin
from cosim.onboard.energy import wind_to_en
from cosim.onboard.locate.planner import Area, PlannerParams
from cosim.onboard.mavlink import telemetry as tm
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.onboard.mission import Mission, MissionConfig

NO_CELL = 65535
# What PX4's own battery simulator reports when our battery does not reach it (firmware report).
PX4_SIM_PCT, PX4_SIM_CA, PX4_SIM_MAH, PX4_SIM_HJ = 50, -100, -273, -1


def wire(msg):
    """Encode `msg` to MAVLink 2 bytes and parse them back: what a receiver gets."""
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = msg.pack(sender)
    parsed = mavlink2.MAVLink(None).parse_buffer(raw)
    assert len(parsed) == 1 and parsed[0].get_type() == msg.get_type()
    return parsed[0]


def sys_status(mav, voltage_mv, current_ca, remaining_pct):
    return mav.sys_status_encode(0, 0, 0, 200, voltage_mv, current_ca, remaining_pct, 0, 0, 0, 0, 0, 0)


def battery_status(mav, pack_mv, current_ca, consumed_mah, energy_hj, remaining_pct):
    cells = [pack_mv] + [NO_CELL] * 9  # whole-pack voltage in cell 0, as MAVLink allows
    return mav.battery_status_encode(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 32767,
                                     cells, current_ca, consumed_mah, energy_hj, remaining_pct)


def wind_cov(mav, north_mps, east_mps, down_mps=0.0, time_usec=0):
    nan = float("nan")
    return mav.wind_cov_encode(time_usec, north_mps, east_mps, down_mps, nan, nan, nan, 0.0, 0.0)


MAV = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


# ------------------------------------------------------------------ battery
def test_px4_simulated_battery_reads_as_unknown_and_says_why():
    b = tm.decode(wire(battery_status(MAV, 16200, PX4_SIM_CA, PX4_SIM_MAH, PX4_SIM_HJ, PX4_SIM_PCT)), 3.0)
    assert b.current_a is None and b.consumed_mah is None and b.energy_consumed_j is None
    assert b.voltage_v == pytest.approx(16.2) and b.remaining_pct == 50.0
    # -1 (energy) is MAVLink's "not provided", not impossible: only the other two are listed.
    assert set(b.impossible) == {("BATTERY_STATUS.current_battery", "negative (charging)"),
                                 ("BATTERY_STATUS.current_consumed", "negative")}
    s = tm.decode(wire(sys_status(MAV, 16200, PX4_SIM_CA, PX4_SIM_PCT)), 3.0)
    assert s.current_a is None and s.voltage_v == pytest.approx(16.2) and s.remaining_pct == 50.0
    assert s.impossible == (("SYS_STATUS.current_battery", "negative (charging)"),)


def test_a_normal_battery_reads_as_it_is_with_nothing_impossible():
    b = tm.decode(wire(battery_status(MAV, 11850, 250, 1200, 520, 77)), 3.0)
    assert (b.voltage_v, b.current_a, b.consumed_mah, b.energy_consumed_j, b.remaining_pct) == \
        (pytest.approx(11.85), 2.5, 1200.0, 52000.0, 77.0)
    assert b.impossible == ()
    s = tm.decode(wire(sys_status(MAV, 11850, 0, 100)), 3.0)  # 0 A (on the ground) and a full pack are real
    assert (s.voltage_v, s.current_a, s.remaining_pct, s.impossible) == (pytest.approx(11.85), 0.0, 100.0, ())


def test_unknown_sentinels_are_none_but_not_impossible():
    s = tm.decode(wire(sys_status(MAV, 65535, -1, -1)), 3.0)
    assert (s.voltage_v, s.current_a, s.remaining_pct, s.impossible) == (None, None, None, ())
    b = tm.decode(wire(battery_status(MAV, NO_CELL, -1, -1, -1, -1)), 3.0)
    assert (b.voltage_v, b.current_a, b.consumed_mah, b.energy_consumed_j, b.remaining_pct) == (None,) * 5
    assert b.impossible == ()


@pytest.mark.parametrize("voltage_mv, remaining_pct, expected", [
    (0, 50, set()),  # no battery monitor: unknown, not impossible
    (12000, 101, {("SYS_STATUS.battery_remaining", "outside 0-100 %")}),
    (12000, -5, {("SYS_STATUS.battery_remaining", "outside 0-100 %")}),
])
def test_impossible_voltage_and_percentage_are_none(voltage_mv, remaining_pct, expected):
    s = tm.decode(wire(sys_status(MAV, voltage_mv, 300, remaining_pct)), 3.0)
    assert set(s.impossible) == expected
    assert (s.voltage_v is None) == (voltage_mv == 0)
    assert (s.remaining_pct is None) == any(f.endswith("battery_remaining") for f, _ in expected)
    assert s.current_a == 3.0


def test_an_absurd_pack_voltage_is_impossible():
    # 80 V, sent as MAVLink says for packs above 65.534 V: cell 0 = UINT16_MAX - 1, cell 1 the rest.
    cells = [65534, 80000 - 65534] + [NO_CELL] * 8
    b = tm.decode(wire(MAV.battery_status_encode(0, 0, 0, 32767, cells, 250, 1200, 520, 77)), 3.0)
    assert b.voltage_v is None and b.impossible == (("BATTERY_STATUS.voltages", "above 70 V"),)
    cells = [25000, 25000] + [NO_CELL] * 8  # a 50 V pack is possible
    assert tm.decode(wire(MAV.battery_status_encode(0, 0, 0, 32767, cells, 250, 1200, 520, 77)), 3.0).voltage_v == 50.0


def test_negative_energy_consumed_is_impossible():
    b = tm.decode(wire(battery_status(MAV, 11850, 250, 1200, -40, 77)), 3.0)
    assert b.energy_consumed_j is None and b.impossible == (("BATTERY_STATUS.energy_consumed", "negative"),)


class Px4Peer:
    """A PX4-flavoured vehicle on the far end of a pipe, sending what it is told to (test only)."""

    def __init__(self, end):
        self.mav = mavlink2.MAVLink(end, srcSystem=1, srcComponent=1)
        self.heartbeat()

    def heartbeat(self):
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4, 0, 0,
                                mavlink2.MAV_STATE_ACTIVE)

    def send(self, msg):
        self.mav.send(msg)


def config() -> MissionConfig:
    return MissionConfig(origin=GeoOrigin(46.518, 6.566, 400.0), area=Area(600.0, 600.0), alt_m=80.0,
                         airspeed_mps=15.8, loiter_radius_m=60.0, planner=PlannerParams(), capacity_wh=24.0,
                         reserve_pct=20.0, home_en=(0.0, 0.0))


def fly(messages_at_t) -> tuple[Mission, Link]:
    """A Mission on a Link to a Px4Peer; messages_at_t(t_s, peer.mav) -> messages, sent each second."""
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    peer = Px4Peer(far)
    link = Link(onboard, request_home=False, max_tries=1000)  # the peer never answers the scan upload
    mission = Mission(link, frames=None, config=config(), logs=None, rng=np.random.default_rng(1))
    for k in range(20):
        clock["t"] = float(k)
        peer.heartbeat()
        for msg in messages_at_t(clock["t"], peer.mav):
            peer.send(msg)
        mission.tick()
    return mission, link


def test_a_mission_on_px4s_simulated_battery_has_no_power_estimate_and_counts_why():
    mission, link = fly(lambda t, mav: [sys_status(mav, 16200, PX4_SIM_CA, PX4_SIM_PCT),
                                        battery_status(mav, 16200, PX4_SIM_CA, PX4_SIM_MAH, PX4_SIM_HJ, PX4_SIM_PCT)])
    # As without battery telemetry: no power, so the reserve rule is not evaluated (never a negative power).
    assert mission.power_w is None
    assert mission.remaining_wh == pytest.approx(12.0)  # the 50 % is a possible value: kept
    assert link.impossible == {"SYS_STATUS.current_battery": {"negative (charging)": 20},
                               "BATTERY_STATUS.current_battery": {"negative (charging)": 20},
                               "BATTERY_STATUS.current_consumed": {"negative": 20}}
    # The same pack drawing +1 A gives a positive power: the test above can fail.
    mission, link = fly(lambda t, mav: [sys_status(mav, 16200, 100, PX4_SIM_PCT)])
    assert mission.power_w == pytest.approx(16.2) and link.impossible == {}


# --------------------------------------------------------------------- wind
@pytest.mark.parametrize("from_deg", [45.0, 60.0, 200.0, 330.0])
def test_wind_cov_gives_the_direction_the_wind_comes_from(from_deg):
    speed = 8.0
    # The air moves towards from_deg + 180: its north / east velocity (NED), as PX4 fills wind_x / wind_y.
    to = math.radians(from_deg + 180.0)
    north, east = speed * math.cos(to), speed * math.sin(to)
    w = tm.decode(wire(wind_cov(MAV, north, east, 0.3, time_usec=12_500_000)), 99.0)
    assert w.source == "WIND_COV" and w.t_s == 12.5
    assert w.from_deg == pytest.approx(from_deg, abs=1e-4) and w.speed_mps == pytest.approx(speed, rel=1e-6)
    assert w.speed_z_mps == pytest.approx(0.3)


def test_wind_cov_from_the_north_east_blows_south_west():
    s = 10.0 / math.sqrt(2.0)
    w = tm.decode(wire(wind_cov(MAV, -s, -s)), 1.0)  # air moving south-west
    assert w.from_deg == pytest.approx(45.0, abs=1e-4) and w.speed_mps == pytest.approx(10.0, rel=1e-6)
    e, n = wind_to_en(w.speed_mps, w.from_deg)
    assert (e, n) == (pytest.approx(-s, rel=1e-5), pytest.approx(-s, rel=1e-5))


def test_wind_cov_with_unknown_horizontal_wind_is_ignored():
    nan = float("nan")
    assert tm.decode(wire(wind_cov(MAV, nan, nan)), 1.0) is None
    assert tm.decode(wire(wind_cov(MAV, 3.0, nan)), 1.0) is None
    w = tm.decode(wire(wind_cov(MAV, 3.0, 0.0, nan)), 1.0)  # only the vertical unknown: keep the horizontal
    assert w.from_deg == pytest.approx(180.0) and w.speed_z_mps is None


def test_the_mission_takes_its_wind_from_px4s_wind_cov_and_skips_unknowns():
    s = 6.0 / math.sqrt(2.0)

    def messages(t, mav):
        stamp = int((t + 1.0) * 1e6)  # PX4 stamps WIND_COV with its boot clock
        if t < 10.0:
            return [wind_cov(mav, -s, -s, time_usec=stamp)]  # from the north-east at 6 m/s
        return [wind_cov(mav, float("nan"), float("nan"), time_usec=stamp)]

    mission, _ = fly(messages)
    e, n = mission.wind_en
    assert e == pytest.approx(-s, rel=1e-5) and n == pytest.approx(-s, rel=1e-5)
