"""Hostile input for every parser and endpoint that takes bytes from outside (issue 13, part 6).

Shared by the property-based tests (`test_fuzz.py`, hypothesis draws the values) and the
long fuzz benchmark (`tools/bench_fuzz.py`, a seeded numpy generator draws them), so both
attack the same doors the same way:

- a target is `make()` -> state, then `feed(state, data)` for each input; `feed` returns
  normally when the input was refused or taken, and anything it raises is a bug, except
  the one error type a target is documented to raise for bad input (`REFUSAL`).
- MAVLink inputs are structure-aware: a valid MAVLink 2 packet (right length and CRC) of a
  message the endpoint handles, its fields drawn from the values that break code (NaN,
  ±inf, extremes of each integer width), so the input gets past the parser into the
  handlers - random bytes alone almost never do.

    pkt = mavlink_packet(msgid, values, src=(255, 190))   # values in wire (sorted) order
"""

from __future__ import annotations

import math
import struct
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError

REPO = Path(__file__).resolve().parents[1]

# Floats that break code: not finite, huge (int() of them overflows a C int, x 1e7 overflows
# an int32), tiny, the float32 limits, and ordinary coordinates.
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 3.4028235e38, -3.4028235e38, 1e-45,
                  2.0**31, -(2.0**31), 2.0**63, 1e20, 46.5, 6.6, 80.0, 200.0, 1e6, -1e6)
# Integers that mean something to a handler: the MAV_CMDs, message ids, modes and frames it knows.
MEANINGFUL_INTS = tuple(sorted({
    *(getattr(mavlink2, f"MAV_CMD_{n}") for n in (
        "DO_SET_MODE", "DO_REPOSITION", "NAV_RETURN_TO_LAUNCH", "NAV_LOITER_UNLIM", "MISSION_START",
        "DO_CHANGE_SPEED", "DO_CHANGE_ALTITUDE", "SET_MESSAGE_INTERVAL", "GET_MESSAGE_INTERVAL", "REQUEST_MESSAGE",
        "REQUEST_AUTOPILOT_CAPABILITIES", "COMPONENT_ARM_DISARM", "NAV_WAYPOINT", "NAV_TAKEOFF", "DO_ORBIT")),
    *range(0, 17), 33, 24, 30, 74, 1, 147, 242, 245, 253, 511, 512, 520, 191, 190, 255}))
_INT_RANGE = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535), "i": (-2**31, 2**31 - 1),
              "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1), "c": (0, 255)}


def wire_fields(msgid: int) -> list[tuple[str, int]]:
    """The payload of message `msgid` as [(struct char, count)], in wire order."""
    fmt = mavlink2.mavlink_map[msgid].unpacker.format.lstrip("<")
    out, count = [], ""
    for ch in fmt:
        if ch.isdigit():
            count += ch
        else:
            out.append((ch, int(count or 1)))
            count = ""
    return out


