"""The onboard side lives through what goes wrong: a link that drops and comes back, commands
held while nobody can answer, GPS it cannot trust, a sniffer that stalls or talks rubbish, the
autopilot's own failsafe, and its own process killed mid-mission (fixed seeds, the small scenario).
"""

import csv

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.cosim import WorldFrames, mission_config, run_mission
from cosim.frames import Frame
from cosim.onboard.link_watch import RECONNECT_MAX_S, LinkWatch
from cosim.onboard.mavlink.link import HOLD_WHEN_SILENT_S, Link
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.onboard.mission import FAILSAFE_WAIT_S, Mission
from cosim.onboard.position_trust import GPS_DOUBT_S, PositionTrust, frame_problem
from cosim.scenario import load_scenario
from cosim.sim.flight.modes import Mode
from cosim.world import World
from tests.test_cosim import SMALL


@pytest.fixture()
def small(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


# ---------------------------------------------------------------- pieces
def test_position_trust_doubts_gaps_lost_or_degraded_gps_and_jumps():
    trust = PositionTrust()
    for k in range(200):
        t = 0.2 * k
        if 10.0 <= t < 20.0:
            continue  # telemetry gap
        east = 16.0 * t + (40.0 if 30.0 <= t < 34.0 else 0.0)  # a 40 m jump at 30 s
        trust.on_position(t, east, 0.0, 16.0, 0.0)
        if k % 5 == 0:
            trust.on_gps(t, 0 if 22.0 <= t < 25.0 else 3, 1.2)
    assert trust.problem_at(-1.0) == "no_position_yet"
    assert trust.problem_at(5.1) is None
    assert trust.problem_at(15.0) == "no_fix_near"
    assert trust.problem_at(23.5) == "gps_lost"
    assert trust.problem_at(25.0 + GPS_DOUBT_S + 0.1) is None
    assert trust.problem_at(30.5) == "position_jump"
    assert trust.problem_at(38.0) is None
    assert frame_problem(Frame(10.0, "3c:28:6d:00:00:01", -80, 1, 6), 10.5) is None
    assert frame_problem(Frame(10.0, "3c:28:6d:00:00:01", 40, 1, 6), 10.5) == "bad_rssi"


def test_reconnects_back_off_to_a_ceiling_and_give_up_in_the_end():
    said, tries = [], []

    def reconnect():
        tries.append(now[0])
        raise OSError("connection refused")

    now = [0.0]
    watch = LinkWatch(said.append, reconnect, give_up_s=300.0)
    watch.went_down(5.0, 5.0, 100.0, "search")
    while watch.waiting(now[0]):
        now[0] += 0.5
    gaps = np.diff(tries)
    assert list(gaps[:5]) == [2.0, 4.0, 8.0, 16.0, RECONNECT_MAX_S] and set(gaps[5:]) == {RECONNECT_MAX_S}
    assert now[0] == pytest.approx(300.5) and "failed (connection refused)" in said[-1]


def test_a_command_in_flight_when_the_link_drops_is_held_then_sent_once_more():
    clock = [0.0]
    onboard_end, vehicle_end = memory_pipe(clock=lambda: clock[0])
    link = Link(onboard_end)
    link.hold_when_silent_s = HOLD_WHEN_SILENT_S   # as the mission sets it
    plane = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heard = mavlink2.MAVLink(None)
    commands = []

    def step(silent: bool, ack: bool = False):
        clock[0] = round(clock[0] + 0.1, 3)
        if not silent and abs(clock[0] % 1.0) < 1e-6:
            vehicle_end.write(plane.heartbeat_encode(1, 3, 0, 10, 4).pack(plane))
        for m in heard.parse_buffer(vehicle_end.read()) or ():
            if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                commands.append(clock[0])
                if ack:
                    vehicle_end.write(plane.command_ack_encode(m.command, 0).pack(plane))
        link.poll()

    for _ in range(30):
        step(False)
    cmd = link.return_to_launch()
    for _ in range(600):  # 60 s without the vehicle: far past max_tries x retry interval
        step(True)
    assert not cmd.done, "held, not timed out"
    sent_while_down = len(commands)
    assert sent_while_down <= 3   # the first send and the re-sends until the silence showed
    for _ in range(30):
        step(False, ack=True)
    assert cmd.done and cmd.accepted and len(commands) == sent_while_down + 1


# ----------------------------------------------------------- closed loop
FAULTS = ("[{kind: link_loss, start_s: 120, duration_s: 30},"
          " {kind: gps_loss, start_s: 170, duration_s: 15},"
          " {kind: gps_glitch, start_s: 200, duration_s: 15, offset_m: 40},"
          " {kind: sniffer_stall, start_s: 225, duration_s: 20},"
          " {kind: sniffer_garbage, start_s: 100, duration_s: 300, rate_hz: 2},"
          " {kind: onboard_restart, start_s: 250, duration_s: 12},"
          " {kind: packet_loss, start_s: 270, duration_s: 100, percent: 20},"
          " {kind: latency, start_s: 270, duration_s: 100, latency_s: 0.3, jitter_s: 0.2},"
          " {kind: reorder, start_s: 270, duration_s: 100, percent: 10},"
          " {kind: corrupt, start_s: 270, duration_s: 100, percent: 3},"
          " {kind: battery_capacity_loss, start_s: 290, duration_s: 1, percent: 20},"
          " {kind: voltage_sag, start_s: 300, duration_s: 40, sag_v: 1.0},"
          " {kind: gust, start_s: 320, duration_s: 15, amplitude_mps: 18}]")


def test_the_mission_lives_through_every_fault_and_keeps_every_frame(small, tmp_path):
    out = tmp_path / "run"
    s = run_mission(load_scenario(small, [f"faults={FAULTS}"]), out, full_logs=False, plots=False)
    f = s["faults"]
    assert s["terminated"] in ("converged", "budget", "battery_reserve") and s["home_reached"], s["failures"]
    assert s["energy"]["reserve_kept"] and s["devices"][0]["error_m"] < 200.0
    began = [e["kind"] for e in f["fired"] if e["what"].startswith("began")]
    assert len(began) == 13 and len(set(began)) == 13   # every kind fired
    # The link: down 30 s, waited for, the mission carried on (not terminated link_lost).
    (t_down, down_s), = f["onboard"]["link_outages"]
    assert 119.0 < t_down < 122.0 and 29.0 < down_s < 37.0
    assert f["counts"]["link_loss.from_vehicle"]["packets_lost"] > 200
    for kind in ("packet_loss", "latency", "reorder", "corrupt"):
        assert any(k.startswith(kind) for k in f["counts"]), kind
    # The restart: one, resumed from the run folder.
    assert f["onboard"]["restarts"] == 1 and any("started again" in e["what"] for e in f["fired"])
    # Frames: every one the sniffer delivered is in packets.csv; the doubtful ones without a position.
    assert f["frames"]["lost"] == 0 and f["frames"]["packets_csv_rows"] == f["frames"]["sniffer_delivered"] > 30
    flagged = f["onboard"]["frames_flagged"]
    assert {"no_fix_near", "gps_lost"} <= set(flagged) and f["counts"]["sniffer_stall"]["stalled_frames"] > 0
    assert sum(f["onboard"]["frames_invalid"].values()) > 100   # the garbage, refused
    with open(out / "packets.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    blank = [r for r in rows if r["east_m"] == ""]
    assert blank and len(blank) >= sum(v for k, v in flagged.items() if k != "restored")
    assert all(-120 <= int(r["rssi_dbm"]) <= 0 for r in rows)
    # The locator got placed frames only.
    assert s["devices"][0]["n_measurements"] <= len(rows) - len(blank)
    modes = [m for _, m in f["vehicle"]["modes"]]
    assert modes[-1] == "RTL" and "GUIDED" in modes


def test_the_autopilots_own_failsafe_is_waited_out_resumed_from_or_ends_the_mission(small):
    scenario = load_scenario(small)
    world = World(scenario)
    v_end, o_end = memory_pipe(clock=lambda: world.vehicle.t_s)
    world.mav.attach(v_end)
    said = []
    mission = Mission(Link(o_end), WorldFrames(world), mission_config(scenario), None,
                      np.random.default_rng(world.onboard_seed), report=said.append)
    ap = world.vehicle.autopilot
    phases = {}
    while not mission.finished and world.vehicle.t_s < 1500.0:
        world.vehicle.step(12)
        world.record_position()
        t = world.vehicle.t_s
        if abs(t - 150.0) < 0.05:
            ap.set_mode(Mode.RTL)        # the autopilot's failsafe, nobody asked for it
        if abs(t - 190.0) < 0.05:
            ap.set_mode(Mode.GUIDED)     # the operator gives control back
        if abs(t - 260.0) < 0.05:
            ap.set_mode(Mode.RTL)        # again, and this time control does not come back
        world.mav.tick()
        mission.tick()
        phases.setdefault(round(t), mission.phase)
    assert phases[170] == "failsafe" and phases[200] == "search" and phases[280] == "failsafe"
    assert [f["outcome"] for f in mission.failsafes] == ["resumed", "ended"]
    assert mission.terminated == "vehicle_failsafe" and mission.t_home_s is not None
    assert any("control back (GUIDED)" in s for s in said)
    assert world.vehicle.t_s - mission.t_home_s == pytest.approx(FAILSAFE_WAIT_S, abs=1.0)
    assert ap.mode == Mode.RTL    # the mission never fought the failsafe


def test_a_link_lost_past_fs_long_timeout_sends_the_aircraft_home_by_itself(small, tmp_path):
    scenario = load_scenario(small, ["vehicle_params={FS_GCS_ENABL: 1, FS_LONG_ACTN: 1, FS_LONG_TIMEOUT: 20}",
                                     "faults=[{kind: link_loss, start_s: 60, duration_s: 150}]"])
    s = run_mission(scenario, tmp_path / "run", full_logs=False, plots=False)
    f = s["faults"]
    modes = f["vehicle"]["modes"]
    rtl = [t for t, m in modes if m == "RTL"]
    assert rtl and 79.0 < rtl[0] < 83.0, modes   # the vehicle's own RTL, FS_LONG_TIMEOUT after the last heartbeat
    (t_down, down_s), = f["onboard"]["link_outages"]
    assert 149.0 < down_s < 156.0
    # The mission found the aircraft in its failsafe when the link came back, waited at home, ended cleanly.
    assert [x["outcome"] for x in f["onboard"]["failsafes"]] == ["ended"]
    assert s["terminated"] == "vehicle_failsafe" and s["home_reached"] and s["energy"]["reserve_kept"]
    assert f["frames"]["lost"] == 0


def test_a_failing_real_transport_reads_as_silence_until_reopened():
    from cosim.app.search import ReopenableTransport
    from cosim.errors import UserError

    class Broken:
        closed = False

        def read(self):
            raise UserError("MAVLink link tcp:127.0.0.1:5760: cannot receive (connection reset)")

        def write(self, data):
            raise UserError("cannot send")

        def close(self):
            self.closed = True

        def clock(self):
            return 0.0

    class Fine(Broken):
        def read(self):
            return b"\xfd"

        def write(self, data):
            pass

    opened = []
    old = Broken()
    t = ReopenableTransport("tcp:127.0.0.1:5760", old, opener=lambda url: opened.append(url) or Fine())
    assert t.read() == b"" and t.write(b"x") is None and t.failures == 2
    t.reopen()
    assert old.closed and opened == ["tcp:127.0.0.1:5760"] and t.read() == b"\xfd" and t.reopened == 1
