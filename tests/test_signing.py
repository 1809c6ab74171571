"""The locked door: MAVLink 2 signing on the link (cosim.signing), as MAVProxy and ArduPilot do it.

In memory first (each rule on its own), then the issue's attack over real UDP: an attacker on
the vehicle's port sends DO_SET_MODE, DO_REPOSITION and NAV_RETURN_TO_LAUNCH unsigned, signed
with a wrong key, and replayed from a capture; every one is refused and the onboard computer's
mission goes on; signed with the right key they are accepted.
"""

from __future__ import annotations

import hashlib
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.transport import memory_pipe, open_url
from cosim.signing import enable_signing, passphrase_to_key, read_key_file, timestamp_10us
from cosim.sim.flight.vehicle import Vehicle
from cosim.sim.mavlink.endpoint import LOG_EPOCH_S, MavlinkVehicle, run_realtime

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)
KEY = passphrase_to_key("correct-horse-battery-staple")
WRONG = passphrase_to_key("not-the-passphrase")
GUIDED, LOITER, RTL = 15, 12, 11
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


# ------------------------------------------------------------------------------- the key file
def test_key_is_sha256_of_the_ascii_passphrase_as_mavproxy_makes_it(tmp_path):
    f = tmp_path / "secret.key"
    f.write_text("  correct-horse-battery-staple\n")   # surrounding whitespace is not the passphrase
    assert read_key_file(f) == hashlib.sha256(b"correct-horse-battery-staple").digest() == KEY


@pytest.mark.parametrize("content, says", [
    (b"", "is empty"), (b"two words\n", "one word"), ("pässwort".encode(), "ASCII"), (b"a\x00b", "one word")])
def test_a_key_file_that_cannot_be_a_passphrase_is_a_user_error(tmp_path, content, says):
    f = tmp_path / "secret.key"
    f.write_bytes(content)
    with pytest.raises(UserError, match=says):
        read_key_file(f)


def test_a_missing_key_file_is_a_user_error_naming_it(tmp_path):
    with pytest.raises(UserError, match="nope.key not found"):
        read_key_file(tmp_path / "nope.key")


# -------------------------------------------------------------------- the vehicle, in memory
class Door:
    """A signed vehicle and a peer (sysid 255) on a memory pipe, the peer's signing chosen per packet."""

    def __init__(self):
        self.vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=4)
        self.end, theirs = memory_pipe(lambda: self.vehicle.t_s)
        self.mv = MavlinkVehicle(self.vehicle, theirs, np.random.default_rng(4))
        self.mv.require_signing(KEY)
        self.clock = lambda: LOG_EPOCH_S + self.vehicle.t_s
        self.good = self.peer(KEY)

    def peer(self, key=None, sysid=255, compid=190):
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.robust_parsing = True
        if key is not None:
            enable_signing(mav, key, unix_clock=self.clock)
        return mav

    def send(self, mav, msg) -> bytes:
        raw = msg.pack(mav)
        self.end.write(raw)
        return raw

    def acks(self, steps=6):
        out = []
        for _ in range(steps):
            self.vehicle.step(2)
            self.mv.tick()
            out += [(m.command, m.result) for m in self.good.parse_buffer(self.end.read()) or []
                    if m.get_type() == "COMMAND_ACK"]
        return out


def set_mode(mav, mode):
    return mav.command_long_encode(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, CUSTOM, mode, 0, 0, 0, 0, 0)


def test_signed_command_with_the_right_key_is_accepted():
    d = Door()
    d.send(d.good, set_mode(d.good, LOITER))
    assert d.acks() == [(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_RESULT_ACCEPTED)]
    assert int(d.mv.autopilot.mode) == LOITER


def test_unsigned_wrongly_signed_and_replayed_commands_are_refused_and_counted():
    d = Door()
    mode0 = int(d.mv.autopilot.mode)
    unsigned, wrong = d.peer(None), d.peer(WRONG)
    d.send(unsigned, set_mode(unsigned, RTL))
    d.send(wrong, set_mode(wrong, RTL))
    assert d.acks() == [] and int(d.mv.autopilot.mode) == mode0
    captured = d.send(d.good, set_mode(d.good, LOITER))   # genuine: accepted once ...
    assert d.acks() == [(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_RESULT_ACCEPTED)]
    d.send(d.good, set_mode(d.good, GUIDED))
    d.acks()
    d.end.write(captured)                                  # ... and its replay is refused
    assert d.acks() == [] and int(d.mv.autopilot.mode) == GUIDED
    assert d.mv.refused == {"unsigned": 1, "bad_signature": 1, "replayed": 1, "unknown_message": 0,
                            "unexpected_source": 0}


