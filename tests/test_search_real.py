"""`cosim search` against real firmware: what PX4 and ArduPlane SITL did to the mission, replayed.

Real MAVLink bytes between the real Link / Mission and fake vehicles (the
`FakePlane` of test_mission_setup.py, and `FakePX4` below, which behaves as
PX4's mission manager and navigator do - mavlink_mission.cpp,
MissionFeasibility/FeasibilityChecker.cpp, mission_base.cpp): an upload is
ACKed ACCEPTED and only then checked; with the fixed-wing default
MIS_TKO_LAND_REQ = 2 a mission without a landing is kept but never flown,
MISSION_CURRENT says mission_state NO_MISSION and, to a ground station on the
link, a STATUSTEXT "Mission rejected: Landing waypoint/pattern required"; a
parameter change does not trigger a new check, only a changed mission (or a
boot) does. Every wait is on the vehicle's clock.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.onboard.mission import PARAM_SETTLE_S, PROGRESS_PERIOD_S, REUPLOADS
from cosim.onboard.mavlink import telemetry as tm
from tests.test_mission_setup import HOME, FakePlane, Rig, config  # noqa: F401  (config: the fixture)

LAND_TEXT = "Mission rejected: Landing waypoint/pattern required"
PX4_POSCTL = 3 << 16
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)
SITL_HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot SITL's default home (CMAC, Canberra)


class FakePX4(FakePlane):
    """A PX4 fixed wing as the companion sees it; the FakePlane's clock, position and upload protocol.

    gcs:    a ground station shares the link, so PX4 sends its STATUSTEXTs here too
    params: MIS_TKO_LAND_REQ (2: a landing is required, the fixed-wing default)
    """

    def __init__(self, end, clock, *, gcs=True, land_req=2, **kw):
        super().__init__(end, clock, **kw)
        self.gcs = gcs
        self.params = {"MIS_TKO_LAND_REQ": float(land_req), "NAV_DLL_ACT": 0.0}
        self.mode = PX4_POSCTL
        self.stored: list = []       # the mission PX4 holds (dataman)
        self.valid = False           # navigator's mission_result.valid
        self.checks = 0              # feasibility checks run
        self.clears = 0
        self.next_current_s = 0.0

    def tick(self) -> None:
        t = self.now()
        for msg in self.mav.parse_buffer(self.end.read()) or ():
            self.handle(msg, t)
        if self.home_set(t) and not self.home_sent:
            self.home_sent = True
            self.send_home()
        if t >= self.next_hb_s:
            self.next_hb_s += 1.0
            state = mavlink2.MAV_STATE_BOOT if self.booting(t) else mavlink2.MAV_STATE_STANDBY
            self.mav.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode, state))
        if t >= self.next_current_s:
            self.next_current_s += 1.0
            state = (mavlink2.MISSION_STATE_NO_MISSION if not self.stored or not self.valid
                     else mavlink2.MISSION_STATE_NOT_STARTED)
            self.mav.send(self.mav.mission_current_encode(0, len(self.stored) or 65535, state, 0))
        if t >= self.next_pos_s:
            self.next_pos_s += 0.25
            lat, lon, alt = HOME
            self.mav.send(self.mav.global_position_int_encode(int(round(t * 1000)), int(round(lat * 1e7)),
                                                              int(round(lon * 1e7)), int(round(alt * 1000)), 0,
                                                              0, 0, 0, 9000))

    def check_mission(self) -> None:
        """FeasibilityChecker::checkTakeoffLandAvailable, case 2 (landing required)."""
        self.checks += 1
        has_land = any(it.command == mavlink2.MAV_CMD_NAV_LAND for it in self.stored)
        self.valid = bool(self.stored) and (self.params["MIS_TKO_LAND_REQ"] != 2 or has_land)
        if not self.valid and self.gcs:
            self.send_text(LAND_TEXT)

    def send_text(self, text: str) -> None:
        """As PX4's STATUSTEXT stream: 50-character chunks of one id (51 characters: two chunks)."""
        self.text_id = getattr(self, "text_id", 0) + 1
        raw = text.encode()
        for seq, i in enumerate(range(0, len(raw), 50)):
            self.mav.send(self.mav.statustext_encode(mavlink2.MAV_SEVERITY_CRITICAL, raw[i:i + 50], self.text_id, seq))

    def handle(self, msg, t: float) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_CLEAR_ALL":
            self.clears += 1
            self.stored = []
            self.mav.send(self.mav.mission_ack_encode(*src, mavlink2.MAV_MISSION_ACCEPTED))
            return
        if kind == "PARAM_SET":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            self.set_param(name.rstrip("\x00"), msg.param_value)
            return
        n_uploads = len(self.uploads)
        if kind == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_DO_SET_MODE:  # PX4: main/sub mode
            self.mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            self.commands.append(msg.command)
            self.command_msgs.append(msg)
            self.mav.send(self.mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, *src))
            return
        super().handle(msg, t)
        if len(self.uploads) > n_uploads:
            new = self.uploads[-1]
            changed = [(i.command, i.x, i.y, i.z) for i in new] != [(i.command, i.x, i.y, i.z) for i in self.stored]
            self.stored = new
            if changed:  # same items, same CRC: PX4 does not check it again (mavlink_mission.cpp)
                self.check_mission()

    def set_param(self, name: str, value: float) -> None:
        """A parameter set (by a ground station, or the companion): PX4 sends the new PARAM_VALUE."""
        self.params[name] = float(value)
        names = sorted(self.params)
        self.mav.send(self.mav.param_value_encode(name.encode(), float(value), mavlink2.MAV_PARAM_TYPE_REAL32,
                                                  len(names), names.index(name)))

    def reboot(self, boot_s: float = 3.0) -> None:
        """Restart: the boot clock starts again at 0; the stored mission is checked at boot."""
        self.boot_at = self.clock()
        self.boot_s = boot_s
        self.next_hb_s = self.next_pos_s = self.next_current_s = 0.0
        self.home_sent = False
        self.mode = PX4_POSCTL
        self._items = None
        self.check_mission()


