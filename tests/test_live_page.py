"""The live map page in a real browser: Debian's Chromium, headless, driven by Selenium.

`cosim run --live` serves the page while a (paced) co-simulation flies; the
browser must see the track grow and the estimates appear and move, with the
frames, the heat maps and the 90 % regions. Then `cosim view` replays the
finished folder: the page plays it from the start. The data endpoint's
incremental answers are checked against the folder's logs without a browser.
The browser is the OS's (`apt-get install chromium chromium-driver`, which
.ci/run does); without it the browser tests are skipped and say why.
"""

import base64
import csv
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cosim.app.live import HEAT_STEP_S, TRACK_STEP_S, RunFeed
from tests.test_run_digest import SCENARIO

CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
needs_browser = pytest.mark.skipif(not (Path(CHROMIUM).exists() and Path(DRIVER).exists()),
                                   reason="no Debian chromium + chromium-driver (apt-get install chromium chromium-driver)")


def _browser(profile: Path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(DRIVER), options=opts)


class _Served:
    """A `cosim` command that serves a page; its URL read from its stderr."""

    def __init__(self, args):
        self.proc = subprocess.Popen([sys.executable, "-m", "cosim", *args], stderr=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, text=True)
        self.lines = []
        self.url = None
        self._got = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        assert self._got.wait(60), f"no URL from cosim {args[0]}: {self.lines}"

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)
            if self.url is None and "http://" in line:
                self.url = line[line.index("http://"):].split()[0]
                self._got.set()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)


def _wait(what, fn, timeout_s=60.0, period_s=0.1):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        value = fn()
        if value:
            return value
        time.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what}")


# The page redraws its elements at every poll: read them in one script, not one element at a time.
def _estimates(driver):
    rows = driver.execute_script("return [...document.querySelectorAll('g.estimate')].map("
                                 "(e) => [e.dataset.device, +e.dataset.east, +e.dataset.north, +e.dataset.t])")
    return {d: (e, n, t) for d, e, n, t in rows}


def _n_track(driver):
    return int(driver.execute_script("return document.getElementById('track').dataset.n || 0"))


def _count(driver, selector):
    return driver.execute_script(f"return document.querySelectorAll('{selector}').length")


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("live") / "digest.yaml"
    p.write_text(SCENARIO)
    return p


@needs_browser
def test_the_live_page_shows_the_mission_as_it_flies_and_replays_it_after(scenario_file, tmp_path):
    run = tmp_path / "run"
    served = _Served(["run", str(scenario_file), "--set", "planner.method=bayes", "--set", "budget.search_s=240",
                      "--out", str(run), "--no-plots", "--live", "127.0.0.1:0", "--pace", "40",
                      "--tiles", "http://127.0.0.1:9/{z}/{x}/{y}.png"])  # nobody serves them: the page works on
    driver = _browser(tmp_path / "profile")
    try:
        driver.get(served.url)
        n0 = _wait("the track", lambda: _n_track(driver))
        first = _wait("an estimate", lambda: _estimates(driver))
        _wait("the track to grow", lambda: _n_track(driver) > n0 + 20)
        moved = _wait("an estimate to move", lambda: any(
            d in first and v[:2] != first[d][:2] and v[2] > first[d][2] for d, v in _estimates(driver).items()))
        assert moved
        tiles = driver.execute_script("return [...document.querySelectorAll('#tiles image')].map((i) => i.getAttribute('href'))")
        assert tiles and all(re.fullmatch(r"http://127\.0\.0\.1:9/1[5-8]/\d+/\d+\.png", t) for t in tiles), tiles
        assert _count(driver, "circle.frame"), "frames are drawn"
        _wait("a posterior heat map", lambda: _count(driver, "image.heat"))
        assert _count(driver, "polygon.region"), "the 90 % region is drawn"
        radii = set(driver.execute_script("return [...document.querySelectorAll('circle.frame')].map((c) => c.getAttribute('r'))"))
        assert len(radii) > 3, "frames are sized by RSSI"
        _wait("the end of the run", lambda: "run finished" in driver.find_element("id", "status").text, 120.0)
        live_final = _estimates(driver)
    finally:
        served.stop()
    # The page drew the run's last estimates, where estimates.csv has them.
    with open(run / "estimates.csv", newline="") as fh:
        last = {}
        for r in csv.DictReader(fh):
            last[r["mac"]] = (float(r["east_m"]), float(r["north_m"]))
    assert sorted(v[:2] for v in live_final.values()) == sorted(last.values())

    view = _Served(["view", str(run), "--listen", "127.0.0.1:0"])
    try:
        driver.get(view.url + "?speed=120")
        _wait("the replay mode", lambda: driver.find_element("id", "mode").text == "replay")
        n_start = _wait("the replayed track", lambda: _n_track(driver))
        _wait("the replayed track to grow", lambda: _n_track(driver) > n_start + 30)
        first = _wait("a replayed estimate", lambda: _estimates(driver))
        _wait("a replayed estimate to move", lambda: any(
            d in first and v[:2] != first[d][:2] for d, v in _estimates(driver).items()))
        _wait("the end of the replay", lambda: driver.execute_script(
            "const b = document.body.dataset; return b.tview !== '' && Number(b.tview) >= Number(b.tend)"), 60.0)
        time.sleep(0.3)
        assert sorted(v[:2] for v in _estimates(driver).values()) == sorted(last.values())
        assert _n_track(driver) == len(RunFeed(run).data({})["track"])
    finally:
        view.stop()
        driver.quit()


