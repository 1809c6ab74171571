"""The estimates in the ground station: the lines and markers, their rate, and a GCS that sees them.

The unit tests feed GroundReport estimates on a vehicle clock; the end-to-end
test runs `cosim vehicle` and `cosim search` as the user does (two processes,
real UDP) with a pymavlink client acting as the ground station on the
vehicle's port: it receives the companion's STATUSTEXT lines and ADSB_VEHICLE
markers, routed by the vehicle as ArduPilot routes them, and the search's tlog
holds them.
"""

import math
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin
from cosim.onboard.ground_report import GroundReport, radius90_m, report_line
from cosim.onboard.mavlink.tlog import read_tlog
from tests.test_cosim import SMALL
from tests.test_search import free_udp_port

ORIGIN = GeoOrigin(46.5180, 6.5660, 400.0)


@dataclass
class Est:
    east_m: float
    north_m: float
    converged: bool = False
    region_m2: float | None = None


def _sent():
    out = []
    return out, out.append


def test_a_line_names_the_phone_its_place_and_its_bound_in_50_ascii_characters():
    text = report_line("phone 3", 46.520134, 6.570212, 38.4, False)
    assert text == "phone 3: 46.52013 N 6.57021 E +/-38 m (90 %)"
    assert report_line("phone 12", -33.9, -70.6, None, True) == "phone 12 located: 33.90000 S 70.60000 W"
    assert len(report_line("phone 123", -89.123456, -179.123456, 12345.0, True).encode("ascii")) <= 50
    assert radius90_m(math.pi * 40.0**2) == 40.0


def test_lines_come_on_a_first_estimate_a_move_beyond_the_region_and_a_fix_and_no_faster_than_the_period():
    sent, send = _sent()
    g = GroundReport(send, ORIGIN)
    r100 = math.pi * 100.0**2  # a region of radius 100 m
    g.update(10.0, {"a": Est(300, 300, region_m2=r100), "b": Est(100, 100, region_m2=r100)}, 400.0)
    g.update(10.5, {"a": Est(300, 300, region_m2=r100), "b": Est(100, 100, region_m2=r100)}, 400.0)
    assert [m.text for m in sent] == [g.lines[0][1]] and g.lines[0][1].startswith("phone 1:")
    g.update(12.0, {"a": Est(380, 300, region_m2=r100), "b": Est(100, 100, region_m2=r100)}, 400.0)  # 80 m < 100
    assert len(sent) == 2 and sent[1].text.startswith("phone 2:")  # b's first line, held back 2 s
    g.update(14.0, {"a": Est(380, 300, region_m2=r100), "b": Est(100, 100, region_m2=r100)}, 400.0)
    assert len(sent) == 2, "a moved less than its region's size: no line"
    g.update(16.0, {"a": Est(420, 300, region_m2=r100 / 4), "b": Est(100, 100, converged=True, region_m2=r100 / 4)},
             400.0)
    assert sent[-1].text.startswith("phone 2 located:"), "a fix goes before a move"
    g.update(18.0, {"a": Est(420, 300, region_m2=r100 / 4), "b": Est(100, 100, converged=True, region_m2=r100 / 4)},
             400.0)
    assert sent[-1].text.startswith("phone 1:") and "+/-50 m" in sent[-1].text  # moved 120 m > 50 m
    times = [t for t, _ in g.lines]
    assert all(b - a >= 2.0 for a, b in zip(times, times[1:]))
    assert all(m.severity == mavlink2.MAV_SEVERITY_NOTICE for m in sent)
    lat, lon = (float(v) for v in re.findall(r"\d+\.\d{5}", sent[-1].text))
    e, n, _ = ORIGIN.to_enu(lat, lon, 400.0)
    assert math.hypot(e - 420, n - 300) < 1.0


def test_the_paper_locator_without_a_region_reports_a_move_of_30_m_and_no_bound():
    sent, send = _sent()
    g = GroundReport(send, ORIGIN)
    g.update(0.0, {"a": Est(300, 300)}, 400.0)
    g.update(5.0, {"a": Est(320, 300)}, 400.0)
    g.update(10.0, {"a": Est(340, 300)}, 400.0)
    assert len(sent) == 2 and "+/-" not in sent[0].text


