"""The onboard command layer (cosim.onboard.mavlink.link) against the simulated ArduPlane, lock-stepped in memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.onboard.mavlink import telemetry as tm
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.sim.mavlink.endpoint import MavlinkVehicle
from cosim.sim.flight.vehicle import Vehicle

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)


class Rig:
    """Real Vehicle + MavlinkVehicle + Link over an in-memory pipe, stepped together."""

    def __init__(self, seed: int = 3, start=(100.0, 100.0, 80.0, 0.0), **vehicle_kw):
        self.vehicle = Vehicle(ORIGIN, start, seed=seed, **vehicle_kw)
        onboard_end, vehicle_end = memory_pipe(lambda: self.vehicle.t_s)
        self.mav = MavlinkVehicle(self.vehicle, vehicle_end, np.random.default_rng(seed))
        self.link = Link(onboard_end)
        self.events: list = []

    def run(self, seconds: float, until=None) -> list:
        """Step 1/60 s at a time; stop early when until() is true. Returns the new events."""
        new = []
        t_end = self.vehicle.t_s + seconds
        while self.vehicle.t_s < t_end:
            self.vehicle.step(2)
            self.mav.tick()
            new += self.link.poll()
            if until is not None and until():
                break
        self.events += new
        return new

    def do(self, pending, seconds: float = 10.0):
        self.run(seconds, until=lambda: pending.done)
        assert pending.done, pending
        return pending

    def connect(self):
        self.run(5.0, until=lambda: self.link.connected)
        assert self.link.connected
        return self

    def enu(self, events):
        """(N, 3) ENU of the Position events."""
        pos = [e for e in events if isinstance(e, tm.Position)]
        return np.array([ORIGIN.to_enu(p.lat_deg, p.lon_deg, p.alt_m) for p in pos])


def test_heartbeat_handshake_identifies_an_arduplane_and_reports_its_mode():
    rig = Rig()
    seen_by_vehicle = []
    rig.mav.add_hook(lambda d, raw, t: seen_by_vehicle.append((d, raw)))
    rig.connect()
    info = rig.link.vehicle
    assert (info.sysid, info.compid) == (1, 1)
    rig.do(rig.link.home_request)
    home_e, home_n = rig.vehicle.autopilot.home_en
    assert ORIGIN.to_enu(*rig.link.home)[:2] == pytest.approx((home_e, home_n), abs=0.05)
    assert info.mav_type == mavlink2.MAV_TYPE_FIXED_WING and info.flavour == "ardupilot"
    rig.run(2.0)
    modes = [e for e in rig.events if isinstance(e, tm.ModeChange)]
    assert modes and modes[0].mode == "LOITER" and modes[0].previous is None
    # The vehicle heard our companion-computer heartbeat (sysid 1, compid 191).
    parser = mavlink2.MAVLink(None)
    heard = [parser.decode(bytearray(raw)) for d, raw in seen_by_vehicle if d == "in"]
    hbs = [m for m in heard if m.get_type() == "HEARTBEAT"]
    assert hbs and hbs[0].type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert (hbs[0].get_srcSystem(), hbs[0].get_srcComponent()) == (1, 191)
    assert rig.link.sent > 0 and rig.link.received > 20
    # Every telemetry event carries vehicle time, never ahead of the simulation.
    assert all(0.0 <= e.t_s <= rig.vehicle.t_s + 1e-9 for e in rig.events)


def test_set_mode_guided_is_accepted_and_the_heartbeat_follows():
    rig = Rig().connect()
    cmd = rig.do(rig.link.set_mode("GUIDED"))
    assert cmd.accepted and cmd.tries == 1
    rig.run(1.5)
    assert rig.link.mode == "GUIDED"
    bad = rig.do(rig.link.command_long(mavlink2.MAV_CMD_DO_SET_MODE, 1, 99))
    assert bad.result == mavlink2.MAV_RESULT_FAILED and not bad.accepted and "FAILED" in bad.error


def test_reposition_with_radius_circles_that_point_at_that_radius():
    rig = Rig().connect()
    centre_e, centre_n, radius = 450.0, 380.0, 70.0
    lat, lon, _ = ORIGIN.to_geodetic(centre_e, centre_n, 0.0)
    cmd = rig.do(rig.link.reposition(lat, lon, 90.0, radius_m=radius, clockwise=True))
    assert cmd.accepted
    rig.run(150.0)                                 # fly there and settle
    track = rig.enu(rig.run(120.0))                # two more minutes on the circle
    r = np.hypot(track[:, 0] - centre_e, track[:, 1] - centre_n)
    assert abs(r.mean() - radius) < 5.0, r.mean()
    assert r.std() < 4.0
    assert abs(track[:, 2].mean() - 90.0) < 4.0
    # Clockwise seen from above: the bearing from the centre increases.
    bearing = np.unwrap(np.arctan2(track[:, 0] - centre_e, track[:, 1] - centre_n))
    assert bearing[-1] - bearing[0] > 2 * math.pi
    assert rig.link.mode == "GUIDED"


def test_reposition_counter_clockwise_turns_the_other_way():
    rig = Rig(seed=5).connect()
    lat, lon, _ = ORIGIN.to_geodetic(300.0, 300.0, 0.0)
    assert rig.do(rig.link.reposition(lat, lon, 80.0, radius_m=60.0, clockwise=False)).accepted
    rig.run(120.0)
    track = rig.enu(rig.run(60.0))
    bearing = np.unwrap(np.arctan2(track[:, 0] - 300.0, track[:, 1] - 300.0))
    assert bearing[-1] - bearing[0] < -math.pi


def test_reposition_without_the_change_mode_flag_is_refused_outside_guided():
    rig = Rig().connect()
    lat, lon, _ = ORIGIN.to_geodetic(300.0, 300.0, 0.0)
    x, y = int(lat * 1e7), int(lon * 1e7)
    no_flag = rig.do(rig.link.command_int(mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                          -1, 0, 60, 0, x, y, 80.0))
    assert no_flag.result == mavlink2.MAV_RESULT_FAILED        # ArduPlane: not GUIDED, no flag
    assert rig.do(rig.link.set_mode("GUIDED")).accepted
    again = rig.do(rig.link.command_int(mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        -1, 0, 60, 0, x, y, 80.0))
    assert again.accepted                                      # already GUIDED: taken
    zero = rig.do(rig.link.command_int(mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                       -1, 1, 60, 0, 0, 0, 80.0))
    assert zero.result == mavlink2.MAV_RESULT_DENIED           # lat/lon 0,0 is not a location


def test_mission_upload_then_auto_flies_the_waypoints():
    rig = Rig().connect()
    legs_en = [(300.0, 100.0), (600.0, 350.0), (300.0, 600.0)]
    wps = [ORIGIN.to_geodetic(e, n, 0.0)[:2] + (85.0,) for e, n in legs_en]
    mission = rig.do(rig.link.upload_mission(wps))
    assert mission.accepted and mission.count == 4             # home + 3
    assert len(rig.vehicle.autopilot.mission) == 3
    assert rig.do(rig.link.start_mission()).accepted
    track = rig.enu(rig.run(150.0))
    for e, n in legs_en:
        closest = np.min(np.hypot(track[:, 0] - e, track[:, 1] - n))
        assert closest < 40.0, (e, n, closest)
    reached = [e.seq for e in rig.events if isinstance(e, tm.MissionProgress) and e.reached]
    assert reached == [1, 2, 3]                                # the last one when the mission completes
    assert rig.vehicle.autopilot.mission_done
    assert rig.link.mode == "AUTO"


def test_return_to_launch_switches_to_rtl_and_comes_home():
    rig = Rig(start=(700.0, 700.0, 80.0, 90.0)).connect()
    cmd = rig.do(rig.link.return_to_launch())
    assert cmd.accepted
    rig.run(1.5)
    assert rig.link.mode == "RTL"
    track = rig.enu(rig.run(150.0))
    home_e, home_n = rig.vehicle.autopilot.home_en
    d = np.hypot(track[-60:, 0] - home_e, track[-60:, 1] - home_n)
    assert d.max() < 120.0                                     # loitering round home


def test_param_read_and_set():
    rig = Rig().connect()
    read = rig.do(rig.link.get_param("WP_LOITER_RAD"))
    assert read.accepted and read.value == pytest.approx(rig.vehicle.autopilot.params["WP_LOITER_RAD"])
    write = rig.do(rig.link.set_param("WP_LOITER_RAD", 75.0))
    assert write.accepted and write.value == pytest.approx(75.0)
    assert rig.vehicle.autopilot.params["WP_LOITER_RAD"] == pytest.approx(75.0)
    refused = rig.do(rig.link.set_param("LIM_ROLL_CD", 9000.0))     # 90 deg bank: out of range
    assert not refused.accepted and "kept" in refused.error
    assert rig.vehicle.autopilot.params["LIM_ROLL_CD"] != pytest.approx(9000.0)


def test_change_speed_only_in_guided_and_unsupported_commands():
    rig = Rig().connect()
    loiter = rig.do(rig.link.change_speed(18.0))
    assert loiter.result == mavlink2.MAV_RESULT_FAILED        # ArduPlane: GUIDED/AUTO only
    rig.do(rig.link.set_mode("GUIDED"))
    assert rig.do(rig.link.change_speed(18.0)).accepted
    assert rig.vehicle.autopilot.airspeed_dem_mps == pytest.approx(18.0)
    orbit = rig.do(rig.link.command_int(mavlink2.MAV_CMD_DO_ORBIT, mavlink2.MAV_FRAME_GLOBAL_INT, 50))
    assert orbit.result == mavlink2.MAV_RESULT_UNSUPPORTED and "UNSUPPORTED" in orbit.error


class SilentVehicle:
    """The far end of a pipe that sends one HEARTBEAT and then never answers (test only)."""

    def __init__(self, end, autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA):
        self.end = end
        self.mav = mavlink2.MAVLink(end, srcSystem=1, srcComponent=1)
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, autopilot, 0, 0, mavlink2.MAV_STATE_ACTIVE)
        self.parser = mavlink2.MAVLink(None)
        self.heard = []

    def drain(self):
        self.heard += self.parser.parse_buffer(self.end.read()) or []
        return self.heard


def test_a_command_never_acknowledged_is_resent_then_times_out():
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    silent = SilentVehicle(far)
    link = Link(onboard, retry_interval_s=1.0, max_tries=4)
    link.poll()
    assert link.connected
    cmd = link.set_mode("RTL")
    while not cmd.done and clock["t"] < 30.0:
        clock["t"] += 0.1
        link.poll()
    assert cmd.done and cmd.result is None and not cmd.accepted
    assert "timed out" in cmd.error and cmd.tries == 4
    assert clock["t"] == pytest.approx(4.0, abs=0.15)         # 4 sends, 1 s apart, then give up
    sent = [m for m in silent.drain() if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_DO_SET_MODE]
    assert [m.confirmation for m in sent] == [0, 1, 2, 3]
    assert all(m.param2 == 11 for m in sent)
    assert link.home_request.done and "timed out" in link.home_request.error   # nobody sent HOME_POSITION


def test_wait_vehicle_raises_user_error_when_nobody_answers():
    clock = {"t": 0.0}
    onboard, _far = memory_pipe(lambda: clock["t"])
    link = Link(onboard)

    def fake_sleep(dt):
        clock["t"] += 0.5

    with pytest.raises(UserError, match="no MAVLink vehicle answered on memory within 3 s"):
        link.wait_vehicle(timeout_s=3.0, sleep=fake_sleep)


def test_px4_flavour_uses_do_orbit_and_main_sub_modes():
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    px4 = SilentVehicle(far, autopilot=mavlink2.MAV_AUTOPILOT_PX4)
    link = Link(onboard)
    link.poll()
    assert link.flavour == "px4"
    link.reposition(46.501, 6.601, 80.0, radius_m=60.0, clockwise=False)
    link.set_mode("AUTO")
    heard = px4.drain()
    orbit = next(m for m in heard if m.get_type() == "COMMAND_INT")
    assert orbit.command == mavlink2.MAV_CMD_DO_ORBIT and orbit.param1 == pytest.approx(-60.0)
    assert orbit.x == 465010000 and orbit.y == 66010000
    mode = next(m for m in heard if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_DO_SET_MODE)
    assert (mode.param1, mode.param2, mode.param3) == (1, 4, 4)   # custom, AUTO, MISSION
    assert tm.px4_mode_name((4 << 16) | (3 << 24)) == "AUTO.LOITER"


def test_messages_from_another_system_are_ignored_once_the_vehicle_is_known():
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    SilentVehicle(far)
    link = Link(onboard)
    link.poll()
    intruder = mavlink2.MAVLink(far, srcSystem=7, srcComponent=1)
    intruder.global_position_int_send(1000, 1, 2, 3, 4, 0, 0, 0, 0)
    assert link.poll() == []
    mine = mavlink2.MAVLink(far, srcSystem=1, srcComponent=1)
    mine.global_position_int_send(2500, 465000000, 66000000, 480000, 80000, 100, -200, 0, 9000)
    (pos,) = link.poll()
    assert isinstance(pos, tm.Position) and pos.t_s == 2.5 and pos.relative_alt_m == 80.0
    assert pos.vel_ned_mps == (1.0, -2.0, 0.0) and pos.heading_deg == 90.0
    assert link.vehicle_time_s == 2.5


def test_waypoints_flown_as_successive_repositions():
    from cosim.onboard.mavlink.link import RepositionRoute

    rig = Rig().connect()
    legs_en = [(350.0, 150.0), (500.0, 450.0)]
    route = RepositionRoute(rig.link, [ORIGIN.to_geodetic(e, n, 0.0)[:2] + (80.0,) for e, n in legs_en],
                            acceptance_m=35.0, radius_m=60.0)
    route.start()
    commanded = []
    t_end = rig.vehicle.t_s + 150.0
    while rig.vehicle.t_s < t_end and not route.done:
        for ev in rig.run(0.5):
            if isinstance(ev, tm.Position):
                route.update(ev)
        commanded.append(route.index)
    assert route.done and route.error is None and route.index == 1
    assert commanded[0] == 0 and commanded[-1] == 1
    assert rig.vehicle.autopilot.target_en == pytest.approx(legs_en[1], abs=0.1)
    assert rig.link.mode == "GUIDED"


def test_companion_heartbeat_is_1_hz_on_the_link_clock_whatever_the_poll_rate():
    for poll_dt in (0.05, 0.3):
        clock = {"t": 0.0}
        onboard, far = memory_pipe(lambda: clock["t"])
        peer = SilentVehicle(far)
        link = Link(onboard, request_home=False)
        while clock["t"] < 100.0 - 1e-9:
            link.poll()
            clock["t"] += poll_dt
        hbs = [m for m in peer.drain() if m.get_type() == "HEARTBEAT"]
        assert len(hbs) == 100, (poll_dt, len(hbs))


def test_in_progress_ack_holds_the_resends_until_the_final_answer():
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    peer = SilentVehicle(far)
    link = Link(onboard, retry_interval_s=1.0, max_tries=3, request_home=False)
    link.poll()
    cmd = link.return_to_launch()
    for step in range(60):                     # 6 s: the vehicle says "in progress" every 0.5 s
        clock["t"] += 0.1
        if step % 5 == 0:
            peer.mav.command_ack_send(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink2.MAV_RESULT_IN_PROGRESS)
        link.poll()
    assert not cmd.done and cmd.tries == 1                 # never re-sent while in progress
    peer.mav.command_ack_send(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink2.MAV_RESULT_ACCEPTED)
    link.poll()
    assert cmd.done and cmd.accepted and cmd.error is None


def test_two_commands_of_one_kind_are_answered_in_order():
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    peer = SilentVehicle(far)
    link = Link(onboard, request_home=False)
    link.poll()
    first = link.set_message_interval("GLOBAL_POSITION_INT", 5.0)
    second = link.set_message_interval("WIND", 0.0)
    sent = [m for m in peer.drain() if m.get_type() == "COMMAND_LONG"]
    assert [(m.param1, m.param2) for m in sent] == [(33.0, 200000.0), (168.0, -1.0)]
    peer.mav.command_ack_send(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAV_RESULT_ACCEPTED)
    peer.mav.command_ack_send(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAV_RESULT_DENIED)
    link.poll()
    assert first.accepted and second.result == mavlink2.MAV_RESULT_DENIED


def test_decode_converts_units_and_marks_unknowns():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = mav.sys_status_encode(0, 0, 0, 0, 11850, -1, -1, 0, 0, 0, 0, 0, 0)
    b = tm.decode(raw, 7.0)
    assert (b.t_s, b.voltage_v, b.current_a, b.remaining_pct) == (7.0, 11.85, None, None)
    cells = [3950, 3940, 3960] + [65535] * 7
    b = tm.decode(mav.battery_status_encode(0, 0, 0, 0, cells, 250, 1200, 520, 77), 7.0)
    assert b.voltage_v == pytest.approx(11.85) and b.current_a == 2.5 and b.consumed_mah == 1200
    assert b.energy_consumed_j == 52000 and b.remaining_pct == 77
    unix = tm.decode(mav.gps_raw_int_encode(1_704_067_200_000_000, 3, 0, 0, 0, 65535, 65535, 65535, 65535, 255), 9.5)
    assert unix.t_s == 9.5 and unix.eph is None and unix.satellites is None and unix.h_acc_m is None
    boot = tm.decode(mav.gps_raw_int_encode(4_200_000, 3, 1, 2, 3000, 90, 150, 1580, 9000, 12), 9.5)
    assert boot.t_s == 4.2 and boot.eph == 0.9 and boot.groundspeed_mps == 15.8 and boot.course_deg == 90.0
    w = tm.decode(mav.wind_encode(-90.0, 5.0, 0.2), 1.0)
    assert w.from_deg == 270.0 and w.speed_mps == 5.0
    assert tm.decode(mav.statustext_encode(4, b"Mode GUIDED"), 1.0).text == "Mode GUIDED"
    assert tm.decode(mav.radio_status_encode(0, 0, 0, 0, 0, 0, 0), 1.0) is None


def test_commands_params_and_missions_get_through_a_lossy_link():
    """30 % of packets lost each way: the re-sends still get every request through."""
    vehicle = Vehicle(ORIGIN, (100.0, 100.0, 80.0, 0.0), seed=6)
    onboard_end, vehicle_end = memory_pipe(lambda: vehicle.t_s, loss_prob=0.3, rng=np.random.default_rng(6))
    mav = MavlinkVehicle(vehicle, vehicle_end, np.random.default_rng(6))
    link = Link(onboard_end, max_tries=10)

    def until(done, seconds=60.0):
        t_end = vehicle.t_s + seconds
        while vehicle.t_s < t_end and not done():
            vehicle.step(2)
            mav.tick()
            link.poll()
        assert done()

    until(lambda: link.connected)
    cmds = [link.set_mode("GUIDED"), link.change_speed(17.0), link.set_message_interval("WIND", 2.0)]
    param = link.set_param("WP_LOITER_RAD", 70.0)
    wps = [ORIGIN.to_geodetic(e, n, 0.0)[:2] + (85.0,) for e, n in [(300, 100), (600, 300), (300, 600), (100, 300)]]
    until(lambda: all(c.done for c in cmds) and param.done)
    mission = link.upload_mission(wps)
    until(lambda: mission.done)
    # (change_speed may overtake a lost-and-re-sent set_mode and be FAILED outside GUIDED: not checked)
    assert all(c.accepted for c in cmds[::2]), cmds
    assert param.accepted and mission.accepted, (param, mission)
    assert len(vehicle.autopilot.mission) == 4
    assert onboard_end.writes_dropped > 0 and vehicle_end.writes_dropped > 0
    assert max(c.tries for c in cmds) > 1                    # some had to be re-sent


def test_lossy_pipe_needs_its_generator():
    with pytest.raises(ValueError, match="needs rng"):
        memory_pipe(lambda: 0.0, loss_prob=0.1)


@pytest.mark.parametrize("autopilot, ready", [(mavlink2.MAV_AUTOPILOT_PX4, True),
                                              (mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, False)])
def test_px4_uninit_is_a_failing_preflight_check_not_a_boot(autopilot, ready):
    # PX4 main (HEARTBEAT.hpp) reports MAV_STATE_UNINIT whenever a pre-flight check fails - airframe
    # 1030 before the eBee parameters: "No connection to the GCS". A real PX4 SITL sat in it for the
    # whole 300 s the mission waits, which then ended not_ready before the user could load them.
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    mav = mavlink2.MAVLink(far, srcSystem=1, srcComponent=1)
    mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, autopilot, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                       mavlink2.MAV_STATE_UNINIT)
    mav.home_position_send(465180000, 65660000, 400000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
    mav.global_position_int_send(1000, 465180000, 65660000, 402000, 2000, 0, 0, 0, 0)
    link = Link(onboard)
    link.poll()
    if ready:
        assert link.not_ready_for_mission() is None
    else:
        assert link.not_ready_for_mission() == "vehicle INITIALISING (MAV_STATE_UNINIT)"
    mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, autopilot, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                       mavlink2.MAV_STATE_CALIBRATING)
    link.poll()
    assert link.not_ready_for_mission() == "vehicle INITIALISING (MAV_STATE_CALIBRATING)"   # calibrating: wait
