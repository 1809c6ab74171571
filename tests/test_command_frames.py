"""Every altitude the command layer sends, in the frame its receiver reads it in, at a site
far above sea level (issue 17: a PX4 orbit given the height above home instead of AMSL
puts the aircraft under the ground as soon as home is not at sea level).

The frames (MAVLink common.xml): MAV_FRAME_GLOBAL_INT takes z in metres AMSL,
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT in metres above home. The commands sent here are
the bytes on the link, parsed back with pymavlink.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.onboard.mavlink.link import TAKEOFF_PITCH_DEG, Link
from cosim.onboard.mavlink.transport import memory_pipe

HOME = (46.5, 6.6, 1650.0)       # lat, lon deg, m AMSL: an alpine strip
CIRCLE_REL_M = 80.0              # height above home the planner asks for
GLOBAL = mavlink2.MAV_FRAME_GLOBAL_INT
RELATIVE = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


class FarEnd:
    """The autopilot's end of the pipe: a HEARTBEAT, optionally HOME_POSITION and a position;
    answers MISSION_COUNT and MISSION_REQUESTs the way both firmwares do (test only)."""

    def __init__(self, end, autopilot, home=True, position_alt_m=None):
        self.end = end
        self.mav = mavlink2.MAVLink(end, srcSystem=1, srcComponent=1)
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, autopilot, 0, 0, mavlink2.MAV_STATE_ACTIVE)
        lat, lon = int(HOME[0] * 1e7), int(HOME[1] * 1e7)
        if home:
            self.mav.home_position_send(lat, lon, int(HOME[2] * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        if position_alt_m is not None:  # airborne at position_alt_m AMSL, CIRCLE_REL_M above home
            self.mav.global_position_int_send(1000, lat, lon, int(position_alt_m * 1000),
                                              int(CIRCLE_REL_M * 1000), 0, 0, 0, 0)
        self.parser = mavlink2.MAVLink(None)
        self.heard = []

    def pump(self):
        for m in self.parser.parse_buffer(self.end.read()) or []:
            self.heard.append(m)
            if m.get_type() == "MISSION_COUNT":
                self.count = m.count
                self.mav.mission_request_int_send(m.get_srcSystem(), m.get_srcComponent(), 0)
            elif m.get_type() == "MISSION_ITEM_INT":
                if m.seq + 1 < self.count:
                    self.mav.mission_request_int_send(m.get_srcSystem(), m.get_srcComponent(), m.seq + 1)
                else:
                    self.mav.mission_ack_send(m.get_srcSystem(), m.get_srcComponent(), 0)

    def sent(self, kind):
        return [m for m in self.heard if m.get_type() == kind]


def _rig(autopilot, **far_kw):
    clock = {"t": 0.0}
    onboard, far_end = memory_pipe(lambda: clock["t"])
    far = FarEnd(far_end, autopilot, **far_kw)
    link = Link(onboard)
    link.poll()
    assert link.connected or link.vehicle is not None

    def settle(pending):
        for _ in range(50):
            far.pump()
            clock["t"] += 0.05
            link.poll()
            if pending.done:
                break
        return pending
    return link, far, settle


def _upload(link, far, settle):
    wps = [(46.501, 6.601, CIRCLE_REL_M), (46.502, 6.602, CIRCLE_REL_M + 20.0)]
    mission = settle(link.upload_mission(wps, takeoff_alt_m=40.0))
    assert mission.done and mission.accepted, mission
    return sorted(far.sent("MISSION_ITEM_INT"), key=lambda m: m.seq)


def test_px4_orbit_altitude_is_amsl_home_plus_the_relative_height():
    link, far, settle = _rig(mavlink2.MAV_AUTOPILOT_PX4)
    assert link.flavour == "px4" and link.home[2] == pytest.approx(HOME[2])
    link.reposition(46.501, 6.601, CIRCLE_REL_M, radius_m=60.0)
    far.pump()
    (orbit,) = far.sent("COMMAND_INT")
    assert orbit.command == mavlink2.MAV_CMD_DO_ORBIT and orbit.frame == GLOBAL
    assert orbit.z == pytest.approx(HOME[2] + CIRCLE_REL_M, abs=0.01)   # 1730 m AMSL, not 80 m
    assert (orbit.x, orbit.y) == (465010000, 66010000)


def test_px4_orbit_before_home_position_takes_home_from_the_position_report():
    # No HOME_POSITION yet: home AMSL = position AMSL - height above home (both in GLOBAL_POSITION_INT).
    link, far, settle = _rig(mavlink2.MAV_AUTOPILOT_PX4, home=False, position_alt_m=HOME[2] + CIRCLE_REL_M)
    assert link.home is None and link.last_position is not None
    link.reposition(46.501, 6.601, 100.0, radius_m=60.0)
    far.pump()
    (orbit,) = far.sent("COMMAND_INT")
    assert orbit.frame == GLOBAL and orbit.z == pytest.approx(HOME[2] + 100.0, abs=0.01)


def test_arduplane_reposition_is_relative_to_home():
    link, far, settle = _rig(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert link.flavour == "ardupilot"
    link.reposition(46.501, 6.601, CIRCLE_REL_M, radius_m=60.0, clockwise=False)
    far.pump()
    (rep,) = far.sent("COMMAND_INT")
    assert rep.command == mavlink2.MAV_CMD_DO_REPOSITION and rep.frame == RELATIVE
    assert rep.z == pytest.approx(CIRCLE_REL_M) and rep.param3 == pytest.approx(60.0) and rep.param4 == 1.0
    assert (rep.x, rep.y) == (465010000, 66010000)


def test_arduplane_mission_home_item_is_amsl_and_the_rest_relative():
    link, far, settle = _rig(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
    items = _upload(link, far, settle)
    assert all(m.current == 0 and m.autocontinue == 1 for m in items)   # flown one after the other
    # NAV_WAYPOINT: no hold, the autopilot's own acceptance and pass radii (0), yaw free;
    # NAV_TAKEOFF: param1 the minimum climb pitch
    assert [(m.param1, m.param2, m.param3, m.param4) for m in items if m.command == mavlink2.MAV_CMD_NAV_WAYPOINT] \
        == [(0.0, 0.0, 0.0, 0.0)] * 3
    assert items[1].param1 == pytest.approx(TAKEOFF_PITCH_DEG) and TAKEOFF_PITCH_DEG > 0
    got = [(m.seq, m.frame, m.command, m.x, m.y, round(m.z, 3)) for m in items]
    assert got == [
        (0, GLOBAL, mavlink2.MAV_CMD_NAV_WAYPOINT, 465000000, 66000000, HOME[2]),     # home, AMSL
        (1, RELATIVE, mavlink2.MAV_CMD_NAV_TAKEOFF, 465010000, 66010000, 40.0),
        (2, RELATIVE, mavlink2.MAV_CMD_NAV_WAYPOINT, 465010000, 66010000, CIRCLE_REL_M),
        (3, RELATIVE, mavlink2.MAV_CMD_NAV_WAYPOINT, 465020000, 66020000, CIRCLE_REL_M + 20.0),
    ]


def test_px4_mission_has_no_home_item_and_relative_heights():
    link, far, settle = _rig(mavlink2.MAV_AUTOPILOT_PX4)
    items = _upload(link, far, settle)
    got = [(m.seq, m.frame, m.command, m.x, m.y, round(m.z, 3)) for m in items]
    assert got == [
        (0, RELATIVE, mavlink2.MAV_CMD_NAV_TAKEOFF, 465010000, 66010000, 40.0),
        (1, RELATIVE, mavlink2.MAV_CMD_NAV_WAYPOINT, 465010000, 66010000, CIRCLE_REL_M),
        (2, RELATIVE, mavlink2.MAV_CMD_NAV_WAYPOINT, 465020000, 66020000, CIRCLE_REL_M + 20.0),
    ]