def test_markers_are_adsb_vehicles_on_the_ground_at_the_estimate_only_when_asked():
    sent, send = _sent()
    GroundReport(send, ORIGIN).update(0.0, {"a": Est(300, 300)}, 412.0)
    assert all(m.get_type() == "STATUSTEXT" for m in sent)
    sent, send = _sent()
    g = GroundReport(send, ORIGIN, markers=True)
    for t in (0.0, 1.0, 5.0):
        g.update(t, {"a": Est(300, 300), "b": Est(50, 60)}, 412.0)
    markers = [m for m in sent if m.get_type() == "ADSB_VEHICLE"]
    assert len(markers) == 4, "both devices, once per MARKER_PERIOD_S"
    m = markers[0]
    lat, lon, _ = ORIGIN.to_geodetic(300, 300, 0.0)
    assert (m.lat, m.lon) == (round(lat * 1e7), round(lon * 1e7)) and m.altitude == 412_000
    assert m.callsign == "PHONE1" and m.flags & mavlink2.ADSB_FLAGS_VALID_COORDS
    assert not m.flags & (mavlink2.ADSB_FLAGS_VALID_ALTITUDE | mavlink2.ADSB_FLAGS_VALID_HEADING
                          | mavlink2.ADSB_FLAGS_VALID_VELOCITY)


def test_a_ground_station_on_the_vehicles_port_sees_the_estimates_of_cosim_search(tmp_path):
    scen = tmp_path / "small.yaml"
    scen.write_text(SMALL)
    port = free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cosim = [sys.executable, "-m", "cosim"]
    vehicle = subprocess.Popen([*cosim, "vehicle", str(scen), "--listen", f"udpin:127.0.0.1:{port}", "--speedup", "60",
                                "--duration", "1500"], env=env, stderr=subprocess.DEVNULL)
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                     dialect="ardupilotmega")
    search = None
    seen = []
    try:
        t_hb = 0.0
        # The ground station says hello first (so the vehicle knows where it is), then the search starts.
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is None:
            gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        search = subprocess.Popen([*cosim, "search", "--connect", f"udpout:127.0.0.1:{port}", "--sniffer", f"sim:{scen}",
                                   "--set", "budget.search_s=120", "--gcs-report", "marker", "--out",
                                   str(tmp_path / "out"), "--connect-timeout", "20", "--max-wall", "90"],
                                  env=env, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 120.0
        while search.poll() is None and time.monotonic() < deadline:
            if time.monotonic() - t_hb > 0.5:
                gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                t_hb = time.monotonic()
            m = gcs.recv_match(type=["STATUSTEXT", "ADSB_VEHICLE"], blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER:
                seen.append(m)
        assert search.wait(timeout=30) == 0
    finally:
        for p in (search, vehicle):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
        gcs.close()
    texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    markers = [m for m in seen if m.get_type() == "ADSB_VEHICLE"]
    assert texts and all(re.fullmatch(r"phone 1( located)?: \d+\.\d{5} N \d+\.\d{5} E", t) for t in texts), texts
    assert markers and {m.callsign for m in markers} == {"PHONE1"}
    # The marker sits where the last line says, within the lines' 1e-5 degree.
    lat, lon = (float(v) for v in re.findall(r"\d+\.\d{5}", texts[-1]))
    assert any(abs(m.lat / 1e7 - lat) < 2e-5 and abs(m.lon / 1e7 - lon) < 2e-5 for m in markers)
    mav = mavlink2.MAVLink(None)
    logged = [m.text for _, raw in read_tlog(tmp_path / "out" / "flight.tlog") for m in mav.parse_buffer(raw) or []
              if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER]
    assert set(texts) <= set(logged), "the search's tlog holds every line the ground station saw"
    assert (tmp_path / "out" / "estimates.geojson").exists() and (tmp_path / "out" / "mission.kml").exists()
