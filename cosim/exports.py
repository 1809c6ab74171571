"""A run folder's answer in the ground team's formats: GeoJSON (RFC 7946), KML 2.2 and GPX 1.1.

    write_exports(run_dir)                  # estimates.geojson + mission.kml, every run folder
    export(run_dir, "gpx", out_path)        # `cosim export DIR --format geojson|kml|gpx|pcap`

Everything is read back from the run folder's own files - `site.json` (the
origin and area, written with the run), `estimates.csv`, `regions.csv` (a locator
that gives a 90 % region), `packets.csv`, `track.csv` - so a `cosim run`, a
`cosim search` flight and a `cosim replay` export the same way, and an export
made later is the one made at the end of the run. Coordinates go through
`cosim.geo.GeoOrigin`, the one conversion of the project, with 7 decimals of
degree (1 cm): they come back to the ENU estimate well within 0.1 m.

Devices are named "phone N" in the order their first estimate appeared (the
names the ground station's STATUSTEXT lines use, cosim.onboard.ground_report).
"radius90_m" is the radius of a circle as large as the 90 % region: the "± m"
of the ground station's line; a locator without a region (the paper's GP) has
none.
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from cosim.errors import UserError
from cosim.geo import GeoOrigin
from cosim.onboard.ground_report import radius90_m
from cosim.onboard.mavlink.tlog import DEFAULT_EPOCH_S

SITE_FILE = "site.json"
FORMATS = ("geojson", "kml", "gpx", "pcap")
KML_NS = "http://www.opengis.net/kml/2.2"
GPX_NS = "http://www.topografix.com/GPX/1/1"
DECIMALS = 7  # degrees: 1.1 cm of latitude


def write_site(run_dir: Path, origin: GeoOrigin, area_m: tuple[float, float], method: str,
               epoch_s: float = DEFAULT_EPOCH_S) -> None:
    """site.json: what the exports and the live page need that the CSV logs do not say.
    epoch_s: UNIX time of vehicle time 0 on the tlog's clock (its record stamps)."""
    site = {"origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m},
            "area_m": [float(area_m[0]), float(area_m[1])], "method": method, "epoch_s": epoch_s}
    (Path(run_dir) / SITE_FILE).write_text(json.dumps(site, indent=1) + "\n")


@dataclass(frozen=True)
class DeviceAnswer:
    name: str
    mac: str
    t_s: float                      # vehicle time of the estimate
    east_m: float
    north_m: float
    n_measurements: int
    converged: bool
    frames: int
    region_m2: float | None
    polygon_en: tuple[tuple[float, float], ...] | None  # counter-clockwise, not closed

    @property
    def radius90_m(self) -> float | None:
        return None if self.region_m2 is None else radius90_m(self.region_m2)


@dataclass(frozen=True)
class RunAnswer:
    origin: GeoOrigin
    area_m: tuple[float, float]
    method: str
    epoch_s: float
    devices: tuple[DeviceAnswer, ...]

    def iso_time(self, t_s: float) -> str:
        return datetime.fromtimestamp(self.epoch_s + t_s, timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")

    def lonlat(self, east_m: float, north_m: float) -> tuple[float, float]:
        lat, lon, _ = self.origin.to_geodetic(east_m, north_m, 0.0)
        return round(float(lon), DECIMALS), round(float(lat), DECIMALS)


def read_site(run_dir: Path) -> dict:
    path = Path(run_dir) / SITE_FILE
    if not Path(run_dir).is_dir():
        raise UserError(f"{run_dir}: not a run folder (no such directory)")
    if not path.exists():
        raise UserError(f"{path}: missing - not a run folder of this version of cosim (site.json gives the origin)")
    try:
        site = json.loads(path.read_text())
        o = site["origin"]
        GeoOrigin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_m"]))
        return site
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{path}: not a cosim site file ({exc})") from None


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def read_answer(run_dir: Path) -> RunAnswer:
    """The last estimate (and region) of every device of a run folder."""
    run_dir = Path(run_dir)
    site = read_site(run_dir)
    o = site["origin"]
    origin = GeoOrigin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_m"]))
    last: dict[str, dict] = {}
    for row in _rows(run_dir / "estimates.csv"):
        last[row["mac"]] = row  # dict order: first appearance
    regions = {row["mac"]: row for row in _rows(run_dir / "regions.csv")}
    frames: dict[str, int] = {}
    for row in _rows(run_dir / "packets.csv"):
        frames[row["mac"]] = frames.get(row["mac"], 0) + 1
    devices = []
    for i, (mac, row) in enumerate(last.items(), start=1):
        reg = regions.get(mac)
        poly = None
        if reg is not None and reg["polygon_en"]:
            poly = tuple(tuple(float(v) for v in p.split(",")) for p in reg["polygon_en"].split())
            if _signed_area(poly) < 0:  # RFC 7946: exterior rings counter-clockwise
                poly = poly[::-1]
        devices.append(DeviceAnswer(f"phone {i}", mac, float(row["t_s"]), float(row["east_m"]), float(row["north_m"]),
                                    int(row["n_measurements"]), row["converged"] == "1", frames.get(mac, 0),
                                    None if reg is None else float(reg["region90_m2"]), poly))
    return RunAnswer(origin, tuple(site["area_m"]), site.get("method", "paper"), float(site.get("epoch_s", DEFAULT_EPOCH_S)),
                     tuple(devices))


def _signed_area(poly) -> float:
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1]))