def px4_rig(config, **kw) -> Rig:
    return Rig(config, plane_cls=FakePX4, **kw)


def test_a_px4_rejection_after_an_accepted_upload_is_reported_then_fixed_by_a_parameter_change(config):
    rig = px4_rig(config).run(30.0, until=lambda r: r.mission.phase == "rejected")
    m, px4 = rig.mission, rig.plane
    assert m.phase == "rejected" and m.rejection == LAND_TEXT, rig.reports
    said = rig.said("will not fly it")
    assert said and LAND_TEXT in said[0][1] and "MIS_TKO_LAND_REQ" in said[0][1]
    assert len(px4.uploads) == 1 and px4.checks == 1
    rig.run(20.0)
    assert m.phase == "rejected" and len(px4.uploads) == 1   # nothing changed: no new upload
    px4.set_param("MIS_TKO_LAND_REQ", 0)                     # the user loads the parameters
    t_set = rig.t
    rig.run(30.0, until=lambda r: r.mission.phase == "scan")
    assert m.phase == "scan" and m.rejection is None and m.reuploads == 1, rig.reports
    assert px4.clears == 1 and len(px4.uploads) == 2 and px4.checks == 2 and px4.valid
    t_again = rig.said("uploading the scan again")[0][0]
    # after the burst settled, on the vehicle clock (PARAM_VALUE has no stamp: the last position's, 0.25 s)
    assert t_again >= t_set + PARAM_SETTLE_S - 0.25 - 1e-6
    assert "MIS_TKO_LAND_REQ" in rig.said("uploading the scan again")[0][1]


def test_a_rejection_seen_only_in_mission_current_is_reported_and_a_restart_gets_a_new_upload(config):
    # No ground station on the link: PX4 sends its reason nowhere here; mission_state says it all.
    rig = px4_rig(config, gcs=False).run(30.0, until=lambda r: r.mission.phase == "rejected")
    m, px4 = rig.mission, rig.plane
    assert m.phase == "rejected" and "NO_MISSION" in m.rejection, rig.reports
    assert "QGroundControl" in rig.said("will not fly it")[0][1]
    px4.params["MIS_TKO_LAND_REQ"] = 0.0    # set, then the vehicle restarted (no PARAM_VALUE reached us)
    t_before = rig.link.vehicle_time_s
    px4.reboot()
    rig.run(30.0, until=lambda r: r.mission.phase == "scan")
    assert m.phase == "scan" and rig.link.restarts == 1, rig.reports
    assert rig.said("the vehicle restarted") and px4.clears == 1 and len(px4.uploads) == 2 and px4.valid
    assert px4.counts[-1] >= px4.boot_s   # uploaded once the restarted vehicle was past its boot (its own clock)
    assert rig.link.vehicle_time_s > t_before + 3.0   # the link's vehicle clock ran on across the restart
    rig.run(5.0)
    said = [t for t, _ in rig.said("on the ground in AUTO but disarmed")]
    assert len(said) == 2 and said[1] > rig.said("the vehicle restarted")[0][0]   # when to arm, after the restart


