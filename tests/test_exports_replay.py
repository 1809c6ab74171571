"""A run folder's answer for the ground team, and the same answer again from the flight's logs.

One short co-simulated mission with the Bayesian locator (two phones, so two
estimates with their 90 % regions) and the estimates sent to the ground station
(`gcs_report="text"`) is shared by the tests: its estimates.geojson must pass
the official GeoJSON schema (tests/fixtures/geojson, from geojson/schema) and
RFC 7946's own rules, mission.kml must parse as KML 2.2 (fastkml), the GPX as
GPX 1.1, every coordinate must come back to the ENU estimate within 0.1 m;
flight.tlog holds the STATUSTEXT lines; and `cosim replay` on its tlog and its
frames written back as a pcap gives the same estimates, byte for byte.
"""

import csv
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import jsonschema
import pytest
from fastkml import kml as fastkml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.app.cli import main as cli_main
from cosim.cosim import run_mission
from cosim.exports import export, read_answer
from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.tlog import encode_record, read_tlog
from cosim.scenario import load_scenario
from tests.test_run_digest import SCENARIO

SCHEMA = Path(__file__).parent / "fixtures" / "geojson" / "FeatureCollection.json"
ORIGIN = GeoOrigin(46.5180, 6.5660, 400.0)
OVERRIDES = ["planner.method=bayes", "budget.search_s=240"]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    root = tmp_path_factory.mktemp("answer")
    path = root / "digest.yaml"
    path.write_text(SCENARIO)
    run = root / "run"
    summary = run_mission(load_scenario(path, OVERRIDES), run, plots=False, gcs_report="text")
    return path, run, summary


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _last(rows):
    out = {}
    for r in rows:
        out[r["mac"]] = r
    return out


def test_estimates_geojson_passes_the_geojson_schema_and_rfc7946(flown):
    _, run, summary = flown
    doc = json.loads((run / "estimates.geojson").read_text())
    jsonschema.Draft7Validator(json.loads(SCHEMA.read_text())).validate(doc)
    points = [f for f in doc["features"] if f["geometry"]["type"] == "Point"]
    polys = [f for f in doc["features"] if f["geometry"]["type"] == "Polygon"]
    assert {f["properties"]["mac"] for f in points} == {d["mac"] for d in summary["devices"] if d["estimate_enu_m"]}
    assert len(polys) == len(points) == 2, "the Bayesian locator gives every estimate a region"
    for f in doc["features"]:
        p = f["properties"]
        assert p["device"].startswith("phone ") and p["frames"] > 0 and p["error_bound_m"] > 0
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d+Z", p["time"])
    for f in polys:
        ring = f["geometry"]["coordinates"][0]
        assert ring[0] == ring[-1] and len(ring) >= 4  # RFC 7946 3.1.6: closed linear ring
        area = 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring, ring[1:]))
        assert area > 0, "RFC 7946 3.1.6: the exterior ring is counter-clockwise"
        assert all(-180 <= lon <= 180 and -90 <= lat <= 90 for lon, lat in ring)  # lon, lat order
    # The validator does reject what RFC 7946 forbids: an open ring of three positions.
    broken = json.loads(json.dumps(doc))
    broken["features"][1]["geometry"]["coordinates"] = [polys[0]["geometry"]["coordinates"][0][:3]]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.Draft7Validator(json.loads(SCHEMA.read_text())).validate(broken)