def _track(run_dir: Path) -> list[tuple[float, float, float, float]]:
    """(t_s, lon, lat, alt AMSL m) of track.csv."""
    return [(float(r["t_s"]), float(r["lon_deg"]), float(r["lat_deg"]), float(r["alt_m"]))
            for r in _rows(Path(run_dir) / "track.csv")]


def _properties(ans: RunAnswer, d: DeviceAnswer, kind: str) -> dict:
    r = d.radius90_m
    return {"kind": kind, "device": d.name, "mac": d.mac, "method": ans.method,
            "error_bound_m": None if r is None else round(r, 1), "error_bound": None if r is None else "radius90",
            "region90_m2": d.region_m2, "frames": d.frames, "measurements": d.n_measurements,
            "converged": d.converged, "t_s": d.t_s, "time": ans.iso_time(d.t_s),
            "east_m": d.east_m, "north_m": d.north_m}


# ------------------------------------------------------------------ GeoJSON
def geojson(ans: RunAnswer) -> dict:
    """A FeatureCollection: per device a Point (the estimate) and, with a region, a Polygon."""
    features = []
    for d in ans.devices:
        features.append({"type": "Feature", "id": f"{d.mac}/estimate",
                         "geometry": {"type": "Point", "coordinates": list(ans.lonlat(d.east_m, d.north_m))},
                         "properties": _properties(ans, d, "estimate")})
        if d.polygon_en:
            ring = [list(ans.lonlat(e, n)) for e, n in d.polygon_en]
            ring.append(ring[0])
            features.append({"type": "Feature", "id": f"{d.mac}/region90",
                             "geometry": {"type": "Polygon", "coordinates": [ring]},
                             "properties": _properties(ans, d, "region90")})
    return {"type": "FeatureCollection", "features": features}


# ---------------------------------------------------------------------- KML
def _builder(ns: str):
    """The qualified-name function and the SubElement helper of one XML namespace (the default one)."""
    ET.register_namespace("", ns)

    def q(tag: str) -> str:
        return f"{{{ns}}}{tag}"

    def sub(parent, tag, text=None, **attrs):
        el = ET.SubElement(parent, q(tag), attrs)
        if text is not None:
            el.text = text
        return el

    return q, sub


def kml(ans: RunAnswer, track) -> bytes:
    """KML 2.2: the flight track (absolute altitude), each estimate and each 90 % region."""
    q, sub = _builder(KML_NS)
    root = ET.Element(q("kml"))
    doc = sub(root, "Document")
    sub(doc, "name", "cosim mission")
    for sid, colour, width in (("track", "ff00aaff", "2"), ("region", "ff0000ff", "2")):
        style = sub(doc, "Style", id=sid)
        ls = sub(style, "LineStyle")
        sub(ls, "color", colour)
        sub(ls, "width", width)
        if sid == "region":
            ps = sub(style, "PolyStyle")
            sub(ps, "color", "400000ff")
    if track:
        pm = sub(doc, "Placemark")
        sub(pm, "name", "flight track")
        sub(pm, "styleUrl", "#track")
        line = sub(pm, "LineString")
        sub(line, "altitudeMode", "absolute")
        sub(line, "coordinates", " ".join(f"{lon:.{DECIMALS}f},{lat:.{DECIMALS}f},{alt:.1f}"
                                          for _, lon, lat, alt in track))
    for d in ans.devices:
        r = d.radius90_m
        bound = "" if r is None else f" ± {r:.0f} m (90 %)"
        pm = sub(doc, "Placemark")
        sub(pm, "name", d.name)
        sub(pm, "description", f"{d.mac}{bound}, {d.frames} frames, {ans.iso_time(d.t_s)}")
        ext = sub(pm, "ExtendedData")
        for key, value in _properties(ans, d, "estimate").items():
            data = sub(ext, "Data", name=key)
            sub(data, "value", "" if value is None else str(value))
        pt = sub(pm, "Point")
        lon, lat = ans.lonlat(d.east_m, d.north_m)
        sub(pt, "coordinates", f"{lon:.{DECIMALS}f},{lat:.{DECIMALS}f}")
        if d.polygon_en:
            pm = sub(doc, "Placemark")
            sub(pm, "name", f"{d.name} 90 % region")
            sub(pm, "styleUrl", "#region")
            poly = sub(pm, "Polygon")
            ring = sub(sub(poly, "outerBoundaryIs"), "LinearRing")
            pts = [ans.lonlat(e, n) for e, n in d.polygon_en]
            pts.append(pts[0])
            sub(ring, "coordinates", " ".join(f"{lon:.{DECIMALS}f},{lat:.{DECIMALS}f}" for lon, lat in pts))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


