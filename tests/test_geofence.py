"""The command-layer geofence: the geometry, then whole co-simulated missions.

The closed-loop tests read what the onboard side actually sent from its
flight.tlog (the MAVLink bytes): every DO_REPOSITION circle and every scan
waypoint must lie inside the fence, and what was clipped or refused is in
geofence.csv and summary.json.
"""

from __future__ import annotations

import csv
import dataclasses
import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import cosim.cosim as cosim_mod
from cosim.onboard.geofence import POLYGON_INCLUSION, VEHICLE_FENCE_CLEARANCE_M, CommandFence
from cosim.onboard.locate.planner import Planner
from cosim.scenario import load_scenario

SCENARIO = """\
name: fence
seed: 4
area:
  origin: {lat_deg: 46.5180, lon_deg: 6.5660, alt_m: 400.0}
  width_m: 700
  height_m: 600
flight: {alt_m: 80, airspeed_mps: 15.8, loiter_radius_m: 60, start_en: [0, 600], start_heading_deg: 90}
devices:
  - mac: "3c:28:6d:00:00:01"
    position: [480, 170]
    eirp_dbm: 14
    probe: {model: paper, dt_s: 6, eps_s: 3}
planner: {n_init: 1}
budget: {search_s: 400}
"""


# ------------------------------------------------------------------ geometry

def test_a_circle_inside_is_sent_as_proposed():
    f = CommandFence((700.0, 600.0), 50.0)
    v = f.check((350.0, 300.0), 60.0)
    assert v.kind == "ok" and v.center_en == (350.0, 300.0)


def test_a_circle_leaving_the_area_plus_margin_is_clipped_to_the_nearest_inside():
    f = CommandFence((700.0, 600.0), 50.0)
    v = f.check((900.0, 300.0), 60.0)
    assert v.kind == "clipped" and v.center_en == pytest.approx((690.0, 300.0))   # 700 + 50 - 60
    assert "search area + 50 m" in v.reason and f.why_not(v.center_en, 60.0) == ""


def test_a_circle_larger_than_the_fence_is_refused():
    f = CommandFence((100.0, 100.0), 10.0)
    v = f.check((50.0, 50.0), 80.0)
    assert v.kind == "refused" and v.center_en is None


def test_the_vehicle_polygon_holds_the_whole_circle_with_clearance():
    f = CommandFence((700.0, 600.0), 100.0)
    tri = [(0.0, 0.0), (600.0, 0.0), (0.0, 600.0)]
    f.set_vehicle_fence([(POLYGON_INCLUSION, n / 1e3, e / 1e3, 3) for e, n in tri],
                        lambda lat, lon: (lon * 1e3, lat * 1e3))     # "degrees" of 1 km: a plain map
    v = f.check((500.0, 500.0), 60.0)                # beyond the hypotenuse
    assert v.kind == "clipped" and "inclusion polygon" in v.reason
    e, n = v.center_en
    d_hyp = (600.0 - e - n) / math.sqrt(2.0)         # distance inside the hypotenuse
    assert d_hyp == pytest.approx(60.0 + VEHICLE_FENCE_CLEARANCE_M, abs=0.5)
    assert e > 60.0 and n > 60.0 and f.why_not(v.center_en, 60.0) == ""


# ------------------------------------------------------------------ missions

def _reposition_centres(tlog):
    """(east, north, radius) of every DO_REPOSITION the onboard side sent, and its scan waypoints."""
    origin = load_scenario_text().area.origin
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    circles, waypoints = [], []
    while (m := log.recv_match()) is not None:
        if m.get_srcComponent() == 1:
            continue      # the vehicle's own messages
        if m.get_type() == "COMMAND_INT" and m.command == mavlink2.MAV_CMD_DO_REPOSITION:
            e, n, _ = origin.to_enu(m.x * 1e-7, m.y * 1e-7, origin.alt_m)
            circles.append((e, n, m.param3))
        elif m.get_type() == "MISSION_ITEM_INT" and m.command == mavlink2.MAV_CMD_NAV_WAYPOINT and m.seq > 0:
            e, n, _ = origin.to_enu(m.x * 1e-7, m.y * 1e-7, origin.alt_m)
            waypoints.append((e, n))
    return circles, waypoints


_TEXT: dict = {}


def load_scenario_text():
    return _TEXT["scenario"]


