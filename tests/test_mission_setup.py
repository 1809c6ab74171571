"""The mission's setup against a booting ArduPlane: readiness, home, NO_SPACE, take-off, endings.

What ArduPlane SITL did to the mission (defects 10 and 13), replayed without
firmware: `FakePlane` below speaks real MAVLink bytes (pymavlink, ardupilotmega
dialect) over the in-memory pipe and behaves as ArduPlane does at boot - mode
INITIALISING with system_status BOOT, MISSION_ACK MAV_MISSION_NO_SPACE to an
upload while its mission storage is not up, HOME_POSITION only once home is
set (possibly before the companion has seen a HEARTBEAT), STANDBY on the
ground and disarmed. The onboard Mission and Link are the real ones; time is the
fake's, so every wait is on the vehicle's clock.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.cosim import mission_config
from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.link import TAKEOFF_PITCH_DEG, Link
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.onboard.mission import NO_SPACE_RETRY_S, NO_SPACE_TRIES, Mission
from cosim.scenario import load_scenario
from tests.test_cosim import SMALL

ORIGIN = GeoOrigin(46.5180, 6.5660, 400.0)
HOME = (46.5181234, 6.5662345, 401.5)  # lat, lon deg, alt m AMSL: not the origin, to tell them apart
TICK_S = 0.05
INITIALISING, MANUAL, AUTO = 16, 0, 10


class FakePlane:
    """A booting ArduPlane as the companion computer sees it (sysid 1, compid 1).

    boot_s:      INITIALISING / MAV_STATE_BOOT until then; an upload meanwhile is answered NO_SPACE
    home_s:      home is set (and HOME_POSITION sent once) at this time; None: never
    refusals:    MISSION_ACK results for the first uploads after boot (then: accepted)
    always:      every upload answered with this result (None: follow `refusals`)
    airborne:    flying at 80 m above home at 16 m/s (else on the ground, at rest, disarmed)
    answer_home: answer REQUEST_MESSAGE(HOME_POSITION) once home is set
    announce_home: send HOME_POSITION by itself when home is set (ArduPilot does)
    """

    def __init__(self, end, clock, *, boot_s=0.0, home_s=0.0, refusals=(), always=None, airborne=False,
                 answer_home=True, announce_home=True):
        self.end, self.clock = end, clock
        self.mav = mavlink2.MAVLink(self, srcSystem=1, srcComponent=1)
        self.boot_s, self.home_s = boot_s, home_s
        self.refusals, self.always = list(refusals), always
        self.airborne, self.answer_home = airborne, answer_home
        self.mode = MANUAL
        self.home_sent = not announce_home
        self.next_hb_s = self.next_pos_s = 0.0
        self.counts: list[float] = []          # vehicle time of each MISSION_COUNT received
        self.uploads: list[list] = []          # each accepted mission's MISSION_ITEM_INTs
        self.commands: list[int] = []          # MAV_CMD of each COMMAND_LONG received
        self.command_msgs: list = []           # each COMMAND_LONG received
        self.heartbeats: list[float] = []      # vehicle time of each companion HEARTBEAT received
        self.boot_at = 0.0                     # clock reading of the last boot (reboot() sets it)
        self.pos_period_s = 0.25               # GLOBAL_POSITION_INT period (its time_boot_ms: the vehicle clock)
        self._items: list | None = None
        self._count = 0

    def write(self, buf) -> None:  # pymavlink's output file
        self.end.write(bytes(buf))

    def now(self) -> float:
        """Seconds since this vehicle booted (its time_boot_ms)."""
        return self.clock() - self.boot_at

    def booting(self, t_s: float) -> bool:
        return t_s < self.boot_s

    def home_set(self, t_s: float) -> bool:
        return self.home_s is not None and t_s >= self.home_s

    def send_home(self) -> None:
        lat, lon, alt = HOME
        self.mav.send(self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                    int(round(alt * 1000)), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))

    def tick(self) -> None:
        t = self.now()
        for msg in self.mav.parse_buffer(self.end.read()) or ():
            self.handle(msg, t)
        if self.home_set(t) and not self.home_sent:
            self.home_sent = True  # ArduPilot sends HOME_POSITION when home is set
            self.send_home()
        if t >= self.next_hb_s:
            self.next_hb_s += 1.0
            booting = self.booting(t)
            state = (mavlink2.MAV_STATE_BOOT if booting else
                     mavlink2.MAV_STATE_ACTIVE if self.airborne else mavlink2.MAV_STATE_STANDBY)
            base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.airborne:
                base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            self.mav.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    base, INITIALISING if booting else self.mode, state))
        if t >= self.next_pos_s:
            self.next_pos_s += self.pos_period_s
            up = 80.0 if self.airborne else 0.0
            lat, lon, alt = HOME
            self.mav.send(self.mav.global_position_int_encode(int(round(t * 1000)), int(round(lat * 1e7)),
                                                              int(round(lon * 1e7)), int(round((alt + up) * 1000)),
                                                              int(round(up * 1000)), 1600 if self.airborne else 0,
                                                              0, 0, 9000))

    def handle(self, msg, t: float) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER:
            self.heartbeats.append(t)
        if kind == "COMMAND_LONG":
            self.commands.append(msg.command)
            self.command_msgs.append(msg)
            if msg.command == mavlink2.MAV_CMD_DO_SET_MODE:
                self.mode = int(msg.param2)
            self.mav.send(self.mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, *src))
            asks_home = (msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
                         and int(msg.param1) == mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
            if asks_home and self.answer_home and self.home_set(t):
                self.send_home()
        elif kind == "MISSION_COUNT":
            self.counts.append(t)
            if self.always is not None:
                result = self.always
            elif self.booting(t):
                result = mavlink2.MAV_MISSION_NO_SPACE  # "Only 0 items are supported"
            elif self.refusals:
                result = self.refusals.pop(0)
            else:
                self._items, self._count = [], msg.count
                self.mav.send(self.mav.mission_request_int_encode(*src, 0))
                return
            self.mav.send(self.mav.mission_ack_encode(*src, result))
        elif kind == "MISSION_ITEM_INT" and self._items is not None and msg.seq == len(self._items):
            self._items.append(msg)
            if len(self._items) < self._count:
                self.mav.send(self.mav.mission_request_int_encode(*src, len(self._items)))
            else:
                self.uploads.append(self._items)
                self._items = None
                self.mav.send(self.mav.mission_ack_encode(*src, mavlink2.MAV_MISSION_ACCEPTED))


class NoFrames:
    def frames_until(self, t_s):
        return []


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("scen") / "small.yaml"
    p.write_text(SMALL)
    return mission_config(load_scenario(p))


class Rig:
    """FakePlane + the real Link and Mission on one memory pipe, stepped TICK_S at a time."""

    def __init__(self, config, *, early_home=False, plane_cls=None, rate=1.0, **plane_kw):
        self.t = 0.0
        onboard, vehicle = memory_pipe(lambda: self.t)
        # rate: the vehicle's clock runs this many times faster than the link's (a simulation in real time x rate)
        self.plane = (plane_cls or FakePlane)(vehicle, lambda: rate * self.t, **plane_kw)
        if early_home:
            self.plane.home_sent = True
            self.plane.send_home()  # before any HEARTBEAT
        self.link = Link(onboard)
        self.reports: list[tuple[float, str]] = []
        self.mission = Mission(self.link, NoFrames(), config, None, np.random.default_rng(0),
                               report=lambda text: self.reports.append((self.t, text)))

    def run(self, seconds: float, until=None) -> "Rig":
        t_end = self.t + seconds
        while self.t < t_end and not self.mission.finished and not (until and until(self)):
            self.t = round(self.t + TICK_S, 6)
            self.plane.tick()
            self.mission.tick()
        return self

    def said(self, words: str) -> list[tuple[float, str]]:
        return [(t, text) for t, text in self.reports if words in text]


def _latlon(item) -> tuple[float, float]:
    return item.x * 1e-7, item.y * 1e-7


def test_an_initialising_vehicle_gets_the_mission_only_once_it_is_ready(config):
    rig = Rig(config, boot_s=8.0, home_s=10.0).run(40.0, until=lambda r: r.mission.phase == "scan")
    assert rig.mission.phase == "scan", rig.reports
    assert rig.plane.counts and rig.plane.counts[0] >= 10.0   # no upload while INITIALISING or homeless
    assert len(rig.plane.uploads) == 1 and len(rig.plane.counts) == 1  # so nothing was refused
    waits = [text for _, text in rig.said("waiting for the vehicle")]
    assert any("vehicle INITIALISING" in w for w in waits) and any("home position not known yet" in w for w in waits)
    assert rig.said("vehicle ready")[0][0] >= 10.0


def test_a_home_position_sent_before_the_first_heartbeat_is_kept(config):
    # Home is sent once, before the companion knows the vehicle, and never again (requests unanswered).
    rig = Rig(config, home_s=None, answer_home=False, early_home=True).run(10.0, until=lambda r: r.plane.uploads)
    assert rig.link.home == pytest.approx(HOME, abs=1e-6)
    home_item = rig.plane.uploads[0][0]
    assert home_item.seq == 0 and home_item.frame == mavlink2.MAV_FRAME_GLOBAL_INT
    assert _latlon(home_item) == pytest.approx(HOME[:2], abs=1e-7) and home_item.z == pytest.approx(HOME[2], abs=1e-3)


def test_a_home_position_from_another_system_before_the_heartbeat_is_not_the_vehicles():
    onboard, far = memory_pipe(lambda: 0.0)

    class Wire:
        def write(self, buf):
            far.write(bytes(buf))

    other = mavlink2.MAVLink(Wire(), srcSystem=7, srcComponent=1)   # another system on the network
    other.send(other.home_position_encode(1, 2, 3, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
    vehicle = mavlink2.MAVLink(Wire(), srcSystem=1, srcComponent=1)
    vehicle.send(vehicle.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                          mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink2.MAV_STATE_STANDBY))
    link = Link(onboard)
    link.poll()
    assert link.connected and link.home is None
    assert link.not_ready_for_mission().startswith("home position not known yet")
    with pytest.raises(ValueError, match="no mission without home"):
        link.upload_mission([(46.52, 6.57, 80.0)])   # never 0, 0, 0


def test_no_space_twice_then_the_third_upload_is_taken(config):
    nospace = mavlink2.MAV_MISSION_NO_SPACE
    rig = Rig(config, refusals=[nospace, nospace]).run(30.0, until=lambda r: r.mission.phase == "scan")
    assert rig.mission.phase == "scan" and rig.mission.terminated is None, rig.reports
    assert len(rig.plane.counts) == 3 and len(rig.plane.uploads) == 1
    assert np.all(np.diff(rig.plane.counts) >= NO_SPACE_RETRY_S - 1e-6)   # spaced on the vehicle's clock
    assert [text for _, text in rig.said("no room")][1].endswith(f"upload 3 of {NO_SPACE_TRIES} in 2 s")
    assert mavlink2.MAV_CMD_DO_SET_MODE in rig.plane.commands and rig.plane.mode == AUTO


def test_a_vehicle_that_always_says_no_space_ends_as_mission_refused(config):
    rig = Rig(config, always=mavlink2.MAV_MISSION_NO_SPACE).run(60.0)
    m = rig.mission
    assert m.finished and m.terminated == "mission_refused"
    assert len(rig.plane.counts) == NO_SPACE_TRIES
    assert "MAV_MISSION_NO_SPACE" in m.failures[-1] and f"({NO_SPACE_TRIES} tries)" in m.failures[-1]
    assert rig.said("scan mission upload failed")          # reported when it happened
    assert mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH not in rig.plane.commands  # nothing flown: no RTL either


def test_a_denied_mission_is_refused_at_once_not_retried(config):
    rig = Rig(config, always=mavlink2.MAV_MISSION_DENIED).run(30.0)
    assert rig.mission.terminated == "mission_refused" and len(rig.plane.counts) == 1
    assert "MAV_MISSION_DENIED" in rig.mission.failures[-1]


def test_on_the_ground_item_1_is_a_nav_takeoff_and_the_scan_follows(config):
    rig = Rig(config).run(20.0, until=lambda r: r.mission.phase == "scan")
    items = rig.plane.uploads[0]
    takeoff = items[1]
    assert takeoff.command == mavlink2.MAV_CMD_NAV_TAKEOFF
    assert takeoff.param1 == pytest.approx(TAKEOFF_PITCH_DEG) and 12.0 <= takeoff.param1 <= 15.0
    assert takeoff.frame == mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert takeoff.z == pytest.approx(min(config.takeoff_alt_m, config.alt_m))
    assert _latlon(takeoff) == pytest.approx(_latlon(items[2]), abs=1e-7)   # climbs out towards the scan
    assert all(it.command == mavlink2.MAV_CMD_NAV_WAYPOINT for it in items[2:])
    assert rig.mission._scan_last_seq == len(items) - 1                   # the scan ends at the last item
    rig.run(1.0)
    assert rig.said("NAV_TAKEOFF") and rig.said("disarmed")                # the user is told to arm it


def test_airborne_the_scan_starts_at_item_1_without_a_takeoff(config):
    rig = Rig(config, airborne=True).run(20.0, until=lambda r: r.mission.phase == "scan")
    items = rig.plane.uploads[0]
    assert all(it.command == mavlink2.MAV_CMD_NAV_WAYPOINT for it in items)
    assert rig.mission._scan_last_seq == len(items) - 1


def test_a_vehicle_that_never_gets_ready_ends_as_not_ready(config):
    short = dataclasses.replace(config, ready_timeout_s=20.0)
    rig = Rig(short, boot_s=math.inf).run(60.0)
    assert rig.mission.terminated == "not_ready" and rig.plane.counts == []
    assert "vehicle INITIALISING" in rig.mission.failures[-1]
    t_end = rig.said("not ready for the mission within 20 s")[0][0]
    assert 20.0 < t_end < 22.0   # on the vehicle's clock


def test_waiting_for_home_asks_for_it_again(config):
    rig = Rig(config, home_s=12.0, announce_home=False).run(30.0, until=lambda r: r.plane.uploads)
    # The request at connect found no home; one of the later ones is answered once home is set.
    requests = [c for c in rig.plane.commands if c == mavlink2.MAV_CMD_REQUEST_MESSAGE]
    assert len(requests) >= 3 and rig.plane.uploads
    assert rig.link.home == pytest.approx(HOME, abs=1e-6) and rig.said("vehicle ready")[0][0] >= 12.0


def test_heartbeats_stopping_while_waiting_ends_as_link_lost(config):
    rig = Rig(config, boot_s=math.inf).run(5.0)
    rig.plane.next_hb_s = math.inf   # the vehicle goes silent
    rig.run(20.0)
    assert rig.mission.terminated == "link_lost" and rig.said("link lost")



def test_the_search_budget_counts_from_the_launch_not_from_the_wait_for_arming(config):
    # Real PX4 SITL after the documented steps: AUTO on the ground, disarmed until the user arms it.
    # The planner's budget clock (started by its first input) ran from there, and the wait ate the
    # search: it must start when the aircraft is airborne.
    rig = Rig(config).run(20.0, until=lambda r: r.mission.phase == "scan")
    budget_s = config.planner.budget_s
    rig.run(budget_s + 60.0)
    assert rig.mission.terminated is None and rig.mission.phase == "scan", rig.reports
    assert rig.said("disarmed")
    rig.plane.airborne = True   # armed, launched, climbing
    rig.run(5.0)
    t_air = rig.said("airborne")[0][0]
    rig.run(budget_s + 60.0, until=lambda r: r.mission.terminated is not None)
    assert rig.mission.terminated == "budget", rig.reports
    assert rig.mission.t_end_search_s - t_air == pytest.approx(budget_s, abs=2.0)
