"""The simulated ArduPlane's side of the MAVLink mission protocol (`MissionProtocol`).

Split from endpoint.py: the upload / download state machine, the
guided-point items and MISSION_ITEM_REACHED are one protocol with their own
state (the installed items, the upload in progress), while `MavlinkVehicle`
keeps the streams, the commands and the tick and hands every MISSION_*
message here. As there, ArduPlane (GCS_MAVLink/MissionItemProtocol*.cpp,
ArduPlane/GCS_Mavlink.cpp) is the reference for every rule:

- Upload: MISSION_COUNT, then MISSION_REQUEST_INT for each item in order
  (a stalled one re-requested every MISSION_RETRY_S, cancelled after
  MISSION_MAX_RETRIES), MISSION_ACK once all are in. Item 0 is home and is
  not flown; only NAV_WAYPOINT items are taken.
- Download (MISSION_REQUEST_LIST / MISSION_REQUEST_INT), MISSION_CLEAR_ALL.
- The fence (mission_type MAV_MISSION_TYPE_FENCE) the same way both ways: items
  from seq 0 (no home), only the fence commands of fence.py; an upload that does
  not make a fence (a polygon short of vertices) is MAV_MISSION_INVALID and the
  fence in force stays. `on_fence(items)` installs it (raising UserError refuses).
- MISSION_ITEM_INT with current=2 (guided point; GUIDED mode only) and
  current=3 (altitude change).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError
from cosim.sim.mavlink.fence import FENCE_COMMANDS

_MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
_FENCE = mavlink2.MAV_MISSION_TYPE_FENCE

MISSION_RETRY_S = 1.0       # re-request a stalled mission item after this long
MISSION_MAX_RETRIES = 5
# The most items an upload may announce: our bound (ArduPlane's depends on its storage), so a
# MISSION_COUNT of 65535 from anyone on the link cannot make us hold 65535 items. Answered
# MAV_MISSION_NO_SPACE, as ArduPlane answers a mission too big for it.
MISSION_MAX_ITEMS = 1000


class MissionProtocol:
    """Mission items and uploads of one MavlinkVehicle. See the module docstring.

    mav:           the vehicle's pymavlink MAVLink object (encodes and sends as sysid 1, compid 1)
    autopilot:     the Autopilot the missions are installed in
    origin:        GeoOrigin of the local frame
    up_from_frame: (MAV_FRAME, z) -> ENU up m, or None for "the current altitude"
    current_up_m:  () -> the aircraft's ENU up now
    send_current:  () -> send MISSION_CURRENT (MISSION_SET_CURRENT's answer)
    """

    def __init__(self, mav, autopilot, origin, *, up_from_frame: Callable[[int, float], float | None],
                 current_up_m: Callable[[], float], send_current: Callable[[], object]):
        self._mav = mav
        self._send = mav.send
        self.autopilot = autopilot
        self.origin = origin
        self._up_from_frame = up_from_frame
        self._current_up_m = current_up_m
        self._send_current = send_current
        self.items: list[tuple] = []   # (command, frame, lat_e7, lon_e7, z, p1..p4) incl. home at 0
        self.fence_items: list[tuple] = []   # the same, from seq 0
        self.on_fence: Callable[[list[tuple]], object] | None = None
        self._upload: dict | None = None
        self._last_upload: tuple | None = None   # (src, count, MAV_MISSION_RESULT, mission_type) of the last finished upload
        self._last_mission_index = autopilot.mission_index
        self._last_mission_done = autopilot.mission_done

    def tick(self, t_s: float) -> None:
        """Report the waypoints reached since the last tick, then re-request a stalled upload."""
        ap = self.autopilot
        index, done = ap.mission_index, ap.mission_done
        if index != self._last_mission_index or done != self._last_mission_done:
            # MISSION_ITEM_REACHED carries the reached item's seq (home is seq 0); the
            # last waypoint is "reached" when the mission completes (index stays put).
            if self.items and int(ap.mode) == 10:
                if index > self._last_mission_index:
                    for seq in range(self._last_mission_index + 1, index + 1):
                        self._send(self._mav.mission_item_reached_encode(seq))
                if done and not self._last_mission_done:
                    self._send(self._mav.mission_item_reached_encode(index + 1))
            self._last_mission_index, self._last_mission_done = index, done
        self._service_upload(t_s)

    def handle(self, kind: str, msg, src, t_s: float) -> None:
        """One MISSION_* message from `src` (sysid, compid)."""
        try:
            self._mission_message(kind, msg, src, t_s)
        except (ValueError, OverflowError):      # NaN coordinates and the like
            self._mission_ack(src, mavlink2.MAV_MISSION_INVALID)

    def _item_to_enu(self, frame: int, lat_e7: int, lon_e7: int, z: float) -> tuple[float, float, float]:
        up = self._up_from_frame(frame, z)
        if up is None:
            up = self._current_up_m()
        e, n, _ = self.origin.to_enu(lat_e7 * 1e-7, lon_e7 * 1e-7, self.origin.alt_m)
        return e, n, up

    def _mission_ack(self, src, result: int, mission_type: int = 0) -> None:
        self._send(self._mav.mission_ack_encode(src[0], src[1], result, mission_type))

    def _request(self, src, seq: int, mission_type: int) -> None:
        self._send(self._mav.mission_request_int_encode(src[0], src[1], seq, mission_type))

    def _stored(self, mission_type: int) -> list[tuple]:
        return self.fence_items if mission_type == _FENCE else self.items

    def set_fence(self, items: list[tuple]) -> int:
        """Install fence items -> MAV_MISSION_RESULT (refused: the fence in force stays)."""
        if any(item[0] not in FENCE_COMMANDS for item in items):
            return mavlink2.MAV_MISSION_UNSUPPORTED
        try:
            if self.on_fence is not None:
                self.on_fence(list(items))
        except UserError:
            return mavlink2.MAV_MISSION_INVALID
        self.fence_items = list(items)
        return mavlink2.MAV_MISSION_ACCEPTED

    def _mission_message(self, kind: str, msg, src, t_s: float) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if kind == "MISSION_COUNT":
            if mission_type not in (_MISSION, _FENCE):
                self._mission_ack(src, mavlink2.MAV_MISSION_UNSUPPORTED, mission_type)
            elif msg.count > MISSION_MAX_ITEMS:
                self._mission_ack(src, mavlink2.MAV_MISSION_NO_SPACE, mission_type)
            elif msg.count == 0:
                result = mavlink2.MAV_MISSION_ACCEPTED
                if mission_type == _FENCE:
                    result = self.set_fence([])
                else:
                    self.items = []
                self._mission_ack(src, result, mission_type)
            else:
                self._last_upload = None
                self._upload = {"src": src, "count": msg.count, "items": [], "t_s": t_s, "retries": 0,
                                "type": mission_type}
                self._request(src, 0, mission_type)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if kind == "MISSION_ITEM_INT":
                lat_e7, lon_e7 = msg.x, msg.y
            else:
                lat_e7, lon_e7 = deg_e7(msg.x), deg_e7(msg.y)
            if not latlon_ok(lat_e7, lon_e7):   # ArduPilot: MAV_MISSION_INVALID_PARAM5_X / PARAM6_Y
                bad_lat = not -900_000_000 <= lat_e7 <= 900_000_000
                self._mission_ack(src, mavlink2.MAV_MISSION_INVALID_PARAM5_X if bad_lat
                                  else mavlink2.MAV_MISSION_INVALID_PARAM6_Y)
                return
            if msg.current in (2, 3) and getattr(msg, "mission_type", 0) == _MISSION:
                self._guided_item(msg, lat_e7, lon_e7, src)
                return
            self._upload_item(msg, lat_e7, lon_e7, src, t_s)
        elif kind == "MISSION_REQUEST_LIST":
            count = len(self._stored(mission_type)) if mission_type in (_MISSION, _FENCE) else 0
            self._send(self._mav.mission_count_encode(src[0], src[1], count, mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            stored = self._stored(mission_type)
            if not 0 <= msg.seq < len(stored):
                self._mission_ack(src, mavlink2.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            cmd, frame, lat_e7, lon_e7, z, p1, p2, p3, p4 = stored[msg.seq]
            current = 1 if mission_type == _MISSION and msg.seq == self.autopilot.mission_index + 1 else 0
            self._send(self._mav.mission_item_int_encode(src[0], src[1], msg.seq, frame, cmd, current, 1,
                                                         p1, p2, p3, p4, lat_e7, lon_e7, z, mission_type))
        elif kind == "MISSION_CLEAR_ALL":
            result = mavlink2.MAV_MISSION_ACCEPTED
            if mission_type in (_FENCE, mavlink2.MAV_MISSION_TYPE_ALL):
                result = self.set_fence([])
            if mission_type in (_MISSION, mavlink2.MAV_MISSION_TYPE_ALL):
                self.items = []
            self._mission_ack(src, result, mission_type)
        elif kind == "MISSION_SET_CURRENT":
            self._send_current()

    def _guided_item(self, msg, lat_e7: int, lon_e7: int, src) -> None:
        # ArduPlane handle_guided_request: only while GUIDED; current=3 changes only the altitude.
        ap = self.autopilot
        if int(ap.mode) != 15:
            self._mission_ack(src, mavlink2.MAV_MISSION_ERROR)
            return
        try:
            e, n, up = self._item_to_enu(msg.frame, lat_e7, lon_e7, msg.z)
            if msg.current == 3:
                ap.set_target_altitude(up)
            else:
                loiter = ap.params["WP_LOITER_RAD"]
                ap.guided((e, n), abs(loiter), clockwise=loiter >= 0, up_m=up)
        except (ValueError, UserError):
            self._mission_ack(src, mavlink2.MAV_MISSION_INVALID)
            return
        self._mission_ack(src, mavlink2.MAV_MISSION_ACCEPTED)

    def _upload_item(self, msg, lat_e7: int, lon_e7: int, src, t_s: float) -> None:
        up = self._upload
        mission_type = getattr(msg, "mission_type", 0)
        if up is None:
            done = self._last_upload
            if done is not None and done[0] == src and msg.seq == done[1] - 1 and done[3] == mission_type:
                self._mission_ack(src, done[2], mission_type)   # our ACK was lost: the sender repeats its last item
            return
        if src != up["src"] or mission_type != up["type"]:
            return
        expected = len(up["items"])
        if msg.seq != expected:
            self._request(src, expected, mission_type)  # ask again, in order
            return
        up["items"].append((msg.command, msg.frame, lat_e7, lon_e7, msg.z, msg.param1, msg.param2, msg.param3,
                            msg.param4))
        up["t_s"], up["retries"] = t_s, 0
        if len(up["items"]) < up["count"]:
            self._request(src, len(up["items"]), mission_type)
            return
        self._upload = None
        result = self.set_fence(up["items"]) if mission_type == _FENCE else self._accept_mission(up["items"])
        self._last_upload = (src, up["count"], result, mission_type)
        self._mission_ack(src, result, mission_type)

    def _accept_mission(self, items: list[tuple]) -> int:
        """Install an uploaded mission (item 0 = home, not flown) -> MAV_MISSION_RESULT."""
        waypoints = []
        for cmd, frame, lat_e7, lon_e7, z, *_ in items[1:]:
            if cmd != mavlink2.MAV_CMD_NAV_WAYPOINT:
                return mavlink2.MAV_MISSION_UNSUPPORTED
            try:
                waypoints.append(self._item_to_enu(frame, lat_e7, lon_e7, z))
            except ValueError:
                return mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
        try:
            if waypoints:
                self.autopilot.set_mission(waypoints)
        except UserError:
            return mavlink2.MAV_MISSION_INVALID
        self.items = list(items)
        self._last_mission_index = self.autopilot.mission_index
        self._last_mission_done = self.autopilot.mission_done
        return mavlink2.MAV_MISSION_ACCEPTED

    def _service_upload(self, t_s: float) -> None:
        up = self._upload
        if up is None or t_s - up["t_s"] < MISSION_RETRY_S:
            return
        if up["retries"] >= MISSION_MAX_RETRIES:
            self._upload = None
            self._mission_ack(up["src"], mavlink2.MAV_MISSION_OPERATION_CANCELLED, up["type"])
            return
        up["retries"] += 1
        up["t_s"] = t_s
        self._request(up["src"], len(up["items"]), up["type"])


# What deg_e7 gives for a float that is no coordinate (inf, 1e30): outside every valid range,
# so the location checks below refuse it, as ArduPilot's check_latlng does.
INVALID_E7 = 2**31


def deg_e7(deg: float) -> int:
    """Degrees -> MAVLink's 1e7 degrees; NaN (a float field left unset) -> 0; inf or a value
    beyond +-214 degrees -> INVALID_E7 (int() of it would raise, and a command carrying it
    comes from outside: refuse it, never crash on it)."""
    if math.isnan(deg):
        return 0
    if not -214.0 < deg < 214.0:
        return INVALID_E7
    return int(round(deg * 1e7))


def latlon_ok(lat_e7: int, lon_e7: int) -> bool:
    """A location ArduPilot would take (AP_Location check_latlng): |lat| <= 90, |lon| <= 180 degrees."""
    return -900_000_000 <= lat_e7 <= 900_000_000 and -1_800_000_000 <= lon_e7 <= 1_800_000_000
