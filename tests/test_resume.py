"""A killed onboard process picks up its mission from its own run folder.

Real processes over real UDP: `cosim vehicle` serves the simulated ArduPlane at 40x
real time, `cosim search` flies the mission against it and is killed with SIGKILL
(no chance to close or flush anything) once it is searching; `cosim search --resume
DIR` then finishes the mission. Every frame the first process wrote is still in the
run folder's packets.csv, and in the resumed mission's data (its frame counts).
Wall-time bounds are hang guards only.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


from tests.test_cosim import SMALL
from tests.test_search import free_udp_port

SPEEDUP = 60.0


def _cosim(*args, **kw) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen([sys.executable, "-m", "cosim", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _packets(path: Path) -> list[tuple]:
    with open(path, newline="") as fh:
        text = fh.read()
    text = text[: text.rfind("\n") + 1]  # a row cut by the kill is not a frame written
    return [tuple(r) for r in list(csv.reader(text.splitlines()))[1:]]


def _state(folder: Path) -> dict:
    try:
        return json.loads((folder / "mission_state.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def test_a_killed_search_resumes_from_its_run_folder_and_keeps_every_frame(tmp_path):
    scenario = tmp_path / "small.yaml"
    scenario.write_text(SMALL)
    port = free_udp_port()
    out = tmp_path / "run"
    vehicle = _cosim("vehicle", str(scenario), "--listen", f"udpin:127.0.0.1:{port}", "--speedup", str(SPEEDUP),
                     "--duration", "2400")
    try:
        first = _cosim("search", "--connect", f"udpout:127.0.0.1:{port}", "--sniffer", f"sim:{scenario}",
                       "--out", str(out), "--connect-timeout", "20")
        t0 = time.monotonic()
        while _state(out).get("decisions", 0) < 2 and first.poll() is None and time.monotonic() - t0 < 90:
            time.sleep(0.2)
        assert first.poll() is None, first.communicate()[1][-2000:]
        assert _state(out)["phase"] == "search", _state(out)
        first.send_signal(signal.SIGKILL)
        first.communicate(timeout=10)
        assert first.returncode == -signal.SIGKILL
        before = _packets(out / "packets.csv")
        placed = [r for r in before if r[5] != ""]
        assert len(placed) >= 5, "the first process heard and placed frames"

        second = _cosim("search", "--resume", str(out), "--connect-timeout", "20", "--max-wall", "90")
        _, err = second.communicate(timeout=150)
        assert second.returncode == 0, err[-3000:]
        assert "resumed in phase search" in err and "uploading the scan" not in err.split("resuming")[-1], err[-3000:]
    finally:
        vehicle.kill()
        vehicle.communicate(timeout=10)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["terminated"] in ("converged", "budget"), summary["failures"]
    after = _packets(out / "packets.csv")
    assert after[: len(before)] == before, "the first process's frames are still in packets.csv, unchanged"
    assert len(after) > len(before), "the resumed mission heard more"
    dev = summary["devices"][0]
    # Its data hold them: every placed frame of the first process counts, with the new ones.
    assert dev["n_frames"] >= len(placed) + 1 and dev["error_m"] is not None
    assert summary["mission_start_vehicle_s"] is not None