def mavlink_packet(msgid: int, values: list, src: tuple[int, int] = (255, 190), seq: int = 0,
                   signature: bytes | None = None) -> bytes:
    """A valid MAVLink 2 packet: payload packed from `values` (one per struct item, in wire
    order; an 's' item takes bytes), the CRC right, so the parser hands it on. `signature`
    (13 bytes: link id, timestamp, signature - a forger's guess) marks it signed."""
    msgtype = mavlink2.mavlink_map[msgid]
    payload = msgtype.unpacker.pack(*values)
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0 if signature is None else 1, 0, seq & 255, src[0],
                         src[1], msgid & 0xFFFF, msgid >> 16)
    crc = mavlink2.x25crc(header[1:] + payload + bytes([msgtype.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc) + (signature or b"")


def values_from(fields: list[tuple[str, int]], draw_float, draw_int, draw_bytes) -> list:
    """One value per struct item of `fields`, from the three drawing functions."""
    out = []
    for ch, n in fields:
        if ch == "s":
            out.append(draw_bytes(n))
            continue
        for _ in range(n):
            if ch in "fd":
                out.append(draw_float())
            else:
                lo, hi = _INT_RANGE[ch]
                out.append(draw_int(lo, hi))
    return out


# Messages each side handles (the rest are ignored without a look).
VEHICLE_MESSAGES = tuple(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in (
    "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT", "FILE_TRANSFER_PROTOCOL",
    "REQUEST_DATA_STREAM", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK",
    "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "HEARTBEAT"))
ONBOARD_MESSAGES = tuple(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in (
    "HEARTBEAT", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "BATTERY_STATUS",
    "WIND", "SYSTEM_TIME", "MISSION_CURRENT", "HOME_POSITION", "COMMAND_ACK", "MISSION_REQUEST_INT",
    "MISSION_REQUEST", "MISSION_ACK", "MISSION_ITEM_REACHED", "PARAM_VALUE", "STATUSTEXT", "EXTENDED_SYS_STATE",
    "NAV_CONTROLLER_OUTPUT", "AUTOPILOT_VERSION", "MESSAGE_INTERVAL"))
PX4_MESSAGES = tuple(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in (
    "HIL_ACTUATOR_CONTROLS", "COMMAND_LONG", "HEARTBEAT"))


# ----------------------------------------------------------------------------- the targets
class Target:
    """name; make() -> state; feed(state, data: bytes); refusal: the exception type that means
    'refused, with a message' (None: nothing may escape); messages: MAVLink ids it handles."""

    def __init__(self, name, make, feed, refusal=None, messages=()):
        self.name, self.make, self.feed, self.refusal, self.messages = name, make, feed, refusal, messages


def _make_vehicle():
    from cosim.geo import GeoOrigin
    from cosim.onboard.mavlink.transport import memory_pipe
    from cosim.sim.flight.vehicle import Vehicle
    from cosim.sim.mavlink.endpoint import MavlinkVehicle

    vehicle = Vehicle(GeoOrigin(46.5, 6.6, 400.0), (200.0, 200.0, 80.0, 0.0), seed=3)
    mine, theirs = memory_pipe(lambda: vehicle.t_s)
    return SimpleNamespace(vehicle=vehicle, end=mine, mv=MavlinkVehicle(vehicle, theirs, np.random.default_rng(3)))


def _make_signed_vehicle():
    from cosim.signing import passphrase_to_key

    st = _make_vehicle()
    st.mv.require_signing(passphrase_to_key("fuzz-key"))
    st.mode0 = int(st.mv.autopilot.mode)
    return st


def _feed_signed_vehicle(st, data: bytes) -> None:
    _feed_vehicle(st, data)
    if int(st.mv.autopilot.mode) != st.mode0 or st.mv.received:   # nobody without the key gets in
        raise AssertionError(f"a packet without the key got through: mode {st.mv.autopilot.mode}, "
                             f"{st.mv.received} accepted")


def _feed_vehicle(st, data: bytes) -> None:
    st.end.write(data)
    st.mv.tick()   # the handlers are what is attacked; the aircraft flies on what they accepted:
    st.n = getattr(st, "n", 0) + 1
    if st.n % 10 == 0:
        st.vehicle.step(2)   # a target that passed every check must still fly (JSBSim, L1, TECS)
        s = st.vehicle.state
        if not all(map(math.isfinite, (s.east_m, s.north_m, s.up_m, s.airspeed_mps))):
            raise AssertionError(f"the aircraft's state went non-finite after accepted commands: {s}")
    st.end.read()  # what it answered: dropped, as an attacker would


def _make_link():
    from cosim.onboard.mavlink.link import Link
    from cosim.onboard.mavlink.transport import memory_pipe

    clock = SimpleNamespace(t=0.0)
    mine, theirs = memory_pipe(lambda: clock.t)
    return SimpleNamespace(clock=clock, end=mine, link=Link(theirs))


def _feed_link(st, data: bytes) -> None:
    st.clock.t += 0.05
    st.end.write(data)
    st.link.poll()
    st.end.read()


def _make_json():
    from cosim.bridges.mapping import default_mapping

    return default_mapping("ardupilot")


def _feed_json(mapping, data: bytes) -> None:
    from cosim.bridges.ardupilot_json import decode_servo_packet

    try:
        frame = decode_servo_packet(data)
    except ValueError:
        return  # the documented refusal: the bridge counts it as a bad packet
    mapping.demand(frame.pwm_us)


class _NullLink:
    def send(self, data: bytes) -> None:
        pass


def _make_px4():
    from cosim.bridges.mapping import default_mapping
    from cosim.bridges.px4_hil import Px4HilBridge

    sensors = SimpleNamespace(config=SimpleNamespace(gps_rate_hz=5.0))
    return Px4HilBridge(None, default_mapping("px4"), sensors, _NullLink())


def _feed_px4(bridge, data: bytes) -> None:
    for msg in bridge.rx.parse_buffer(data) or ():
        bridge._handle(msg, 0)


def _make_scenario():
    return None


def _feed_scenario(_, data: bytes) -> None:
    from cosim.scenario import parse_scenario
    from cosim.yamlpath import load_yaml

    parse_scenario(load_yaml(data.decode("utf-8", errors="replace"), "fuzz.yaml"))


def _make_pcap():
    return None


def _feed_pcap(_, data: bytes) -> None:
    from cosim.onboard.radio import pcap as pcapfile
    from cosim.onboard.radio.sniffer import _Parser

    kind = pcapfile.capture_kind(data, "fuzz.pcap")
    if kind == "pcap":
        pcapfile.pcap_linktype(data, "fuzz.pcap")
    for _frame in _Parser().frames(pcapfile.records(data, "fuzz.pcap")):
        pass


def _make_csv():
    return Path(tempfile.mkdtemp(prefix="cosim-fuzz-")) / "survey.csv"


def _feed_csv(path: Path, data: bytes) -> None:
    from cosim.sim.radio.channel import load_survey_csv

    path.write_bytes(data)
    load_survey_csv(path)


TARGETS = {t.name: t for t in (
    Target("vehicle_endpoint", _make_vehicle, _feed_vehicle, messages=VEHICLE_MESSAGES),
    Target("vehicle_signed", _make_signed_vehicle, _feed_signed_vehicle, messages=VEHICLE_MESSAGES),
    Target("onboard_link", _make_link, _feed_link, messages=ONBOARD_MESSAGES),
    Target("ardupilot_json", _make_json, _feed_json),
    Target("px4_hil", _make_px4, _feed_px4, messages=PX4_MESSAGES),
    Target("scenario_yaml", _make_scenario, _feed_scenario, refusal=UserError),
    Target("pcap", _make_pcap, _feed_pcap, refusal=UserError),
    Target("survey_csv", _make_csv, _feed_csv, refusal=UserError),
)}


def run_one(target: Target, state, data: bytes) -> None:
    """Feed one input; a refusal of the documented type is fine, anything else propagates."""
    try:
        target.feed(state, data)
    except Exception as exc:
        if target.refusal is None or not isinstance(exc, target.refusal):
            raise


# ----------------------------------------------------- seeds the structured inputs start from
def seed_texts() -> dict[str, bytes]:
    """Valid inputs of the text/file targets, to mutate (a mutated valid file reaches deeper)."""
    sc = (REPO / "scenarios" / "paper-single.yaml").read_bytes()
    pcaps = [p.read_bytes() for p in sorted((REPO / "tests" / "fixtures").glob("*.pcap*"))]
    rows = ["distance_m,rssi_dbm,t_s"] + [f"{10 + 7 * i},{-40 - i * 0.7:.1f},{i * 0.5}" for i in range(30)]
    return {"scenario_yaml": sc, "pcap": pcaps, "survey_csv": ("\n".join(rows) + "\n").encode()}


# Tokens a hostile YAML or CSV puts where a value belongs.
HOSTILE_TOKENS = (b"nan", b".nan", b".inf", b"-.inf", b"inf", b"1e400", b"-1", b"0", b"null", b"~", b"[]", b"{}",
                  b"[1, 2, 3]", b"{a: 1}", b"true", b"''", b"\"x\"", b"999999999999999999999", b"0x10",
                  b"!!binary AAAA", b"&a [*a]", b"*b", b"\x00", b"\xff\xfe", b"- -", b": :", b"1,2", b"\t")


def mutate_text(seed: bytes, picks: list[tuple[int, int, int]]) -> bytes:
    """Apply edits to `seed`: each (kind, position, token index): 0 replace a value after a ':'
    or ',' at that line, 1 delete the line, 2 duplicate it, 3 insert a token there."""
    lines = seed.split(b"\n")
    for kind, pos, tok in picks:
        if not lines:
            break
        i = pos % len(lines)
        token = HOSTILE_TOKENS[tok % len(HOSTILE_TOKENS)]
        line = lines[i]
        if kind == 0:
            for sep in (b": ", b","):
                if sep in line:
                    head, _, _ = line.rpartition(sep)
                    lines[i] = head + sep + token
                    break
        elif kind == 1:
            del lines[i]
        elif kind == 2:
            lines.insert(i, line)
        else:
            cut = (pos // 7) % (len(line) + 1)
            lines[i] = line[:cut] + token + line[cut:]
    return b"\n".join(lines)


def mutate_bytes(seed: bytes, picks: list[tuple[int, int]]) -> bytes:
    """Flip bytes of a binary seed: each (position, new byte); a position past the end truncates."""
    buf = bytearray(seed)
    for pos, value in picks:
        if not buf:
            break
        if pos >= 4 * len(buf):
            del buf[(pos // 4) % len(buf):]   # truncated file
        else:
            buf[pos % len(buf)] = value
    return bytes(buf)
