"""Pacing (`cosim hil --speed X`): simulated time advances at most X times the wall clock.

Lock-step runs as fast as the autopilot answers: 5-7x real time with PX4 SITL.
The autopilot then measures in its own (simulated) clock the silences of peers
that live on the wall clock - a ground station's or the mission computer's 1 Hz
heartbeat reaches PX4 every 5-7 s of its time, against COM_OBC_LOSS_T 5 s and
COM_DL_LOSS_T 10 s. Holding each frame until the wall clock allows it keeps
those peers in step. Pacing only delays frames: what they carry is the same at
any speed. The bridge is the simulation side, so it may read the wall clock.

The pace is kept from an anchor (wall time, simulated time) taken at the first
frame: a frame at simulated time t goes out no earlier than
wall0 + (t - sim0) / X, so no drift accumulates over a long run. A bridge that
falls behind (a slow autopilot, a stalled machine) by more than MAX_LAG_S is
re-anchored where it is instead of catching up in a burst; either way the
simulated time since the start never exceeds X times the wall time since the
start (plus one MIN_SLEEP_S).
"""

from __future__ import annotations

import math
import time

MIN_SLEEP_S = 0.001  # sleep only once this far ahead: fewer, longer sleeps than one per frame
MAX_LAG_S = 0.25  # behind the pace by more than this: re-anchor rather than run free to catch up


def check_speed(speed: float | None) -> float | None:
    """None (free-running) or a finite speed > 0; ValueError otherwise."""
    if speed is None:
        return None
    speed = float(speed)
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be a positive finite number, got {speed!r}")
    return speed


class Pacer:
    """Holds frames so that simulated time runs at most `speed` x wall time (None: free-running).

    clock / sleep: the wall clock and a sleep in seconds (injectable for tests).
    """

    def __init__(self, speed: float | None = None, clock=time.monotonic, sleep=time.sleep):
        self.speed = check_speed(speed)
        self.clock, self.sleep = clock, sleep
        self._anchor: tuple[float, float] | None = None  # (wall s, simulated s)
        self.slept_s = 0.0  # wall time spent holding frames
        self.reanchored = 0  # times the bridge fell behind by more than MAX_LAG_S

    def reset(self) -> None:
        """The simulated clock restarted (a new autopilot): take a new anchor at the next frame."""
        self._anchor = None

    def pace(self, t_s: float) -> None:
        """Return once the frame at simulated time t_s may go out."""
        if self.speed is None:
            return
        now = self.clock()
        if self._anchor is None:
            self._anchor = (now, t_s)
            return
        wall0, sim0 = self._anchor
        ahead_s = wall0 + (t_s - sim0) / self.speed - now  # > 0: the frame is early
        if ahead_s > MIN_SLEEP_S:
            self.sleep(ahead_s)
            self.slept_s += ahead_s
        elif ahead_s < -MAX_LAG_S:
            self._anchor = (now, t_s)
            self.reanchored += 1
