"""PX4 simulator MAVLink API: a peer in this file plays PX4 over real TCP on 127.0.0.1.

The peer connects like simulator_mavlink (TCP client), sends HEARTBEAT and
MAV_CMD_SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION as PX4 does, decodes
everything it receives with pymavlink's ardupilotmega *and* common dialects, and
answers each HIL_SENSOR with HIL_ACTUATOR_CONTROLS stamped with that sensor's
time_usec (PX4's lock-step clock), flags = 1 (lock-step), mode = armed.
"""

from __future__ import annotations

import math
import socket
import threading
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega, common

from cosim.bridges.errors import BridgeError
from cosim.bridges.links import TcpServerLink
from cosim.bridges.mapping import default_mapping
from cosim.bridges.px4_hil import ALL_FIELDS, Px4HilBridge
from cosim.bridges.sensors import SensorConfig, SensorSuite
from cosim.bridges.world import world_from_scenario
from cosim.scenario import load_scenario
from tests.threads import CheckedThread

REPO = Path(__file__).resolve().parents[1]
SCENARIO = str(REPO / "scenarios" / "paper-single.yaml")
CALM = ["wind.speed_mps=0", "wind.turbulence=none"]
RATE = 250


class Px4Peer(threading.Thread):
    """PX4's side. `policy(sensor, truth) -> (controls[16], mode)` or None to stay silent."""

    def __init__(self, port: int, policy, max_sensors: int, request_truth_us: int | None = 4000,
                 delays_s: dict[int, float] | None = None):
        super().__init__(daemon=True)
        self.port, self.policy, self.max_sensors = port, policy, max_sensors
        self.request_truth_us = request_truth_us
        self.tx = common.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx_apm = ardupilotmega.MAVLink(None)
        self.rx_common = common.MAVLink(None)
        self.sensors: list = []
        self.truth: list = []
        self.gps: list = []
        self.types: dict[str, int] = {}
        self.acks: list = []
        self.error: BaseException | None = None
        self.inject: dict[int, bytes] = {}  # sensor index -> raw bytes to send before answering
        self.delays_s = dict(delays_s or {})  # sensor index -> wall seconds to wait before answering it
        self.backlog: list[int] = []  # per HIL_SENSOR: frames received and not answered yet when it came
        self.answered = 0
        self.connect_attempts = 1

    def run(self):
        try:
            self._run()
        except BaseException as exc:  # noqa: BLE001 - an assert here too: re-raised by run() below
            self.error = exc

    def raise_error(self):
        """Raise what ended the peer's thread (a failed check, a socket error), in the test."""
        if self.error is not None:
            raise self.error

    def _run(self):
        for attempt in range(self.connect_attempts):  # like simulator_mavlink: retry until we listen
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=5.0)
                break
            except ConnectionRefusedError:
                if attempt == self.connect_attempts - 1:
                    raise
                threading.Event().wait(0.05)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = s
        s.sendall(self.tx.heartbeat_encode(common.MAV_TYPE_FIXED_WING, common.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(self.tx))
        if self.request_truth_us:
            s.sendall(self.tx.command_long_encode(0, 0, common.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                  common.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, self.request_truth_us,
                                                  0, 0, 0, 0, 0).pack(self.tx))
        truth = None
        while len(self.sensors) < self.max_sensors:
            data = s.recv(65536)
            if not data:
                return
            got_apm = self.rx_apm.parse_buffer(data) or []
            got_common = self.rx_common.parse_buffer(data) or []
            # both dialects decode the same messages with the same fields
            assert [m.get_type() for m in got_apm] == [m.get_type() for m in got_common]
            for ma, mc in zip(got_apm, got_common):
                assert ma.to_dict() == mc.to_dict()
            for m in got_common:
                t = m.get_type()
                self.types[t] = self.types.get(t, 0) + 1
                if t == "HIL_STATE_QUATERNION":
                    truth = m
                    self.truth.append(m)
                elif t == "HIL_GPS":
                    self.gps.append(m)
                elif t == "COMMAND_ACK":
                    self.acks.append(m)
                elif t == "HIL_SENSOR":
                    self.sensors.append(m)
                    k = len(self.sensors) - 1
                    self.backlog.append(k - self.answered)
                    if k in self.delays_s:  # PX4 still booting, or a slow answer
                        threading.Event().wait(self.delays_s[k])
                    if k in self.inject:
                        s.sendall(self.inject[k])
                    answer = self.policy(m, truth)
                    if answer is None:
                        continue
                    controls, mode = answer
                    s.sendall(self.tx.hil_actuator_controls_encode(m.time_usec, controls, mode, 1).pack(self.tx))
                    self.answered += 1

    def close(self):
        try:
            self.sock.close()
        except (AttributeError, OSError):
            pass


ARMED = 128 | 1


def make_bridge(airborne=True, seed_overrides=(), **kw):
    sc = load_scenario(SCENARIO, list(CALM) + list(seed_overrides))
    world = world_from_scenario(sc, airborne=airborne)
    sensors = SensorSuite(sc.area.origin, SensorConfig(gps_rate_hz=sc.gps.rate_hz, gps_sigma_m=sc.gps.sigma_m),
                          np.random.default_rng(sc.seed))
    link = TcpServerLink("127.0.0.1", 0)
    # the trim the peer flies with (an autopilot's TRIM_* parameters), known before launch too
    world.trim = world.airframe.trim_point(sc.flight.airspeed_mps, sc.area.origin.alt_m + sc.flight.alt_m)
    return world, Px4HilBridge(world, default_mapping("px4"), sensors, link, rate_hz=RATE, **kw)


def euler(q):
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))