def test_a_px4_restart_longer_than_the_link_timeout_is_waited_for_when_the_mission_is_told(config):
    # Real PX4 SITL, as docs/hil.md restarts it after loading the eBee parameters (shutdown, start
    # again): its UDP link is silent for as long as that takes, 10-20 s by hand. Mission's default
    # 5 s ended the mission as link_lost; `cosim hil px4` gives it the bridge's own reconnect wait.
    for link_timeout_s, survives in ((None, False), (120.0, True)):
        rig = px4_rig(config, gcs=False).run(30.0, until=lambda r: r.mission.phase == "rejected")
        m, px4 = rig.mission, rig.plane
        if link_timeout_s is not None:
            m.link_timeout_s = link_timeout_s
        px4.params["MIS_TKO_LAND_REQ"] = 0.0
        px4.next_hb_s = px4.next_pos_s = px4.next_current_s = math.inf   # shutdown
        rig.run(20.0)
        if not survives:
            assert m.terminated == "link_lost" and rig.said("no HEARTBEAT from the vehicle for 5 s")
            continue
        assert not m.finished and m.phase == "rejected", rig.reports
        px4.reboot()                                                     # started again
        rig.run(30.0, until=lambda r: r.mission.phase == "scan")
        assert m.phase == "scan" and rig.link.restarts == 1 and len(px4.uploads) == 2 and px4.valid, rig.reports


def test_a_mission_that_stays_rejected_ends_as_mission_rejected_with_the_vehicles_reason(config):
    short = dataclasses.replace(config, rejected_timeout_s=40.0)
    rig = px4_rig(short).run(120.0)
    m = rig.mission
    assert m.finished and m.terminated == "mission_rejected", rig.reports
    assert LAND_TEXT in m.failures[-1] and "within 40 s" in m.failures[-1]
    t_rejected = rig.said("will not fly it")[0][0]
    assert 40.0 < rig.said("nothing changed within")[0][0] - t_rejected < 42.0   # vehicle clock (rate 1)
    progress = [text for _, text in rig.said("still rejects the scan")]
    assert progress and LAND_TEXT in progress[0]                # never a silent wait
    assert mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH not in rig.plane.commands


def test_parameter_changes_that_never_fix_it_end_after_the_reupload_limit(config):
    rig = px4_rig(config)
    for _ in range(3 * REUPLOADS):
        rig.run(40.0, until=lambda r: r.mission.phase == "rejected" or r.mission.finished)
        if rig.mission.finished:
            break
        rig.plane.set_param("NAV_DLL_ACT", 0)   # a parameter changes, the landing is still required
        rig.run(PARAM_SETTLE_S + 0.5, until=lambda r: r.mission.phase != "rejected")
    m = rig.mission
    assert m.terminated == "mission_rejected" and f"after {REUPLOADS} re-uploads" in m.failures[-1], rig.reports
    assert len(rig.plane.uploads) == REUPLOADS + 1 and LAND_TEXT in m.failures[-1]


def _heartbeats_per_link_second(rate: float, config, seconds: float = 20.0,
                                pos_period_s: float = 0.25) -> tuple[float, float]:
    rig = Rig(config, rate=rate, airborne=True)
    rig.plane.pos_period_s = pos_period_s
    rig.run(seconds)
    hb = [t for t in rig.plane.heartbeats if t >= 5.0 * rate]   # past the first seconds
    gaps = [b - a for a, b in zip(hb, hb[1:])]
    return len(hb) / (seconds - 5.0), max(gaps)


@pytest.mark.parametrize("rate", [1.0, 5.0, 7.0])
def test_heartbeats_follow_the_vehicle_clock(config, rate):
    per_link_s, worst_gap_vehicle_s = _heartbeats_per_link_second(rate, config)
    # One a second of the vehicle's time (PX4 calls a companion lost after 2.5 s of its time) ...
    assert worst_gap_vehicle_s <= 1.0 + rate * 0.05 + 1e-6  # one link tick of quantisation
    assert per_link_s == pytest.approx(rate, rel=0.25)
    if rate == 1.0:
        assert per_link_s == pytest.approx(1.0, abs=0.07)   # ... and no more when the clocks agree


