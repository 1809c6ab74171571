"""Hostile input, property-based: whatever arrives from outside is refused or taken, never a traceback.

Every parser and endpoint that takes outside bytes (`fuzz_targets.TARGETS`: the vehicle endpoint,
the onboard link, the ArduPilot JSON and PX4 HIL bridges, the scenario loader, the pcap reader, the
survey CSV reader) gets a few hundred generated inputs each - valid MAVLink packets whose fields
are drawn from the values that break code (NaN, inf, integer extremes), raw datagrams, and
mutated valid files. `derandomize=True`: the same inputs every run, so the suite is
deterministic; `tools/bench_fuzz.py` runs 100 000 per target. Plus the crash that started it
(COMMAND_LONG with param6 = inf killed `cosim vehicle`) and the bounds a flood must meet.
"""

from __future__ import annotations

import math
import re
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests import fuzz_targets as fz

FAST = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOW = settings(FAST, max_examples=120)   # the scenario loader takes ~20 ms an input

_STATE: dict = {}


def state(name: str):
    """One target state per test session (building a vehicle costs a JSBSim load)."""
    if name not in _STATE:
        _STATE[name] = fz.TARGETS[name].make()
    return _STATE[name]


def special_float(width: int):
    return st.one_of(st.sampled_from(fz.SPECIAL_FLOATS), st.floats(width=width))


@st.composite
def mavlink_datagram(draw, messages):
    """1-3 valid MAVLink 2 packets of `messages`, fields from the breaking values; sometimes cut short."""
    out = b""
    for _ in range(draw(st.integers(1, 3))):
        msgid = draw(st.sampled_from(messages))

        def ints(lo, hi):
            meaningful = [v for v in fz.MEANINGFUL_INTS if lo <= v <= hi]
            return draw(st.one_of(st.sampled_from(meaningful + [lo, hi]), st.integers(lo, hi)))

        values = fz.values_from(fz.wire_fields(msgid), lambda: draw(special_float(32)), ints,
                                lambda n: draw(st.binary(min_size=n, max_size=n)))
        src = draw(st.sampled_from([(1, 1), (255, 190), (1, 191)]))
        signature = draw(st.one_of(st.none(), st.binary(min_size=13, max_size=13)))
        out += fz.mavlink_packet(msgid, values, src, seq=draw(st.integers(0, 255)), signature=signature)
    if draw(st.booleans()) and draw(st.booleans()):
        out = out[:draw(st.integers(0, len(out)))]
    return out


def attack(name: str, data: bytes) -> None:
    fz.run_one(fz.TARGETS[name], state(name), data)


# ------------------------------------------------------------------------------ MAVLink doors
@FAST
@given(mavlink_datagram(fz.VEHICLE_MESSAGES))
def test_vehicle_endpoint_survives_any_command_packet(data):
    attack("vehicle_endpoint", data)


@FAST
@given(st.binary(max_size=600))
def test_vehicle_endpoint_survives_random_datagrams(data):
    attack("vehicle_endpoint", data)


@FAST
@given(mavlink_datagram(fz.VEHICLE_MESSAGES))
def test_signed_vehicle_lets_no_packet_in_without_the_key(data):
    """Unsigned or with a forger's 13 signature bytes: not one packet reaches the handlers."""
    attack("vehicle_signed", data)


@FAST
@given(mavlink_datagram(fz.ONBOARD_MESSAGES))
def test_onboard_link_survives_any_telemetry_packet(data):
    attack("onboard_link", data)


@FAST
@given(st.binary(max_size=600))
def test_onboard_link_survives_random_datagrams(data):
    attack("onboard_link", data)


@FAST
@given(st.one_of(mavlink_datagram(fz.PX4_MESSAGES), st.binary(max_size=400)))
def test_px4_hil_bridge_survives_any_packet(data):
    attack("px4_hil", data)


@FAST
@given(st.one_of(st.binary(min_size=40, max_size=40), st.binary(min_size=72, max_size=72), st.binary(max_size=100)))
def test_ardupilot_json_bridge_decodes_or_refuses_any_datagram(data):
    attack("ardupilot_json", data)


# ------------------------------------------------------------------------------- file doors
_SEEDS = fz.seed_texts()
_edits = st.lists(st.tuples(st.integers(0, 3), st.integers(0, 10**6), st.integers(0, 99)), min_size=1, max_size=5)