def attitude_hold(trim, throttle_of_k, roll_cmd_of_k=lambda k: None):
    """A small PX4 stand-in: pitch hold + wings level from the ground-truth attitude it asked for."""
    state = {"k": 0}

    def policy(sensor, truth):
        k = state["k"]
        state["k"] += 1
        e, a = trim.pitch, trim.roll
        if truth is not None:
            roll, pitch = euler(truth.attitude_quaternion)
            e = trim.pitch + 2.0 * (trim.alpha_rad - pitch) - 0.3 * sensor.ygyro
            a = trim.roll - 1.5 * roll - 0.2 * sensor.xgyro
        rc = roll_cmd_of_k(k)
        if rc is not None:
            a = rc
        c = [0.0] * 16
        c[0], c[1], c[2] = max(-1, min(1, e - a)), max(-1, min(1, e + a)), throttle_of_k(k)
        return c, ARMED
    return policy


def airspeed_from(sensor) -> float:
    """What PX4 computes from the pitot: V = sqrt(2 q / rho), rho from abs pressure and temperature."""
    rho = sensor.abs_pressure * 100.0 / (287.05287 * (sensor.temperature + 273.15))
    return math.sqrt(max(2.0 * sensor.diff_pressure * 100.0 / rho, 0.0))


def run(bridge, peer, frames):
    peer.start()
    try:
        bridge.serve(max_frames=frames, connect_timeout_s=5.0)
    finally:
        peer.join(timeout=5.0)
        peer.close()
        bridge.link.close()
    peer.raise_error()


def assert_lockstep(bridge, peer, n):
    """Lock-step, whatever the peer's speed: every frame answered exactly once, sensor time
    advancing by exactly one frame, and after the boot prefix (frames paced at real time
    until the first answer came back) each frame sent only once the previous one was
    answered - nothing outstanding when it arrives. Only boot-time answers may be stale."""
    paced = bridge.stats.frames - bridge.stats.stepped
    assert bridge.stats.frames == n and bridge.stats.controls == n and len(peer.sensors) == n
    assert paced >= 1 and bridge.stats.stale_controls <= paced - 1
    assert max(peer.backlog[paced:], default=0) == 0, peer.backlog[paced:paced + 20]
    t = np.array([s.time_usec for s in peer.sensors])
    assert np.all(np.diff(t) == 1_000_000 // RATE) and t[0] == 1_000_000 // RATE
    return paced


def test_throttle_up_raises_airspeed_in_lockstep():
    world, bridge = make_bridge()
    trim = world.trim
    n = 6 * RATE
    peer = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: trim.throttle_at_max_volts if k < 2 * RATE else 1.0), n)
    run(bridge, peer, n)
    v = [airspeed_from(s) for s in peer.sensors]
    v_low = np.mean(v[RATE:2 * RATE])
    v_high = np.mean(v[-RATE:])
    assert 14.5 < v_low < 17.0 and v_high > v_low + 3.0
    assert_lockstep(bridge, peer, n)
    assert world.airframe.t_s == pytest.approx(math.floor(n * 120 / RATE) / 120, abs=1e-9)