def test_sparse_vehicle_stamps_are_carried_forward_not_taken_for_a_faster_clock(config):
    # Stamps 1.4 s apart on a vehicle at the link's pace: read alone, the clock would seem to jump ahead.
    per_link_s, _ = _heartbeats_per_link_second(1.0, config, seconds=30.0, pos_period_s=1.4)
    assert per_link_s == pytest.approx(1.0, abs=0.05)


def test_a_vehicle_clock_slower_than_the_link_still_gets_heartbeats_on_the_link_clock(config):
    per_link_s, _ = _heartbeats_per_link_second(0.5, config)
    assert per_link_s == pytest.approx(1.0, abs=0.07)


def test_a_home_16000_km_from_the_scenario_is_refused(config, monkeypatch):
    monkeypatch.setattr("tests.test_mission_setup.HOME", SITL_HOME)
    rig = Rig(config).run(20.0)
    m = rig.mission
    assert m.terminated == "home_far" and rig.plane.counts == [], rig.reports   # nothing uploaded
    assert "16,6" in m.failures[-1] and "km from the scenario's origin" in m.failures[-1]
    assert mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH not in rig.plane.commands


def test_a_home_a_little_outside_the_area_is_taken(config, monkeypatch):
    lat, lon, _ = config.origin.to_geodetic(-1500.0, -1000.0, 0.0)   # inside the 2 km margin
    monkeypatch.setattr("tests.test_mission_setup.HOME", (lat, lon, 401.0))
    rig = Rig(config).run(20.0, until=lambda r: r.mission.phase == "scan")
    assert rig.mission.phase == "scan", rig.reports


def test_cosim_search_exits_2_on_a_home_far_away(tmp_path, monkeypatch, capsys):
    from tests.test_cosim import SMALL
    from cosim.app.cli import main as cli_main

    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    far = {"terminated": "home_far", "failures": ["the vehicle's home (-35.363261, 149.165230) is 16,675.6 km ..."]}
    monkeypatch.setattr("cosim.app.search.run_search", lambda *a, **k: far)
    assert cli_main(["search", "--connect", "udpout:127.0.0.1:9", "--sniffer", f"sim:{p}",
                     "--out", str(tmp_path / "o")]) == 2
    assert "16,675.6 km" in capsys.readouterr().err


def _speed_commands(plane) -> list:
    return [c for c in plane.command_msgs if c.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED]


def test_do_change_speed_commands_the_scenario_airspeed_at_the_scan_and_after_each_mode_change(config):
    on = dataclasses.replace(config, command_airspeed=True)
    rig = Rig(on, airborne=True).run(20.0, until=lambda r: r.mission.phase == "scan")
    rig.run(2.0)
    sent = _speed_commands(rig.plane)
    assert len(sent) == 1 and rig.mission.airspeed_command == "accepted", rig.reports
    assert sent[0].param1 == mavlink2.SPEED_TYPE_AIRSPEED and sent[0].param2 == pytest.approx(config.airspeed_mps)
    assert sent[0].param3 == -1   # throttle unchanged
    rig.plane.mode = 15           # GUIDED (a DO_REPOSITION's change of mode): ArduPlane forgets the speed
    rig.run(3.0)
    assert len(_speed_commands(rig.plane)) == 2


def test_the_lock_stepped_mission_commands_no_airspeed(config):
    assert config.command_airspeed is False   # cosim run's configuration: its runs stay byte-identical
    rig = Rig(config, airborne=True).run(20.0, until=lambda r: r.mission.phase == "scan")
    rig.run(2.0)
    assert rig.mission.phase == "scan" and _speed_commands(rig.plane) == []


def test_progress_lines_come_every_period_of_vehicle_time(config):
    rig = Rig(config).run(2.5 * PROGRESS_PERIOD_S)
    lines = rig.said(" frames from ")
    assert len(lines) == 2 and lines[1][0] - lines[0][0] == pytest.approx(PROGRESS_PERIOD_S, abs=0.1)
    assert lines[-1][1].startswith("scan at") and "no progress for" in lines[-1][1] and "disarmed" in lines[-1][1]