def test_a_capture_older_than_a_minute_is_refused_even_on_a_new_stream():
    d = Door()
    old = d.peer(None, sysid=7)
    enable_signing(old, KEY, unix_clock=lambda: LOG_EPOCH_S - 120.0)   # signed two minutes before now
    d.send(old, set_mode(old, RTL))
    assert d.acks() == [] and d.mv.refused["replayed"] == 1


def test_a_forged_future_timestamp_cannot_lock_out_the_genuine_sender():
    """pymavlink's own check records a stream's timestamp before the signature: one forged packet
    stamped far ahead would make every genuine one after it a 'replay'. Ours checks the signature first."""
    d = Door()
    forger = d.peer(WRONG)
    forger.signing.timestamp = timestamp_10us(LOG_EPOCH_S + 10 * 365 * 86400.0)   # ten years ahead
    d.send(forger, set_mode(forger, RTL))
    d.acks()
    d.send(d.good, set_mode(d.good, LOITER))
    assert d.acks() == [(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_RESULT_ACCEPTED)]


def test_commands_from_an_unexpected_system_are_ignored_and_counted():
    d = Door()
    d.mv.accept_commands_from([(1, 191)])
    d.send(d.good, set_mode(d.good, RTL))                  # signed, but from 255:190
    assert d.acks() == [] and d.mv.refused["unexpected_source"] == 1
    onboard = d.peer(KEY, sysid=1, compid=191)
    d.send(onboard, set_mode(onboard, LOITER))
    d.acks()
    assert int(d.mv.autopilot.mode) == LOITER


# ------------------------------------------------------------------------ the onboard side
def test_onboard_link_ignores_unsigned_telemetry_claiming_to_be_the_vehicle():
    t = {"s": 0.0}
    mine, theirs = memory_pipe(lambda: t["s"])
    link = Link(theirs)
    link.require_signing(KEY, unix_clock=lambda: LOG_EPOCH_S + t["s"])
    fake = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = lambda m: m.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             CUSTOM, GUIDED, mavlink2.MAV_STATE_ACTIVE)
    mine.write(heartbeat(fake).pack(fake))
    link.poll()
    assert link.vehicle is None and link.refused["unsigned"] == 1
    real = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    enable_signing(real, KEY, unix_clock=lambda: LOG_EPOCH_S + t["s"])
    mine.write(heartbeat(real).pack(real))
    link.poll()
    assert link.vehicle is not None and link.mode == "GUIDED"
    t["s"] = 0.5
    spoof = fake.global_position_int_encode(500, 0, 0, 0, 0, 0, 0, 0, 0)   # "the vehicle" at 0, 0
    mine.write(spoof.pack(fake))
    events = link.poll()
    assert link.last_position is None and not events and link.refused["unsigned"] == 2


# --------------------------------------------------------------------- the attack over UDP
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _attacks(port_key_clock):
    """The three commands, as an attacker builds them with `key` (None: unsigned)."""
    key, clock = port_key_clock
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        enable_signing(mav, key, unix_clock=clock)
    return [set_mode(mav, RTL).pack(mav),
            mav.command_int_encode(1, 1, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_DO_REPOSITION,
                                   0, 0, -1, mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 90, 0,
                                   465100000, 66100000, 120).pack(mav),
            mav.command_long_encode(1, 1, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)]