@SLOW
@given(_edits)
def test_scenario_loader_refuses_bad_yaml_with_a_user_error(edits):
    attack("scenario_yaml", fz.mutate_text(_SEEDS["scenario_yaml"], edits))


@FAST
@given(st.sampled_from(range(len(_SEEDS["pcap"]))),
       st.lists(st.tuples(st.integers(0, 10**5), st.integers(0, 255)), min_size=1, max_size=6))
def test_pcap_reader_refuses_damaged_captures_with_a_user_error(which, flips):
    attack("pcap", fz.mutate_bytes(_SEEDS["pcap"][which], flips))


@FAST
@given(st.one_of(_edits.map(lambda e: fz.mutate_text(_SEEDS["survey_csv"], e)), st.binary(max_size=300)))
def test_survey_csv_reader_refuses_bad_files_with_a_user_error(data):
    attack("survey_csv", data)


# --------------------------------------------------------------------- the crash, by name
def test_command_long_with_infinite_longitude_is_denied_not_a_crash():
    """The issue's attack: one COMMAND_LONG DO_REPOSITION with param6 = inf among random datagrams
    killed `cosim vehicle` (OverflowError in deg_e7). Now it is DENIED and the aircraft flies on."""
    st_ = fz.TARGETS["vehicle_endpoint"].make()
    rng = np.random.default_rng(13)
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    mode_before = int(st_.mv.autopilot.mode)
    for _ in range(30):
        fz.run_one(fz.TARGETS["vehicle_endpoint"], st_, rng.bytes(int(rng.integers(1, 300))))
    # 300 zero bytes complete any packet the random ones left half-read (at most 280 bytes long),
    # which would otherwise swallow the attack packet: it must reach the command handler.
    fz.run_one(fz.TARGETS["vehicle_endpoint"], st_, b"\0" * 300)
    bad = gcs.command_long_encode(1, 1, mavlink2.MAV_CMD_DO_REPOSITION, 0, -1, 1, 60, 0, 46.5, math.inf, 80)
    st_.end.write(bad.pack(gcs))
    st_.mv.tick()
    acks = [m for m in gcs.parse_buffer(st_.end.read()) or [] if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_RESULT_DENIED)]
    assert int(st_.mv.autopilot.mode) == mode_before
    st_.vehicle.step(12)
    assert math.isfinite(st_.vehicle.state.east_m)


