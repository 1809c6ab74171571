"""The link down and back: how long to wait, when to try to reconnect, when to give up.

Once the aircraft flies its mission, a silent link (no vehicle HEARTBEAT for the
mission's `link_timeout_s`) no longer ends it: the aircraft keeps flying what it
was told (or its own failsafe), so the mission waits, with the sniffer still
listening, and carries on where it was when the vehicle is heard again. Where the
transport can be opened again (`reconnect`, e.g. a TCP link the peer dropped) it is
tried after RECONNECT_FIRST_S, then at doubling intervals up to RECONNECT_MAX_S, on
the link's clock. The wait ends as link_lost after `give_up_s` of silence.
"""

from __future__ import annotations

from collections.abc import Callable

RECONNECT_FIRST_S = 1.0
RECONNECT_MAX_S = 30.0
LINK_GIVE_UP_S = 900.0  # an ArduPlane in RTL is home and loitering long before this


class LinkWatch:
    """Says when the link went down, each reconnect try, and when it came back."""

    def __init__(self, report: Callable[[str], None], reconnect: Callable[[], None] | None = None,
                 give_up_s: float = LINK_GIVE_UP_S):
        self.report = report
        self.reconnect = reconnect
        self.give_up_s = give_up_s
        self.down_since_s: float | None = None  # link clock
        self.outages: list[tuple[float, float]] = []  # (vehicle time it went down, seconds down)
        self.reconnects = 0
        self._t_vehicle_down_s = 0.0
        self._next_try_s = 0.0
        self._backoff_s = RECONNECT_FIRST_S

    @property
    def down(self) -> bool:
        return self.down_since_s is not None

    def went_down(self, now_s: float, silent_s: float, t_vehicle_s: float, phase: str) -> None:
        self.down_since_s = now_s - silent_s
        self._t_vehicle_down_s = t_vehicle_s
        self._backoff_s = RECONNECT_FIRST_S
        self._next_try_s = now_s + self._backoff_s
        self.report(f"link lost in phase {phase}: no HEARTBEAT from the vehicle for {silent_s:.0f} s; the aircraft "
                    f"flies on by itself - waiting for the link (up to {self.give_up_s:g} s), the sniffer listening")

    def waiting(self, now_s: float) -> bool:
        """While down: False once it is time to give up; tries a reconnect when one is due."""
        if now_s - self.down_since_s > self.give_up_s:
            return False
        if self.reconnect is not None and now_s >= self._next_try_s:
            self.reconnects += 1
            self._backoff_s = min(RECONNECT_MAX_S, 2.0 * self._backoff_s)
            self._next_try_s = now_s + self._backoff_s
            try:
                self.reconnect()
                self.report(f"link: reconnected the transport (try {self.reconnects}); waiting for the vehicle")
            except Exception as exc:  # a real link's open failed: try again later
                self.report(f"link: reconnect try {self.reconnects} failed ({exc}); next in {self._backoff_s:g} s")
        return True

    def came_back(self, now_s: float) -> float:
        """The vehicle is heard again: the outage's length (s, link clock)."""
        down_s = now_s - self.down_since_s
        self.outages.append((round(self._t_vehicle_down_s, 3), round(down_s, 3)))
        self.down_since_s = None
        self.report(f"link back after {down_s:.1f} s: carrying on")
        return down_s
