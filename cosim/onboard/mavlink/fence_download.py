"""Download the vehicle's geofence with the mission protocol (mission_type MAV_MISSION_TYPE_FENCE).

    MISSION_REQUEST_LIST(fence)  ->  MISSION_COUNT(fence, n)
    MISSION_REQUEST_INT(fence, i) -> MISSION_ITEM_INT(fence, i)     for i in 0..n-1
    MISSION_ACK(fence, ACCEPTED)                                    ends it (mavlink.io mission protocol)

A request without an answer is sent again every `retry_interval_s` of the link
clock, at most `max_tries` times per step; then the download ends with `error`.
`items` holds what arrived: (command, lat_deg, lon_deg, param1) per fence item, in
order. The link hands every fence-type MISSION_COUNT / MISSION_ITEM_INT here.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
MAX_FENCE_ITEMS = 200   # more than any fence we take (ArduPilot's default storage holds ~80 points)


class FenceDownload:
    """One download. mav: the link's pymavlink MAVLink (encodes as the link); send: the link's send."""

    def __init__(self, mav, send: Callable[[object], None], target: tuple[int, int], now_s: float,
                 retry_interval_s: float, max_tries: int):
        self._mav, self._send, self._target = mav, send, target
        self.retry_interval_s, self.max_tries = retry_interval_s, max_tries
        self.count: int | None = None
        self.items: list[tuple[int, float, float, float]] = []
        self.done = False
        self.error: str | None = None
        self._tries = 0
        self._t_sent_s = now_s
        self._ask(now_s)

    @property
    def ok(self) -> bool:
        return self.done and self.error is None

    def _ask(self, now_s: float) -> None:
        ts, tc = self._target
        if self.count is None:
            self._send(self._mav.mission_request_list_encode(ts, tc, FENCE))
        else:
            self._send(self._mav.mission_request_int_encode(ts, tc, len(self.items), FENCE))
        self._tries += 1
        self._t_sent_s = now_s

    def on_message(self, msg, now_s: float) -> None:
        """A MISSION_COUNT or MISSION_ITEM_INT of mission_type FENCE from the vehicle."""
        if self.done:
            return
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and self.count is None:
            if msg.count > MAX_FENCE_ITEMS:
                self._end(f"the vehicle's fence has {msg.count} items, more than the {MAX_FENCE_ITEMS} we take")
                return
            self.count = msg.count
            self._tries = 0
            if self.count == 0:
                self._finish()
            else:
                self._ask(now_s)
        elif kind == "MISSION_ITEM_INT" and self.count is not None and msg.seq == len(self.items):
            self.items.append((msg.command, msg.x * 1e-7, msg.y * 1e-7, float(msg.param1)))
            self._tries = 0
            if len(self.items) == self.count:
                self._finish()
            else:
                self._ask(now_s)

    def service(self, now_s: float) -> None:
        """Re-ask a step the vehicle has not answered; give up after max_tries."""
        if self.done or now_s - self._t_sent_s < self.retry_interval_s:
            return
        if self._tries >= self.max_tries:
            step = "MISSION_COUNT" if self.count is None else f"fence item {len(self.items)}"
            self._end(f"fence download: no {step} after {self._tries} tries: timed out")
            return
        self._ask(now_s)

    def _finish(self) -> None:
        ts, tc = self._target
        self._send(self._mav.mission_ack_encode(ts, tc, mavlink2.MAV_MISSION_ACCEPTED, FENCE))
        self.done = True

    def _end(self, error: str) -> None:
        self.error = error
        self.done = True
