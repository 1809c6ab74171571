"""The link's requests in flight: `PendingCommand`, `PendingMission`, `PendingParam`,
and the link side of the mission-upload protocol (`MissionUpload`).

Split from link.py so that `Link` reads as the connection (parse, heartbeats,
dispatch, the commands it offers) while the bookkeeping of what still awaits
an answer lives here. Every request follows one rule (`_Retrying`): sent at
once, re-sent every `retry_interval_s` on the link's clock until answered,
given up with `.error` = "... timed out" after `max_tries` sends. `Link`
drives them: it sends, feeds in the answers and calls the re-sends when due.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


class _Retrying:
    """Shared re-send bookkeeping for commands, missions and parameters."""

    what = "request"

    def __init__(self, max_tries: int, retry_interval_s: float):
        self.max_tries = max_tries
        self.retry_interval_s = retry_interval_s
        self.tries = 0
        self.done = False
        self.error: str | None = None
        self.t_last_sent_s = -math.inf
        self.t_done_s: float | None = None

    def _finish(self, t_s: float, error: str | None = None) -> None:
        if not self.done:
            self.done = True
            self.error = error
            self.t_done_s = t_s

    def _due(self, now_s: float) -> bool:
        return not self.done and now_s - self.t_last_sent_s >= self.retry_interval_s

    def _timed_out(self) -> bool:
        return self.tries >= self.max_tries


class PendingCommand(_Retrying):
    """A COMMAND_LONG / COMMAND_INT awaiting its COMMAND_ACK.

    `.done` once answered or given up; `.result` the MAV_RESULT (None if no ACK
    came); `.accepted` True only for MAV_RESULT_ACCEPTED; `.error` a sentence
    when not accepted (the result's name, or 'timed out').
    """

    def __init__(self, command: int, build: Callable[[int], object], max_tries: int, retry_interval_s: float):
        super().__init__(max_tries, retry_interval_s)
        self.command = command
        self.name = command_name(command)
        self._build = build  # confirmation number -> message
        self.result: int | None = None

    @property
    def accepted(self) -> bool:
        return self.result == mavlink2.MAV_RESULT_ACCEPTED

    def __repr__(self):
        state = "pending" if not self.done else (self.error or "accepted")
        return f"PendingCommand({self.name}, tries={self.tries}, {state})"


def mission_result_name(result: int) -> str:
    """MAV_MISSION_RESULT number -> its name, e.g. 4 -> 'MAV_MISSION_NO_SPACE'."""
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


class PendingMission(_Retrying):
    """A mission upload (MISSION_COUNT -> MISSION_REQUEST_INT* -> MISSION_ITEM_INT* -> MISSION_ACK).

    When `.done`, `.outcome` says how it ended, so a caller can tell a refusal it may
    retry from one it may not:
      'accepted'   every item asked for and MISSION_ACK ACCEPTED
      'refused'    the vehicle answered MISSION_ACK with an error: `.result` is the
                   MAV_MISSION_RESULT; `.no_space` for MAV_MISSION_NO_SPACE (ArduPlane
                   answers it while its mission storage is not set up yet, at boot)
      'timed_out'  no answer after `max_tries` sends
      'superseded' a newer upload replaced it
    """

    def __init__(self, items: list, build_count: Callable[[], object], max_tries: int, retry_interval_s: float,
                 label: str = "mission upload"):
        super().__init__(max_tries, retry_interval_s)
        self.label = label            # what its errors call it ('mission clear': no items, MISSION_CLEAR_ALL)
        self.items = items            # MISSION_ITEM_INT messages, seq order
        self.count = len(items)
        self._build_count = build_count  # -> the MISSION_COUNT message
        self.result: int | None = None  # MAV_MISSION_RESULT of the MISSION_ACK, None before / without one
        self.outcome: str | None = None  # see the class docstring
        self.last_sent_seq: int | None = None  # None: the count is what we last sent
        self.max_seq_requested = -1

    @property
    def accepted(self) -> bool:
        return self.done and self.error is None

    @property
    def refused(self) -> bool:
        """The vehicle answered, and not with ACCEPTED for the whole mission."""
        return self.outcome == "refused"

    @property
    def no_space(self) -> bool:
        """Refused with MAV_MISSION_NO_SPACE (worth retrying while the vehicle boots)."""
        return self.refused and self.result == mavlink2.MAV_MISSION_NO_SPACE

    def _end(self, t_s: float, outcome: str, error: str | None = None) -> None:
        if not self.done:
            self.outcome = outcome
        self._finish(t_s, error)

    def __repr__(self):
        state = "pending" if not self.done else (self.error or "accepted")
        return f"PendingMission({self.count} items, {state})"


class PendingParam(_Retrying):
    """A PARAM_REQUEST_READ or PARAM_SET awaiting the PARAM_VALUE that answers it."""

    def __init__(self, name: str, build: Callable[[], object], requested: float | None,
                 max_tries: int, retry_interval_s: float):
        super().__init__(max_tries, retry_interval_s)
        self.name = name
        self._build = build
        self.requested = requested
        self.value: float | None = None

    @property
    def accepted(self) -> bool:
        return self.done and self.error is None

    def _matches(self, value: float) -> bool:
        # PARAM_VALUE carries a float32: compare at that precision.
        return self.requested is None or abs(value - self.requested) <= 1e-6 * max(1.0, abs(self.requested))

    def __repr__(self):
        return f"PendingParam({self.name}, value={self.value}, error={self.error})"


class MissionUpload:
    """The link side of the mission-upload protocol, one upload at a time.

    MISSION_COUNT is re-sent until the vehicle asks for an item; then each
    MISSION_ITEM_INT it asks for is sent (and re-sent until it asks for the
    next: each request is progress, so it starts the retry budget again);
    MISSION_ACK ends the upload. `t_s` arguments are the vehicle's time (what
    `_finish` stamps), `now_s` the link's clock (what the re-sends run on).
    """

    def __init__(self, send: Callable[[object], None]):
        self._send = send
        self.mission: PendingMission | None = None  # the upload in flight

    def start(self, mission: PendingMission, now_s: float, t_s: float) -> None:
        """Begin uploading `mission`; it supersedes one still running."""
        if self.mission is not None:
            self.mission._end(t_s, "superseded", f"{self.mission.label} superseded by a newer one")
        self.mission = mission
        self._send_step(mission, now_s)

    def _send_step(self, mission: PendingMission, now_s: float) -> None:
        if mission.last_sent_seq is None:
            self._send(mission._build_count())
        else:
            self._send(mission.items[mission.last_sent_seq])
        mission.tries += 1
        mission.t_last_sent_s = now_s

    def on_request(self, seq: int, now_s: float) -> None:
        """MISSION_REQUEST_INT / MISSION_REQUEST for item `seq`."""
        mission = self.mission
        if mission is None or not 0 <= seq < mission.count:
            return
        mission.last_sent_seq = seq
        mission.max_seq_requested = max(mission.max_seq_requested, seq)
        mission.tries = 0  # progress: the retry budget starts again
        self._send_step(mission, now_s)

    def on_ack(self, result: int, t_s: float) -> None:
        """MISSION_ACK with MAV_MISSION_RESULT `result`."""
        mission = self.mission
        if mission is None:
            return
        mission.result = result
        self.mission = None
        if result == mavlink2.MAV_MISSION_ACCEPTED and mission.max_seq_requested == mission.count - 1:
            mission._end(t_s, "accepted")
        elif result == mavlink2.MAV_MISSION_ACCEPTED:
            mission._end(t_s, "refused", f"{mission.label}: vehicle acknowledged after asking for "
                                         f"{mission.max_seq_requested + 1} of {mission.count} items")
        else:
            mission._end(t_s, "refused", f"{mission.label} refused: {mission_result_name(result)}")

    def service(self, now_s: float, t_s: float) -> None:
        """Re-send the last step when due; give up after `max_tries` sends without progress."""
        mission = self.mission
        if mission is not None and mission._due(now_s):
            if mission._timed_out():
                mission._end(t_s, "timed_out", f"{mission.label}: no answer after {mission.tries} tries: timed out")
                self.mission = None
            else:
                self._send_step(mission, now_s)
