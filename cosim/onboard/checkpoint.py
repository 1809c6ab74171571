"""A mission's own memory in its run folder, so a restarted process carries on.

`mission_state.json` (written whole, atomically, at every phase change and planner
decision) holds what the logs do not: the phase, the scan's mission items, when the
mission and the search budget started, the decisions so far. The logs hold the rest:
`track.csv` (the positions the planner saw), `packets.csv` (every frame, placed or
flagged) and `estimates.csv`. `restore(mission, out_dir)` replays them, in time order,
into a freshly built mission, whose logs then carry on the same files (append).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from cosim.errors import UserError
from cosim.onboard.locate.planner import Estimate

STATE_FILE = "mission_state.json"
STATE_VERSION = 1
FLYING = ("scan", "search", "return", "failsafe")


def save_state(out_dir: Path, state: dict) -> None:
    path = Path(out_dir) / STATE_FILE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"version": STATE_VERSION, **state}, indent=1) + "\n")
    os.replace(tmp, path)  # a kill leaves the old state or the new one, never half of one


def load_state(out_dir: Path) -> dict:
    path = Path(out_dir) / STATE_FILE
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"--resume {out_dir}: no {STATE_FILE} there (not the run folder of a mission)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise UserError(f"--resume {out_dir}: {STATE_FILE} cannot be read ({exc})") from None
    if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
        raise UserError(f"--resume {out_dir}: {STATE_FILE} is not a mission state of version {STATE_VERSION}")
    return state


def read_rows(path: Path) -> list[dict]:
    """A CSV log's rows as dicts; a last row cut short by a kill is left out."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        text = fh.read()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.DictReader(text.splitlines()))
    return [r for r in rows if None not in r and None not in r.values()]


def _f(text: str) -> float | None:
    return float(text) if text not in ("", None) else None


def restore(mission, out_dir: Path) -> dict:
    """Bring a new Mission to where the one that wrote `out_dir` was; returns the saved state."""
    out_dir = Path(out_dir)
    state = load_state(out_dir)
    m, p = mission, mission.planner
    t_end = state.get("t_end_search_s")
    t_start = state.get("t_start_s")
    events = []
    for r in read_rows(out_dir / "track.csv"):
        if r["phase"] in FLYING:
            events.append((float(r["t_s"]), 0, r))
    for r in read_rows(out_dir / "packets.csv"):
        events.append((float(r["t_s"]), 1, r))
    events.sort(key=lambda e: (e[0], e[1]))
    if state.get("t_budget0_s") is not None:
        p.start_budget(state["t_budget0_s"])
    for t, kind, r in events:
        if kind == 0:
            p.on_position(t, float(r["east_m"]), float(r["north_m"]), float(r["up_m"]))
            continue
        e, n, up = _f(r["east_m"]), _f(r["north_m"]), _f(r["up_m"])
        mac = r["mac"]
        if e is None:
            m.frames_flagged["restored"] = m.frames_flagged.get("restored", 0) + 1
            continue
        if t_start is not None and t >= t_start and (t_end is None or t <= t_end):
            p.on_measurement(t, mac, float(r["rssi_dbm"]), e, n, up)
        m.frames_kept[mac] = m.frames_kept.get(mac, 0) + 1
        m.placed_frames.setdefault(mac, []).append((t, e, n, up))
    if state.get("planner_phase") in ("search", "done"):
        p.notify_scan_done(t_end if t_end is not None else 0.0)
    last = {}
    for r in read_rows(out_dir / "estimates.csv"):
        t = float(r["t_s"])
        m.estimate_history.append((t, r["mac"], float(r["east_m"]), float(r["north_m"])))
        if r["converged"] == "1" and r["mac"] not in m.first_fix_t_s:
            m.first_fix_t_s[r["mac"]] = t
        last[r["mac"]] = r
    for mac, r in last.items():  # the estimate stands until the next decision makes a new one
        if mac not in p.estimates:
            p.estimates[mac] = Estimate(float(r["t_s"]), float(r["east_m"]), float(r["north_m"]),
                                        int(r["n_measurements"]), r["converged"] == "1")
            m._last_est[mac] = None
    return state
