"""The live map page: a run folder served to a browser as it is written, or replayed after.

    server = LiveServer(run_dir, "127.0.0.1:8016")   # `cosim run|search --live`, `cosim view DIR`
    server.start(); ...; server.stop()

A standard-library HTTP server in a background thread. It serves one page
(live_page.html: plain SVG and JavaScript, no build step, no internet; map
tiles only when `--tiles URL` gives a tile server) and one data endpoint,
`/data`, that the page polls. The data come from the run folder's own logs,
which the mission flushes row by row (`site.json`, `track.csv`, `packets.csv`,
`estimates.csv`, `regions.csv`, `heatmaps.jsonl`, and `summary.json` once the
run is over): the live page and `cosim view` are one page over one folder.

`/data?track=N&frames=M&estimates=K&heat=H` answers only what is new since the
counts the page already has, so an answer costs what arrived since the last
poll, not the run's length; the logs are tailed incrementally (each byte read
once). The track is kept at TRACK_STEP_S (the page draws a line, not the 5 Hz
fixes). tools/bench_live.py measures the endpoint with a 2-hour run loaded.
"""

from __future__ import annotations

import base64
import csv
import json
import math
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

from cosim.errors import UserError
from cosim.geo import GeoOrigin

PAGE = Path(__file__).with_name("live_page.html")
TRACK_STEP_S = 1.0   # the track the page draws: a point a second
HEAT_STEP_S = 10.0   # heat maps kept: at most one a device this often (the onboard maps come every 10 s)
DEFAULT_ADDRESS = "127.0.0.1:8016"
READ_PERIOD_S = 0.5  # the server reads the growing logs this often


class _Tail:
    """New complete lines of a file that is being appended to."""

    def __init__(self, path: Path, header: bool):
        self.path = path
        self._offset = 0
        self._rest = b""
        self._skip_header = header

    def lines(self) -> list[str]:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except FileNotFoundError:
            return []
        self._offset += len(data)
        data = self._rest + data
        cut = data.rfind(b"\n") + 1
        self._rest = data[cut:]
        out = data[:cut].decode("utf-8", "replace").splitlines()
        if self._skip_header and out:
            self._skip_header = False
            out = out[1:]
        return out