# ---------------------------------------------------------------------- GPX
def gpx(ans: RunAnswer, track) -> bytes:
    """GPX 1.1: a waypoint per estimate, a route around each 90 % region, the track."""
    q, sub = _builder(GPX_NS)

    def deg(v: float) -> str:
        return f"{v:.{DECIMALS}f}"

    root = ET.Element(q("gpx"), {"version": "1.1", "creator": "cosim"})
    for d in ans.devices:
        lon, lat = ans.lonlat(d.east_m, d.north_m)
        w = sub(root, "wpt", lat=deg(lat), lon=deg(lon))
        sub(w, "time", ans.iso_time(d.t_s))
        sub(w, "name", d.name)
        r = d.radius90_m
        sub(w, "desc", f"{d.mac}" + ("" if r is None else f" ± {r:.0f} m (90 %)") + f", {d.frames} frames")
    for d in ans.devices:
        if not d.polygon_en:
            continue
        rte = sub(root, "rte")
        sub(rte, "name", f"{d.name} 90 % region")
        for e, n in (*d.polygon_en, d.polygon_en[0]):
            lon, lat = ans.lonlat(e, n)
            sub(rte, "rtept", lat=deg(lat), lon=deg(lon))
    if track:
        trk = sub(root, "trk")
        sub(trk, "name", "flight track")
        seg = sub(trk, "trkseg")
        for t, lon, lat, alt in track:
            p = sub(seg, "trkpt", lat=deg(lat), lon=deg(lon))
            sub(p, "ele", f"{alt:.1f}")
            sub(p, "time", ans.iso_time(t))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


# ------------------------------------------------------------------- pcap
def packets_pcap(run_dir: Path, out: Path, epoch_s: float) -> int:
    """packets.csv back as a radiotap pcap (the project's writer), stamped epoch_s + vehicle time:
    the UNIX clock of the vehicle's SYSTEM_TIME, as a sniffer on a GPS-timed companion stamps them."""
    from cosim.frames import Frame
    from cosim.sim.radio.pcap_writer import write_pcap

    frames = [Frame(epoch_s + float(r["t_s"]), r["mac"], int(r["rssi_dbm"]), int(r["seq"]), int(r["channel"]))
              for r in _rows(Path(run_dir) / "packets.csv")]
    return write_pcap(out, frames)


# ------------------------------------------------------------------ writers
def write_exports(run_dir: Path) -> RunAnswer:
    """estimates.geojson and mission.kml of a run folder (its end, or any time later)."""
    run_dir = Path(run_dir)
    ans = read_answer(run_dir)
    (run_dir / "estimates.geojson").write_text(json.dumps(geojson(ans), indent=1) + "\n")
    (run_dir / "mission.kml").write_bytes(kml(ans, _track(run_dir)))
    return ans


def export(run_dir: Path, fmt: str, out: Path | None = None) -> Path:
    run_dir = Path(run_dir)
    if fmt not in FORMATS:
        raise UserError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    ans = read_answer(run_dir)
    name = {"geojson": "estimates.geojson", "kml": "mission.kml", "gpx": "mission.gpx", "pcap": "packets.pcap"}[fmt]
    out = Path(out) if out is not None else run_dir / name
    if fmt == "geojson":
        out.write_text(json.dumps(geojson(ans), indent=1) + "\n")
    elif fmt == "kml":
        out.write_bytes(kml(ans, _track(run_dir)))
    elif fmt == "gpx":
        out.write_bytes(gpx(ans, _track(run_dir)))
    else:
        from cosim.sim.mavlink.endpoint import LOG_EPOCH_S

        packets_pcap(run_dir, out, LOG_EPOCH_S)
    return out
