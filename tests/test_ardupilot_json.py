"""ArduPilot SITL JSON backend: a peer in this file speaks SITL's side byte for byte over UDP.

The peer packs `<HHI16H` / `<HHI32H` servo packets itself (struct, not our encoder),
sends them to the bridge on 127.0.0.1 (ephemeral port), and reads the answers the
way libraries/SITL/SIM_JSON.cpp does (strstr + sscanf("[%f, %f, %f]")) as well as
with a strict JSON parser.
"""

from __future__ import annotations

import json
import math
import re
import socket
import struct
import threading
from pathlib import Path

import numpy as np
import pytest

from cosim.bridges.ardupilot_json import ArduPilotJsonBridge, decode_servo_packet, encode_servo_packet
from cosim.bridges.errors import BridgeError
from cosim.bridges.mapping import default_mapping
from cosim.bridges.world import world_from_scenario
from cosim.scenario import load_scenario
from tests.threads import CheckedThread

REPO = Path(__file__).resolve().parents[1]
SCENARIO = str(REPO / "scenarios" / "paper-single.yaml")
CALM = ["wind.speed_mps=0", "wind.turbulence=none"]
RATE = 400


def strict_json(text: str) -> dict:
    def reject(name):
        raise ValueError(f"non-strict JSON constant {name}")
    return json.loads(text, parse_constant=reject)


def sim_json_vector(text: str, section: str, key: str) -> tuple[float, ...]:
    """Read a vector the way SIM_JSON::parse_sensors does: strstr(section), strstr(key), skip '":'."""
    p = 0
    if section:
        p = text.index(section) + len(section) + 1
    p = text.index(key, p) + len(key) + 2
    m = re.match(r"\[\s*([^,\]]+),\s*([^,\]]+),\s*([^,\]]+)(?:,\s*([^,\]]+))?\]", text[p:])
    assert m, f"sscanf('[%f, %f, %f]') would fail at {text[p:p + 30]!r}"
    return tuple(float(g) for g in m.groups() if g is not None)


def euler_from_quaternion(q) -> tuple[float, float]:
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))