class RunFeed:
    """What the page shows, read incrementally from a run folder (thread-safe).

    Each row is turned into JSON once, when it is read: an answer is the join of the rows it
    carries, so its cost is its size, whatever the length of the run. Heat maps travel as
    base64 bytes (one per cell), and their history is kept every HEAT_STEP_S per device."""

    LISTS = ("track", "frames", "estimates", "regions", "heat")

    def __init__(self, run_dir: Path, tiles: str | None = None):
        self.run_dir = Path(run_dir)
        self.tiles = tiles
        self._lock = threading.Lock()
        self._tails = {name: _Tail(self.run_dir / f, f.endswith(".csv")) for name, f in (
            ("track", "track.csv"), ("packets", "packets.csv"), ("estimates", "estimates.csv"),
            ("regions", "regions.csv"), ("heat", "heatmaps.jsonl"))}
        self.site: dict | None = None
        # JSON rows: track [t_s, east, north, up]; frames [t_s, device, rssi, east, north]; estimates
        # [t_s, device, east, north, measurements, converged]; regions [t_s, device, m2, [[e, n], ...]];
        # heat {"t_s", "device", "kind", "nx", "ny", "b64"}
        self.rows: dict[str, list[str]] = {name: [] for name in self.LISTS}
        self._t_track = -math.inf
        self._t_heat: dict[int, float] = {}
        self.status: dict = {}
        self.devices: list[str] = []     # macs, numbered from 1 in order of appearance
        self.summary: dict | None = None

    def _device(self, mac: str) -> int:
        if mac not in self.devices:
            self.devices.append(mac)
        return self.devices.index(mac) + 1

    def refresh(self) -> None:
        dump = json.dumps
        with self._lock:
            if self.site is None:
                self._read_site()
            rows = self.rows
            for row in csv.reader(self._tails["track"].lines()):
                t = float(row[0])
                if t - self._t_track >= TRACK_STEP_S:
                    self._t_track = t
                    rows["track"].append(dump([t, round(float(row[4]), 1), round(float(row[5]), 1),
                                               round(float(row[6]), 1)]))
                self.status = {"t_s": t, "mode": row[9], "battery_pct": row[10], "phase": row[12],
                               "east": float(row[4]), "north": float(row[5])}
            for row in csv.reader(self._tails["packets"].lines()):
                rows["frames"].append(dump([float(row[0]), self._device(row[1]), int(row[2]), float(row[5]),
                                            float(row[6])]))
            for row in csv.reader(self._tails["estimates"].lines()):
                rows["estimates"].append(dump([float(row[0]), self._device(row[1]), float(row[2]), float(row[3]),
                                               int(row[4]), row[5] == "1"]))
            for row in csv.reader(self._tails["regions"].lines()):
                poly = [[float(v) for v in p.split(",")] for p in row[3].split()]
                rows["regions"].append(dump([float(row[0]), self._device(row[1]), float(row[2]), poly]))
            for line in self._tails["heat"].lines():
                h = json.loads(line)
                dev = self._device(h["mac"])
                if h["t_s"] - self._t_heat.get(dev, -math.inf) < HEAT_STEP_S:
                    continue
                self._t_heat[dev] = h["t_s"]
                rows["heat"].append(dump({"t_s": h["t_s"], "device": dev, "kind": h["kind"], "nx": h["nx"],
                                          "ny": h["ny"], "b64": base64.b64encode(bytes(h["values"])).decode()}))
            if self.summary is None and (self.run_dir / "summary.json").exists():
                try:
                    self.summary = json.loads((self.run_dir / "summary.json").read_text())
                except ValueError:
                    self.summary = None  # being written: next poll

    def _read_site(self) -> None:
        path = self.run_dir / "site.json"
        if not path.exists():
            return
        try:
            site = json.loads(path.read_text())
        except ValueError:
            return
        o = site["origin"]
        origin = GeoOrigin(o["lat_deg"], o["lon_deg"], o["alt_m"])
        w, h = site["area_m"]
        # Metres per degree at the area's centre, for placing map tiles (the page's only geodesy).
        lat_c, lon_c, _ = origin.to_geodetic(w / 2, h / 2, 0.0)
        e1, n1, _ = origin.to_enu(lat_c + 1e-3, lon_c + 1e-3, o["alt_m"])
        e0, n0, _ = origin.to_enu(lat_c, lon_c, o["alt_m"])
        site["geo"] = {"lat_c": float(lat_c), "lon_c": float(lon_c), "east_c": float(e0), "north_c": float(n0),
                       "m_per_deg_lon": float((e1 - e0) / 1e-3), "m_per_deg_lat": float((n1 - n0) / 1e-3)}
        site["tiles"] = self.tiles
        self.site = site

    def answer(self, since: dict[str, int], **extra) -> bytes:
        """The /data answer (JSON bytes): what is new since the counts in `since`."""
        self.refresh()
        with self._lock:
            done = self.summary is not None
            head = {"site": self.site, "devices": self.devices, "status": self.status, "done": done,
                    "counts": {name: len(rows) for name, rows in self.rows.items()},
                    "summary": None if not done else {k: self.summary.get(k) for k in ("terminated", "sim_time_s")},
                    **extra}
            parts = [json.dumps(head, separators=(",", ":"))[:-1]]
            for name, rows in self.rows.items():
                parts.append(f',"{name}":[' + ",".join(rows[max(0, since.get(name, 0)):]) + "]")
        return ("".join(parts) + "}").encode()

    def data(self, since: dict[str, int]) -> dict:
        return json.loads(self.answer(since))