def _run(tmp_path, monkeypatch=None):
    p = tmp_path / "fence.yaml"
    p.write_text(SCENARIO)
    scenario = load_scenario(p)
    _TEXT["scenario"] = scenario
    summary = cosim_mod.run_mission(scenario, tmp_path / "run", plots=False)
    return scenario, summary


def test_planner_proposals_outside_are_clipped_or_refused_and_logged(tmp_path, monkeypatch):
    original = Planner.decide
    changed = {"n": 0}

    def decide(self, t_s):
        d = original(self, t_s)
        if d is not None and d.kind == "circle" and changed["n"] < 2:
            changed["n"] += 1
            if changed["n"] == 1:     # far outside: clipped
                return dataclasses.replace(d, center_en=(d.center_en[0] + 2000.0, d.center_en[1]))
            return dataclasses.replace(d, radius_m=1000.0)   # no such circle fits: refused
        return d

    monkeypatch.setattr(Planner, "decide", decide)
    _, summary = _run(tmp_path)
    assert changed["n"] == 2
    assert summary["geofence"]["clipped"] >= 1 and summary["geofence"]["refused"] >= 1
    rows = list(csv.DictReader(open(tmp_path / "run" / "geofence.csv")))
    clipped = [r for r in rows if r["verdict"] == "clipped"]
    refused = [r for r in rows if r["verdict"] == "refused"]
    assert float(clipped[0]["proposed_east_m"]) > 1500.0 and float(clipped[0]["sent_east_m"]) <= 700 + 100 - 60
    assert refused[0]["radius_m"] == "1000" and refused[0]["sent_east_m"] == ""
    circles, _ = _reposition_centres(tmp_path / "run" / "flight.tlog")
    fence = CommandFence((700.0, 600.0), 100.05)     # 5 cm: the 1e-7 degree rounding of the bytes
    assert circles and all(fence.why_not((e, n), r) == "" for e, n, r in circles)
    assert all(r < 1000.0 for _, _, r in circles)


def test_the_vehicle_fence_is_downloaded_and_every_command_stays_inside_it(tmp_path, monkeypatch):
    west = [(0.0, 0.0), (380.0, 0.0), (380.0, 600.0), (0.0, 600.0)]   # the device is at (480, 170): outside

    class FencedWorld(cosim_mod.World):
        def __init__(self, scenario):
            super().__init__(scenario)
            o = scenario.area.origin
            items = []
            for e, n in west:
                lat, lon, _ = o.to_geodetic(e, n, 0.0)
                items.append((POLYGON_INCLUSION, mavlink2.MAV_FRAME_GLOBAL, int(round(lat * 1e7)),
                              int(round(lon * 1e7)), 0.0, 4.0, 0.0, 0.0, 0.0))
            assert self.mav.set_fence(items) == mavlink2.MAV_MISSION_ACCEPTED
            self.mav.failsafe_params.set("FENCE_ACTION", 0)    # the vehicle only reports a breach
            self.mav.failsafe_params.set("FENCE_ENABLE", 1)

    monkeypatch.setattr(cosim_mod, "World", FencedWorld)
    scenario, summary = _run(tmp_path)
    assert summary["geofence"]["vehicle_fence_items"] == 4
    assert summary["geofence"]["clipped"] >= 1
    circles, waypoints = _reposition_centres(tmp_path / "run" / "flight.tlog")
    assert circles and waypoints
    k = VEHICLE_FENCE_CLEARANCE_M
    for e, n, r in circles:
        assert k + r - 0.02 <= e <= 380.0 - r - k + 0.02, (e, n, r)   # 0.02 m: 1e-7 degree rounding
    for e, n in waypoints:
        assert -0.02 <= e <= 380.0 - k + 0.02, (e, n)


def test_hostile_fence_items_from_the_link_are_ignored_not_trusted():
    f = CommandFence((700.0, 600.0), 100.0)
    nan = float("nan")
    f.set_vehicle_fence([(POLYGON_INCLUSION, 200.0, 0.0, 3), (POLYGON_INCLUSION, 0.0, 0.0, 3),
                         (POLYGON_INCLUSION, 0.0, 1.0, 3), (5003, 0.0, 0.0, nan), (5003, nan, 0.0, 50.0),
                         (POLYGON_INCLUSION, 0.0, 0.0, nan)], lambda lat, lon: (lon, lat))
    assert f.inclusion_polygons == () and f.inclusion_circles == ()
    assert f.check((350.0, 300.0), 60.0).kind == "ok"
    assert f.check((nan, 300.0), 60.0).kind == "refused"


