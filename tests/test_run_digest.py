"""A fixed scenario and seed flown end to end must give the stored bytes.

The digest pins the whole closed loop (airframe, autopilot, channel, MAVLink, the
onboard mission) to what it was when the digest was written: a refactor that
claims to move code without changing it keeps this test green. Floating-point
bits depend on the libraries and the CPU's vector units, so the digest is
checked on the platforms it was seen on and skipped elsewhere (the reason names
what differs from the nearest). Rewrite it, after checking the change is meant,
or add the platform you are on once it gives the same bytes, with

    COSIM_WRITE_DIGEST=1 python -m pytest tests/test_run_digest.py
"""

import hashlib
import json
import os
import platform
from importlib import metadata
from pathlib import Path

import pytest

from cosim.cosim import run_mission
from cosim.scenario import load_scenario

STORED = Path(__file__).parent / "fixtures" / "run_digest.json"

SCENARIO = """\
name: digest
seed: 11
area:
  origin: {lat_deg: 46.5180, lon_deg: 6.5660, alt_m: 400.0}
  width_m: 700
  height_m: 600
flight: {alt_m: 80, airspeed_mps: 15.8, loiter_radius_m: 60, start_en: [0, 600], start_heading_deg: 90}
wind: {speed_mps: 5, from_deg: 230, turbulence: light}
devices:
  - mac: "3c:28:6d:00:00:01"
    position: [480, 170]
    eirp_dbm: 14
    probe: {model: paper, dt_s: 6, eps_s: 3}
  - mac: "3c:28:6d:00:00:02"
    position: random
    eirp_dbm: 12
    probe: {model: android}
planner: {n_init: 1, multi: max}
budget: {search_s: 360}
"""

FILES = ("track.csv", "packets.csv", "estimates.csv", "flight.tlog")


def platform_fingerprint() -> dict:
    from numpy._core._multiarray_umath import __cpu_features__  # what numpy's SIMD dispatch sees

    simd = sorted(k for k, v in __cpu_features__.items() if v)
    return {"machine": platform.machine(), "python": platform.python_version(),
            "libraries": {name: metadata.version(name) for name in ("jsbsim", "numpy", "scipy", "filterpy",
                                                                     "pymavlink")},
            "cpu_features": hashlib.sha256(",".join(simd).encode()).hexdigest()[:16]}


def run_digest(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    p = out / "digest.yaml"
    p.write_text(SCENARIO)
    summary = run_mission(load_scenario(p), out / "run", plots=False)
    summary = {k: v for k, v in summary.items() if k not in ("wall_time_s", "realtime_factor")}
    digest = {"summary.json": hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest()}
    for name in FILES:
        digest[name] = hashlib.sha256((out / "run" / name).read_bytes()).hexdigest()
    return digest


def test_the_stored_run_digest_is_unchanged(tmp_path):
    here = platform_fingerprint()
    if os.environ.get("COSIM_WRITE_DIGEST") == "1":
        digest = run_digest(tmp_path)
        old = json.loads(STORED.read_text()) if STORED.exists() else {"platforms": [], "digest": None}
        seen = old["platforms"] if old["digest"] == digest else []  # new bytes: only this platform has seen them
        STORED.write_text(json.dumps({"platforms": [*[p for p in seen if p != here], here], "digest": digest},
                                     indent=1) + "\n")
    stored = json.loads(STORED.read_text())
    if here not in stored["platforms"]:
        nearest = min(stored["platforms"], key=lambda p: sum(here[k] != p.get(k) for k in here))
        differs = sorted(k for k in here if here[k] != nearest.get(k))
        pytest.skip(f"digest seen on other platforms ({', '.join(differs)} differ)")
    assert run_digest(tmp_path) == stored["digest"]
