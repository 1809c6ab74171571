"""Check a SITL build against cosim: fly a short HIL mission with it and say what worked.

    python tools/hil_check.py --ardupilot ~/ardupilot            # a checkout with build/sitl/bin/arduplane
    python tools/hil_check.py --arduplane BINARY --plane-parm Tools/autotest/models/plane.parm
    python tools/hil_check.py --px4 ~/PX4-Autopilot              # a checkout with build/px4_sitl_default
    python tools/hil_check.py --analyse RUN_FOLDER               # only the checks, on a run already flown

ArduPlane: it starts, in the order docs/hil.md gives (bridge first, then SITL):

1. `cosim hil ardupilot SCENARIO --mission --set budget.search_s=S --duration D --out OUT`
   (`sys.executable -m cosim`, this repository on PYTHONPATH);
2. the arduplane binary with the documented command line (JSON backend, `-w`,
   `--serial0 tcp:0`, `--defaults plane.parm,aircraft/ebee/ardupilot.parm`, `--home` at
   the scenario origin and start heading, `-I0`), this process staying its parent for the
   whole run (SITL ends when its parent does), working directory OUT/sitl;
3. arms the aircraft over SERIAL1 (tcp:127.0.0.1:5762) once the mission has put it in
   AUTO: MAV_CMD_COMPONENT_ARM_DISARM every 5 s until accepted (ArduPlane refuses for
   about 20 s after boot, "Arm: Accels/Gyros inconsistent"). The mission never arms.

PX4: docs/hil.md's "PX4 SITL" steps, bridge first:

1. `cosim hil px4 SCENARIO --mission --set budget.search_s=S --duration D --out OUT`;
2. PX4 as `PX4_SYS_AUTOSTART=1030 PX4_SIM_MODEL=plane make px4_sitl none` runs it (bin/px4 with
   the build's etc as its data path) but in its own working directory OUT/px4 (so from airframe
   1030's defaults, not a stale parameters.bson) and without the pxh shell (-d): the pxh commands
   go through the bin/px4-* clients, as from a second terminal;
3. loads aircraft/ebee/px4_sitl.params (`px4-param set` per line, `px4-param save`), stops PX4
   (`px4-shutdown`) and starts it again, then checks with `px4-param show` that every value of
   the file survived the restart;
4. arms once the mission flies its scan on the restarted PX4 (its `AUTO: flying the scan` line)
   and PX4 is in AUTO.MISSION: `px4-commander arm` (pxh's `commander arm`) every 5 s until the
   HEARTBEAT on PX4's ground-station port, UDP 14550, says armed (nothing is sent there).

When the bridge's --duration is over (simulated s of the last PX4 run) it stops the autopilot
(ArduPlane: SIGTERM, SIGKILL after 10 s; PX4: px4-shutdown first) and the bridge, reads
OUT/summary.json, OUT/track.csv and OUT/mission/flight.tlog, and prints one JSON object: each
check {name, pass, detail}. Exit status 0 if all pass, 1 if any fails, 2 on bad input (a
missing binary or parameter file, a bad option).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as _mav

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = REPO / "scenarios" / "paper-single.yaml"
SERIAL1_URL = "tcp:127.0.0.1:5762"
PX4_PARAMS = REPO / "aircraft" / "ebee" / "px4_sitl.params"
PX4_ENV = {"PX4_SYS_AUTOSTART": "1030", "PX4_SIM_MODEL": "plane"}
# PX4 SITL's "Normal" MAVLink instance streams to UDP 14550 on localhost, a ground station's port.
PX4_GCS_URL = "udpin:127.0.0.1:14550"
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)  # custom_mode: main mode AUTO, sub mode MISSION
MISSION_FLYING = "mission: AUTO: flying the scan"  # the mission's report once its upload is in and AUTO on
# In flight at least this share of the vehicle's battery currents must be usable (the reserve rule's V * I).
MIN_CURRENT_SHARE = 0.9
LOITER_TOLERANCE = 0.15
# how the mission may end for the check to pass ("terminated" check)
GOOD_ENDINGS = ("converged", "budget")
# mission endings that mean the upload was not accepted or never flown
REFUSALS = ("not_ready", "home_far", "mission_refused", "mission_timeout", "mode_refused", "mission_rejected")
MAV_SENSOR_DIFF_PRESSURE = _mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE  # 0x10 (0x20 is GPS)
MAV_MODE_FLAG_SAFETY_ARMED = _mav.MAV_MODE_FLAG_SAFETY_ARMED


class BadInput(Exception):
    """Exit status 2 with this message."""


# ----------------------------------------------------------------------------- reading a run folder

def read_track(path: Path) -> dict[str, np.ndarray]:
    """track.csv -> one float array per column."""
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def read_tlog(path: Path) -> dict:
    """What the checks need of a MAVLink tlog, in file order.

    counts: messages by type; vfr: (after_arm, airspeed) per VFR_HUD; sys_status: (after_arm,
    present, enabled, health) per SYS_STATUS; battery: (after_arm, current usable, impossible
    (field, reason) pairs) per SYS_STATUS / BATTERY_STATUS of the vehicle, decoded as the mission
    decodes them; mission_acks: MISSION_ACK types; armed: the vehicle armed at some point.
    """
    from pymavlink import mavutil

    from cosim.onboard.mavlink import telemetry as tm

    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    out = {"counts": {}, "vfr": [], "sys_status": [], "mission_acks": [], "armed": False, "wind_speeds": [],
           "battery": []}
    armed = False
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        t = m.get_type()
        if t == "BAD_DATA":
            continue
        out["counts"][t] = out["counts"].get(t, 0) + 1
        if t == "HEARTBEAT" and m.get_srcComponent() == 1 and m.type != 18:  # the vehicle, not a companion
            if m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED:
                armed = True
        elif t == "VFR_HUD":
            out["vfr"].append((armed, float(m.airspeed)))
        if t in ("SYS_STATUS", "BATTERY_STATUS") and m.get_srcComponent() == 1:  # what the mission reads
            ev = tm.decode(m, 0.0)
            out["battery"].append((armed, ev.current_a is not None, ev.impossible))
        if t == "SYS_STATUS":
            out["sys_status"].append((armed, m.onboard_control_sensors_present, m.onboard_control_sensors_enabled,
                                      m.onboard_control_sensors_health))
        elif t == "MISSION_ACK":
            out["mission_acks"].append(int(m.type))
        elif t == "WIND":
            out["wind_speeds"].append(float(m.speed))
    out["armed"] = armed
    return out


# ----------------------------------------------------------------------------- the checks

def _check(name: str, ok: bool, detail: str) -> dict:
    return {"name": name, "pass": bool(ok), "detail": detail}


def check_mission_accepted(summary: dict, tlog: dict | None) -> dict:
    name = "mission_accepted"
    m = summary.get("mission")
    if not m:
        return _check(name, False, "summary.json has no mission (was --mission given?)")
    if m.get("error"):
        return _check(name, False, f"mission error: {m['error']}")
    term = m.get("terminated")
    if term in REFUSALS:
        why = "; ".join(str(f) for f in m.get("failures") or []) or m.get("rejection") or ""
        return _check(name, False, f"mission ended {term}" + (f": {why}" if why else ""))
    if m.get("mission_start_vehicle_s") is None:
        return _check(name, False, f"the mission never started flying (terminated {term}, phase {m.get('phase')})")
    if tlog is not None and 0 not in tlog["mission_acks"]:
        return _check(name, False, f"no MISSION_ACK ACCEPTED in flight.tlog (acks {tlog['mission_acks']})")
    acks = "" if tlog is None else f", MISSION_ACK types {tlog['mission_acks']}"
    return _check(name, True, f"accepted; flying from {m['mission_start_vehicle_s']} s vehicle time, "
                              f"reuploads {m.get('reuploads')}{acks}")


def check_took_off(summary: dict, track: dict, alt_m: float, margin_m: float = 10.0) -> dict:
    name = "took_off"
    if not summary.get("launched"):
        return _check(name, False, "never launched (the catapult did not fire: was the aircraft armed?)")
    if not track or "up_m" not in track:
        return _check(name, False, "launched, but track.csv is empty")
    top = float(np.max(track["up_m"]))
    if top < alt_m - margin_m:
        return _check(name, False, f"launched, but the highest point was {top:.1f} m, below the scan "
                                   f"altitude {alt_m:g} m - {margin_m:g} m")
    return _check(name, True, f"launched ({summary.get('launches')} launch(es)); highest {top:.1f} m "
                              f"for a scan at {alt_m:g} m")


def check_airspeed_valid(tlog: dict | None) -> dict:
    name = "airspeed_valid_whole_flight"
    if tlog is None:
        return _check(name, False, "no flight.tlog")
    if not tlog["armed"]:
        return _check(name, False, "the vehicle never armed in flight.tlog: no flight to judge")
    vfr = [a for armed, a in tlog["vfr"] if armed]
    if not vfr:
        return _check(name, False, "no VFR_HUD after arming")
    bad = [a for a in vfr if not math.isfinite(a)]
    if bad:
        return _check(name, False, f"{len(bad)} of {len(vfr)} VFR_HUD airspeeds after arming not finite")
    ss = [s for s in tlog["sys_status"] if s[0]]
    if not ss:
        return _check(name, False, "no SYS_STATUS after arming")
    dp = MAV_SENSOR_DIFF_PRESSURE
    missing = sum(1 for _, p, e, h in ss if not (p & dp and e & dp))
    unhealthy = sum(1 for _, p, e, h in ss if not h & dp)
    if missing or unhealthy:
        return _check(name, False, f"SYS_STATUS after arming: differential pressure not present/enabled in "
                                   f"{missing}, unhealthy in {unhealthy} of {len(ss)}")
    return _check(name, True, f"{len(vfr)} VFR_HUD airspeeds after arming all finite ({min(vfr):.1f}-{max(vfr):.1f} "
                              f"m/s); differential pressure healthy in all {len(ss)} SYS_STATUS")


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (algebraic fit): centre x, centre y, radius."""
    a = np.c_[2 * x, 2 * y, np.ones_like(x)]
    cx, cy, c = np.linalg.lstsq(a, x ** 2 + y ** 2, rcond=None)[0]
    return float(cx), float(cy), float(math.sqrt(max(c + cx ** 2 + cy ** 2, 0.0)))


