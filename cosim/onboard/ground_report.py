"""The answer in the ground station: each device's estimate over MAVLink, as it changes.

    report = GroundReport(link.send, origin, markers=False)
    mission = Mission(..., observers=[report])   # report.on_tick(mission) after every tick

What a ground station already shows, without changing what the vehicle does
(see docs/ground.md for what QGroundControl and MAVProxy display):

- a STATUSTEXT line (severity NOTICE) for a device's first estimate, whenever
  the estimate moves by more than its 90 % region's size (the radius of a circle
  as large as the region; the paper's GP has no region: MOVE_NO_REGION_M), and
  when the device is located (the locator's stop rule holds for it):
  "phone 3: 46.52013 N 6.57021 E +/-38 m (90 %)". ASCII "+/-", not "±": STATUSTEXT
  text is a char[50], and pymavlink (MAVProxy) decodes it as ASCII, so a UTF-8
  "±" arrives as two replacement characters.
- with markers=True, an ADSB_VEHICLE per device (callsign PHONEn, on the
  ground at home's altitude, only the coordinates and callsign flagged valid):
  QGroundControl's ADS-B vehicle manager and MAVProxy's adsb module draw it on
  their maps. It is off by default: an autopilot whose own ADS-B avoidance is
  enabled (ArduPilot ADSB_TYPE > 0 with AVD_ENABLE, PX4 NAV_TRAFF_AVOID) may take
  it for traffic. The vehicle's mission, fence and rally points are never touched.

Rate-limited on the vehicle's clock so it never gets in the way of the command
link: at most one STATUSTEXT per TEXT_PERIOD_S (a newer line for a device
replaces its unsent one; "located" lines go first), and the markers once per
MARKER_PERIOD_S - together well under 100 bytes/s on a link that carries
kilobytes per second of telemetry. Nothing is sent before the vehicle is known.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin

TEXT_PERIOD_S = 2.0       # at most one STATUSTEXT this often (vehicle s)
MARKER_PERIOD_S = 5.0     # every device's marker this often (vehicle s)
MOVE_NO_REGION_M = 30.0   # a locator without a region: a new line when the estimate moves this far
MAX_MARKERS = 16          # devices drawn at most
ICAO_BASE = 0xF0C000      # the markers' made-up ICAO addresses: ICAO_BASE + device number
TEXT_BYTES = 50           # STATUSTEXT's text field


def radius90_m(region_m2: float) -> float:
    """The radius of a circle as large as a 90 % region (m): the "+/- m" of a report."""
    return math.sqrt(max(region_m2, 0.0) / math.pi)


def report_line(name: str, lat_deg: float, lon_deg: float, radius_m: float | None, located: bool) -> str:
    """ "phone 3: 46.52013 N 6.57021 E +/-38 m (90 %)" (at most TEXT_BYTES ASCII characters)."""
    ns = f"{abs(lat_deg):.5f} {'N' if lat_deg >= 0 else 'S'}"
    ew = f"{abs(lon_deg):.5f} {'E' if lon_deg >= 0 else 'W'}"
    bound = "" if radius_m is None else f" +/-{radius_m:.0f} m (90 %)"
    text = f"{name}{' located' if located else ''}: {ns} {ew}{bound}"
    return text[:TEXT_BYTES]


class GroundReport:
    """See the module docstring. send: the link's `send(message)`; origin: the ENU frame's origin."""

    def __init__(self, send: Callable, origin: GeoOrigin, *, markers: bool = False,
                 text_period_s: float = TEXT_PERIOD_S, marker_period_s: float = MARKER_PERIOD_S):
        self.send = send
        self.origin = origin
        self.markers = markers
        self.text_period_s = text_period_s
        self.marker_period_s = marker_period_s
        self.names: dict[str, str] = {}         # mac -> "phone N", in order of the first estimate
        self._reported: dict[str, tuple[float, float]] = {}  # mac -> (east, north) last put in a line
        self._located: set[str] = set()
        self._queue: dict[str, tuple[bool, str]] = {}  # mac -> (located, text) not sent yet
        self._t_text_s = -math.inf
        self._t_marker_s = -math.inf
        self.lines: list[tuple[float, str]] = []  # (vehicle t, text) of every line sent
        self.markers_sent = 0

    def on_tick(self, mission) -> None:
        link = mission.link
        if link.vehicle is None or not link.vehicle_clock_known:
            return
        home_alt_m = link.home[2] if link.home is not None else self.origin.alt_m
        self.update(link.vehicle_time_s, mission.planner.estimates, home_alt_m)

    def update(self, t_s: float, estimates: dict, ground_alt_m: float) -> None:
        """estimates: mac -> the planner's Estimate (east_m, north_m, converged, region_m2)."""
        for mac, est in estimates.items():
            name = self.names.setdefault(mac, f"phone {len(self.names) + 1}")
            radius = None if est.region_m2 is None else radius90_m(est.region_m2)
            last = self._reported.get(mac)
            moved = last is not None and math.hypot(est.east_m - last[0], est.north_m - last[1]) > (
                radius if radius is not None else MOVE_NO_REGION_M)
            located = bool(est.converged) and mac not in self._located
            if last is None or moved or located:
                lat, lon = self._latlon(est.east_m, est.north_m)
                self._queue[mac] = (located or mac in self._located,
                                    report_line(name, lat, lon, radius, located or mac in self._located))
                self._reported[mac] = (est.east_m, est.north_m)
                if located:
                    self._located.add(mac)
        if self._queue and t_s - self._t_text_s >= self.text_period_s:
            mac = next((m for m, (loc, _) in self._queue.items() if loc), next(iter(self._queue)))
            _, text = self._queue.pop(mac)
            self.send(mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_NOTICE, text.encode("ascii")))
            self.lines.append((t_s, text))
            self._t_text_s = t_s
        if self.markers and estimates and t_s - self._t_marker_s >= self.marker_period_s:
            self._t_marker_s = t_s
            for mac, est in list(estimates.items())[:MAX_MARKERS]:
                self._marker(mac, est, ground_alt_m)

    def _latlon(self, east_m: float, north_m: float) -> tuple[float, float]:
        lat, lon, _ = self.origin.to_geodetic(east_m, north_m, 0.0)
        return float(lat), float(lon)

    def _marker(self, mac: str, est, ground_alt_m: float) -> None:
        number = int(self.names[mac].split()[-1])
        lat, lon = self._latlon(est.east_m, est.north_m)
        flags = mavlink2.ADSB_FLAGS_VALID_COORDS | mavlink2.ADSB_FLAGS_VALID_CALLSIGN
        self.send(mavlink2.MAVLink_adsb_vehicle_message(
            ICAO_BASE + number, int(round(lat * 1e7)), int(round(lon * 1e7)), mavlink2.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            int(round(ground_alt_m * 1000.0)), 0, 0, 0, f"PHONE{number}"[:8].encode("ascii"),
            mavlink2.ADSB_EMITTER_TYPE_POINT_OBSTACLE, 0, flags, 0))
        self.markers_sent += 1