@pytest.mark.parametrize("delays_s", [{0: 0.15}, {0: 0.15, RATE: 0.15, RATE + 7: 0.3}])
def test_lockstep_holds_with_a_peer_that_answers_150_ms_late(delays_s):
    # PX4 answering its first frame 150 ms late (still booting: the bridge paces frames at
    # real time meanwhile), and then, in lock-step, two answers late: the bridge waits for
    # them, steps nothing ahead, and the flight is the same as with a prompt peer.
    world, bridge = make_bridge()
    trim = world.trim
    n = 2 * RATE
    peer = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: trim.throttle_at_max_volts), n, delays_s=delays_s)
    run(bridge, peer, n)
    paced = assert_lockstep(bridge, peer, n)
    assert paced >= 0.15 * RATE - 2                      # the 150 ms of boot were paced at real time
    prompt_world, prompt_bridge = make_bridge()
    prompt = Px4Peer(prompt_bridge.link.port, attitude_hold(trim, lambda k: trim.throttle_at_max_volts), n)
    run(prompt_bridge, prompt, n)
    assert_lockstep(prompt_bridge, prompt, n)
    assert world.airframe.t_s == prompt_world.airframe.t_s
    # Same frames, answered in lock-step after the boot: the late peer's flight differs only by
    # its longer boot (controls held at the first answer's); it still flies level.
    assert abs(world.state.up_m - prompt_world.state.up_m) < 3.0


def test_elevon_roll_demand_rolls_right_then_left():
    world, bridge = make_bridge()
    trim = world.trim

    def roll_cmd(k):
        if k < RATE // 2:
            return None
        return 0.3 if k < RATE else -0.6
    n = int(1.5 * RATE)
    peer = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: trim.throttle_at_max_volts, roll_cmd), n)
    run(bridge, peer, n)
    gx = np.array([s.xgyro for s in peer.sensors])
    roll = np.array([euler(m.attitude_quaternion)[0] for m in peer.truth])
    assert gx[RATE // 2:RATE].max() > 0.3 and roll.max() > math.radians(10)
    assert gx[RATE:].min() < -0.3


def test_messages_decode_with_both_dialects_and_carry_the_right_fields():
    world, bridge = make_bridge(airborne=False)  # on the ground, at rest, before launch
    n = 2 * RATE
    peer = Px4Peer(bridge.link.port, lambda s, t: ([0.0] * 16, 1), n)  # disarmed PX4: zeros
    run(bridge, peer, n)
    assert peer.error is None and not world.airborne
    s0 = peer.sensors[-1]
    assert s0.fields_updated == ALL_FIELDS and s0.id == 0
    acc = np.array([[s.xacc, s.yacc, s.zacc] for s in peer.sensors])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, -9.81], abs=0.1)  # at rest: -g on body z
    gyro = np.array([[s.xgyro, s.ygyro, s.zgyro] for s in peer.sensors])
    assert np.abs(gyro.mean(axis=0)).max() < 0.01
    alt_msl = world.origin.alt_m + world.start.launch_up_m  # on the launcher rail at the start point
    assert np.mean([s.pressure_alt for s in peer.sensors]) == pytest.approx(alt_msl, abs=1.0)
    assert all(900.0 < s.abs_pressure < 1013.0 for s in peer.sensors)  # hPa at 400 m
    # magnetometer in gauss, heading east at rest (start_heading_deg 90)
    mag = np.array([[s.xmag, s.ymag, s.zmag] for s in peer.sensors]).mean(axis=0)
    assert 0.4 < np.linalg.norm(mag) < 0.55
    mag_heading = math.degrees(math.atan2(-mag[1], mag[0]))  # magnetic heading of the body x axis
    assert mag_heading + bridge.sensors.declination_deg == pytest.approx(90.0, abs=1.0)
    # GPS at the scenario rate, 3-D fix, degE7 near the origin
    assert len(peer.gps) == pytest.approx(2 * 5, abs=1)
    g = peer.gps[-1]
    assert g.fix_type == 3 and abs(g.lat / 1e7 - world.state.lat_deg) < 1e-4 and g.satellites_visible >= 6
    # PX4's SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION is acknowledged and honoured (4000 us = every frame)
    assert peer.acks and peer.acks[0].command == common.MAV_CMD_SET_MESSAGE_INTERVAL and peer.acks[0].result == 0
    assert len(peer.truth) >= n - 2
    assert peer.types["HEARTBEAT"] == 2 and peer.types["SYSTEM_TIME"] == 2