def check_loiter_radius(summary: dict, track: dict, asked_m: float, tol: float = LOITER_TOLERANCE,
                        settle_s: float = 10.0, min_s: float = 30.0) -> dict:
    """The circle flown after the mission ended (back over home, RTL loiter) against the asked radius."""
    name = "loiter_radius"
    m = summary.get("mission") or {}
    if m.get("terminated") not in ("converged", "budget", "battery_reserve") or m.get("phase") != "done":
        return _check(name, False, f"the mission did not end back over home (terminated {m.get('terminated')}, "
                                   f"phase {m.get('phase')}): no RTL loiter to measure")
    vt, off = m.get("vehicle_time_s"), m.get("clock_offset_s")
    if vt is None or not track or "t_s" not in track:
        return _check(name, False, "no mission end time or no track to place the loiter in")
    t0 = vt - (off or 0.0) + settle_s  # world time = vehicle time - (vehicle - world)
    seg = track["segment"] == track["segment"][-1] if "segment" in track else np.ones_like(track["t_s"], bool)
    sel = seg & (track["t_s"] >= t0)
    span = float(track["t_s"][sel][-1] - track["t_s"][sel][0]) if sel.sum() > 1 else 0.0
    if span < min_s:
        return _check(name, False, f"only {span:.0f} s of track after the mission ended (at {t0 - settle_s:.0f} s "
                                   f"world time): need {min_s:g} s; give a longer --duration")
    x, y = track["east_m"][sel], track["north_m"][sel]
    cx, cy, r = fit_circle(x, y)
    d = np.hypot(x - cx, y - cy)
    ang = np.unwrap(np.arctan2(y - cy, x - cx))
    turned = abs(float(ang[-1] - ang[0]))
    where = (f"fitted R {r:.1f} m (points {d.min():.1f}-{d.max():.1f} m) about E{cx:.0f} N{cy:.0f} over "
             f"{span:.0f} s from t {t0:.0f} s, {math.degrees(turned) / 360:.1f} turns; asked {asked_m:g} m")
    if turned < 2 * math.pi * 0.9:
        return _check(name, False, f"not a loiter: turned less than one circle; {where}")
    if float(np.std(d)) > tol * asked_m:
        return _check(name, False, f"not a circle: spread {np.std(d):.1f} m; {where}")
    err = (r - asked_m) / asked_m
    return _check(name, abs(err) <= tol, f"{where}: {err:+.1%} (tolerance {tol:.0%})")


