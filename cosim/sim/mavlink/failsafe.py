"""Vehicle-side failsafes, as ArduPlane takes them, through ArduPlane's parameters.

`Failsafes.update(...)` runs at CHECK_RATE_HZ on the simulation clock (ArduPlane
checks its failsafes and its fence at 3-10 Hz); each failsafe reports itself the
way ArduPlane does: a STATUSTEXT, the SYS_STATUS health bits (`sys_status_bits`),
HEARTBEAT system_status CRITICAL while a GCS or battery failsafe holds (`critical`)
and the mode change itself. The references are ArduPlane/events.cpp,
ArduPlane/system.cpp (check_long_failsafe), AP_BattMonitor(_Backend).cpp and
ArduPlane/fence.cpp.

- GCS / companion heartbeat (FS_GCS_ENABL): armed by the first HEARTBEAT heard
  from anyone but the vehicle. FS_SHORT_TIMEOUT without one: the short action
  (FS_SHORT_ACTN, rc_failsafe_short_on_event's table); FS_LONG_TIMEOUT: the long
  action (FS_LONG_ACTN, failsafe_long_on_event's table; from CIRCLE or LOITER that
  is RTL). In ArduPlane the short stage follows the RC link only; this aircraft's
  control link is MAVLink, so the heartbeat drives both stages (the long stage is
  ArduPlane's own GCS failsafe). A heartbeat back clears them; clearing the short
  stage restores the mode it left, clearing the long one does not (as ArduPlane).
- Battery: low / critical by voltage (BATT_LOW_VOLT / BATT_CRT_VOLT held for
  BATT_LOW_TIMER, raw or sag-compensated by BATT_FS_VOLTSRC) or by capacity left
  (BATT_CAPACITY - used < BATT_LOW_MAH / BATT_CRT_MAH); latched, critical after low,
  action BATT_FS_LOW_ACT / BATT_FS_CRT_ACT (RTL; no landing sequence, so "land"
  and AUTOLAND fall back to RTL, as ArduPlane's handler does).
- GPS loss (MavlinkVehicle.set_gps_available(False)): the navigation dead-reckons
  (the endpoint grows its position error) and, after FS_LONG_TIMEOUT without a fix,
  FS_LONG_ACTN is taken. ArduPlane itself has no fixed-wing GPS-loss action (its EKF
  failsafe acts in VTOL modes only); the long action is this simulation's choice, and
  with FS_LONG_ACTN 0 (the default) the aircraft dead-reckons on, as ArduPlane does.
- Fence (FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION, fence.py): on a new breach
  "<fences> breached" and the action (RTL, or GUIDED to the return point at the
  middle of the altitude band); no second action while recovering in that mode;
  "Fence breach cleared" once inside again.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.sim.flight.modes import Mode
from cosim.sim.mavlink import fence as fence_mod
from cosim.sim.mavlink.failsafe_params import FailsafeParams

CHECK_RATE_HZ = 10.0
_EPS_S = 1e-6
MODE_NAMES = {Mode.MANUAL: "MANUAL", Mode.CIRCLE: "CIRCLE", Mode.FBWA: "FBWA", Mode.AUTO: "AUTO",
              Mode.RTL: "RTL", Mode.LOITER: "LOITER", Mode.GUIDED: "GUIDED"}
_WARNING = mavlink2.MAV_SEVERITY_WARNING
_NOTICE = mavlink2.MAV_SEVERITY_NOTICE
_INFO = mavlink2.MAV_SEVERITY_INFO
_CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL

_NONE, _SHORT, _LONG = 0, 1, 2          # GCS failsafe state (ArduPlane's failsafe.state)
BATT_OK, BATT_LOW, BATT_CRITICAL = 0, 1, 2
_STABILIZED = (Mode.MANUAL, Mode.FBWA)  # the "stabilization and manual modes" of the tables


class Failsafes:
    """The failsafe state of one vehicle. See the module docstring.

    autopilot: the Autopilot (mode, set_mode, guided, home_en)
    battery:   the Battery (voltage_v, current_a, internal_resistance_ohm, consumed_mah, capacity_ah)
    params:    FailsafeParams (served by the parameter protocol)
    send_text: (severity, text) -> a STATUSTEXT
    """

    def __init__(self, autopilot, battery, params: FailsafeParams, send_text: Callable[[int, str], None]):
        self.autopilot = autopilot
        self.battery = battery
        self.params = params
        self._text = send_text
        self.zones = fence_mod.FenceZones()
        self._next_check_s = 0.0
        self._last_heartbeat_s: float | None = None
        self._gcs = _NONE
        self._saved_mode: Mode | None = None
        self._short_mode: Mode | None = None   # the mode the short stage switched to
        self.battery_level = BATT_OK
        self._low_v_since: float | None = None
        self._crit_v_since: float | None = None
        self.gps_ok = True
        self._gps_lost_s: float | None = None
        self._gps_fs = False
        self.fence_breaches = 0
        self._fence_mode: Mode | None = None   # the mode a fence action switched to
        self._alt_min_armed = False
        self.events: list[tuple[float, str]] = []   # (t_s, STATUSTEXT) of every failsafe event
        self._off_version: int | None = None   # the params.version _all_off was derived from
        self._all_off = False

    # ------------------------------------------------------------ inputs
    def heard_heartbeat(self, t_s: float) -> None:
        """A HEARTBEAT from the GCS or companion arrived at vehicle time t_s."""
        self._last_heartbeat_s = t_s

    def set_gps(self, ok: bool, t_s: float) -> None:
        """The GPS has (ok) or has not a fix from t_s on."""
        if ok == self.gps_ok:
            return
        self.gps_ok = ok
        if not ok:
            self._gps_lost_s = t_s
            self._say(t_s, _CRITICAL, "GPS 1: lost fix, dead reckoning")
        else:
            self._gps_lost_s = None
            self._say(t_s, _INFO, "GPS 1: fix regained")
            if self._gps_fs:
                self._gps_fs = False
                self._say(t_s, _WARNING, "GPS Failsafe Cleared")

    def set_zones(self, zones: fence_mod.FenceZones) -> None:
        self.zones = zones

    # ------------------------------------------------------------ status
    @property
    def critical(self) -> bool:
        """ArduPlane's any_failsafe_triggered() (GCS / RC or battery; not the GPS, not the fence):
        HEARTBEAT system_status CRITICAL."""
        return self._gcs != _NONE or self.battery_level != BATT_OK

    @property
    def last_heartbeat_s(self) -> float | None:
        """Vehicle time the last GCS / companion HEARTBEAT arrived (None: none yet)."""
        return self._last_heartbeat_s

    @property
    def gps_lost_s(self) -> float | None:
        """When the fix was lost (None: it is not)."""
        return self._gps_lost_s

    def sys_status_bits(self, present: int, enabled: int, health: int) -> tuple[int, int, int]:
        """SYS_STATUS sensor words with the failsafes' bits, as GCS_MAVLINK::get_sensor_status_flags."""
        p = self.params
        if not self.gps_ok:
            health &= ~mavlink2.MAV_SYS_STATUS_SENSOR_GPS
        if any(p[k] > 0 for k in ("BATT_LOW_VOLT", "BATT_LOW_MAH", "BATT_CRT_VOLT", "BATT_CRT_MAH")):
            # ArduPilot reports the battery bit always; here only once a failsafe level is set,
            # so a default flight keeps the SYS_STATUS bytes it had before failsafes existed.
            bit = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
            present |= bit
            enabled |= bit
            health = health | bit if self.battery_level == BATT_OK else health & ~bit
        if p["FENCE_ENABLE"]:
            bit = mavlink2.MAV_SYS_STATUS_GEOFENCE
            present |= bit
            enabled |= bit
            health = health & ~bit if self.fence_breaches else health | bit
        return present, enabled, health

    # ------------------------------------------------------------ the check
    def due(self, t_s: float) -> bool:
        """A check is due at t_s (CHECK_RATE_HZ)."""
        return t_s + _EPS_S >= self._next_check_s

    def pass_quietly(self, t_s: float) -> bool:
        """If a check is due and every check would do nothing (no failsafe set, none active,
        no GPS loss), count it as run and return True: the caller need not work out the
        position for update(). The checks keep their CHECK_RATE_HZ grid either way."""
        if not self.due(t_s):
            return False
        version = self.params.version
        if version != self._off_version:
            p = self.params
            self._all_off = (not p["FS_GCS_ENABL"] and not p["FENCE_ENABLE"]
                             and all(p[k] <= 0 for k in ("BATT_LOW_VOLT", "BATT_LOW_MAH", "BATT_CRT_VOLT",
                                                         "BATT_CRT_MAH")))
            self._off_version = version
        if not (self._all_off and self._gcs == _NONE and self._low_v_since is None and self._crit_v_since is None
                and self._gps_lost_s is None and not self.fence_breaches and self._fence_mode is None):
            return False
        self._next_check_s = t_s + 1.0 / CHECK_RATE_HZ
        return True

    def update(self, t_s: float, east_m: float, north_m: float, up_above_home_m: float) -> None:
        """Run the checks due at t_s; (east, north, up) is the autopilot's own position estimate."""
        if not self.due(t_s):
            return
        self._next_check_s = t_s + 1.0 / CHECK_RATE_HZ
        self._check_gcs(t_s)
        self._check_battery(t_s)
        self._check_gps(t_s)
        self._check_fence(t_s, east_m, north_m, up_above_home_m)

    def _say(self, t_s: float, severity: int, text: str) -> None:
        self.events.append((t_s, text))
        self._text(severity, text)

    def _mode(self) -> Mode:
        return Mode(int(self.autopilot.mode))

    def _set(self, mode: Mode) -> bool:
        return bool(self.autopilot.set_mode(mode))

    # GCS heartbeat ----------------------------------------------------
    def _check_gcs(self, t_s: float) -> None:
        p = self.params
        enabled = int(p["FS_GCS_ENABL"])
        if self._last_heartbeat_s is None:
            return
        silent_s = t_s - self._last_heartbeat_s
        if not enabled or (enabled == 3 and self._gcs == _NONE and self._mode() != Mode.AUTO):
            if self._gcs != _NONE and silent_s < p["FS_SHORT_TIMEOUT"]:
                self._clear_gcs(t_s)
            return
        if self._gcs == _NONE and silent_s > p["FS_SHORT_TIMEOUT"] and p["FS_SHORT_ACTN"] != 3:
            self._short_on(t_s)
        if self._gcs != _LONG and silent_s > p["FS_LONG_TIMEOUT"]:
            self._long_on(t_s, "GCS")
        elif self._gcs != _NONE and silent_s < min(p["FS_SHORT_TIMEOUT"], p["FS_LONG_TIMEOUT"]):
            self._clear_gcs(t_s)

    def _short_on(self, t_s: float) -> None:
        """rc_failsafe_short_on_event, with the heartbeat for the RC link."""
        action = int(self.params["FS_SHORT_ACTN"])
        self._gcs = _SHORT
        mode = self._saved_mode = self._mode()
        if mode in _STABILIZED:
            self._set(Mode.FBWA if action == 2 else Mode.CIRCLE)
        elif mode in (Mode.AUTO, Mode.GUIDED, Mode.LOITER) and action != 0:
            self._set(Mode.FBWA if action == 2 else Mode.CIRCLE)
        now = self._mode()
        self._short_mode = now if now != mode else None
        if now != mode:
            self._say(t_s, _WARNING, f"GCS Short Failsafe: switched to {MODE_NAMES[now]}")
        else:
            self._say(t_s, _WARNING, "GCS Short Failsafe On")

    def _long_on(self, t_s: float, why: str) -> None:
        """failsafe_long_on_event."""
        action = int(self.params["FS_LONG_ACTN"])
        if why == "GCS":
            self._gcs = _LONG
        mode = self._mode()
        target = None
        if mode in (*_STABILIZED, Mode.CIRCLE, Mode.LOITER):
            target = {2: Mode.FBWA, 4: Mode.AUTO}.get(action, Mode.RTL)
        elif mode in (Mode.AUTO, Mode.GUIDED):
            target = {1: Mode.RTL, 2: Mode.FBWA, 4: Mode.AUTO, 5: Mode.RTL}.get(action)
        elif mode == Mode.RTL and action == 4:
            target = Mode.AUTO
        if target is not None and target != mode and not self._set(target) and target == Mode.AUTO:
            self._set(Mode.RTL)    # AUTO refused (no mission): home is the safe choice
        self._say(t_s, _WARNING, f"{why} Failsafe On: switched to {MODE_NAMES[self._mode()]}")

    def _clear_gcs(self, t_s: float) -> None:
        if self._gcs == _LONG:
            self._say(t_s, _WARNING, "GCS Failsafe Cleared")
        else:
            self._say(t_s, _WARNING, "GCS Short Failsafe Cleared")
            if self._short_mode is not None and self._mode() == self._short_mode and self._saved_mode is not None:
                self._set(self._saved_mode)
                self._say(t_s, _INFO, f"Flight mode {MODE_NAMES[self._mode()]} restored")
        self._gcs = _NONE
        self._short_mode = self._saved_mode = None

    # battery ----------------------------------------------------------
    def _check_battery(self, t_s: float) -> None:
        p = self.params
        b = self.battery
        volts = b.voltage_v
        if p["BATT_FS_VOLTSRC"] == 1:
            volts += max(0.0, b.current_a) * b.internal_resistance_ohm   # resting estimate
        capacity_mah = p["BATT_CAPACITY"] or 1000.0 * b.capacity_ah
        left_mah = capacity_mah - b.consumed_mah
        timer = p["BATT_LOW_TIMER"]

        def held(level_v: float, since: float | None) -> tuple[bool, float | None]:
            if level_v > 0 and 0 < volts < level_v:
                since = t_s if since is None else since
                return timer > 0 and t_s - since > timer, since
            return False, None

        crit_v, self._crit_v_since = held(p["BATT_CRT_VOLT"], self._crit_v_since)
        low_v, self._low_v_since = held(p["BATT_LOW_VOLT"], self._low_v_since)
        if crit_v or (p["BATT_CRT_MAH"] > 0 and left_mah < p["BATT_CRT_MAH"]):
            level = BATT_CRITICAL
        elif low_v or (p["BATT_LOW_MAH"] > 0 and left_mah < p["BATT_LOW_MAH"]):
            level = BATT_LOW
        else:
            return
        if level <= self.battery_level:
            return
        self.battery_level = level
        kind = "critical" if level == BATT_CRITICAL else "low"
        self._say(t_s, _WARNING, f"Battery 1 is {kind} {b.voltage_v:.2f}V used {b.consumed_mah:.0f} mAh")
        action = int(p["BATT_FS_CRT_ACT" if level == BATT_CRITICAL else "BATT_FS_LOW_ACT"])
        if action in (1, 2, 7) and self._mode() != Mode.RTL:
            self._set(Mode.RTL)

    # GPS --------------------------------------------------------------
    def _check_gps(self, t_s: float) -> None:
        if self._gps_lost_s is None or self._gps_fs:
            return
        if t_s - self._gps_lost_s > self.params["FS_LONG_TIMEOUT"] and int(self.params["FS_LONG_ACTN"]) != 0:
            self._gps_fs = True
            self._long_on(t_s, "GPS")

    # fence ------------------------------------------------------------
    def _check_fence(self, t_s: float, e: float, n: float, up: float) -> None:
        p = self.params
        if not p["FENCE_ENABLE"]:
            self.fence_breaches = 0
            self._fence_mode = None
            return
        if up > p["FENCE_ALT_MIN"]:
            self._alt_min_armed = True
        bits = fence_mod.breaches(p, self.zones, e, n, up, self.autopilot.home_en, self._alt_min_armed)
        new = bits & ~self.fence_breaches
        old = self.fence_breaches
        self.fence_breaches = bits
        if self._fence_mode is not None and self._mode() != self._fence_mode:
            self._fence_mode = None    # the operator took over: recovery is over
        if self._fence_mode is not None:
            if not bits and old:
                self._say(t_s, _NOTICE, "Fence breach cleared")
            return
        if new:
            self._say(t_s, _NOTICE, f"{fence_mod.fence_names(new)} breached")
            action = int(p["FENCE_ACTION"])
            if action in (1, 8):
                self._set(Mode.RTL)
                self._fence_mode = Mode.RTL
            elif action in (6, 7):
                self._fence_guided()
                self._fence_mode = Mode.GUIDED
        elif old and not bits:
            self._say(t_s, _NOTICE, "Fence breach cleared")

    def _fence_guided(self) -> None:
        """GUIDED to the fence's return point (home without one), halfway up the altitude band."""
        p = self.params
        point = self.zones.return_point_en or self.autopilot.home_en
        lo, hi = p["FENCE_ALT_MIN"], p["FENCE_ALT_MAX"]
        up_m = 0.5 * (lo + hi) if lo < hi and 0.5 * (lo + hi) > 0 else None
        loiter = self.autopilot.params["WP_LOITER_RAD"]
        self.autopilot.guided(point, abs(loiter), clockwise=loiter >= 0, up_m=up_m)


def dead_reckoning_error_m(lost_for_s: float, drift_mps: tuple[float, float]) -> tuple[float, float]:
    """East, north error (m) of a position dead-reckoned for lost_for_s seconds at a constant
    velocity error drift_mps (the wind estimate's error: the airspeed is measured, the wind
    is not once the GPS is gone)."""
    t = max(0.0, lost_for_s)
    return drift_mps[0] * t, drift_mps[1] * t

