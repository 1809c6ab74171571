"""The scenario's faults: validated like the rest, each class fires, and the mission lives through them.

Injectors are tested on real MAVLink bytes and the real simulated vehicle; the
closed-loop runs are short (the small scenario), with fixed seeds.
"""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.app.cli import main as cli_main
from cosim.errors import UserError
from cosim.faults import FAULT_KINDS
from cosim.frames import Frame
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.onboard.position_trust import frame_problem
from cosim.scenario import load_scenario
from cosim.sim.faults.link import REORDER_HOLD_S, faulty_pipe
from cosim.sim.faults.log import FaultLog
from cosim.sim.faults.sniffer import FaultyFrames, garbage_frame
from cosim.sim.faults.vehicle import SimVehicleHooks, VehicleFaults
from cosim.world import World
from tests.test_cosim import SMALL


@pytest.fixture()
def small(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


def _faults(path, text):
    return load_scenario(path, [f"faults={text}"]).faults


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("faults, where, what", [
    ("[{kind: link_loss, start_s: 10}]", "faults[0].duration_s", "missing key"),
    ("[{kind: warp, start_s: 1, duration_s: 2}]", "faults[0].kind", "must be one of link_loss"),
    ("[{kind: packet_loss, start_s: 1, duration_s: 2, percent: 120}]", "faults[0].percent", "must be <= 100"),
    ("[{kind: latency, start_s: 1, duration_s: 2, latency: 1}]", "faults[0].latency", "unknown key"),
    ("[{kind: link_loss, start_s: 1, duration_s: 2, direction: up}]", "faults[0].direction", "must be one of both"),
    ("[{kind: gps_loss, start_s: -1, duration_s: 2}]", "faults[0].start_s", "must be >= 0"),
    ("[{kind: gps_loss, start_s: 1, duration_s: 0}]", "faults[0].duration_s", "must be > 0"),
    ("{kind: gps_loss}", "faults", "must be a list"),
    ("[{kind: onboard_restart, start_s: 100, duration_s: 50}, {kind: onboard_restart, start_s: 120, duration_s: 5}]",
     "faults[1].start_s", "still down"),
])
def test_a_bad_fault_names_its_key_path(small, faults, where, what):
    with pytest.raises(UserError) as err:
        _faults(small, faults)
    assert str(err.value).startswith(where) and what in str(err.value)


def test_a_bad_fault_in_the_file_names_its_line_and_the_command_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text(SMALL + "faults:\n  - kind: gps_glitch\n    start_s: 100\n    duration_s: 20\n    offset_m: .nan\n")
    with pytest.raises(UserError, match=r"^faults\[0\]\.offset_m \(bad\.yaml, line 20\): must be finite"):
        load_scenario(p)
    out = tmp_path / "out"
    assert cli_main(["run", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "faults[0].offset_m (bad.yaml, line 20)" in err and "Traceback" not in err
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("params, where, what", [
    ("{FS_LONG_ACTN: 3}", "vehicle_params.FS_LONG_ACTN", "not supported"),
    ("{FS_LONG_TIMEOUT: 900}", "vehicle_params.FS_LONG_TIMEOUT", "outside 1..300"),
    ("{FS_GCS_ENABLE: 1}", "vehicle_params.FS_GCS_ENABLE", "not a parameter"),
    ("{FS_GCS_ENABL: on}", "vehicle_params.FS_GCS_ENABL", "must be a number"),
    ("[1, 2]", "vehicle_params", "must be a mapping"),
])
def test_bad_vehicle_params_name_their_key_path(small, params, where, what):
    with pytest.raises(UserError) as err:
        load_scenario(small, [f"vehicle_params={params}"])
    assert str(err.value).startswith(where) and what in str(err.value)


def test_vehicle_params_reach_the_simulated_arduplane(small):
    world = World(load_scenario(small, ["vehicle_params={FS_GCS_ENABL: 1, FS_LONG_TIMEOUT: 42}"]))
    assert world.mav.failsafe_params["FS_GCS_ENABL"] == 1 and world.mav.failsafe_params["FS_LONG_TIMEOUT"] == 42
    assert World(load_scenario(small)).mav.failsafe_params["FS_GCS_ENABL"] == 0   # ArduPlane's default: off


def test_every_kind_parses_with_its_defaults(small):
    text = "[" + ", ".join(f"{{kind: {k}, start_s: {10 * i}, duration_s: 5}}" for i, k in enumerate(FAULT_KINDS)) + "]"
    faults = _faults(small, text)
    assert [f.kind for f in faults] == list(FAULT_KINDS)
    assert faults[0].direction == "both" and faults[1].percent == 20.0 and faults[0].end_s == 5.0
    assert load_scenario(small).faults == ()


# ------------------------------------------------------------ the link, hurt
class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def _heartbeats(n):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return [mav.heartbeat_encode(1, 3, 0, i, 4).pack(mav) for i in range(n)]


def _pipe(small, fault, seed=3):
    clock = Clock()
    a, b = memory_pipe(clock=clock)
    log = FaultLog()
    v, o = faulty_pipe(a, b, _faults(small, f"[{fault}]"), np.random.default_rng(seed), log)
    return clock, v, o, log


def _parse(data):
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return [m for m in mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def test_link_loss_one_way_loses_that_way_only(small):
    clock, v, o, log = _pipe(small, "{kind: link_loss, start_s: 1, duration_s: 2, direction: from_vehicle}")
    got_o, got_v = [], []
    for i, pkt in enumerate(_heartbeats(40)):
        clock.t = i * 0.1
        v.write(pkt)
        o.write(pkt)
        got_o += _parse(o.read())
        got_v += _parse(v.read())
    assert len(got_v) == 40                          # to the vehicle: all through
    assert [m.custom_mode for m in got_o] == list(range(10)) + list(range(30, 40))
    assert log.counts["link_loss.from_vehicle"]["packets_lost"] == 20


def test_packet_loss_loses_about_its_percentage(small):
    clock, v, o, log = _pipe(small, "{kind: packet_loss, start_s: 0, duration_s: 1000, percent: 30}")
    got = []
    for i, pkt in enumerate(_heartbeats(2000)):
        clock.t = i * 0.1
        v.write(pkt)
        got += _parse(o.read())
    assert 0.26 < 1 - len(got) / 2000 < 0.34
    assert [m.custom_mode for m in got] == sorted(m.custom_mode for m in got)   # what arrives keeps its order


def test_latency_delays_by_latency_plus_jitter(small):
    clock, v, o, _ = _pipe(small, "{kind: latency, start_s: 0, duration_s: 100, latency_s: 0.5, jitter_s: 0.2}")
    sent_at, arrived = {}, {}
    for i, pkt in enumerate(_heartbeats(200)):
        clock.t = round(i * 0.05, 3)
        sent_at[i] = clock.t
        v.write(pkt)
        for m in _parse(o.read()):
            arrived[m.custom_mode] = clock.t
    delays = [arrived[i] - sent_at[i] for i in arrived]
    assert len(arrived) > 180 and min(delays) >= 0.5 - 1e-9 and max(delays) <= 0.75
    assert np.mean(delays) == pytest.approx(0.6, abs=0.05)


def test_reorder_holds_packets_back_behind_later_ones(small):
    clock, v, o, log = _pipe(small, "{kind: reorder, start_s: 0, duration_s: 100, percent: 30}")
    order = []
    for i, pkt in enumerate(_heartbeats(300)):
        clock.t = i * 0.1
        v.write(pkt)
        order += [m.custom_mode for m in _parse(o.read())]
    clock.t += 2 * REORDER_HOLD_S
    order += [m.custom_mode for m in _parse(o.read())]
    assert sorted(order) == list(range(300))             # nothing lost
    inversions = sum(1 for x, y in zip(order, order[1:]) if y < x)
    assert inversions > 30 and log.counts["reorder.from_vehicle"]["packets_held_back"] > 60


def test_corrupted_packets_fail_the_mavlink_crc(small):
    clock, v, o, log = _pipe(small, "{kind: corrupt, start_s: 0, duration_s: 100, percent: 10}")
    good = 0
    for i, pkt in enumerate(_heartbeats(1000)):
        clock.t = i * 0.1
        v.write(pkt)
        good += len(_parse(o.read()))
    corrupted = log.counts["corrupt.from_vehicle"]["packets_corrupted"]
    assert 70 < corrupted < 130
    assert 1000 - corrupted - 20 <= good <= 1000 - corrupted // 2   # a flipped bit in the payload fails the CRC


# --------------------------------------------------------- the sniffer, hurt
class Frames:
    def __init__(self):
        self.t = 0.0

    def frames_until(self, t_s):
        out = [Frame(t, "3c:28:6d:00:00:01", -70, 0, 6) for t in np.arange(self.t, t_s, 1.0)]
        self.t = math.ceil(t_s)
        return out


def test_a_stalled_sniffer_delivers_nothing_and_garbage_is_refused(small):
    log = FaultLog()
    faults = _faults(small, "[{kind: sniffer_stall, start_s: 10, duration_s: 10},"
                            " {kind: sniffer_garbage, start_s: 30, duration_s: 10, rate_hz: 4}]")
    src = FaultyFrames(Frames(), faults, np.random.default_rng(1), log)
    got = []
    for t in np.arange(0.5, 50.0, 0.5):
        got += [(t, f) for f in src.frames_until(float(t))]
    real = [f for _, f in got if frame_problem(f, 50.0) is None]
    junk = [f for _, f in got if frame_problem(f, 50.0) is not None]
    assert not [f for f in real if 10 <= f.t_s < 20]            # stalled
    assert len(real) == src.delivered == 50 - 10
    assert log.counts["sniffer_stall"]["stalled_frames"] == 10
    assert len(junk) == log.counts["sniffer_garbage"]["garbage_frames"] == pytest.approx(40, abs=2)
    kinds = {frame_problem(garbage_frame(np.random.default_rng(s), 100.0), 100.0) for s in range(60)}
    assert kinds == {"bad_mac", "bad_time", "time_out_of_range", "bad_rssi"}


# ---------------------------------------------------------- the vehicle, hurt
def _messages(raw):
    mav = mavlink2.MAVLink(None)
    return mav.parse_buffer(raw) or []


def test_vehicle_faults_reach_the_telemetry_and_the_airframe(small):
    scenario = load_scenario(small, ["faults=[{kind: gps_loss, start_s: 2, duration_s: 3},"
                                     " {kind: gps_glitch, start_s: 7, duration_s: 3, offset_m: 40, bearing_deg: 90},"
                                     " {kind: battery_capacity_loss, start_s: 12, duration_s: 1, percent: 40},"
                                     " {kind: voltage_sag, start_s: 14, duration_s: 2, sag_v: 1.5},"
                                     " {kind: gust, start_s: 17, duration_s: 4, amplitude_mps: 18, from_deg: 90}]"])
    world = World(scenario)
    v_end, o_end = memory_pipe(clock=lambda: world.vehicle.t_s)
    world.mav.attach(v_end)
    for name in ("GPS_RAW_INT", "GLOBAL_POSITION_INT", "SYS_STATUS"):
        world.mav._set_rate(name, 5.0, 0.0)
    log = FaultLog()
    faults = VehicleFaults(scenario.faults, SimVehicleHooks(world.mav), log)
    seen, truth = [], []
    while world.vehicle.t_s < 22.0:
        world.vehicle.step(12)
        faults.tick(world.vehicle.t_s)
        world.mav.tick()
        true_e = world.vehicle.position_enu()[0]
        seen += [(world.vehicle.t_s, m) for m in _messages(o_end.read())]
        truth.append((world.vehicle.t_s, true_e))
        if 18.95 < world.vehicle.t_s < 19.1:
            wind = world.vehicle.state.wind_ned_mps
    gps = [(t, m) for t, m in seen if m.get_type() == "GPS_RAW_INT"]
    assert {m.fix_type for t, m in gps if 2.3 < t < 5} == {mavlink2.GPS_FIX_TYPE_NO_FIX}
    assert {m.fix_type for t, m in gps if t < 2 or 5.3 < t < 7} == {mavlink2.GPS_FIX_TYPE_3D_FIX}
    true_e = dict(truth)
    offset = [(t, world.mav.origin.to_enu(m.lat * 1e-7, m.lon * 1e-7, 0.0)[0] - true_e[t])
              for t, m in seen if m.get_type() == "GLOBAL_POSITION_INT"]
    assert all(abs(d) < 3.0 for t, d in offset if 5.5 < t < 7.0)          # the estimate: metres from the truth
    assert all(abs(d - 40.0) < 3.0 for t, d in offset if 7.2 < t < 10.0)  # the glitch: 40 m east
    assert all(abs(d) < 3.0 for t, d in offset if 10.2 < t < 12.0)
    status = [(t, m) for t, m in seen if m.get_type() == "SYS_STATUS"]
    pct = {round(t): m.battery_remaining for t, m in status}
    assert pct[13] <= 0.62 * pct[11] + 1
    volts = [(t, m.voltage_battery / 1000.0) for t, m in status]
    sag = np.mean([v for t, v in volts if 14.3 < t < 15.8]) - np.mean([v for t, v in volts if 16.5 < t < 17.5])
    assert sag == pytest.approx(-1.5, abs=0.3)  # the pack sags 1.5 V (the current, and its own drop, vary a little)
    assert wind[1] < -12.0  # the gust from the east blows west, 18 m/s at its peak (start + 2 s)
