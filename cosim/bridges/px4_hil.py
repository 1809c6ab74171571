"""PX4 simulator MAVLink API: PX4 (SITL, or HITL on a board) flies our JSBSim eBee.

Protocol (PX4 src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp and
the px4-jsbsim-bridge's mavlink_interface.cpp):

* PX4 SITL connects to us on TCP 4560 + instance; HITL uses the board's USB
  serial port (SYS_HITL = 1). MAVLink 2 only: HIL_SENSOR.id is an extension
  field and PX4 boots only after a HIL_SENSOR with id 0.
* We send, each frame, HIL_SENSOR (accel specific force m/s^2, gyro rad/s,
  magnetometer gauss from the IGRF field at the scenario origin, absolute and
  differential pressure hPa, pressure altitude m, temperature degC, every field
  refreshed and flagged in fields_updated - PX4's health checks watch the value
  stream). HIL_GPS at the GPS rate (noisy fix, degE7 / mm / cm/s / cdeg),
  HIL_STATE_QUATERNION as ground truth when PX4 asks for it
  (MAV_CMD_SET_MESSAGE_INTERVAL, answered with COMMAND_ACK) or when enabled,
  HEARTBEAT and SYSTEM_TIME at 1 Hz of simulated time.
* PX4 answers HIL_ACTUATOR_CONTROLS (controls[16], armed = mode bit 128, lock-step
  = flags bit 0), time-stamped with the lock-step clock, i.e. the time_usec of
  the HIL_SENSOR it answers.
* Lock-step: after the first controls arrive, frame k+1 is stepped only when the
  controls answering frame k are in (time_usec >= frame k's); waiting longer
  than `timeout_s` raises BridgeError naming the frame. Before the first controls
  (PX4 booting) and in HITL (a real board runs in real time) sensor frames are
  paced at real time instead.

* Battery: SimulatorMavlink::handle_message (the simulator link) takes no battery
  message - HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, RC_CHANNELS, ODOMETRY and a
  few others only - and PX4 SITL runs its own battery_simulator. PX4's MAVLink
  module does take BATTERY_STATUS (MavlinkReceiver::handle_message_battery_status,
  src/modules/mavlink/mavlink_receiver.cpp) from its own system id and another
  component, and publishes it as battery_status. So, given `battery_out`, the bridge
  sends our pack's BATTERY_STATUS (cell voltages, current, mAh consumed, % left) at
  battery_rate_hz of simulated time from system `battery_sysid`, component
  MAV_COMP_ID_BATTERY: in SITL over UDP to one of PX4's MAVLink ports, in HITL over
  the board's serial link (a MAVLink instance there). PX4 must stop its own battery
  (SIM_BAT_ENABLE 0, read at boot, or BAT1_SOURCE 1 "External"; docs/hil.md).
* Pacing (`pacer`): lock-step runs as fast as PX4 answers; a `Pacer` with a speed
  holds each frame until simulated time is no more than speed x wall time.

Bad input: HIL_ACTUATOR_CONTROLS with a non-finite mapped control is counted,
logged and answered with throttle 0 / neutral surfaces for that frame; MAVLink
frames that fail CRC are counted (pymavlink robust parsing) and ignored.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from cosim.bridges.errors import BridgeError, PeerClosed
from cosim.bridges.mapping import SAFE, ActuatorMapping, Demand
from cosim.bridges.pacing import Pacer
from cosim.bridges.sensors import SensorSuite, quaternion_from_euler

log = logging.getLogger(__name__)

ALL_FIELDS = 0x1FFF  # bits 0-12: acc xyz, gyro xyz, mag xyz, abs/diff pressure, pressure alt, temperature
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS.flags bit 0
# SYSTEM_TIME needs a Unix time; we never read the wall clock, so simulated time is
# counted from this fixed instant (2025-01-01T00:00:00Z, the field model's epoch).
UNIX_EPOCH_BASE_S = 1735689600
BATTERY_RATE_HZ = 1.0  # BATTERY_STATUS per second of simulated time; PX4 calls a battery unhealthy after 5 s without


def _clip_int(x: float, lo: int, hi: int) -> int:
    return int(min(max(round(x), lo), hi))


@dataclass
class Px4BridgeStats:
    frames: int = 0  # HIL_SENSOR sent
    stepped: int = 0  # frames whose controls arrived in lock-step
    controls: int = 0  # HIL_ACTUATOR_CONTROLS received
    stale_controls: int = 0  # controls older than the frame waited for
    bad_controls: int = 0  # non-finite mapped controls -> SAFE
    bad_mavlink: int = 0  # CRC / framing errors
    gps: int = 0
    ground_truth: int = 0
    commands_acked: int = 0
    restarts: int = 0  # PX4 reconnected (SITL restarted): the world was reset
    battery: int = 0  # BATTERY_STATUS sent to PX4's MAVLink port
    battery_errors: int = 0  # ... that the kernel refused (PX4's port not there)
    paced_s: float = 0.0  # wall time frames were held by --speed
    armed: bool = False
    world_ns: int = 0  # stepping the world (JSBSim + state building)
    total_ns: int = 0  # our work per frame: world + sensors + encode + send + parse (not the wait)
    wait_ns: int = 0  # waiting for PX4 (its compute, not ours; includes the parse time)


class Px4HilBridge:
    """One PX4 instance over `link` (TcpServerLink or SerialLink).

    world: HilWorld; mapping: ActuatorMapping (input 'normalized');
    sensors: SensorSuite; rate_hz: HIL_SENSOR frames per second of simulated time.
    lockstep: True for SITL (TCP); False for HITL (the board runs on its own clock).
    battery_out: where our BATTERY_STATUS goes (an object with send(bytes), e.g. a
    `UdpSender` to PX4's MAVLink port or the serial link itself), or None.
    pacer: a `Pacer` (--speed), or None for free-running lock-step.
    clock / sleep: wall-clock functions for real-time pacing only (injectable for tests).
    """

    MAX_LOGGED = 20

    def __init__(self, world, mapping: ActuatorMapping, sensors: SensorSuite, link, rate_hz: int = 250,
                 gps_rate_hz: float | None = None, ground_truth_hz: float = 0.0, lockstep: bool = True,
                 timeout_s: float = 5.0, sysid: int = 1, compid: int = 51, battery_out=None,
                 battery_rate_hz: float = BATTERY_RATE_HZ, battery_sysid: int = 1, pacer: Pacer | None = None,
                 clock=time.monotonic, sleep=time.sleep):
        if mapping.input != "normalized":
            raise ValueError(f"PX4 sends normalised controls; mapping {mapping.source} has input {mapping.input!r}")
        self.world = world
        self.mapping = mapping
        self.sensors = sensors
        self.link = link
        self.rate_hz = int(rate_hz)
        self.gps_period_s = 1.0 / (gps_rate_hz or sensors.config.gps_rate_hz)
        self.truth_period_s = 1.0 / ground_truth_hz if ground_truth_hz > 0 else None
        self.lockstep = lockstep
        self.timeout_s = timeout_s
        self.clock, self.sleep = clock, sleep
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        # PX4's receiver takes BATTERY_STATUS only from its own system id and another component.
        self.battery_out = battery_out
        self.battery_period_s = 1.0 / battery_rate_hz
        self.bat_mav = mavlink2.MAVLink(None, srcSystem=battery_sysid, srcComponent=mavlink2.MAV_COMP_ID_BATTERY)
        self.pacer = pacer if pacer is not None else Pacer(None)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.stats = Px4BridgeStats()
        self.demand: Demand = SAFE
        self._got_controls = False
        self._last_controls_t_us = -1
        self._next_gps_s = 0.0
        self._next_truth_s = 0.0
        self._next_1hz_s = 0.0
        self._next_battery_s = 0.0
        self._pace_t0 = None

    # --- wire ---------------------------------------------------------------------------------

    def _send(self, msg) -> None:
        self.link.send(msg.pack(self.mav))

    def sensor_messages(self, t_s: float) -> list:
        """The MAVLink messages for the frame at t_s (the world already advanced), in send order."""
        st = self.world.state
        t_us = int(round(t_s * 1e6))
        imu, mag, air = self.sensors.frame(st)
        msgs = [self.mav.hil_sensor_encode(
            t_us, *imu.accel_body_mps2, *imu.gyro_radps, *mag,
            air.abs_pressure_pa / 100.0, air.diff_pressure_pa / 100.0, air.pressure_alt_m, air.temperature_degc,
            ALL_FIELDS, 0)]
        if t_s + 1e-9 >= self._next_gps_s:
            while self._next_gps_s <= t_s + 1e-9:
                self._next_gps_s += self.gps_period_s
            fix = self.sensors.gps(st, t_s)
            vn, ve, vd = fix.vel_ned_mps
            msgs.append(self.mav.hil_gps_encode(
                t_us, 3, int(round(fix.lat_deg * 1e7)), int(round(fix.lon_deg * 1e7)), int(round(fix.alt_m * 1000)),
                _clip_int(fix.eph_m * 100, 0, 65534), _clip_int(fix.epv_m * 100, 0, 65534),
                _clip_int(fix.groundspeed_mps * 100, 0, 65534), _clip_int(vn * 100, -32767, 32767),
                _clip_int(ve * 100, -32767, 32767), _clip_int(vd * 100, -32767, 32767),
                _clip_int(math.degrees(fix.cog_rad) * 100, 0, 35999), fix.satellites, 0, 0))
            self.stats.gps += 1
        if self.truth_period_s is not None and t_s + 1e-9 >= self._next_truth_s:
            self._next_truth_s = t_s + self.truth_period_s
            msgs.append(self._ground_truth(st, t_us))
            self.stats.ground_truth += 1
        if t_s + 1e-9 >= self._next_1hz_s:
            self._next_1hz_s = t_s + 1.0
            msgs.append(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  mavlink2.MAV_STATE_ACTIVE))
            msgs.append(self.mav.system_time_encode(UNIX_EPOCH_BASE_S * 1_000_000 + t_us, int(t_us // 1000) & 0xFFFFFFFF))
        return msgs

    def _ground_truth(self, st, t_us: int):
        q = quaternion_from_euler(st.roll_rad, st.pitch_rad, st.yaw_rad)
        vn, ve, vd = st.vel_ned_mps
        ias = st.airspeed_mps * math.sqrt(st.air_density_kgpm3 / 1.225)
        ax, ay, az = (a / 9.80665 * 1000.0 for a in st.accel_body_mps2)  # mG
        return self.mav.hil_state_quaternion_encode(
            t_us, q, st.p_radps, st.q_radps, st.r_radps, int(round(st.lat_deg * 1e7)), int(round(st.lon_deg * 1e7)),
            int(round(st.alt_m * 1000)), _clip_int(vn * 100, -32767, 32767), _clip_int(ve * 100, -32767, 32767),
            _clip_int(vd * 100, -32767, 32767), _clip_int(ias * 100, 0, 65535), _clip_int(st.airspeed_mps * 100, 0, 65535),
            _clip_int(ax, -32767, 32767), _clip_int(ay, -32767, 32767), _clip_int(az, -32767, 32767))

    def battery_message(self):
        """Our pack as BATTERY_STATUS (None on an ideal supply), in PX4's reading of it: the cell
        voltages add up to the pack voltage, current cA, consumed mAh, remaining %."""
        b = self.world.battery
        if b is None:
            return None
        r = b.mavlink_values()
        return self.bat_mav.battery_status_encode(
            0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, r.temperature_cdegc,
            list(r.cell_voltages_mv), r.current_battery_ca, r.current_consumed_mah, r.energy_consumed_hj,
            r.battery_remaining_pct)

    def _send_battery(self, t_s: float) -> None:
        if self.battery_out is None or t_s + 1e-9 < self._next_battery_s:
            return
        while self._next_battery_s <= t_s + 1e-9:
            self._next_battery_s += self.battery_period_s
        msg = self.battery_message()
        if msg is None:
            return
        try:
            self.battery_out.send(msg.pack(self.bat_mav))
            self.stats.battery += 1
        except OSError as exc:  # best effort: PX4 flies on without it, on its own battery reading
            self.stats.battery_errors += 1
            if self.stats.battery_errors == 1:
                log.warning("PX4 bridge: cannot send BATTERY_STATUS to %s: %s", self.battery_out.describe(), exc)

    def _handle(self, msg, waiting_for_us: int) -> bool:
        """Process one incoming message; True if it is the controls answer for `waiting_for_us`."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats.bad_mavlink += 1
            if self.stats.bad_mavlink <= self.MAX_LOGGED:
                log.warning("PX4 bridge: ignored bad MAVLink data (%s)", getattr(msg, "reason", "?"))
            return False
        if mtype == "HIL_ACTUATOR_CONTROLS":
            self.stats.controls += 1
            lockstep_peer = bool(msg.flags & LOCKSTEP_FLAG)
            if self.lockstep and lockstep_peer and msg.time_usec < waiting_for_us:
                self.stats.stale_controls += 1
                return False
            armed = bool(msg.mode & ARMED_FLAG)
            self.stats.armed = armed
            demand = self.mapping.demand(msg.controls)
            if demand is None:
                self.stats.bad_controls += 1
                if self.stats.bad_controls <= self.MAX_LOGGED or self.stats.bad_controls % 1000 == 0:
                    log.warning("PX4 bridge: HIL_ACTUATOR_CONTROLS at t=%d us has non-finite mapped controls %s; "
                                "throttle 0, surfaces neutral (%d so far)", msg.time_usec,
                                list(msg.controls[:self.mapping.max_channel]), self.stats.bad_controls)
                demand = SAFE
            elif not armed:
                demand = Demand(demand.left_elevon, demand.right_elevon, 0.0)
            self.demand = demand
            self._got_controls = True
            self._last_controls_t_us = msg.time_usec
            return True
        if mtype == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            # param1 / param2 come off the wire: NaN or inf in them is refused (int(nan) would raise).
            if not (math.isfinite(msg.param1) and math.isfinite(msg.param2)):
                self._send(self.mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_DENIED, 0, 0,
                                                       msg.get_srcSystem(), msg.get_srcComponent()))
                return False
            if int(msg.param1) == mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                us = msg.param2
                self.truth_period_s = None if us < 0 else (us / 1e6 if us > 0 else 1.0 / 50.0)
            self._send(self.mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_ACCEPTED, 0, 0,
                                                   msg.get_srcSystem(), msg.get_srcComponent()))
            self.stats.commands_acked += 1
        return False

    def _receive(self, timeout_s: float, waiting_for_us: int) -> bool:
        """Read what arrives within timeout_s; True once the awaited controls are in."""
        data = self.link.recv(timeout_s)
        got = False
        if data:
            t0 = time.perf_counter_ns()
            for msg in self.rx.parse_buffer(data) or ():
                got = self._handle(msg, waiting_for_us) or got
            self.stats.total_ns += time.perf_counter_ns() - t0
        return got

    # --- the loop -----------------------------------------------------------------------------

    def step_frame(self) -> None:
        """Advance one frame, send its sensors, and (in lock-step) wait for PX4's answer."""
        t0 = time.perf_counter_ns()
        tw = t0
        self.world.advance(self.rate_hz, self.demand)
        self.stats.world_ns += time.perf_counter_ns() - tw
        t_s = self.world.t_s
        t_us = int(round(t_s * 1e6))
        out = b"".join(m.pack(self.mav) for m in self.sensor_messages(t_s))
        busy = time.perf_counter_ns() - t0
        self.pacer.pace(t_s)  # --speed: hold the frame until the wall clock allows it
        t0 = time.perf_counter_ns()
        self.link.send(out)
        self._send_battery(t_s)
        self.stats.frames += 1
        busy += time.perf_counter_ns() - t0
        tw = time.perf_counter_ns()
        if self.lockstep and self._got_controls:
            deadline = self.clock() + self.timeout_s
            while not self._receive(max(deadline - self.clock(), 0.0), t_us):
                if self.clock() >= deadline:
                    raise BridgeError(
                        f"PX4 sent no HIL_ACTUATOR_CONTROLS for frame {self.stats.frames} (t={t_s:.3f} s) "
                        f"within {self.timeout_s:g} s on {self.link.describe()}; lock-step stopped - "
                        f"is PX4 still running?")
            self.stats.stepped += 1
        else:
            # Booting PX4 or HITL: pace at real time, take whatever controls arrived.
            if self._pace_t0 is None:
                self._pace_t0 = self.clock() - t_s
            while True:
                left = self._pace_t0 + t_s - self.clock()
                answered = self._receive(max(left, 0.0), t_us)
                if left <= 0 or (answered and self.lockstep):
                    break  # in SITL, lock-step takes over from the first answer on
        self.stats.wait_ns += time.perf_counter_ns() - tw
        self.stats.total_ns += busy
        self.stats.paced_s = self.pacer.slept_s

    def _restart(self) -> None:
        """A new PX4 is coming: the world and our bookkeeping go back to the start."""
        self.world.reset()
        self.demand = SAFE
        self._got_controls = False
        self._last_controls_t_us = -1
        self._next_gps_s = self._next_truth_s = self._next_1hz_s = self._next_battery_s = 0.0
        self._pace_t0 = None
        self.pacer.reset()
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.stats.restarts += 1

    def _accept(self, timeout_s: float) -> None:
        self.link.accept(timeout_s)
        aim = getattr(self.battery_out, "aim", None)
        peer = getattr(self.link, "peer", None)
        if aim is not None and isinstance(peer, tuple):  # the battery goes to the host PX4 connected from
            aim(peer[0])

    def serve(self, duration_s: float | None = None, max_frames: int | None = None, connect_timeout_s: float = 60.0,
              on_frame=None, reconnect: bool = False) -> Px4BridgeStats:
        """Wait for PX4, then run frames until duration_s of simulated time or max_frames.

        reconnect: when PX4 closes the connection (SITL stopped or restarted), reset the
        world and wait up to connect_timeout_s for the next PX4 instead of ending.
        """
        self._accept(connect_timeout_s)
        while True:
            if duration_s is not None and self.world.t_s >= duration_s:
                break
            if max_frames is not None and self.stats.frames >= max_frames:
                break
            try:
                self.step_frame()
            except PeerClosed as exc:
                if not reconnect:
                    raise
                log.warning("PX4 bridge: %s; resetting the world and waiting for PX4 to reconnect", exc)
                self._restart()
                self._accept(connect_timeout_s)
                continue
            if on_frame is not None:
                on_frame(self.world)
        return self.stats