# ----------------------------------------------------------------------------- floods are bounded
def test_a_flood_of_mission_uploads_cannot_grow_the_vehicle_without_limit():
    """MISSION_COUNT 65535 then items, from anyone: refused past MISSION_MAX_ITEMS (NO_SPACE), and the
    vehicle's traced memory after 5 000 flood packets is what it was after 500."""
    from cosim.sim.mavlink.mission_protocol import MISSION_MAX_ITEMS

    s = fz.TARGETS["vehicle_endpoint"].make()
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    s.end.write(gcs.mission_count_encode(1, 1, 65535, 0).pack(gcs))
    s.mv.tick()
    acks = [m for m in gcs.parse_buffer(s.end.read()) or [] if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [mavlink2.MAV_MISSION_NO_SPACE]

    def flood(n):
        for i in range(n):
            s.end.write(gcs.mission_count_encode(1, 1, MISSION_MAX_ITEMS, 0).pack(gcs) if i % 500 == 0 else
                        gcs.mission_item_int_encode(1, 1, i % MISSION_MAX_ITEMS, 6, 16, 0, 1, 0, 0, 0, 0,
                                                    465000000, 66000000, 80).pack(gcs))
            s.end.write(gcs.command_long_encode(1, 1, 511, 0, 33, 1e3, 0, 0, 0, 0, 0).pack(gcs))
            s.mv.tick()
            s.end.read()

    tracemalloc.start()
    flood(500)
    after_500 = tracemalloc.get_traced_memory()[0]
    flood(4500)
    after_5k = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert after_5k - after_500 < 512 * 1024, (after_500, after_5k)


def test_a_reader_that_stops_reading_bounds_the_memory_pipe_and_counts_the_drops():
    from cosim.onboard.mavlink.transport import MemoryEnd, memory_pipe

    a, b = memory_pipe(lambda: 0.0)
    packet = b"x" * 280
    for _ in range(2 * MemoryEnd.MAX_INBOX_BYTES // len(packet)):
        a.write(packet)
    assert len(b.read()) <= MemoryEnd.MAX_INBOX_BYTES
    assert a.writes_dropped_full > 0
    a.write(packet)                       # once read, the pipe carries again
    assert b.read() == packet


@pytest.mark.parametrize("text, says", [
    ("area: &a [*a]\n", "line 1: area[0] refers to itself"),
    ("a: &a [1,1,1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
     "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d,*d]\nf: [*e,*e,*e,*e,*e,*e,*e,*e,*e,*e]\n",
     "more than 10000 values"),
    ("area:\n  width_m: " + "[" * 3000 + "\n", "nested too deeply"),
    ("area:\n  width_m: !!binary 'zz!'\n", "line 2: area.width_m: cannot read this value"),
])
def test_hostile_yaml_constructs_are_user_errors_naming_the_place(text, says):
    """Aliases of themselves, alias bombs, 3000-deep nesting, a bad tag: one clear message, no traceback."""
    from cosim.errors import UserError
    from cosim.yamlpath import load_yaml

    with pytest.raises(UserError, match=says.replace("[", r"\[")):
        load_yaml(text, "bad.yaml")


@pytest.mark.parametrize("param1, param2", [(math.nan, 1e4), (math.inf, 1e4), (32.0, -math.inf)])
def test_px4_bridge_denies_a_message_interval_that_is_no_number(param1, param2):
    """int(nan) raised inside the PX4 bridge's receive loop: a non-finite SET_MESSAGE_INTERVAL is DENIED."""
    sent = []
    bridge = fz.TARGETS["px4_hil"].make()
    bridge.link.send = sent.append
    peer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    pkt = peer.command_long_encode(1, 51, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, param1, param2, 0, 0, 0, 0, 0)
    for msg in bridge.rx.parse_buffer(pkt.pack(peer)):
        bridge._handle(msg, 0)
    acks = [m for m in peer.parse_buffer(b"".join(sent)) or [] if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink2.MAV_RESULT_DENIED]


def test_a_udp_server_link_keeps_only_the_latest_few_peers():
    """pymavlink's udpin remembers and streams to every address that wrote to it: a datagram from
    each of 40 ports must not make 40 copies of every packet, nor keep growing."""
    import socket as so

    from cosim.onboard.mavlink.transport import UrlTransport, open_url

    with so.socket(so.AF_INET, so.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = open_url(f"udpin:127.0.0.1:{port}")
    senders = [so.socket(so.AF_INET, so.SOCK_DGRAM) for _ in range(40)]
    try:
        for s in senders:
            s.sendto(b"\xfd\x00", ("127.0.0.1", port))
        import time as _t

        deadline = _t.monotonic() + 5.0
        while server.peers_dropped < 40 - UrlTransport.MAX_UDP_PEERS and _t.monotonic() < deadline:
            server.read()
            _t.sleep(0.01)
        assert len(server._conn.clients) == UrlTransport.MAX_UDP_PEERS
        assert server.peers_dropped == 40 - UrlTransport.MAX_UDP_PEERS
    finally:
        for s in senders:
            s.close()
        server.close()


@pytest.mark.parametrize("key", ["start_en", "home_en", "position"])
def test_a_null_position_in_the_scenario_is_a_user_error_not_a_type_error(tmp_path, key):
    """`flight.start_en: ~`, `devices[0].position: ~` reached `e, n = None` (TypeError) - found by
    tools/bench_fuzz.py."""
    from cosim.errors import UserError
    from cosim.scenario import load_scenario

    path = tmp_path / "s.yaml"
    text = (fz.REPO / "scenarios" / "paper-single.yaml").read_text()
    if key == "position":
        path.write_text(text.replace("    position: random", "    position: ~", 1))
        with pytest.raises(UserError, match=r"devices\[0\].position \(s.yaml, line \d+\): must be \[east_m"):
            load_scenario(path)
        return
    text = re.sub(r"(?m)^  start_en:.*$", "  start_en: [0, 1000]", text)
    path.write_text(re.sub(rf"(?m)^  {key}:.*$", "", text).replace("  start_heading_deg: 90",
                                                                   f"  start_heading_deg: 90\n  {key}: ~", 1))
    with pytest.raises(UserError, match=rf"flight.{key} \(s.yaml, line \d+\): must be \[east_m, north_m\], got null"):
        load_scenario(path)