def test_geojson_coordinates_round_trip_to_the_enu_estimate_within_a_decimetre(flown):
    _, run, summary = flown
    doc = json.loads((run / "estimates.geojson").read_text())
    truth = {d["mac"]: d for d in summary["devices"]}
    regions = _last(_rows(run / "regions.csv"))
    for f in doc["features"]:
        mac = f["properties"]["mac"]
        if f["geometry"]["type"] == "Point":
            lon, lat = f["geometry"]["coordinates"]
            e, n, _ = ORIGIN.to_enu(lat, lon, ORIGIN.alt_m)
            want = truth[mac]["estimate_enu_m"]
            assert math.hypot(e - want[0], n - want[1]) < 0.1
        else:
            want = [tuple(float(v) for v in p.split(",")) for p in regions[mac]["polygon_en"].split()]
            got = [tuple(ORIGIN.to_enu(lat, lon, ORIGIN.alt_m)[:2]) for lon, lat in f["geometry"]["coordinates"][0][:-1]]
            assert len(want) == len(got)
            assert max(min(math.dist(a, b) for b in want) for a in got) < 0.1


def test_mission_kml_parses_as_kml_2_2_with_track_estimates_and_regions(flown):
    _, run, summary = flown
    raw = (run / "mission.kml").read_bytes()
    root = ET.fromstring(raw)
    assert root.tag == "{http://www.opengis.net/kml/2.2}kml"
    doc = fastkml.KML.from_string(raw)
    placemarks = list(next(iter(doc.features)).features)
    kinds = [type(p.kml_geometry).__name__ for p in placemarks]
    assert kinds.count("LineString") == 1 and kinds.count("Point") == 2 and kinds.count("Polygon") == 2, kinds
    track = next(p for p in placemarks if type(p.kml_geometry).__name__ == "LineString")
    assert len(track.kml_geometry.geometry.coords) == len(_rows(run / "track.csv"))
    want = {d["mac"]: d["estimate_enu_m"] for d in summary["devices"]}
    answer = {d.name: d.mac for d in read_answer(run).devices}
    for p in placemarks:
        if type(p.kml_geometry).__name__ == "Point":
            lon, lat = p.kml_geometry.geometry.coords[0][:2]
            e, n, _ = ORIGIN.to_enu(lat, lon, ORIGIN.alt_m)
            w = want[answer[p.name]]
            assert math.hypot(e - w[0], n - w[1]) < 0.1


def test_gpx_export_is_gpx_1_1_with_waypoints_region_routes_and_the_track(flown, tmp_path):
    _, run, _ = flown
    out = export(run, "gpx", tmp_path / "m.gpx")
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    root = ET.parse(out).getroot()
    assert root.tag == "{http://www.topografix.com/GPX/1/1}gpx" and root.get("version") == "1.1"
    assert len(root.findall("g:wpt", ns)) == 2 and len(root.findall("g:rte", ns)) == 2
    assert len(root.findall("g:trk/g:trkseg/g:trkpt", ns)) == len(_rows(run / "track.csv"))
    assert cli_main(["export", str(tmp_path / "nowhere"), "--format", "gpx"]) == 2


def test_the_tlog_holds_the_ground_stations_estimate_lines_rate_limited(flown):
    _, run, _ = flown
    mav = mavlink2.MAVLink(None)
    lines = []
    for t_us, raw in read_tlog(run / "flight.tlog"):
        for m in mav.parse_buffer(raw) or []:
            if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER:
                lines.append((t_us / 1e6, m.text))
    assert {text.split(":")[0] for _, text in lines} == {"phone 1", "phone 2"}, lines
    pattern = re.compile(r"phone \d+( located)?: \d+\.\d{5} [NS] \d+\.\d{5} [EW] \+/-\d+ m \(90 %\)")
    assert all(pattern.fullmatch(text) for _, text in lines), lines
    gaps = [b[0] - a[0] for a, b in zip(lines, lines[1:])]
    assert min(gaps) >= 2.0 - 1e-6, "at most one line every TEXT_PERIOD_S"
    # A phone's next line only once its estimate moved by more than its (new) region's "+/-".
    by_phone = {}
    for _, text in lines:
        lat, lon = (float(v) for v in re.findall(r"\d+\.\d{5}", text)[:2])
        by_phone.setdefault(text.split(":")[0], []).append((ORIGIN.to_enu(lat, lon, ORIGIN.alt_m)[:2],
                                                            float(re.search(r"\+/-(\d+)", text).group(1))))
    assert any(len(v) > 1 for v in by_phone.values())
    for v in by_phone.values():
        assert all(math.dist(a[0], b[0]) > b[1] - 1.5 for a, b in zip(v, v[1:]))  # 1e-5 deg, 1 m rounding
    # The first line of a phone is where its first estimate was.
    first = _rows(run / "estimates.csv")[0]
    t0, text = next((t, s) for t, s in lines if s.startswith("phone 1"))
    lat, lon = (float(v) for v in re.findall(r"\d+\.\d{5}", text)[:2])
    e, n, _ = ORIGIN.to_enu(lat, lon, ORIGIN.alt_m)
    assert math.hypot(e - float(first["east_m"]), n - float(first["north_m"])) < 1.0  # 1e-5 deg: < 1 m