class BatteryPlane(FakePlane):
    """FakePlane with a BATTERY_STATUS at 1 Hz: a pack of `pack_wh` drained at `power_w`."""

    def __init__(self, end, clock, *, pack_wh: float, power_w: float, **kw):
        super().__init__(end, clock, **kw)
        self.pack_wh, self.power_w = pack_wh, power_w
        self.next_batt_s = 0.0

    def tick(self) -> None:
        super().tick()
        t = self.now()
        if t >= self.next_batt_s:
            self.next_batt_s += 1.0
            used_wh = self.power_w * t / 3600.0
            pct = int(round(100.0 * (1.0 - used_wh / self.pack_wh)))
            self.mav.send(self.mav.battery_status_encode(0, 0, 0, 2500, [4000, 4000, 4000] + [65535] * 7,
                                                         int(round(100 * self.power_w / 12.0)), -1,
                                                         int(round(used_wh * 36.0)), pct))


@pytest.mark.parametrize("pack_wh, source", [(48.0, "vehicle telemetry"), (24.0, "scenario battery")])
def test_the_reserve_rule_takes_the_vehicles_own_pack_when_its_telemetry_shows_another(config, pack_wh, source):
    rig = Rig(config, plane_cls=BatteryPlane, airborne=True, pack_wh=pack_wh, power_w=400.0).run(60.0)
    m = rig.mission
    assert config.capacity_wh == 24.0 and m.battery.source == source, rig.reports
    if source == "vehicle telemetry":
        assert m.battery.capacity_wh == pytest.approx(48.0, rel=0.06) and m.reserve.capacity_wh == m.battery.capacity_wh
        assert m.remaining_wh == pytest.approx(48.0 - 400.0 * rig.t / 3600.0, rel=0.07)
        assert rig.said("its pack holds")
    else:
        assert m.battery.capacity_wh == 24.0


def test_mission_current_decodes_mission_state_and_statustext_rejections():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def wire(msg):
        return mavlink2.MAVLink(None).parse_buffer(msg.pack(mav))[0]

    ev = tm.decode(wire(mav.mission_current_encode(0, 65535, mavlink2.MISSION_STATE_NO_MISSION, 0)), 3.0)
    assert ev.no_mission and ev.total is None and ev.state == 1
    ev = tm.decode(wire(mav.mission_current_encode(2, 7, mavlink2.MISSION_STATE_ACTIVE, 0)), 3.0)
    assert not ev.no_mission and ev.total == 7
    assert tm.decode(wire(mav.statustext_encode(2, LAND_TEXT.encode())), 3.0).rejects_mission
    assert not tm.decode(wire(mav.statustext_encode(2, b"PreArm: Waiting for RC")), 3.0).rejects_mission


def test_search_summaries_run_on_mission_time_and_carry_the_error_when_the_truth_is_known(tmp_path):
    from types import SimpleNamespace

    from cosim.app.search import device_summaries
    from cosim.scenario import load_scenario
    from tests.test_cosim import SMALL

    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    scenario = load_scenario(p)
    mac = scenario.devices[0].mac
    est = SimpleNamespace(east_m=400.0, north_m=180.0, n_measurements=12, converged=True)
    mission = SimpleNamespace(   # the scan started at 1000 s of the autopilot's boot clock
        t_start_s=1000.0, t_end_search_s=1100.0, link=SimpleNamespace(vehicle_time_s=1150.0),
        planner=SimpleNamespace(estimates={mac: est}), estimate_history=[(1035.0, mac, 400.0, 180.0)],
        first_fix_t_s={mac: 1035.0}, frames_kept={mac: 20}, frames_by_address={(mac, mac): 20})
    truth = [(420.0, 180.0, 0.0)]
    devices, evt = device_summaries(mission, scenario, truth)
    d = devices[0]
    assert d["error_m"] == pytest.approx(20.0) and d["time_to_fix_s"] == pytest.approx(35.0)
    guess = math.hypot(300.0 - 420.0, 300.0 - 180.0)   # the area's centre, before the first estimate
    assert [t for t, _ in evt] == [float(t) for t in range(0, 101, 10)]
    assert [e for t, e in evt if t < 35.0] == pytest.approx([guess] * 4, abs=0.01)
    assert [e for t, e in evt if t >= 35.0] == pytest.approx([20.0] * 7, abs=0.01)
    unknown, none = device_summaries(mission, scenario, None)   # pcap / iface: no truth, no errors
    assert none is None and "error_m" not in unknown[0] and unknown[0]["n_frames"] == 20


def test_a_px4_on_the_ground_in_auto_is_armed_from_its_own_shell(config):
    rig = px4_rig(config, land_req=0).run(30.0, until=lambda r: r.said("disarmed"))
    assert "`commander arm` in PX4's pxh shell" in rig.said("disarmed")[0][1], rig.reports