def test_ground_start_launches_when_throttle_is_commanded():
    world, bridge = make_bridge(airborne=False)
    n = 2 * RATE
    trim = world.trim
    peer = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: 0.0 if k < RATE else 1.0), n)
    run(bridge, peer, n)
    assert world.airborne and world.launches == 1
    # fired by the first full-throttle answer (to the frame at (RATE + 1) / RATE; it steps the next),
    # flying off the rail's height
    assert world.stroke.t0_s == pytest.approx((RATE + 2) / RATE)
    assert world.state.up_m > world.start.launch_up_m and world.state.airspeed_mps > 12.0
    up = [m.alt / 1000.0 - world.origin.alt_m for m in peer.truth]  # ground truth, on the rail and after
    assert min(up) > world.start.launch_up_m - 0.05


def test_nan_controls_are_counted_and_the_world_steps_safely(caplog):
    world, bridge = make_bridge()
    nan = float("nan")

    def policy(sensor, truth):
        k = len(peer.sensors)
        if k > RATE // 5:
            return [nan] * 16, ARMED
        return [0.0, 0.0, 1.0] + [0.0] * 13, ARMED
    n = RATE
    peer = Px4Peer(bridge.link.port, policy, n)
    run(bridge, peer, n)
    assert bridge.stats.bad_controls == n - RATE // 5
    assert_lockstep(bridge, peer, n)                                # the world kept stepping
    assert "non-finite" in caplog.text
    assert world.state.motor_current_a < 0.3  # throttle forced to zero
    assert all(math.isfinite(s.xacc) for s in peer.sensors)


def test_bad_mavlink_bytes_are_counted_and_ignored():
    world, bridge = make_bridge()
    trim = world.trim
    n = 50
    peer = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: 0.5), n)
    good = peer.tx.hil_actuator_controls_encode(0, [0.0] * 16, ARMED, 1).pack(peer.tx)
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF  # CRC broken
    peer.inject[10] = bytes(corrupt) + b"\x00garbage"
    run(bridge, peer, n)
    assert bridge.stats.bad_mavlink >= 1
    assert bridge.stats.frames == n and bridge.stats.controls == n


def test_silent_peer_gives_a_clear_timeout():
    world, bridge = make_bridge(timeout_s=0.5)
    trim = world.trim
    base = attitude_hold(trim, lambda k: 0.5)
    peer = Px4Peer(bridge.link.port, lambda s, t: base(s, t) if len(peer.sensors) <= 5 else None, 1000)
    peer.start()
    try:
        with pytest.raises(BridgeError, match=r"no HIL_ACTUATOR_CONTROLS for frame 6 .* within 0.5 s"):
            bridge.serve(max_frames=1000, connect_timeout_s=5.0)
    finally:
        peer.close()
        bridge.link.close()
        peer.join(timeout=5.0)


def test_no_px4_connecting_gives_a_clear_timeout():
    world, bridge = make_bridge()
    try:
        with pytest.raises(BridgeError, match=r"no PX4 connected to TCP 127.0.0.1:\d+ within 0.2 s"):
            bridge.serve(max_frames=10, connect_timeout_s=0.2)
    finally:
        bridge.link.close()