def check_reserve_rule(summary: dict, tlog: dict | None = None, track: dict | None = None) -> dict:
    """The mission's energy is there, and (with a tlog) the battery telemetry it reads in flight is sound.

    In flight (after arming) no battery value may be impossible - except a negative current, which
    our eBee does draw (its windmilling motor feeds the pack in descents: track.csv battery_a < 0)
    and which costs the rule one V * I sample -, and at least MIN_CURRENT_SHARE of the currents
    must be usable. Impossible values before arming are reported, not failed: PX4's own battery
    simulator runs until the restart that SIM_BAT_ENABLE 0 needs. Without a tlog: no impossible
    value at all (the summary's telemetry_impossible)."""
    name = "reserve_rule_alive"
    m = summary.get("mission") or {}
    e = m.get("energy")
    if not e:
        return _check(name, False, "mission summary has no energy estimate")
    vals = {k: e.get(k) for k in ("used_wh", "remaining_wh", "capacity_wh")}
    if any(v is None or not math.isfinite(v) for v in vals.values()):
        return _check(name, False, f"energy fields missing or not finite: {vals}")
    if vals["used_wh"] <= 0:
        return _check(name, False, f"no energy counted (used {vals['used_wh']} Wh): no power estimate")
    imp = m.get("telemetry_impossible") or {}
    base = f"{vals['used_wh']:.2f} Wh used, {vals['remaining_wh']:.2f} of {vals['capacity_wh']:.1f} Wh left, " \
           f"source {e.get('source')}"
    if tlog is not None:
        return _check_battery_in_flight(name, base, tlog, track)
    if imp:
        return _check(name, False, f"{base}; but battery values were impossible (read as unknown, so no reserve "
                                   f"rule on them): {imp}")
    return _check(name, True, f"{base}; no impossible battery telemetry")