@pytest.mark.timeout(120)
def test_attacker_on_the_udp_link_is_refused_every_time_and_the_mission_goes_on():
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=9)
    mv = MavlinkVehicle(vehicle, None, np.random.default_rng(9))
    mv.require_signing(KEY, unix_clock=time.time)
    port = _free_port()
    stop, errors = threading.Event(), []

    def serve():
        try:
            run_realtime(mv, open_url(f"udpin:127.0.0.1:{port}"), speedup=10.0, duration_s=600.0, stop=stop.is_set)
        except Exception as exc:  # surfaced below
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    link = Link(open_url(f"udpout:127.0.0.1:{port}"))
    link.require_signing(KEY)
    captured = []
    link.add_hook(lambda way, raw, _t: captured.append(raw) if way == "out" and raw[7:10] in (
        b"\x4c\x00\x00", b"\x4b\x00\x00") else None)   # COMMAND_LONG (76) / COMMAND_INT (75): the attacker's capture
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link.wait_vehicle(20.0)
        # The onboard mission's own commands: GUIDED, circle its target (an old capture of them is replayed below).
        assert link.wait(link.set_mode("GUIDED"), 20.0).accepted
        target = (46.5020, 6.6010)
        assert link.wait(link.reposition(*target, 80.0, radius_m=60.0), 20.0).accepted
        replays = list(captured)
        link.wait(link.request_message("HOME_POSITION"), 20.0)   # newer signed traffic: the captures are now old
        before = dict(mv.refused)
        forged = (_attacks((None, time.time)) + _attacks((WRONG, time.time))) * 5 + replays * 5
        answered = []   # what the attacker hears back (read as it comes: its socket buffer is small)
        for raw in forged:
            attacker.sendto(raw, ("127.0.0.1", port))
            time.sleep(0.01)
            link.poll()
            answered += _read_acks(attacker)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            link.poll()
            answered += _read_acks(attacker)
            time.sleep(0.01)
        refused = {k: mv.refused[k] - before[k] for k in before}
        assert sum(refused.values()) == len(forged), refused          # 100 % refused
        assert refused["unsigned"] == 15 and refused["bad_signature"] == 15 and refused["replayed"] == len(replays) * 5
        assert int(mv.autopilot.mode) == GUIDED and link.mode == "GUIDED"   # the mission is unaffected
        e, n, _ = ORIGIN.to_enu(*target, ORIGIN.alt_m)
        assert np.hypot(*(np.subtract(mv.autopilot.target_en, (e, n)))) < 1.0
        assert answered == []                                          # not one forged command was answered
        # With the right key, the same three commands are accepted (the last, RTL, wins). A udpin
        # vehicle streams to every peer that wrote to it, the attacker too: read as we go, or the
        # attacker's socket buffer fills and drops the ACKs.
        acks = []
        for raw in _attacks((KEY, time.time)):
            attacker.sendto(raw, ("127.0.0.1", port))
            time.sleep(0.3)
            acks += [(m.command, m.result) for m in _read_acks(attacker)]
        assert int(mv.autopilot.mode) == RTL
        assert acks.count((mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_RESULT_ACCEPTED)) == 1
        assert acks.count((mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_RESULT_ACCEPTED)) == 1
        assert acks.count((mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink2.MAV_RESULT_ACCEPTED)) == 1
    finally:
        attacker.close()
        stop.set()
        thread.join(timeout=10.0)
        link.close()
    assert not errors, errors


def _read_acks(sock):
    sock.setblocking(False)
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    enable_signing(mav, KEY, unix_clock=time.time)
    out = []
    try:
        while True:
            out += [m for m in mav.parse_buffer(sock.recv(4096)) or [] if m.get_type() == "COMMAND_ACK"]
    except BlockingIOError:
        return out


# ------------------------------------------------------------------ the co-simulation, signed
def test_a_signed_cosimulation_flies_the_same_mission_as_an_unsigned_one(tmp_path):
    """`cosim run --signing-key`: every packet signed and checked both ways, nothing refused, and the
    mission (track, frames, estimates, decisions) identical to the unsigned run of the same seed."""
    import json

    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario
    from tests.test_run_digest import SCENARIO

    path = tmp_path / "digest.yaml"
    path.write_text(SCENARIO)
    scenario = load_scenario(path, ["budget.search_s=120"])
    plain = run_mission(scenario, tmp_path / "plain", plots=False)
    signed = run_mission(scenario, tmp_path / "signed", plots=False, signing_key=KEY)
    assert signed.pop("signing") == {
        "vehicle_refused": {"unsigned": 0, "bad_signature": 0, "replayed": 0, "unknown_message": 0,
                            "unexpected_source": 0},
        "onboard_refused": {"unsigned": 0, "bad_signature": 0, "replayed": 0, "unknown_message": 0},
        "onboard_other_sources": 0}
    for s in (plain, signed):
        s.pop("wall_time_s"), s.pop("realtime_factor")
    assert signed == plain
    for name in ("track.csv", "packets.csv", "estimates.csv"):
        assert (tmp_path / "signed" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes(), name
    tlog = (tmp_path / "signed" / "flight.tlog").read_bytes()
    assert tlog != (tmp_path / "plain" / "flight.tlog").read_bytes()   # signed bytes on the wire
    assert json.loads((tmp_path / "signed" / "summary.json").read_text())["signing"]["onboard_refused"]["unsigned"] == 0
