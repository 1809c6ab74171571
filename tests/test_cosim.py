"""The closed loop end to end: world + MAVLink + onboard mission, lock-stepped."""

import csv
import json

import pytest
from pymavlink import mavutil

from cosim.app.cli import main as cli_main
from cosim.cosim import run_mission
from cosim.errors import UserError
from cosim.scenario import load_scenario
from cosim.world import World

SMALL = """\
name: small
seed: 4
area:
  origin: {lat_deg: 46.5180, lon_deg: 6.5660, alt_m: 400.0}
  width_m: 600
  height_m: 600
flight: {alt_m: 80, airspeed_mps: 15.8, loiter_radius_m: 60}
wind: {speed_mps: 3, from_deg: 200, turbulence: light}
devices:
  - mac: "3c:28:6d:00:00:01"
    position: [420, 180]
    eirp_dbm: 15
    probe: {model: paper, dt_s: 6, eps_s: 3}
planner: {n_init: 1}
budget: {search_s: 420}
"""


@pytest.fixture(scope="module")
def small_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("scen") / "small.yaml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def small_run(small_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    summary = run_mission(load_scenario(small_path), out, plots=True)
    return out, summary


def test_run_folder_has_every_log_and_figure(small_run):
    out, summary = small_run
    for name in ("summary.json", "track.csv", "packets.csv", "estimates.csv", "flight.tlog",
                 "trajectory.png", "error_vs_time.png", "energy.png"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "summary.json").read_text()) == summary
    for key in ("scenario", "seed", "sim_time_s", "wall_time_s", "realtime_factor", "terminated", "devices",
                "error_vs_time", "energy", "mavlink"):
        assert key in summary
    assert summary["terminated"] in ("converged", "budget", "battery_reserve", "link_lost")
    assert set(summary["energy"]) >= {"used_wh", "remaining_pct", "reserve_pct", "reserve_kept"}
    assert summary["mavlink"]["sent"] > 10 and summary["mavlink"]["received"] > 1000


def test_the_mission_finds_the_phone_and_comes_home(small_run):
    _, summary = small_run
    dev = summary["devices"][0]
    assert dev["n_frames"] >= 10
    # Measured 67.5 m (seed 4); seeds 5, 6, 7 of the same scenario: 40.8, 26.8, 49.5 m.
    assert dev["error_m"] is not None and dev["error_m"] < 90.0
    assert summary["home_reached"]
    assert summary["energy"]["reserve_kept"]
    # error_vs_time: every 10 s, from 0 to the end of the search.
    t = [p[0] for p in summary["error_vs_time"]]
    assert t[0] == 0.0 and all(b - a == 10.0 for a, b in zip(t, t[1:]))


def test_frames_are_placed_on_the_flown_track(small_run):
    out, _ = small_run
    with open(out / "track.csv") as fh:
        track = list(csv.DictReader(fh))
    with open(out / "packets.csv") as fh:
        packets = list(csv.DictReader(fh))
    assert len(track) > 100 and packets
    tt = [float(r["t_s"]) for r in track]
    for p in packets:
        t = float(p["t_s"])
        k = min(range(len(tt)), key=lambda i: abs(tt[i] - t))
        d = ((float(p["east_m"]) - float(track[k]["east_m"])) ** 2
             + (float(p["north_m"]) - float(track[k]["north_m"])) ** 2) ** 0.5
        assert d < 25.0  # within a fix interval of flight (5 Hz at 16 m/s) plus GPS noise


def test_tlog_holds_the_command_exchange_both_ways(small_run):
    out, _ = small_run
    log = mavutil.mavlink_connection(str(out / "flight.tlog"), dialect="ardupilotmega")
    seen = set()
    while (msg := log.recv_match()) is not None:
        seen.add((msg.get_type(), msg.get_srcComponent()))
    vehicle, onboard = 1, 191
    assert ("HEARTBEAT", vehicle) in seen and ("HEARTBEAT", onboard) in seen
    assert ("GLOBAL_POSITION_INT", vehicle) in seen
    assert ("COMMAND_INT", onboard) in seen and ("COMMAND_ACK", vehicle) in seen
    assert ("COMMAND_LONG", onboard) in seen
    assert ("MISSION_ITEM_INT", onboard) in seen and ("MISSION_ACK", vehicle) in seen


def test_same_scenario_and_seed_give_the_same_run(small_path, small_run, tmp_path):
    out, first = small_run
    again = run_mission(load_scenario(small_path), tmp_path, plots=False)
    strip = lambda s: {k: v for k, v in s.items() if k not in ("wall_time_s", "realtime_factor")}
    assert strip(again) == strip(first)
    for name in ("track.csv", "packets.csv", "estimates.csv", "flight.tlog"):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name


def test_another_seed_gives_another_run(small_path, small_run, tmp_path):
    _, first = small_run
    other = run_mission(load_scenario(small_path).with_seed(5), tmp_path, plots=False)
    assert other["error_vs_time"] != first["error_vs_time"] or other["devices"] != first["devices"]


def test_an_interrupted_run_leaves_readable_logs(small_path, tmp_path, monkeypatch):
    original = World.hear

    def hear_then_interrupt(self, t_now_s):
        if t_now_s > 150.0:
            raise KeyboardInterrupt
        return original(self, t_now_s)

    monkeypatch.setattr(World, "hear", hear_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_mission(load_scenario(small_path), tmp_path, plots=False)
    with open(tmp_path / "track.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) > 500 and 140.0 < float(rows[-1]["t_s"]) <= 151.0
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"), dialect="ardupilotmega")
    n = 0
    while log.recv_match() is not None:
        n += 1
    assert n > 1000


def test_cli_run_reports_and_bad_input_exits_2(small_path, tmp_path, capsys):
    assert cli_main(["run", str(small_path), "--out", str(tmp_path / "r"), "--no-plots",
                     "--set", "budget.search_s=120"]) == 0
    assert "small seed 4" in capsys.readouterr().out
    assert cli_main(["run", str(small_path), "--set", "wind.speed_mps=40"]) == 2
    err = capsys.readouterr().err
    assert "wind.speed_mps (from --set): must be <= 25, got 40" in err and "Traceback" not in err
    assert cli_main(["run", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_check_gives_a_verdict(small_path, capsys):
    assert cli_main(["check", str(small_path)]) == 0
    assert "verdict: OK" in capsys.readouterr().out
    assert cli_main(["check", str(small_path), "--set", "battery.capacity_wh=3"]) == 1
    assert "verdict: NO" in capsys.readouterr().out


def test_unknown_key_in_a_scenario_is_a_user_error(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(SMALL + "radio: {}\n")
    with pytest.raises(UserError, match=r"radio \(s.yaml, line 16\): unknown key"):
        load_scenario(p)