def _check_battery_in_flight(name: str, base: str, tlog: dict, track: dict | None) -> dict:
    flight = [(ok, imp) for armed, ok, imp in tlog["battery"] if armed]
    if not flight:
        return _check(name, False, f"{base}; but no SYS_STATUS / BATTERY_STATUS from the vehicle after arming")

    def tally(pairs) -> dict:
        out: dict[str, int] = {}
        for field, reason in pairs:
            out[f"{field}: {reason}"] = out.get(f"{field}: {reason}", 0) + 1
        return out

    before = tally(p for armed, _, imp in tlog["battery"] if not armed for p in imp)
    charging = tally(p for _, imp in flight for p in imp if p[1] == "negative (charging)")
    bad = tally(p for _, imp in flight for p in imp if p[1] != "negative (charging)")
    share = sum(ok for ok, _ in flight) / len(flight)
    notes = f"{len(flight)} battery messages in flight, {share:.1%} with a usable current"
    if charging:
        low = f", track.csv battery_a down to {np.min(track['battery_a']):.2f} A" if track and "battery_a" in track else ""
        notes += f"; negative currents read as unknown (the windmilling motor charging the pack{low}): {charging}"
    if before:
        notes += f"; before arming (not flown on): {before}"
    if bad:
        return _check(name, False, f"{base}; impossible battery values in flight: {bad}; {notes}")
    if share < MIN_CURRENT_SHARE:
        return _check(name, False, f"{base}; {notes}: under {MIN_CURRENT_SHARE:.0%}")
    return _check(name, True, f"{base}; {notes}")


def check_wind(tlog: dict | None) -> dict:
    name = "wind_received"
    if tlog is None:
        return _check(name, False, "no flight.tlog")
    n = tlog["counts"].get("WIND", 0) + tlog["counts"].get("WIND_COV", 0)
    if n == 0:
        return _check(name, False, "no WIND or WIND_COV message in flight.tlog")
    ws = tlog["wind_speeds"]
    last = f", last WIND {ws[-1]:.1f} m/s" if ws else ""
    return _check(name, True, f"{tlog['counts'].get('WIND', 0)} WIND, {tlog['counts'].get('WIND_COV', 0)} "
                              f"WIND_COV{last}")


def check_terminated(summary: dict) -> dict:
    name = "terminated"
    m = summary.get("mission") or {}
    term = m.get("terminated")
    fails = m.get("failures") or []
    detail = f"terminated {term}, phase {m.get('phase')}" + (f"; failures {fails}" if fails else "")
    return _check(name, term in GOOD_ENDINGS, detail if term in GOOD_ENDINGS else
                  f"{detail} (want one of {', '.join(GOOD_ENDINGS)})")


def analyse(out: Path, asked_radius_m: float, alt_m: float) -> list[dict]:
    """Every check on the run folder `out`, in a fixed order."""
    out = Path(out)
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        return [_check("summary", False, f"cannot read {out / 'summary.json'}: {exc}")]
    track = read_track(out / "track.csv") if (out / "track.csv").exists() else {}
    tlog_path = out / "mission" / "flight.tlog"
    tlog = read_tlog(tlog_path) if tlog_path.exists() else None
    return [check_mission_accepted(summary, tlog), check_took_off(summary, track, alt_m), check_airspeed_valid(tlog),
            check_loiter_radius(summary, track, asked_radius_m), check_reserve_rule(summary, tlog, track),
            check_wind(tlog),
            check_terminated(summary)]


# ----------------------------------------------------------------------------- flying

def resolve_ardupilot(args) -> tuple[Path, Path]:
    """(arduplane binary, plane.parm), or BadInput naming what is missing."""
    if args.ardupilot:
        root = Path(args.ardupilot).expanduser().resolve()
        binary = root / "build" / "sitl" / "bin" / "arduplane"
    else:
        binary = Path(args.arduplane).expanduser().resolve()
        root = binary.parents[3] if len(binary.parents) > 3 else binary.parent  # CHECKOUT/build/sitl/bin/arduplane
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise BadInput(f"no arduplane SITL binary at {binary} (build it in the checkout: "
                       "./waf configure --board sitl && ./waf plane)")
    if args.plane_parm:
        parm = Path(args.plane_parm).expanduser().resolve()
    else:
        cands = [root / "Tools" / "autotest" / "models" / "plane.parm",
                 root / "Tools" / "autotest" / "default_params" / "plane.parm"]
        parm = next((c for c in cands if c.is_file()), cands[0])
    if not parm.is_file():
        raise BadInput(f"no plane.parm at {parm} (give --plane-parm PATH)")
    return binary, parm