def test_the_data_endpoint_answers_only_what_is_new_and_the_maps_change_nothing(scenario_file, tmp_path):
    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario

    run, plain = tmp_path / "run", tmp_path / "plain"
    scenario = load_scenario(scenario_file, ["planner.method=bayes", "budget.search_s=120"])
    run_mission(scenario, run, plots=False, heatmaps=True)
    run_mission(scenario, plain, plots=False)
    for name in ("estimates.csv", "regions.csv", "track.csv"):  # the page's maps never change the mission
        assert (run / name).read_bytes() == (plain / name).read_bytes(), name
    feed = RunFeed(run)
    full = feed.data({})
    with open(run / "track.csv", newline="") as fh:
        track = list(csv.DictReader(fh))
    with open(run / "packets.csv", newline="") as fh:
        packets = list(csv.DictReader(fh))
    assert full["done"] and full["site"]["area_m"] == [700.0, 600.0]
    assert len(full["frames"]) == len(packets) and full["counts"]["frames"] == len(packets)
    assert full["track"][0][0] == float(track[0]["t_s"])
    assert all(b[0] - a[0] >= TRACK_STEP_S - 1e-9 for a, b in zip(full["track"], full["track"][1:]))
    assert full["heat"] and all(len(base64.b64decode(h["b64"])) == h["nx"] * h["ny"] for h in full["heat"])
    times = [h["t_s"] for h in full["heat"] if h["device"] == 1]
    assert all(b - a >= HEAT_STEP_S for a, b in zip(times, times[1:]))
    again = feed.data(full["counts"])
    assert all(again[k] == [] for k in ("track", "frames", "estimates", "regions", "heat"))
    part = feed.data(dict(full["counts"], frames=len(packets) - 3))
    assert part["frames"] == full["frames"][-3:]


def test_view_and_live_refuse_what_they_cannot_serve(tmp_path, capsys):
    from cosim.app.cli import main

    assert main(["view", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    (tmp_path / "site.json").write_text(json.dumps({"origin": {"lat_deg": 46.5, "lon_deg": 6.5, "alt_m": 400.0},
                                                     "area_m": [100.0, 100.0]}))
    busy = _Busy()
    try:
        assert main(["view", str(tmp_path), "--listen", busy.address]) == 2
    finally:
        busy.close()
    assert "cannot serve there" in capsys.readouterr().err
    assert main(["view", str(tmp_path), "--listen", "127.0.0.1:http"]) == 2
    assert "expected HOST:PORT" in capsys.readouterr().err


class _Busy:
    """A port already taken."""

    def __init__(self):
        import socket

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.address = f"127.0.0.1:{self.sock.getsockname()[1]}"

    def close(self):
        self.sock.close()