class SitlPeer:
    """ArduPilot's side: servo packets out, JSON in."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(3.0)
        self.addr = ("127.0.0.1", port)
        self.last_count = 0  # the highest frame_count sent

    @staticmethod
    def packet(count: int, pwm, rate: int = RATE) -> bytes:
        if len(pwm) == 16:
            return struct.pack("<HHI16H", 18458, rate, count, *pwm)
        return struct.pack("<HHI32H", 29569, rate, count, *pwm)

    def send(self, data: bytes) -> None:
        if len(data) >= 8:
            self.last_count = max(self.last_count, struct.unpack_from("<I", data, 4)[0])
        self.sock.sendto(data, self.addr)

    def exchange(self, count: int, pwm, rate: int = RATE) -> tuple[dict, str]:
        self.send(self.packet(count, pwm, rate))
        data, _ = self.sock.recvfrom(65536)
        text = data.decode("ascii")
        assert text.startswith("\n") and text.endswith("\n")
        return strict_json(text), text

    def silent(self, timeout_s: float = 0.3) -> bool:
        self.sock.settimeout(timeout_s)
        try:
            self.sock.recvfrom(65536)
            return False
        except socket.timeout:
            return True
        finally:
            self.sock.settimeout(3.0)

    def close(self):
        self.sock.close()


@pytest.fixture
def rig():
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    bridge = ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0)
    ending = threading.Event()

    def end_of_test(_world):
        if ending.is_set():
            raise _EndOfTest

    def run():
        # The idle timeout is a hang guard only: a test that takes its time between frames
        # (a loaded machine) must not see the bridge give up. The test's end stops it.
        try:
            bridge.serve(idle_timeout_s=60.0, max_frames=100_000, on_frame=end_of_test)
        except _EndOfTest:
            pass

    thread = CheckedThread(run)
    thread.start()
    peer = SitlPeer(bridge.port)
    yield world, bridge, peer
    ending.set()
    if thread.is_alive():  # one more frame, answered, then the bridge stops
        peer.send(peer.packet(peer.last_count + 1, [1500] * 16))
    try:
        thread.join_checked(10.0)
    finally:
        peer.close()
        bridge.close()


class _EndOfTest(Exception):
    """Raised in the bridge's on_frame to end a rig's serve() at the end of its test."""


def pwm_of(v: float) -> int:
    return int(round(1500 + 500 * max(-1.0, min(1.0, v))))


def fly(peer, world, start_count, frames, throttle, roll_cmd=None, state=None):
    """Close a wings-level / pitch-hold loop over the wire for `frames` frames; returns (answers, last)."""
    trim = world.airframe.trim
    answers = []
    d = state
    for i in range(frames):
        if d is None:
            e, a = trim.pitch, trim.roll
        else:
            roll, pitch = euler_from_quaternion(d["quaternion"])
            p, q, _ = d["imu"]["gyro"]
            e = trim.pitch + 2.0 * (world_pitch0(world) - pitch) - 0.3 * q
            a = roll_cmd if roll_cmd is not None else trim.roll - 1.5 * roll - 0.2 * p
        pwm = [1500] * 16
        pwm[0], pwm[1] = pwm_of(e - a), pwm_of(e + a)  # left, right elevon (+ = trailing edge up)
        pwm[2] = int(round(1000 + 1000 * throttle))
        d, _ = peer.exchange(start_count + i, pwm)
        answers.append(d)
    return answers, d


def world_pitch0(world):
    return world.airframe.trim.alpha_rad  # level flight: pitch = alpha


def test_servo_packet_layout_matches_sim_json():
    raw = struct.pack("<HHI16H", 18458, 400, 7, *range(1000, 1016))
    f = decode_servo_packet(raw)
    assert (f.frame_rate_hz, f.frame_count, f.pwm_us[0], f.pwm_us[15]) == (400, 7, 1000, 1015)
    assert len(raw) == 40 and len(struct.pack("<HHI32H", 29569, 400, 7, *([1500] * 32))) == 72


def test_throttle_up_raises_airspeed_in_closed_loop(rig):
    world, bridge, peer = rig
    trim = world.airframe.trim
    low, d = fly(peer, world, 0, 2 * RATE, trim.throttle_at_max_volts)
    high, d = fly(peer, world, 2 * RATE, 4 * RATE, 1.0, state=d)
    v_low = sum(x["airspeed"] for x in low[-RATE:]) / RATE
    v_high = sum(x["airspeed"] for x in high[-RATE:]) / RATE
    assert 14.5 < v_low < 17.0
    assert v_high > v_low + 3.0
    # the loop held the wings level while it sped up
    assert abs(euler_from_quaternion(d["quaternion"])[0]) < math.radians(5)


def test_right_roll_demand_rolls_right(rig):
    world, bridge, peer = rig
    _, d = fly(peer, world, 0, RATE // 2, world.airframe.trim.throttle_at_max_volts)
    answers, d = fly(peer, world, RATE // 2, RATE // 2, world.airframe.trim.throttle_at_max_volts, roll_cmd=0.3, state=d)
    roll, _ = euler_from_quaternion(d["quaternion"])
    assert roll > math.radians(10)
    assert max(x["imu"]["gyro"][0] for x in answers) > 0.3  # p > 0: rolling right
    answers, d = fly(peer, world, RATE, RATE // 2, world.airframe.trim.throttle_at_max_volts, roll_cmd=-0.6, state=d)
    assert min(x["imu"]["gyro"][0] for x in answers) < -0.3


def test_lockstep_every_frame_answered_once_and_time_advances_by_one_frame(rig):
    world, bridge, peer = rig
    answers, _ = fly(peer, world, 0, 300, 0.55)
    stamps = [a["timestamp"] for a in answers]
    assert stamps == pytest.approx([(k + 1) / RATE for k in range(300)], abs=1e-9)
    # 300 frames at 400 Hz = 0.75 s = exactly 90 airframe steps of 1/120 s
    assert world.airframe.t_s == pytest.approx(0.75, abs=1e-9)
    # a repeated frame_count (SITL's resend) is neither stepped nor answered again
    peer.send(peer.packet(299, [1500] * 16))
    assert peer.silent(0.3)
    assert bridge.stats.duplicates == 1 and world.airframe.t_s == pytest.approx(0.75, abs=1e-9)
    d, _ = peer.exchange(300, [1500] * 16)
    assert d["timestamp"] == pytest.approx(301 / RATE)
    assert bridge.stats.frames == 301 and bridge.stats.answered >= 300 and bridge.stats.missed == 0


def test_frame_count_going_back_resets_the_world(rig):
    world, bridge, peer = rig
    first, _ = peer.exchange(0, [1500, 1500, 1600] + [1500] * 13)
    fly(peer, world, 1, RATE, 1.0)
    moved = world.state.east_m
    assert moved > world.start.east_m + 10
    d, _ = peer.exchange(0, [1500, 1500, 1600] + [1500] * 13)  # SITL restarted
    assert bridge.stats.resets == 1
    assert d["timestamp"] == pytest.approx(first["timestamp"])
    assert d["position"] == pytest.approx(first["position"], abs=1e-6)


def test_32_channel_packet_and_frame_rate_change(rig):
    world, bridge, peer = rig
    pwm = [1500] * 32
    pwm[2] = 1550
    d1, _ = peer.exchange(0, pwm)
    d2, _ = peer.exchange(1, pwm, rate=200)
    assert d1["timestamp"] == pytest.approx(1 / 400) and d2["timestamp"] == pytest.approx(1 / 400 + 1 / 200)
    assert bridge.stats.rate_changes == 1


def test_json_is_strict_finite_and_readable_by_sim_json_parser(rig):
    world, bridge, peer = rig
    d, text = peer.exchange(0, [1500, 1500, 1550] + [1500] * 13)
    for key in ("timestamp", "imu", "position", "velocity", "attitude", "quaternion", "airspeed", "velocity_wind"):
        assert key in d
    nums = [d["timestamp"], d["airspeed"], *d["imu"]["gyro"], *d["imu"]["accel_body"], *d["position"],
            *d["velocity"], *d["attitude"], *d["quaternion"], *d["velocity_wind"], d["battery"]["voltage"], d["battery"]["current"]]
    assert all(isinstance(v, float) and math.isfinite(v) for v in nums)
    assert sim_json_vector(text, "imu", "gyro") == pytest.approx(d["imu"]["gyro"])
    assert sim_json_vector(text, "imu", "accel_body") == pytest.approx(d["imu"]["accel_body"])
    assert sim_json_vector(text, "", "position") == pytest.approx(d["position"])
    # strstr("velocity") must land on velocity, not velocity_wind
    assert sim_json_vector(text, "", "velocity") == pytest.approx(d["velocity"])
    assert sim_json_vector(text, "", "quaternion") == pytest.approx(d["quaternion"])
    assert sim_json_vector(text, "", "attitude") == pytest.approx(d["attitude"])
    assert euler_from_quaternion(d["quaternion"]) == pytest.approx(d["attitude"][:2], abs=1e-9)
    q = d["quaternion"]
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-9)
    # position is NED from the origin: start (0, 1000) east/north at 80 m up
    assert d["position"] == pytest.approx([1000.0, 0.0, -80.0], abs=0.5)
    # specific force in level trimmed flight: about -1 g on body z
    assert d["imu"]["accel_body"][2] == pytest.approx(-9.8, abs=0.3)


def test_bad_packets_are_counted_and_ignored_world_keeps_stepping_safely(rig, caplog):
    world, bridge, peer = rig
    peer.exchange(0, [1500, 1500, 1800] + [1500] * 13)
    peer.send(b"\x1aH\x90\x01")  # short
    peer.send(struct.pack("<HHI16H", 12345, 400, 1, *([1500] * 16)))  # wrong magic
    peer.send(b"x" * 72)  # right size, garbage magic
    assert peer.silent(0.3)
    assert bridge.stats.bad_packets == 3
    assert "ignored packet" in caplog.text
    # a well-formed frame with an undriven throttle channel (PWM 0): stepped with throttle 0
    answers = [peer.exchange(k, [1500, 1500, 0] + [1500] * 13)[0] for k in range(1, RATE + 1)]
    assert bridge.stats.unsafe_frames == RATE
    assert answers[-1]["timestamp"] == pytest.approx((RATE + 1) / RATE)
    assert answers[-1]["battery"]["current"] < 0.3  # motor off
    assert all(math.isfinite(a["airspeed"]) for a in answers)


def test_no_sitl_is_a_connect_timeout_that_names_the_serial0_wait():
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as bridge:
        with pytest.raises(BridgeError, match=r"no servo packet from ArduPilot SITL on UDP port \d+ within 0.2 s "
                                              r"\(--connect-timeout\).*--serial0 tcp:0"):
            bridge.serve(connect_timeout_s=0.2, idle_timeout_s=30.0, max_frames=10)


def test_first_packet_gets_the_connect_timeout_and_silence_after_it_the_idle_one():
    """SITL's first packet may come late (it waits for a client on SERIAL0): a wait longer than
    the in-flight silence timeout is not an error then; once frames flow, that silence is."""
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    bridge = ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0)
    errors: list[BridgeError] = []

    def serve():
        try:
            bridge.serve(connect_timeout_s=20.0, idle_timeout_s=0.3, max_frames=100_000)
        except BridgeError as exc:
            errors.append(exc)
    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    peer = SitlPeer(bridge.port)
    try:
        threading.Event().wait(0.9)  # three idle timeouts before the first packet
        for k in range(20):
            peer.exchange(k, [1500, 1500, 1500] + [1500] * 13)
        thread.join(timeout=10.0)  # then SITL stops: the silence timeout ends the run
    finally:
        peer.close()
        bridge.close()
    assert not thread.is_alive() and len(errors) == 1
    assert re.search(r"no servo packet on UDP port \d+ for 0.3 s \(after 20 frames\)", str(errors[0]))
    assert bridge.stats.frames == 20


def test_pwm_mapping_reaches_the_airframe_with_the_right_sign():
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    m = default_mapping("ardupilot")
    d = m.demand([1300, 1700, 2000] + [1500] * 13)
    assert (d.left_elevon, d.right_elevon, d.throttle) == pytest.approx((-0.4, 0.4, 1.0))
    from cosim.sim.flight.controls import Controls
    c = Controls.from_elevons(d.left_elevon, d.right_elevon, d.throttle)
    assert c.roll == pytest.approx(0.4) and c.pitch == pytest.approx(0.0)
    assert m.demand([1500, 1500, 0] + [1500] * 13) is None
    assert world.state.up_m == pytest.approx(80.0, abs=0.01)


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_cosim_hil_ardupilot_writes_a_run_folder_and_reports_a_silent_sitl(tmp_path):
    from cosim.app.cli import main as cosim_main

    port = _free_udp_port()
    out = tmp_path / "run"
    rc: list[int] = []
    argv = ["hil", "ardupilot", SCENARIO, "--set", "wind.turbulence=none", "--airborne", "--port", str(port),
            "--timeout", "1.0", "--out", str(out)]
    thread = threading.Thread(target=lambda: rc.append(cosim_main(argv)), daemon=True)
    thread.start()
    peer = SitlPeer(port)
    pwm = [1500, 1500, 1550] + [1500] * 13
    peer.sock.settimeout(0.1)
    for _ in range(200):  # first contact: the CLI may still be building the world (bounded: 20 s)
        try:
            peer.exchange(0, pwm)
            break
        except socket.timeout:
            continue
    peer.sock.settimeout(3.0)
    for k in range(1, RATE):  # 1 s of flight in all, then SITL "dies"
        peer.exchange(k, pwm)
    thread.join(timeout=30.0)
    peer.close()
    assert rc == [2]  # the silent autopilot is a clear error, not a traceback
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "error" and "no servo packet" in summary["error"]
    assert summary["bridge"]["frames"] == RATE and summary["sim_time_s"] == pytest.approx(1.0)
    assert summary["bridge"]["overhead_us_per_frame"] > 0
    rows = (out / "track.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,east_m,north_m,up_m") and len(rows) == 1 + 11  # t = 1/400, 0.1, ..., 1.0


def test_cosim_hil_bad_mapping_is_a_user_error(tmp_path):
    from cosim.app.cli import main as cosim_main

    bad = tmp_path / "map.yaml"
    bad.write_text("input: pwm\noutputs:\n  left_elevon: {channel: 1}\n  right_elevon: {channel: 1}\n"
                   "  throttle: {channel: 3, wobble: 2}\n")
    assert cosim_main(["hil", "ardupilot", SCENARIO, "--mapping", str(bad), "--out", str(tmp_path / "r")]) == 2
    bad.write_text("input: pwm\noutputs: [1, 2]\n")
    assert cosim_main(["hil", "ardupilot", SCENARIO, "--mapping", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert cosim_main(["hil", "px4", SCENARIO, "--rate", "5", "--out", str(tmp_path / "r")]) == 2
    assert cosim_main(["hil", "ardupilot", SCENARIO, "--busy-poll-us", "-1", "--out", str(tmp_path / "r")]) == 2


def test_parameter_file_matches_the_mapping():
    """aircraft/ebee/ardupilot.parm loads with pymavlink's parameter-file reader and routes
    elevons and throttle to the channels the mapping file reads."""
    from pymavlink import mavparm

    params = mavparm.MAVParmDict()
    assert params.load(str(REPO / "aircraft" / "ebee" / "ardupilot.parm"), use_excludes=False)
    m = default_mapping("ardupilot")
    assert params[f"SERVO{m.left_elevon.channel}_FUNCTION"] == 77  # ElevonLeft
    assert params[f"SERVO{m.right_elevon.channel}_FUNCTION"] == 78  # ElevonRight
    assert params[f"SERVO{m.throttle.channel}_FUNCTION"] == 70  # Throttle
    assert params["AIRSPEED_CRUISE"] == pytest.approx(15.8) and params["TRIM_ARSPD_CM"] == 1580
    assert params["BATT_CAPACITY"] == pytest.approx(24.0 / 11.1 * 1000, rel=0.05)
    assert 50 <= params["WP_LOITER_RAD"] <= 80
    assert params["SIM_RATE_HZ"] == RATE


class _FakeLink:
    """What TrueTrackFrames reads from the onboard Link: connected, vehicle_time_s."""

    def __init__(self):
        self.connected = True
        self.vehicle_time_s = 0.0


def test_mission_frames_come_from_the_true_track_on_the_vehicle_clock():
    from cosim.app.hil_mission import TrueTrackFrames
    from cosim.bridges.mapping import Demand

    sc = load_scenario(SCENARIO, CALM + ["devices.0.position=[100, 900]", "devices.0.probe.dt_s=0.5",
                                         "devices.0.probe.eps_s=0.1"])
    world = world_from_scenario(sc, airborne=True)
    link = _FakeLink()
    frames = TrueTrackFrames(sc, link)
    offset = 12.5  # the autopilot booted 12.5 s before the physics started
    demand = Demand(0.0, 0.0, world.airframe.trim.throttle_at_max_volts)
    heard = []
    for k in range(RATE * 20):  # 20 s along the north edge, passing the phone at 100 m
        world.advance(RATE, demand)
        frames.record(world)
        link.vehicle_time_s = world.t_s + offset
        if k % 40 == 0:
            heard += frames.frames_until(link.vehicle_time_s)
    assert frames.offset_s == pytest.approx(offset, abs=1e-9)
    assert len(heard) > 5
    t = np.array([f.t_s for f in heard])
    assert np.all(np.diff(t) >= 0) and t.min() > offset and t.max() <= world.t_s + offset + 1e-9
    assert {f.mac for f in heard} == {sc.devices[0].mac}
    # louder where the true track passes closest to the phone (east = 100 m, about t = 6 s)
    rssi = np.array([f.rssi_dbm for f in heard])
    t_w = t - offset
    near = rssi[np.abs(t_w - 100.0 / 15.8) < 3.0]
    far = rssi[np.abs(t_w - 100.0 / 15.8) > 9.0]
    assert near.size and far.size and near.mean() > far.mean()


def test_after_an_autopilot_restart_frames_are_stamped_on_the_running_vehicle_clock():
    # Real PX4 SITL, restarted as docs/hil.md says: the world starts again at 0 while the link's
    # vehicle clock runs on (231 s there). Frames kept the old offset and were placed 231 s in the
    # past, on the ground; and the true track stopped until the new world passed the old end.
    from cosim.app.hil_mission import TrueTrackFrames
    from cosim.bridges.mapping import Demand

    sc = load_scenario(SCENARIO, CALM + ["devices.0.position=[100, 900]", "devices.0.probe.dt_s=0.5",
                                         "devices.0.probe.eps_s=0.1"])
    link = _FakeLink()
    frames = TrueTrackFrames(sc, link)
    world = world_from_scenario(sc, airborne=True)
    demand = Demand(0.0, 0.0, world.airframe.trim.throttle_at_max_volts)
    heard = []
    for run, offset in enumerate((0.5, 231.0)):   # the restarted autopilot's clock continues the link's
        if run:
            world.reset()
        for k in range(RATE * 10):
            world.advance(RATE, demand)
            frames.record(world)
            link.vehicle_time_s = world.t_s + offset
            if k % 40 == 0:
                heard += [(run, f) for f in frames.frames_until(link.vehicle_time_s)]
        assert frames.offset_s == pytest.approx(offset, abs=1e-9)
    after = [f.t_s for run, f in heard if run == 1]
    assert len(after) > 5 and min(after) > 231.0 and max(after) <= 231.0 + 10.0 + 1e-9


def test_mission_hook_reports_an_autopilot_that_never_answers(tmp_path):
    from cosim.app.hil_mission import HilMission

    sc = load_scenario(SCENARIO, CALM)
    world = world_from_scenario(sc, airborne=True)
    port = _free_udp_port()
    m = HilMission(world, f"udpin:127.0.0.1:{port}", tmp_path / "mission", sc, connect_timeout_s=0.3)
    m.thread.join(timeout=10.0)
    summary = m.stop()
    assert summary["connect"] == f"udpin:127.0.0.1:{port}"
    assert "no MAVLink vehicle answered" in summary["error"]


def test_same_seed_same_answers_byte_for_byte():
    from cosim.bridges.ardupilot_json import encode_servo_packet

    def run(seed):
        sc = load_scenario(SCENARIO, [f"seed={seed}"])  # light turbulence, 4 m/s wind: seeded
        world = world_from_scenario(sc, airborne=True)
        with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as b:
            return [b.handle(encode_servo_packet(RATE, k, [1450, 1550, 1600] + [1500] * 13)) for k in range(800)]
    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert a != c  # another seed: other turbulence


def test_battery_reaches_sim_json_as_our_pack():
    """SIM_JSON's keytable has battery/voltage and battery/current (DATA_FLOAT: atof two characters
    after the key): what it reads is our pack's terminal voltage and current, frame by frame."""
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as bridge:
        for k in range(RATE):
            text = bridge.handle(encode_servo_packet(RATE, k, [1500, 1500, 1800] + [1500] * 13)).decode()
            p = text.index("battery") + len("battery") + 1
            volt = float(re.match(r"[-0-9.e+]+", text[text.index("voltage", p) + len("voltage") + 2:]).group())
            amp = float(re.match(r"[-0-9.e+]+", text[text.index("current", p) + len("current") + 2:]).group())
            assert volt == world.battery.voltage_v and amp == world.battery.current_a
    assert 3 * 3.5 < volt < 3 * 4.2 and amp > 1.0  # a 3S pack under an opened throttle
    assert world.battery.consumed_mah > 0