def test_parameter_file_matches_the_mapping():
    """aircraft/ebee/px4_hitl.params (QGC format) routes servo 1/2 (left/right elevon) and motor 1
    to the controls[] indices the mapping file reads, in SITL (PWM_MAIN) and HITL (HIL_ACT)."""
    params = {}
    for line in (REPO / "aircraft" / "ebee" / "px4_hitl.params").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        vid, cid, name, value, kind = line.split("\t")
        params[name] = float(value) if kind.strip() == "9" else int(value)
    m = default_mapping("px4")
    for prefix in ("PWM_MAIN_FUNC", "HIL_ACT_FUNC"):
        assert params[f"{prefix}{m.left_elevon.channel}"] == 201 and params[f"{prefix}{m.right_elevon.channel}"] == 202
        assert params[f"{prefix}{m.throttle.channel}"] == 101
    assert params["CA_SV_CS0_TYPE"] == 5 and params["CA_SV_CS1_TYPE"] == 6  # left / right elevon
    assert params["CA_SV_CS0_TRQ_R"] < 0 < params["CA_SV_CS1_TRQ_R"]  # + roll raises the right elevon
    assert params["FW_AIRSPD_TRIM"] == pytest.approx(15.8) and 50 <= params["NAV_LOITER_RAD"] <= 80
    assert params["FW_LAUN_DETCN_ON"] == 0 and params["BAT1_N_CELLS"] == 3
    sitl = (REPO / "aircraft" / "ebee" / "px4_sitl.params").read_text()
    assert "\tSIM_BAT_ENABLE\t0\t" in sitl  # our BATTERY_STATUS is SITL's only battery


def test_serial_spec_and_a_missing_board_are_clear_errors(tmp_path):
    from cosim.bridges.links import DEFAULT_BAUD, parse_serial_spec
    from cosim.app.cli import main as cosim_main

    assert parse_serial_spec("/dev/ttyACM0:57600") == ("/dev/ttyACM0", 57600)
    assert parse_serial_spec("/dev/ttyACM0") == ("/dev/ttyACM0", DEFAULT_BAUD)
    by_path = "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0"
    assert parse_serial_spec(by_path) == (by_path, DEFAULT_BAUD)
    with pytest.raises(BridgeError, match="baud rate 12 is out of range"):
        parse_serial_spec("/dev/ttyACM0:12")
    rc = cosim_main(["hil", "px4", SCENARIO, "--serial", str(tmp_path / "no-such-board") + ":921600",
                     "--out", str(tmp_path / "run")])
    assert rc == 2