# ---- properties over generated fences and proposals (hypothesis, derandomized) ----

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

PROPS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow])
coord = st.floats(-3000.0, 3000.0, allow_nan=False)


@PROPS
@given(st.lists(st.tuples(st.floats(-500.0, 1200.0), st.floats(-500.0, 1100.0)), min_size=3, max_size=12),
       st.tuples(coord, coord), st.floats(0.0, 400.0))
def test_whatever_is_sent_is_inside_every_fence(vertices, proposal, radius_m):
    f = CommandFence((700.0, 600.0), 100.0)
    f.set_vehicle_fence([(POLYGON_INCLUSION, n / 1e3, e / 1e3, len(vertices)) for e, n in vertices],
                        lambda lat, lon: (lon * 1e3, lat * 1e3))
    v = f.check(proposal, radius_m)
    assert v.kind in ("ok", "clipped", "refused")
    if v.kind == "refused":
        assert v.center_en is None
    else:
        assert f.why_not(v.center_en, radius_m) == ""          # never a circle outside
    if v.kind == "ok":
        assert v.center_en == proposal


@settings(PROPS, max_examples=60)     # each one flies the vehicle 0.15 s
@given(st.lists(st.tuples(st.sampled_from([5000, 5001, 5002, 5003, 5004, 16, 0]), st.integers(-2**31, 2**31 - 1),
                          st.integers(-2**31, 2**31 - 1), st.floats(width=32)),
                max_size=8))
def test_any_fence_upload_is_answered_never_a_traceback(items):
    from tests.test_mavlink_vehicle import Gcs
    g = _GCS.setdefault("g", Gcs(seed=2))
    g.mav.mission_count_send(1, 1, len(items), mavlink2.MAV_MISSION_TYPE_FENCE)
    for seq, (cmd, x, y, p1) in enumerate(items):
        g.mav.mission_item_int_send(1, 1, seq, mavlink2.MAV_FRAME_GLOBAL, cmd, 0, 1, p1, 0, 0, 0, x, y, 0.0,
                                    mavlink2.MAV_MISSION_TYPE_FENCE)
    g.run(0.05)
    g.mv.failsafe_params.set("FENCE_ENABLE", 1)
    g.run(0.1)                                              # the fence check runs on whatever was kept
    assert g.of("MISSION_ACK", [m for _, m in g.log[-50:]])   # uploads are answered


_GCS: dict = {}


@settings(PROPS, max_examples=150)
@given(st.integers(0, 300), st.lists(st.tuples(st.integers(0, 12), st.sampled_from([5000, 5001, 5003, 16]),
                                               st.integers(-2**31, 2**31 - 1), st.floats(width=32)), max_size=10))
def test_the_onboard_fence_download_takes_any_answer(count, items):
    from cosim.onboard.mavlink.link import Link
    from cosim.onboard.mavlink.transport import memory_pipe

    clock = {"t": 0.0}
    mine, theirs = memory_pipe(lambda: clock["t"])
    link = Link(mine)
    vehicle = mavlink2.MAVLink(theirs, srcSystem=1, srcComponent=1)
    vehicle.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 129, 12, 4)
    vehicle.sys_status_send(mavlink2.MAV_SYS_STATUS_GEOFENCE, 0, 0, 200, 12000, 100, 90, 0, 0, 0, 0, 0, 0)
    link.poll()
    assert link.fence is not None                          # asked once the vehicle reports a fence
    vehicle.mission_count_send(1, 191, count, mavlink2.MAV_MISSION_TYPE_FENCE)
    for seq, cmd, xy, p1 in items:
        vehicle.mission_item_int_send(1, 191, seq, 0, cmd, 0, 1, p1, 0, 0, 0, xy, xy, 0.0,
                                      mavlink2.MAV_MISSION_TYPE_FENCE)
    for k in range(8):
        clock["t"] = 1.1 * k
        link.poll()
    f = CommandFence((700.0, 600.0), 100.0)
    from cosim.geo import GeoOrigin
    o = GeoOrigin(46.5, 6.6, 400.0)
    f.set_vehicle_fence(link.fence.items, lambda lat, lon: o.to_enu(lat, lon, o.alt_m)[:2])
    v = f.check((350.0, 300.0), 60.0)
    assert v.kind == "refused" or f.why_not(v.center_en, 60.0) == ""