def test_replay_of_the_runs_tlog_and_pcap_reproduces_its_estimates(flown, tmp_path):
    scenario_path, run, summary = flown
    pcap = export(run, "pcap", tmp_path / "heard.pcap")
    out = tmp_path / "replayed"
    args = ["replay", str(run / "flight.tlog"), str(pcap), "--scenario", str(scenario_path), "--out", str(out)]
    assert cli_main([*args, *sum((["--set", s] for s in OVERRIDES), [])]) == 0
    for name in ("estimates.csv", "regions.csv", "packets.csv"):
        assert (out / name).read_bytes() == (run / name).read_bytes(), name
    replayed = json.loads((out / "summary.json").read_text())
    assert {d["mac"]: d["estimate_enu_m"] for d in replayed["devices"]} == {
        d["mac"]: d["estimate_enu_m"] for d in summary["devices"]}
    assert json.loads((out / "estimates.geojson").read_text()) == json.loads((run / "estimates.geojson").read_text())
    # Other settings on the same flight: the paper's GP gives other estimates from the same frames.
    other = tmp_path / "gp"
    assert cli_main([*args[:-1], str(other), "--set", "budget.search_s=240"]) == 0
    assert (other / "packets.csv").read_bytes() == (run / "packets.csv").read_bytes()
    assert (other / "estimates.csv").read_bytes() != (run / "estimates.csv").read_bytes()


def test_replay_refuses_a_tlog_without_positions_and_a_pcap_from_another_time(flown, tmp_path, capsys):
    scenario_path, run, _ = flown
    pcap = export(run, "pcap", tmp_path / "heard.pcap")
    mav = mavlink2.MAVLink(None)
    kept = [(t, raw) for t, raw in read_tlog(run / "flight.tlog")
            if not any(m.get_type() == "GLOBAL_POSITION_INT" for m in mav.parse_buffer(raw) or [])]
    no_pos = tmp_path / "no_positions.tlog"
    no_pos.write_bytes(b"".join(encode_record(t, raw) for t, raw in kept))
    base = ["--scenario", str(scenario_path), "--out", str(tmp_path / "out")]
    assert cli_main(["replay", str(no_pos), str(pcap), *base]) == 2
    err = capsys.readouterr().err
    assert "sent no positions (GLOBAL_POSITION_INT)" in err and err.count("\n") == 1
    # The same frames a day later: another flight.
    from cosim.onboard.radio.sniffer import open_source
    from cosim.sim.radio.pcap_writer import write_pcap
    from cosim.frames import Frame

    late = tmp_path / "late.pcap"
    write_pcap(late, [Frame(f.t_s + 86400.0, f.mac, f.rssi_dbm, f.seq, f.channel) for f in open_source(f"pcap:{pcap}")])
    assert cli_main(["replay", str(run / "flight.tlog"), str(late), *base]) == 2
    err = capsys.readouterr().err
    assert "do not overlap the flight" in err and "2024-01-02" in err and err.count("\n") == 1
    assert cli_main(["replay", str(tmp_path / "missing.tlog"), str(pcap), *base]) == 2
    assert "no such telemetry log" in capsys.readouterr().err