def test_cosim_hil_px4_end_to_end_run_folder(tmp_path):
    import json

    from cosim.app.cli import main as cosim_main

    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    out = tmp_path / "run"
    rc: list[int] = []
    argv = ["hil", "px4", SCENARIO, "--set", "wind.turbulence=none", "--airborne", "--port", str(port),
            "--duration", "1.0", "--connect-timeout", "20", "--out", str(out)]
    thread = CheckedThread(lambda: rc.append(cosim_main(argv)))
    thread.start()
    peer = Px4Peer(port, lambda m, t: ([0.0, 0.0, 0.6] + [0.0] * 13, ARMED), 10_000)
    peer.connect_attempts = 400  # bounded: 20 s while the CLI builds the world
    peer.start()
    thread.join_checked(30.0)
    peer.close()
    assert rc == [0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "duration" and summary["sim_time_s"] == pytest.approx(1.0, abs=0.005)
    assert summary["bridge"]["frames"] == 250 and summary["bridge"]["bad_controls"] == 0


class _MemoryLink:
    """Records what the bridge sends; answers each frame at once (an instantaneous PX4)."""

    def __init__(self):
        self.tx = common.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent: list[bytes] = []
        self.bridge = None

    def describe(self):
        return "memory"

    def accept(self, timeout_s):
        return None

    def send(self, data):
        self.sent.append(data)

    def recv(self, timeout_s):
        t_us = int(round(self.bridge.world.t_s * 1e6))
        return self.tx.hil_actuator_controls_encode(t_us, [0.1, -0.1, 0.6] + [0.0] * 13, ARMED, 1).pack(self.tx)

    def close(self):
        return None


def test_same_seed_same_sensor_stream_byte_for_byte():
    def run(seed):
        sc = load_scenario(SCENARIO, [f"seed={seed}"])
        world = world_from_scenario(sc, airborne=True)
        link = _MemoryLink()
        sensors = SensorSuite(sc.area.origin, SensorConfig(), np.random.default_rng(sc.seed))
        bridge = Px4HilBridge(world, default_mapping("px4"), sensors, link, rate_hz=RATE)
        link.bridge = bridge
        bridge.serve(max_frames=500)
        return link.sent
    a, b, c = run(3), run(3), run(4)
    assert a == b and a != c


def test_px4_restart_resets_the_world_and_lockstep_resumes(tmp_path):
    from cosim.app.hil import TrackLog

    world, bridge = make_bridge()
    track = TrackLog(tmp_path / "track.csv")
    trim = world.trim
    first = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: 1.0), 100)  # leaves after 100 frames
    second = Px4Peer(bridge.link.port, attitude_hold(trim, lambda k: 0.5), 10_000)
    second.connect_attempts = 200

    def relay():
        first.start()
        first.join(timeout=10.0)
        first.close()  # PX4 SITL stopped ...
        second.start()  # ... and started again
    t = CheckedThread(relay)
    t.start()
    try:
        bridge.serve(max_frames=250, connect_timeout_s=10.0, reconnect=True,
                     on_frame=lambda w: track(w, bridge.demand))
    finally:
        t.join(timeout=10.0)
        second.close()
        bridge.link.close()
        track.close()
    t.join_checked(0.0)
    first.raise_error()   # (the second peer is cut off by the bridge's close: a socket error is its end)
    assert not isinstance(second.error, AssertionError), second.error
    assert bridge.stats.restarts == 1 and world.resets == 1
    assert second.sensors[0].time_usec == 4000  # the new PX4 starts from a fresh clock
    t2 = np.array([s.time_usec for s in second.sensors])
    assert np.all(np.diff(t2) == 4000)
    assert world.state.east_m == pytest.approx(world.start.east_m + 15.8 * world.t_s, rel=0.1)
    # the track log goes on from the new PX4's clock: rows every 0.1 s from its first frame,
    # marked as the second segment, each segment with its own frames
    rows = [line.split(",") for line in (tmp_path / "track.csv").read_text().splitlines()[1:]]
    t_first = [float(r[0]) for r in rows if r[-1] == "0"]
    t_second = [float(r[0]) for r in rows if r[-1] == "1"]
    assert t_first[0] == t_second[0] == pytest.approx(0.004)
    assert len(t_second) == math.floor(world.t_s / 0.1 + 1e-9) + 1 and np.all(np.diff(t_second) > 0)
    assert [s.rows for s in track.segments] == [len(t_first), len(t_second)]
    seg0, seg1 = world.past_segments[0], world.segment()
    assert seg0.frames + seg1.frames == bridge.stats.frames and seg1.sim_time_s == pytest.approx(world.t_s)
    assert seg0.energy_wh > 0 and world.battery.consumed_wh == seg1.energy_wh  # a fresh pack for the new run


@pytest.mark.parametrize("busy_poll_s", [0.0, 0.002])
def test_wait_readable_polls_then_sleeps(busy_poll_s):
    """With or without the busy-poll phase: data already there -> True at once; data
    arriving during the poll or the sleep after it -> True; nothing -> False after the
    whole timeout, not after the poll alone."""
    import time

    from cosim.bridges.links import wait_readable

    a, b = socket.socketpair()
    try:
        t0 = time.monotonic()
        assert not wait_readable(a, 0.05, busy_poll_s)
        assert time.monotonic() - t0 >= 0.045
        b.send(b"x")
        assert wait_readable(a, 1.0, busy_poll_s)
        a.recv(1)
        for delay in (0.001, 0.02):  # inside the poll phase, then after it
            timer = threading.Timer(delay, b.send, args=(b"y",))
            timer.start()
            assert wait_readable(a, 2.0, busy_poll_s)
            a.recv(1)
            timer.join()
    finally:
        a.close()
        b.close()


def test_pacing_holds_simulated_time_to_speed_times_wall_time():
    """--speed 2 over real TCP: the simulated time flown never outruns twice the wall time
    (a short run; a bound that pacing keeps, not a speed measurement)."""
    import time

    from cosim.bridges.pacing import Pacer

    world, bridge = make_bridge(pacer=Pacer(2.0))
    n = RATE  # 1 s of simulated time
    peer = Px4Peer(bridge.link.port, attitude_hold(world.trim, lambda k: 0.5), n)
    wall0 = time.monotonic()
    run(bridge, peer, n)
    wall_s = time.monotonic() - wall0
    assert peer.error is None and bridge.stats.frames == n and world.t_s == pytest.approx(1.0)
    assert world.t_s <= 2.0 * wall_s + 0.02
    assert bridge.stats.paced_s > 0.0