def test_frame_rate_wobble_is_counted_and_logged_once_it_holds(caplog):
    """SITL's adjust_frame_time wobbles the rate by 1 Hz hundreds of times while it settles: every
    change counts, but the log says a rate only once it has held for a second (then a real change)."""
    import logging

    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    pwm = [1500, 1500, 1550] + [1500] * 13
    rates = [400 if k % 2 else 399 for k in range(800)] + [400] * 500 + [200] * 250
    with caplog.at_level(logging.INFO, logger="cosim.bridges.ardupilot_json"):
        with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as bridge:
            for k, rate in enumerate(rates):
                assert bridge.handle(encode_servo_packet(rate, k, pwm)) is not None
    lines = [r.getMessage() for r in caplog.records if "frame rate" in r.getMessage()]
    assert bridge.stats.rate_changes == 800
    assert len(lines) == 2 and "frame rate 400 Hz" in lines[0] and "frame rate 200 Hz" in lines[1]


def test_unusable_pwm_at_boot_is_logged_once_and_counted(caplog):
    import logging

    caplog.set_level(logging.INFO, logger="cosim.bridges.ardupilot_json")
    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as bridge:
        for k in range(200):  # ArduPilot sends 0 on outputs it has not started yet
            bridge.handle(encode_servo_packet(RATE, k, [0] * 16))
        for k in range(200, 300):
            bridge.handle(encode_servo_packet(RATE, k, [1500, 1500, 1500] + [1500] * 13))
    warnings = [r for r in caplog.records if "unusable PWM" in r.getMessage()]
    back = [r for r in caplog.records if "usable again" in r.getMessage()]
    assert bridge.stats.unsafe_frames == 200 and bridge.stats.frames == 300
    assert len(warnings) == 1 and len(back) == 1 and "after 200 frame(s)" in back[0].getMessage()


def test_pacing_holds_simulated_time_to_speed_times_wall_time():
    """--speed 2 over real UDP: the simulated time flown never outruns twice the wall time
    (a short run; a bound that pacing keeps, not a speed measurement)."""
    import time

    from cosim.bridges.pacing import Pacer

    world = world_from_scenario(load_scenario(SCENARIO, CALM), airborne=True)
    bridge = ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0, pacer=Pacer(2.0))
    thread = threading.Thread(target=lambda: bridge.serve(idle_timeout_s=5.0, max_frames=200), daemon=True)
    thread.start()
    peer = SitlPeer(bridge.port)
    try:
        wall0 = time.monotonic()
        for k in range(200):
            peer.exchange(k, [1500, 1500, 1550] + [1500] * 13)
        wall_s = time.monotonic() - wall0
        thread.join(timeout=5.0)
    finally:
        peer.close()
        bridge.close()
    assert world.t_s == pytest.approx(0.5)
    assert world.t_s <= 2.0 * wall_s + 0.02
    assert bridge.stats.paced_s > 0.0