def sitl_command(binary: Path, plane_parm: Path, origin, heading_deg: float) -> list[str]:
    """The documented bare-binary command line (docs/hil.md, ArduPlane SITL)."""
    ebee = REPO / "aircraft" / "ebee" / "ardupilot.parm"
    return [str(binary), "--model", "JSON:127.0.0.1", "-w", "--serial0", "tcp:0",
            "--defaults", f"{plane_parm},{ebee}",
            "--home", f"{origin.lat_deg:.6f},{origin.lon_deg:.6f},{origin.alt_m:g},{heading_deg:g}", "-I0"]


def log(text: str) -> None:
    print(f"hil_check [{time.strftime('%H:%M:%S')}]: {text}", file=sys.stderr, flush=True)


def arm_when_in_auto(url: str, deadline: float, alive) -> str:
    """Connect to SERIAL1, and once the vehicle is in AUTO and disarmed, send ARM every 5 s until it is armed.

    Returns what happened (for the report). `alive()` False stops waiting (the bridge ended)."""
    from pymavlink import mavutil

    conn = None
    while conn is None:
        try:
            conn = mavutil.mavlink_connection(url, source_system=250, source_component=191)
        except OSError:
            if time.monotonic() > deadline or not alive():
                return f"could not connect to {url}"
            time.sleep(1.0)
    try:
        last_try, tries, refusals = -1e9, 0, []
        while time.monotonic() < deadline and alive():
            msg = conn.recv_match(type=["HEARTBEAT", "COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "STATUSTEXT" and msg.text.startswith("Arm"):
                refusals.append(msg.text)
                log(f"vehicle says: {msg.text}")
            elif t == "COMMAND_ACK" and msg.command == 400:
                if msg.result == 0:
                    return f"armed after {tries} ARM command(s); refusals before: {refusals}"
            elif t == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                if msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED:
                    return f"armed (seen in HEARTBEAT) after {tries} ARM command(s); refusals before: {refusals}"
                if mavutil.mode_string_v10(msg) == "AUTO" and time.monotonic() - last_try >= 5.0:
                    last_try, tries = time.monotonic(), tries + 1
                    log(f"AUTO and disarmed: sending MAV_CMD_COMPONENT_ARM_DISARM (try {tries})")
                    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        return f"not armed: {tries} ARM command(s), refusals {refusals}"
    finally:
        conn.close()


def stop(proc: subprocess.Popen, name: str, grace_s: float) -> None:
    if proc.poll() is not None:
        return
    log(f"stopping {name} (SIGTERM)")
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        log(f"{name} still running after {grace_s:g} s: SIGKILL")
        proc.kill()
        proc.wait()


def bridge_command(firmware: str, args, out: Path) -> list[str]:
    """`cosim hil FIRMWARE SCENARIO --mission ...` as this check runs it."""
    return [sys.executable, "-m", "cosim", "hil", firmware, str(args.scenario), "--mission",
            "--set", f"budget.search_s={args.search_s:g}", "--duration", f"{args.duration:g}",
            "--out", str(out), *[a for s in args.set for a in ("--set", s)],
            *(["--speed", f"{args.speed:g}"] if args.speed else [])]


def start_bridge(cmd: list[str], out: Path, bridge_log) -> subprocess.Popen:
    """Start the bridge and wait until it listens for the autopilot (BadInput if it does not)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    log(f"starting the bridge: {' '.join(cmd)}")
    bridge = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=bridge_log, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL)
    t_wait = time.monotonic() + 60
    while "waiting for the autopilot" not in (out / "bridge.log").read_text():
        if bridge.poll() is not None or time.monotonic() > t_wait:
            stop(bridge, "the bridge", 10.0)
            raise BadInput(f"the bridge did not start (exit {bridge.poll()}): see {out / 'bridge.log'}")
        time.sleep(0.5)
    return bridge


def wait_flight(bridge: subprocess.Popen, firmware: subprocess.Popen, name: str, firmware_log: Path,
                wall_limit: float) -> None:
    """Until the bridge ends (its --duration), the firmware dies, or the wall-clock limit passes."""
    while bridge.poll() is None and time.monotonic() < wall_limit:
        if firmware.poll() is not None:
            log(f"{name} ended early (exit {firmware.returncode}): see {firmware_log}")
            return
        time.sleep(1.0)


def fly(args, scenario, binary: Path, plane_parm: Path, out: Path) -> str:
    """Run bridge + SITL + arming; return what the arming said. The run folder is `out`."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "sitl").mkdir(exist_ok=True)
    bridge_cmd = bridge_command("ardupilot", args, out)
    sitl_cmd = sitl_command(binary, plane_parm, scenario.area.origin, scenario.flight.start_heading_deg)
    (out / "hil_check_commands.txt").write_text(" ".join(bridge_cmd) + "\n" + " ".join(sitl_cmd) + "\n")
    bridge_log, sitl_log = (out / "bridge.log").open("w"), (out / "sitl" / "sitl.log").open("w")
    sitl = bridge = None
    try:
        bridge = start_bridge(bridge_cmd, out, bridge_log)
        log(f"starting SITL: {' '.join(sitl_cmd)}")
        # This process stays SITL's parent until the end: SITL exits when its parent does.
        sitl = subprocess.Popen(sitl_cmd, cwd=out / "sitl", stdout=sitl_log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        wall_limit = time.monotonic() + args.duration * 1.5 + 240
        arming = arm_when_in_auto(SERIAL1_URL, time.monotonic() + args.arm_timeout,
                                  lambda: bridge.poll() is None and sitl.poll() is None)
        log(arming)
        wait_flight(bridge, sitl, "SITL", out / "sitl" / "sitl.log", wall_limit)
        return arming
    finally:
        if sitl is not None:
            stop(sitl, "SITL", 10.0)
        if bridge is not None:
            stop(bridge, "the bridge", 30.0)  # SIGTERM: it writes summary.json first
        bridge_log.close()
        sitl_log.close()


# ----------------------------------------------------------------------------- PX4

def resolve_px4(path: str) -> tuple[Path, Path]:
    """(bin/px4, its etc data directory) of a PX4 checkout's build/px4_sitl_default, or BadInput."""
    build = Path(path).expanduser().resolve() / "build" / "px4_sitl_default"
    binary, etc = build / "bin" / "px4", build / "etc"
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise BadInput(f"no PX4 SITL binary at {binary} (build it in the checkout: make px4_sitl_default)")
    if not (etc / "init.d-posix" / "rcS").is_file():
        raise BadInput(f"no PX4 startup script at {etc / 'init.d-posix' / 'rcS'} (an incomplete px4_sitl_default build)")
    return binary, etc


def px4_command(binary: Path, etc: Path, rootfs: Path) -> list[str]:
    """bin/px4 as `make px4_sitl none` starts it (the build's etc as data path), in working directory
    `rootfs` (parameters, dataman, logs), without the pxh shell (-d): commands go through bin/px4-*."""
    return [str(binary), "-d", "-w", str(rootfs), str(etc)]


def read_px4_params(path: Path = PX4_PARAMS) -> list[tuple[str, str]]:
    """(name, value) of each row of a QGroundControl parameter file, as docs/hil.md's awk line reads it."""
    rows = []
    for line in Path(path).read_text().splitlines():
        cols = line.split("\t")
        if not line.startswith("#") and len(cols) == 5:
            rows.append((cols[2], cols[3]))
    return rows


def px4_client(binary: Path, module: str, *argv: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess:
    """bin/px4-MODULE ARGV...: a command to the running PX4 (instance 0), as pxh would run it
    (exit status -1 if PX4 does not answer within timeout_s)."""
    cmd = [str(binary.parent / f"px4-{module}"), *argv]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return subprocess.CompletedProcess(cmd, -1, "", f"no answer from PX4 within {timeout_s:g} s")


def wait_px4_started(proc: subprocess.Popen, log_path: Path, mark: int, timeout_s: float = 120.0) -> None:
    """Until PX4's startup script has run (its log past byte `mark` says so); BadInput if it ends first."""
    deadline = time.monotonic() + timeout_s
    while "Startup script returned successfully" not in log_path.read_text(errors="replace")[mark:]:
        if proc.poll() is not None:
            raise BadInput(f"PX4 ended during its start (exit {proc.returncode}; another PX4 instance 0 running?): "
                           f"see {log_path}")
        if time.monotonic() > deadline:
            raise BadInput(f"PX4 did not finish its startup script within {timeout_s:g} s: see {log_path}")
        time.sleep(0.5)


def load_px4_params(binary: Path, path: Path = PX4_PARAMS) -> list[str]:
    """`px4-param set NAME VALUE` for each row, then `px4-param save`; returns the failures."""
    failed = []
    for name, value in read_px4_params(path):
        r = px4_client(binary, "param", "set", name, value)
        if r.returncode != 0:
            failed.append(f"param set {name} {value}: exit {r.returncode} {(r.stdout + r.stderr).strip()[-200:]}")
    r = px4_client(binary, "param", "save")
    if r.returncode != 0:
        failed.append(f"param save: exit {r.returncode} {(r.stdout + r.stderr).strip()[-200:]}")
    return failed


def px4_params_kept(binary: Path, path: Path = PX4_PARAMS) -> list[str]:
    """After the restart: every row's value as `px4-param show -q NAME` prints it (plain `show` lists
    only parameters in use: not BAT1_CAPACITY with SIM_BAT_ENABLE 0); returns the mismatches."""
    wrong = []
    for name, value in read_px4_params(path):
        shown = px4_client(binary, "param", "show", "-q", name).stdout.split()
        try:
            ok = bool(shown) and math.isclose(float(shown[-1]), float(value), rel_tol=1e-4, abs_tol=1e-6)
        except ValueError:
            ok = False
        if not ok:
            wrong.append(f"{name}: {shown[-1] if shown else 'not shown'} (file {value})")
    return wrong


def stop_px4(proc: subprocess.Popen, binary: Path, grace_s: float = 20.0) -> None:
    """`px4-shutdown` (pxh's shutdown), then SIGTERM / SIGKILL if PX4 is still there."""
    if proc.poll() is not None:
        return
    log("stopping PX4 (px4-shutdown)")
    px4_client(binary, "shutdown", timeout_s=10.0)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        stop(proc, "PX4", 10.0)


def arm_px4_when_in_mission(binary: Path, url: str, deadline: float, alive, scan_started, px4_log: Path) -> str:
    """Listen to PX4's ground-station stream; once the mission flies its scan (`scan_started()`: its
    upload to this PX4 run is in) and PX4 is in AUTO.MISSION and disarmed, `px4-commander arm` every
    5 s until a HEARTBEAT says armed. Returns what happened, with PX4's refusals (its log's `Arming
    denied` lines: the client prints nothing). `alive()` False stops waiting."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(url, source_system=250, source_component=190)
    mark = px4_log.stat().st_size
    try:
        last_try, tries, answers = -1e9, 0, []
        while time.monotonic() < deadline and alive():
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            if msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED:
                denied = [ln.split("]", 1)[-1].strip() for ln in px4_log.read_text(errors="replace")[mark:].splitlines()
                          if "Arming denied" in ln]
                return (f"armed (seen in HEARTBEAT) after {tries} `commander arm`; refusals before: {denied}"
                        + (f"; client output {answers}" if answers else ""))
            if msg.custom_mode == PX4_AUTO_MISSION and scan_started() and time.monotonic() - last_try >= 5.0:
                last_try, tries = time.monotonic(), tries + 1
                log(f"AUTO.MISSION and disarmed: px4-commander arm (try {tries})")
                r = px4_client(binary, "commander", "arm")
                text = (r.stdout + r.stderr).strip()
                if r.returncode != 0 or text:
                    answers.append(f"exit {r.returncode}: {text[-300:]}")
                    log(f"px4-commander arm: exit {r.returncode} {text[-300:]}")
        return f"not armed: {tries} `commander arm`, answers {answers}"
    finally:
        conn.close()


def fly_px4(args, binary: Path, etc: Path, out: Path) -> dict:
    """Bridge, PX4, parameters, restart, arming, flight; returns what the steps said. The run folder is `out`."""
    out.mkdir(parents=True, exist_ok=True)
    rootfs = out / "px4"
    rootfs.mkdir(exist_ok=True)
    bridge_cmd = bridge_command("px4", args, out)
    px4_cmd = px4_command(binary, etc, rootfs)
    # PX4's timeouts are wall-clock: stretched by its own factor when the bridge paces the run at X.
    px4_env = {**PX4_ENV, **({"PX4_SIM_SPEED_FACTOR": f"{args.speed:g}"} if args.speed else {})}
    env = dict(os.environ, **px4_env)
    (out / "hil_check_commands.txt").write_text(
        " ".join(bridge_cmd) + "\n" + " ".join(f"{k}={v}" for k, v in px4_env.items()) + " " + " ".join(px4_cmd) + "\n")
    bridge_log, px4_log_path = (out / "bridge.log").open("w"), rootfs / "px4.log"
    px4_log = px4_log_path.open("w")
    bridge = px4 = None
    said: dict = {}

    def start_px4(what: str) -> subprocess.Popen:
        px4_log.flush()
        mark = px4_log_path.stat().st_size
        log(f"starting PX4 ({what}): {' '.join(px4_cmd)}")
        proc = subprocess.Popen(px4_cmd, cwd=rootfs, env=env, stdout=px4_log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        wait_px4_started(proc, px4_log_path, mark)
        return proc

    try:
        bridge = start_bridge(bridge_cmd, out, bridge_log)
        px4 = start_px4("airframe 1030's defaults")
        failed = load_px4_params(binary)
        said["params_loaded"] = f"{len(read_px4_params())} rows of {PX4_PARAMS.name}" + (
            f"; failed: {failed}" if failed else "")
        log(said["params_loaded"])
        stop_px4(px4, binary)
        bridge_log.flush()
        mark = (out / "bridge.log").stat().st_size
        px4 = start_px4("again, with the eBee parameters")
        wrong = px4_params_kept(binary)
        said["params_after_restart"] = "all kept" if not wrong else f"changed: {wrong}"
        log(f"parameters after the restart: {said['params_after_restart']}")
        wall_limit = time.monotonic() + args.duration * 1.5 + 240
        said["arming"] = arm_px4_when_in_mission(binary, PX4_GCS_URL, time.monotonic() + args.arm_timeout,
                                                 lambda: bridge.poll() is None and px4.poll() is None,
                                                 lambda: MISSION_FLYING in (out / "bridge.log").read_text()[mark:],
                                                 px4_log_path)
        log(said["arming"])
        wait_flight(bridge, px4, "PX4", px4_log_path, wall_limit)
        return said
    finally:
        if px4 is not None:
            stop_px4(px4, binary)
        if bridge is not None:
            stop(bridge, "the bridge", 30.0)  # SIGTERM: it writes summary.json first
        bridge_log.close()
        px4_log.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--ardupilot", metavar="CHECKOUT", help="ArduPilot checkout with build/sitl/bin/arduplane")
    g.add_argument("--arduplane", metavar="BINARY", help="the arduplane SITL binary itself")
    g.add_argument("--px4", metavar="CHECKOUT", help="PX4 checkout with build/px4_sitl_default (make px4_sitl_default)")
    g.add_argument("--analyse", metavar="RUN_FOLDER", help="only run the checks on a run folder already flown")
    p.add_argument("--plane-parm", help="ArduPilot's plane.parm (default: from the checkout)")
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario YAML (default paper-single)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="scenario override")
    p.add_argument("--search-s", type=float, default=240.0, help="search budget, s (default 240)")
    p.add_argument("--duration", type=float, default=480.0, help="simulated seconds to fly (default 480)")
    p.add_argument("--arm-timeout", type=float, default=240.0, help="wall seconds to get the aircraft armed")
    p.add_argument("--out", help="run folder (default runs/hil-check-<time>)")
    p.add_argument("--speed", type=float, default=None,
                   help="PX4 only: pace the bridge at X times real time (cosim hil --speed X) and run PX4 "
                        "with PX4_SIM_SPEED_FACTOR=X, as docs/hil.md pairs them (default: free-running)")
    args = p.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from cosim.errors import UserError
    from cosim.scenario import load_scenario

    try:
        if args.speed is not None and not (args.px4 and math.isfinite(args.speed) and args.speed > 0):
            raise BadInput(f"--speed {args.speed:g}: a factor > 0, with --px4 only (ArduPilot SITL paces "
                           "itself: its --speedup)")
        if not (args.search_s > 0 and args.duration > args.search_s):
            raise BadInput(f"--duration {args.duration:g} must be longer than --search-s {args.search_s:g} "
                           "(the return and the loiter fly after the search)")
        try:
            scenario = load_scenario(args.scenario, args.set + [f"budget.search_s={args.search_s:g}"])
        except (UserError, OSError) as exc:
            raise BadInput(str(exc)) from None
        out = Path(args.out) if args.out else REPO / "runs" / f"hil-check-{time.strftime('%Y%m%d-%H%M%S')}"
        firmware, steps = ("px4" if args.px4 else "ardupilot"), {}
        if args.analyse:
            out, steps = Path(args.analyse), {"arming": None}
            if not (out / "summary.json").is_file():
                raise BadInput(f"no summary.json in {out}")
            firmware = json.loads((out / "summary.json").read_text()).get("firmware", firmware)
        elif args.px4:
            binary, etc = resolve_px4(args.px4)
            steps = fly_px4(args, binary, etc, out)
        else:
            binary, parm = resolve_ardupilot(args)
            steps = {"arming": fly(args, scenario, binary, parm, out)}
    except BadInput as exc:
        print(f"hil_check: {exc}", file=sys.stderr)
        return 2
    checks = analyse(out, scenario.flight.loiter_radius_m, scenario.flight.alt_m)
    ok = all(c["pass"] for c in checks)
    print(json.dumps({"run": str(out), "firmware": firmware, **steps, "pass": ok, "checks": checks}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