def _battery_listener():
    """A UDP port standing in for PX4's MAVLink instance: what arrives, and the sender's address."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def test_battery_status_goes_to_px4s_mavlink_port_with_our_packs_values():
    """Over UDP, as to PX4's MAVLink receiver: BATTERY_STATUS from PX4's own system id and the
    battery component, once per second of simulated time, decoding (pymavlink, and summed the
    way MavlinkReceiver::handle_message_battery_status does) to our pack at that frame."""
    from cosim.bridges.links import UdpSender

    port = _battery_listener()
    sender = UdpSender("192.0.2.1", port.getsockname()[1])  # aimed at the peer's host on accept
    world, bridge = make_bridge(battery_out=sender, battery_sysid=3)
    sent_at = []  # our pack when each message went out

    def on_frame(w):
        if bridge.stats.battery > len(sent_at):
            sent_at.append((w.t_s, w.battery.mavlink_values(), w.battery.voltage_v, w.battery.current_a,
                            w.battery.consumed_mah, w.battery.remaining_pct))
    n = int(2.5 * RATE)
    peer = Px4Peer(bridge.link.port, attitude_hold(world.trim, lambda k: 1.0), n)
    peer.start()
    try:
        bridge.serve(max_frames=n, connect_timeout_s=5.0, on_frame=on_frame)
    finally:
        peer.join(timeout=5.0)
        peer.close()
        bridge.link.close()
    rx, got = common.MAVLink(None), []
    try:
        while True:
            data, addr = port.recvfrom(65536)
            port.sendto(b"\xfd" + bytes(20), addr)  # PX4 streams to its partner: the bridge drops it
            got += rx.parse_buffer(data) or []
    except socket.timeout:
        pass
    sender.close()
    port.close()
    assert sender.host == "127.0.0.1"  # where PX4 connected from
    assert [t for t, *_ in sent_at] == pytest.approx([0.004, 1.0, 2.0]) and bridge.stats.battery == 3
    assert [m.get_type() for m in got] == ["BATTERY_STATUS"] * 3
    for m, (t, r, volt, amp, mah, pct) in zip(got, sent_at):
        assert (m.get_srcSystem(), m.get_srcComponent()) == (3, common.MAV_COMP_ID_BATTERY)
        assert list(m.voltages) == list(r.cell_voltages_mv) and m.current_battery == r.current_battery_ca
        assert (m.current_consumed, m.battery_remaining) == (r.current_consumed_mah, r.battery_remaining_pct)
        cells = [v for v in m.voltages if v < 65535]
        assert len(cells) == 3 and sum(cells) / 1000.0 == pytest.approx(volt, abs=0.002)
        assert m.current_battery / 100.0 == pytest.approx(amp, abs=0.006)
        assert m.current_consumed == round(mah) and m.battery_remaining == round(pct)
    assert got[-1].current_battery > 100 and got[-1].current_consumed > 0  # full throttle draws


def test_cosim_hil_px4_battery_port_and_speed_options(tmp_path):
    from cosim.app.cli import build_parser
    from cosim.app.hil import build_bridge

    sc = load_scenario(SCENARIO, CALM)
    for extra, port in (([], 14280), (["--instance", "2"], 14282), (["--battery-port", "15000"], 15000),
                        (["--battery-port", "0"], None)):
        args = build_parser().parse_args(["hil", "px4", SCENARIO, "--port", "0", "--speed", "1.5", *extra])
        bridge = build_bridge(args, sc, world_from_scenario(sc, airborne=True))
        try:
            assert (bridge.battery_out.port if bridge.battery_out else None) == port
            assert bridge.pacer.speed == 1.5
            if port is not None:
                assert bridge.bat_mav.srcSystem == 1 + args.instance  # PX4 SITL's MAV_SYS_ID
        finally:
            bridge.link.close()
            if bridge.battery_out is not None:
                bridge.battery_out.close()
