"""Whether the aircraft's reported position can place a frame, and whether a frame is real.

A frame is placed where the position filter says the drone was at the frame's
time. That position is not to be trusted (the frame is kept in packets.csv with
its position left empty, and not given to the locator) when:
- no_fix_near: no position report within MAX_FIX_GAP_S before the frame (the link
  was down: the filter would extrapolate a circling aircraft in a straight line);
- gps_lost / gps_degraded: the receiver reported no 3-D fix (GPS_RAW_INT fix_type
  < 3: the autopilot dead-reckons), or a horizontal accuracy worse than
  MAX_H_ACC_M (a glitch), at the last report at or before the frame, or in any
  report of the GPS_DOUBT_S after it already received;
- position_jump: the reported position jumped more than JUMP_M (plus 5 m/s of
  manoeuvre per second between reports) from where the last report was heading
  (a GPS glitch the autopilot's EKF followed): from that jump to the jump back, or
  for GLITCH_MAX_S when none comes, and GPS_DOUBT_S either side; a jump within
  RECOVERY_S of a bad GPS report is the estimate snapping back, doubted only there.

`frame_problem` refuses frames no receiver hears: a broken address, an RSSI
outside what a radio reports, a time that is not a number or far from now.
"""

from __future__ import annotations

import bisect
import math
import re

from cosim.frames import Frame

MAX_FIX_GAP_S = 1.0
MAX_H_ACC_M = 10.0
GPS_DOUBT_S = 1.5
JUMP_M = 20.0
GLITCH_MAX_S = 120.0
RECOVERY_S = 3.0  # a jump this soon after a lost or degraded GPS report is the fix coming back
RSSI_RANGE_DBM = (-120, 0)
FRAME_PAST_S = 3600.0
FRAME_FUTURE_S = 5.0
_MAC_RE = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")


def frame_problem(f: Frame, t_now_s: float) -> str | None:
    """Why `f` cannot be a frame heard by the sniffer (None: it can)."""
    if not isinstance(f.mac, str) or not _MAC_RE.match(f.mac):
        return "bad_mac"
    if not isinstance(f.t_s, (int, float)) or not math.isfinite(f.t_s):
        return "bad_time"
    if not t_now_s - FRAME_PAST_S <= f.t_s <= t_now_s + FRAME_FUTURE_S:
        return "time_out_of_range"
    if not isinstance(f.rssi_dbm, (int, float)) or not RSSI_RANGE_DBM[0] <= f.rssi_dbm <= RSSI_RANGE_DBM[1]:
        return "bad_rssi"
    return None


class PositionTrust:
    """GPS health and position continuity over time, from the vehicle's telemetry."""

    def __init__(self):
        self._fix_t: list[float] = []  # position report times (increasing)
        self._gps_t: list[float] = []  # GPS_RAW_INT times
        self._gps_problem: list[str | None] = []  # and what was wrong with each
        self._doubt: list[tuple[float, str]] = []  # (t, reason) of bad GPS reports and jumps
        self._last: tuple | None = None
        self._glitches: list[list] = []  # [t_jump, t_jump_back or None]

    def on_position(self, t_s: float, east_m: float, north_m: float, ve_mps: float, vn_mps: float) -> None:
        """A position report (ENU m, velocity m/s): a jump from where the last one was heading is doubted."""
        if self._fix_t and t_s <= self._fix_t[-1]:
            return
        last = self._last
        dt = None if last is None else t_s - last[0]
        # Only between reports close in time: after a gap (the link was down) nothing is expected.
        if dt is not None and dt <= MAX_FIX_GAP_S and math.hypot(
                east_m - last[1] - last[3] * dt, north_m - last[2] - last[4] * dt) > JUMP_M + 5.0 * dt:
            self._doubt.append((t_s, "position_jump"))
            bad = [t for t, p in zip(self._gps_t[-3:], self._gps_problem[-3:]) if p is not None]
            if bad and t_s - bad[-1] <= RECOVERY_S:
                pass  # the estimate snapping back onto the GPS after a loss: not a glitch
            elif self._glitches and self._glitches[-1][1] is None and t_s - self._glitches[-1][0] <= GLITCH_MAX_S:
                self._glitches[-1][1] = t_s  # the jump back closes the glitch
            else:
                self._glitches.append([t_s, None])  # a jump opens one (taken as true after GLITCH_MAX_S)
        self._last = (t_s, east_m, north_m, ve_mps, vn_mps)
        self._fix_t.append(t_s)

    def on_gps(self, t_s: float, fix_type: int, h_acc_m: float | None) -> None:
        problem = "gps_lost" if fix_type < 3 else (
            "gps_degraded" if h_acc_m is not None and h_acc_m > MAX_H_ACC_M else None)
        if self._gps_t and t_s <= self._gps_t[-1]:
            return
        self._gps_t.append(t_s)
        self._gps_problem.append(problem)
        if problem is not None:
            self._doubt.append((t_s, problem))

    def problem_at(self, t_s: float) -> str | None:
        """Why the position at t_s is not to be trusted (None: it is)."""
        k = bisect.bisect_right(self._fix_t, t_s)
        if k == 0 or t_s - self._fix_t[k - 1] > MAX_FIX_GAP_S:
            return "no_fix_near" if k > 0 else "no_position_yet"
        g = bisect.bisect_right(self._gps_t, t_s)
        if g > 0 and self._gps_problem[g - 1] is not None:
            return self._gps_problem[g - 1]
        for t0, t1 in reversed(self._glitches):
            end = t0 + GLITCH_MAX_S if t1 is None else t1
            if t0 - GPS_DOUBT_S <= t_s <= end + GPS_DOUBT_S:
                return "position_jump"
            if end < t_s:
                break
        for t, why in reversed(self._doubt):
            if t < t_s - GPS_DOUBT_S:
                break
            if t <= t_s + GPS_DOUBT_S:
                return why
        return None
