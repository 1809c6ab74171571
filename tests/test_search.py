"""`cosim search` over real UDP against `cosim vehicle`: the onboard mission as it would fly SITL.

The simulated ArduPlane serves on 127.0.0.1 at 40x real time in a thread; the
onboard mission connects by URL, with frames synthesised from the position the
vehicle reports (sim:). Bounded in simulated and wall time (the wall limit is a
hang guard only; nothing is asserted about speed).
"""

import json
import socket
import threading

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.app.cli import main as cli_main
from cosim.errors import UserError
from cosim.scenario import load_scenario
from cosim.app.search import run_search
from cosim.onboard.mavlink.transport import open_url
from cosim.sim.mavlink.endpoint import run_realtime
from cosim.world import World
from tests.test_cosim import SMALL
from tests.threads import CheckedThread


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_search_against_the_served_vehicle_over_udp(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    scenario = load_scenario(p, ["budget.search_s=240"])
    world = World(scenario)
    port = free_udp_port()
    stop = threading.Event()
    errors = []

    def serve():
        try:
            run_realtime(world.mav, open_url(f"udpin:127.0.0.1:{port}"), speedup=40.0, duration_s=900.0, stop=stop.is_set)
        except Exception as exc:
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        summary = run_search(scenario, f"udpout:127.0.0.1:{port}", f"sim:{p}", tmp_path / "out",
                             connect_timeout_s=10.0, max_wall_s=60.0)
    finally:
        stop.set()
        thread.join(timeout=10.0)
    assert not errors, errors
    assert summary["vehicle"] == "ardupilot"
    # The search itself ended on its own rule; the run ended back over home, or at the hang
    # guard (--max-wall) if the machine was slow during the return: that is told apart.
    assert summary["search_ended"] in ("converged", "budget"), summary["failures"]
    assert summary["terminated"] in (summary["search_ended"], "max_wall"), summary["failures"]
    assert summary["devices"], "the mission heard and estimated the phone"
    dev = summary["devices"][0]
    assert dev["mac"] == "3c:28:6d:00:00:01" and dev["n_frames"] >= 5
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["terminated"] == summary["terminated"]
    # Our simulated ArduPlane reports a possible battery: no sentinel, no NaN. The one kind allowed
    # is a charging current, which its pack shows when the motor windmills in a descent (how many
    # depends on the wall-clock pacing of this test; telemetry.py reads them as unknown).
    kinds = {kind for fields in summary["telemetry_impossible"].values() for kind in fields}
    assert kinds <= {"negative (charging)"}, summary["telemetry_impossible"]
    assert (tmp_path / "out" / "flight.tlog").stat().st_size > 10_000
    # The truth of a sim: sniffer is known: errors as in cosim run, on mission time.
    assert dev["error_m"] is not None and 0.0 <= dev["error_m"] < 1000.0 and dev["true_enu_m"]
    t0 = summary["mission_start_vehicle_s"]
    assert t0 is not None and t0 > 0.0
    evt = summary["error_vs_time"]
    assert evt[0][0] == 0.0 and evt[-1][0] <= summary["sim_time_s"] - t0 + 1e-6
    assert dev["error_vs_time"] == evt
    assert dev["time_to_fix_s"] is None or 0.0 <= dev["time_to_fix_s"] <= evt[-1][0] + 10.0
    assert summary["energy"]["source"] == "scenario battery" and summary["energy"]["capacity_wh"] == 24.0
    # The scenario airspeed was commanded, in real bytes.
    assert summary["airspeed_command"] == "accepted"
    speeds = [m for m in tlog_messages(tmp_path / "out" / "flight.tlog")
              if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED]
    assert speeds and all(m.param2 == pytest.approx(scenario.flight.airspeed_mps) for m in speeds)


def test_a_wall_clock_stop_is_its_own_ending_not_the_budget(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    scenario = load_scenario(p, ["budget.search_s=240"])
    world = World(scenario)
    port = free_udp_port()
    stop = threading.Event()
    thread = CheckedThread(run_realtime, world.mav, open_url(f"udpin:127.0.0.1:{port}"), speedup=40.0,
                           duration_s=900.0, stop=stop.is_set)
    thread.start()
    try:
        summary = run_search(scenario, f"udpout:127.0.0.1:{port}", f"sim:{p}", tmp_path / "out",
                             connect_timeout_s=10.0, max_wall_s=1.0)
    finally:
        stop.set()
        thread.join_checked(10.0)
    # One wall second is 40 s of simulated flight: the vehicle is still getting ready or
    # taking off, far from its 240 s search budget.
    assert summary["terminated"] == "max_wall" and summary["search_ended"] is None
    assert summary["failures"][-1].startswith("stopped after --max-wall 1 s (phase ")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["terminated"] == "max_wall"


def tlog_messages(path):
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while (msg := log.recv_match()) is not None:
        out.append(msg)
    return out


def test_a_vehicle_that_never_answers_is_a_clear_error(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    port = free_udp_port()
    with pytest.raises(UserError, match=r"no MAVLink vehicle answered .* within 1 s"):
        run_search(load_scenario(p), f"udpout:127.0.0.1:{port}", f"sim:{p}", tmp_path / "out", connect_timeout_s=1.0)
    # What was opened is still there and readable.
    assert (tmp_path / "out" / "track.csv").read_text().startswith("t_s,")


def test_search_cli_needs_a_scenario_for_pcap(tmp_path, capsys):
    assert cli_main(["search", "--connect", "udpout:127.0.0.1:9", "--sniffer", "pcap:x.pcap"]) == 2
    assert "--scenario is needed" in capsys.readouterr().err