class LiveServer:
    """Serve a RunFeed on host:port (port 0: any free one; `url` says which)."""

    def __init__(self, run_dir: Path, address: str = DEFAULT_ADDRESS, tiles: str | None = None, replay: bool = False):
        host, _, port = address.rpartition(":")
        try:
            port_n = int(port)
        except ValueError:
            raise UserError(f"--live {address!r}: expected HOST:PORT or PORT, e.g. 127.0.0.1:8016") from None
        self.feed = RunFeed(run_dir, tiles)
        self.replay = replay
        feed, page, mode = self.feed, PAGE.read_bytes(), "view" if replay else "live"

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - the http.server name
                url = urlparse(self.path)
                if url.path in ("/", "/index.html"):
                    self._send(200, "text/html; charset=utf-8", page)
                elif url.path == "/data":
                    q = parse_qs(url.query)
                    try:
                        since = {k: int(v[0]) for k, v in q.items() if k in ("track", "frames", "estimates",
                                                                              "regions", "heat")}
                    except ValueError:
                        self._send(400, "text/plain", b"counts must be integers")
                        return
                    self._send(200, "application/json", feed.answer(since, mode=mode))
                else:
                    self._send(404, "text/plain", b"not found")

            def _send(self, code, kind, body: bytes):
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):  # quiet: the run's own lines go to stderr
                pass

        try:
            self._httpd = ThreadingHTTPServer((host or "127.0.0.1", port_n), Handler)
        except OSError as exc:
            raise UserError(f"--live {address!r}: cannot serve there ({exc.strerror or exc})") from None
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None
        self._stopped = threading.Event()

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> "LiveServer":
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="cosim-live", daemon=True)
        self._thread.start()
        # Keep reading the logs as they grow, page or no page: a page opened late in a long run
        # gets its answer from what is read already, not from hours of logs read at its request.
        self._reader = threading.Thread(target=self._keep_reading, name="cosim-live-reader", daemon=True)
        self._reader.start()
        return self

    def _keep_reading(self) -> None:
        while not self._stopped.wait(READ_PERIOD_S):
            self.feed.refresh()

    def stop(self) -> None:
        self._stopped.set()
        self._httpd.shutdown()
        self._httpd.server_close()


def serve_until_interrupted(server: LiveServer, what: str) -> None:
    """Keep serving a finished run's page until Ctrl-C (which is then no error: the run is written)."""
    print(f"{what}: {server.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        print("stopped serving the page", file=sys.stderr)
    finally:
        server.stop()


def live_arguments(p) -> None:
    p.add_argument("--live", nargs="?", const=DEFAULT_ADDRESS, default=None, metavar="[HOST:]PORT",
                   help=f"serve the live map page while the mission runs (default {DEFAULT_ADDRESS}; port 0: any free "
                        "one) and keep serving it afterwards until Ctrl-C")
    p.add_argument("--tiles", default=None, metavar="URL",
                   help="map tiles under the page, e.g. https://tile.openstreetmap.org/{z}/{x}/{y}.png "
                        "(default: none, the page works offline)")


def address(value: str) -> str:
    return value if ":" in value else f"127.0.0.1:{value}"


# -------------------------------------------------------------------- view
def view_arguments(p) -> None:
    p.add_argument("run_dir", metavar="DIR", help="a finished run folder (cosim run / search / replay)")
    p.add_argument("--listen", default=DEFAULT_ADDRESS, metavar="[HOST:]PORT",
                   help=f"where to serve the page (default {DEFAULT_ADDRESS}; port 0: any free one)")
    p.add_argument("--tiles", default=None, metavar="URL", help="map tiles under the page (default: none)")


def view_main(args) -> int:
    run_dir = Path(args.run_dir)
    if not (run_dir / "site.json").exists():
        raise UserError(f"{run_dir}: not a run folder of this version of cosim (no site.json)")
    server = LiveServer(run_dir, address(args.listen), args.tiles, replay=True)
    server.feed.refresh()  # read the whole folder once, before the first request
    server.start()
    serve_until_interrupted(server, f"cosim view: replaying {run_dir}")
    return 0
