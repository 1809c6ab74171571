"""ArduPilot SITL JSON physics backend: ArduPlane (`--model JSON:127.0.0.1`) flies our eBee.

Protocol (libraries/SITL/SIM_JSON.cpp and examples/JSON/readme.md):

* SITL sends one UDP datagram per physics frame to port 9002 + 10 * instance:
  little-endian `<HHI16H` (magic 18458, frame_rate, frame_count, pwm[16] us), or
  `<HHI32H` with magic 29569 when SERVO_32_ENABLE = 1.
* We answer each to the sender's address with one JSON object wrapped in "\\n":
  timestamp (s, physics time), imu.gyro (body rad/s), imu.accel_body (specific
  force, m/s^2), position (NED m from home), velocity (NED m/s), quaternion
  (w, x, y, z; used when present) and attitude (roll, pitch, yaw; for SIM_JSON
  versions before quaternion support), airspeed, velocity_wind (NED m/s),
  battery {voltage, current}.
  SIM_JSON's parser finds keys with strstr() and reads vectors with
  sscanf("[%f, %f, %f]") right after `"key":` - so no space after the colon and
  "velocity" must come before "velocity_wind" in the text. We write exactly that.
  The battery keys are in SIM_JSON.h's keytable ("battery"/"voltage", "current",
  BAT_VOLT / BAT_AMP) in current ArduPilot; SITL then feeds them to its analog
  battery monitor (BATT_MONITOR 4) in place of its own throttle-driven model.
  Builds whose keytable lacks them ignore the keys.
* Lock-step: ArduPilot waits for each answer. frame_count + 1 = next frame; a
  lower frame_count = SITL restarted -> we reset the world; the same
  frame_count again = a resend -> not stepped and not answered a second time.
* SITL sends nothing before its SERIAL0 has a MAVLink client (tcp:0:wait by
  default), so the first packet gets its own, longer wait (connect_timeout_s)
  than the silence allowed once frames flow (idle_timeout_s).
* ArduPilot paces itself at its --speedup (SIM_SPEEDUP, 1 = real time); a `Pacer`
  (--speed) holds our answers too, an upper bound on top of it.

Bad datagrams (wrong size or magic) are counted, logged and dropped; a valid
frame whose mapped PWMs are unusable (0 = channel not driven, out of range)
steps with throttle 0 and neutral surfaces; it is logged once per run of such
frames (ArduPilot sends 0 for the first frames after boot), with the count when
the PWM comes good. SITL's frame rate wobbles by 1 Hz while it settles (its
adjust_frame_time), hundreds of times at start: each change is counted, and
logged once the rate has held for a second. Numbers are checked finite before
sending (strict JSON: no NaN/Infinity); a non-finite state means the physics
diverged and raises `BridgeError`.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from dataclasses import dataclass

from cosim.bridges.errors import BridgeError
from cosim.bridges.links import DEFAULT_BUSY_POLL_US, wait_readable
from cosim.bridges.mapping import SAFE, ActuatorMapping
from cosim.bridges.pacing import Pacer

log = logging.getLogger(__name__)

MAGIC_16 = 18458
MAGIC_32 = 29569
_PKT16 = struct.Struct("<HHI16H")
_PKT32 = struct.Struct("<HHI32H")
BASE_PORT = 9002
PORT_STEP = 10  # SITL instance i uses 9002 + 10 i


@dataclass(frozen=True, slots=True)
class ServoFrame:
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]  # 16 or 32 values


def decode_servo_packet(data: bytes) -> ServoFrame:
    """Raw datagram -> ServoFrame; ValueError naming what is wrong."""
    if len(data) == _PKT16.size:
        magic, rate, count, *pwm = _PKT16.unpack(data)
        if magic != MAGIC_16:
            raise ValueError(f"magic {magic} in a {len(data)}-byte packet, expected {MAGIC_16}")
    elif len(data) == _PKT32.size:
        magic, rate, count, *pwm = _PKT32.unpack(data)
        if magic != MAGIC_32:
            raise ValueError(f"magic {magic} in a {len(data)}-byte packet, expected {MAGIC_32}")
    else:
        raise ValueError(f"{len(data)} bytes, expected {_PKT16.size} (16 channels) or {_PKT32.size} (32 channels)")
    if rate == 0:
        raise ValueError("frame_rate 0")
    return ServoFrame(rate, count, tuple(pwm))


def encode_servo_packet(frame_rate_hz: int, frame_count: int, pwm_us, magic: int | None = None) -> bytes:
    """What ArduPilot sends (used by tests and the benchmark's peer)."""
    pwm = list(pwm_us)
    if len(pwm) == 16:
        return _PKT16.pack(magic if magic is not None else MAGIC_16, frame_rate_hz, frame_count, *pwm)
    if len(pwm) == 32:
        return _PKT32.pack(magic if magic is not None else MAGIC_32, frame_rate_hz, frame_count, *pwm)
    raise ValueError("pwm must have 16 or 32 channels")


def _vec(values) -> str:
    return "[" + ",".join(repr(float(v)) for v in values) + "]"


def encode_state_json(t_s: float, state, position_ned, battery=None) -> bytes:
    """One SIM_JSON state object, "\\n"-wrapped, as bytes. Raises BridgeError if any number is not finite.

    state: AirframeState; position_ned: (3,) m from the origin; battery: object with
    voltage_v, current_a, or None.
    """
    from cosim.bridges.sensors import quaternion_from_euler

    gyro = (state.p_radps, state.q_radps, state.r_radps)
    euler = (state.roll_rad, state.pitch_rad, state.yaw_rad)
    quat = quaternion_from_euler(*euler)
    nums = (t_s, *gyro, *state.accel_body_mps2, *position_ned, *state.vel_ned_mps, *euler, *quat,
            state.airspeed_mps, *state.wind_ned_mps)
    bat = ""
    if battery is not None:
        nums = nums + (battery.voltage_v, battery.current_a)
        bat = f',"battery":{{"voltage":{float(battery.voltage_v)!r},"current":{float(battery.current_a)!r}}}'
    for v in nums:
        if not math.isfinite(v):
            raise BridgeError(f"physics state at t={t_s:.3f} s is not finite ({nums}); the airframe diverged")
    # Key order matters to SIM_JSON's strstr() parser: "velocity" before "velocity_wind".
    text = (f'\n{{"timestamp":{float(t_s)!r},'
            f'"imu":{{"gyro":{_vec(gyro)},"accel_body":{_vec(state.accel_body_mps2)}}},'
            f'"position":{_vec(position_ned)},"velocity":{_vec(state.vel_ned_mps)},'
            f'"attitude":{_vec(euler)},"quaternion":{_vec(quat)},"airspeed":{float(state.airspeed_mps)!r},'
            f'"velocity_wind":{_vec(state.wind_ned_mps)}{bat}}}\n')
    return text.encode("ascii")


@dataclass
class JsonBridgeStats:
    frames: int = 0  # distinct frames stepped and answered
    answered: int = 0
    duplicates: int = 0  # same frame_count again: not stepped, not answered
    missed: int = 0  # frame_count jumped forward: frames ArduPilot sent that never reached us
    resets: int = 0  # frame_count went back: SITL restarted
    bad_packets: int = 0  # wrong size or magic
    unsafe_frames: int = 0  # valid header, mapped PWM unusable -> SAFE demand
    rate_changes: int = 0
    paced_s: float = 0.0  # wall time answers were held by --speed
    world_ns: int = 0  # time spent stepping the world (JSBSim + state building)
    total_ns: int = 0  # time from datagram in to answer out
    last_error: str = ""


class ArduPilotJsonBridge:
    """UDP server speaking SIM_JSON to one ArduPilot SITL instance.

    world: a `HilWorld`; mapping: ActuatorMapping with input 'pwm'.
    Bind port 0 for an ephemeral port (tests); `port` then tells which.
    pacer: a `Pacer` (--speed), or None to answer at once.
    """

    MAX_LOGGED_BAD = 20  # then only every 1000th, so a flood cannot drown the log

    def __init__(self, world, mapping: ActuatorMapping, host: str = "127.0.0.1", port: int = BASE_PORT,
                 send_battery: bool = True, busy_poll_us: float = DEFAULT_BUSY_POLL_US,
                 pacer: Pacer | None = None):
        if mapping.input != "pwm":
            raise ValueError(f"ArduPilot sends PWM; mapping {mapping.source} has input {mapping.input!r}")
        self.world = world
        self.mapping = mapping
        self.send_battery = send_battery
        self.busy_poll_s = max(float(busy_poll_us), 0.0) * 1e-6
        self.stats = JsonBridgeStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise BridgeError(f"cannot bind UDP {host}:{port} for the ArduPilot JSON backend: {exc}") from None
        self.port = self.sock.getsockname()[1]
        self.last_frame_count: int | None = None
        self.frame_rate_hz: int | None = None
        self.peer = None
        self.demand = SAFE  # what the last frame commanded (after the safety rules)
        self.pacer = pacer if pacer is not None else Pacer(None)
        self._rate_held = 0  # frames at the current rate in a row
        self._rate_logged: int | None = None  # the last rate the log was told
        self._unsafe_run = 0  # frames in a row with unusable PWM
        self._unsafe_runs = 0  # such runs so far

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _bad(self, what: str) -> None:
        self.stats.bad_packets += 1
        self.stats.last_error = what
        n = self.stats.bad_packets
        if n <= self.MAX_LOGGED_BAD or n % 1000 == 0:
            log.warning("ArduPilot JSON bridge: ignored packet %d: %s", n, what)

    def handle(self, data: bytes) -> bytes | None:
        """One datagram in -> the answer to send back, or None (dropped / duplicate)."""
        t0 = time.perf_counter_ns()
        try:
            frame = decode_servo_packet(data)
        except ValueError as exc:
            self._bad(str(exc))
            return None
        last = self.last_frame_count
        if last is not None:
            if frame.frame_count == last:
                self.stats.duplicates += 1
                return None
            if frame.frame_count < last:
                log.warning("ArduPilot JSON bridge: frame_count went back %d -> %d: SITL restarted, resetting the world",
                            last, frame.frame_count)
                self.stats.resets += 1
                self.world.reset()
                self.pacer.reset()
                self.frame_rate_hz = None
            elif frame.frame_count > last + 1:
                self.stats.missed += frame.frame_count - last - 1
        self.last_frame_count = frame.frame_count
        self._note_rate(frame.frame_rate_hz)
        demand = self.mapping.demand(frame.pwm_us)
        self._note_pwm(frame, demand is not None)
        self.demand = demand or SAFE
        tw = time.perf_counter_ns()
        self.world.advance(frame.frame_rate_hz, self.demand)
        self.stats.world_ns += time.perf_counter_ns() - tw
        battery = self.world.battery if self.send_battery else None
        out = encode_state_json(self.world.t_s, self.world.state, self.world.position_ned_m(), battery)
        self.stats.frames += 1
        self.stats.total_ns += time.perf_counter_ns() - t0
        return out

    def _note_rate(self, rate_hz: int) -> None:
        """Count each frame-rate change; log a rate once it has held for a second of frames."""
        if rate_hz != self.frame_rate_hz:
            if self.frame_rate_hz is not None:
                self.stats.rate_changes += 1
                log.debug("ArduPilot JSON bridge: frame rate %s -> %d Hz", self.frame_rate_hz, rate_hz)
            self.frame_rate_hz = rate_hz
            self._rate_held = 0
        self._rate_held += 1
        if self._rate_held == rate_hz and rate_hz != self._rate_logged:
            log.info("ArduPilot JSON bridge: frame rate %d Hz (held 1 s; %d changes so far)", rate_hz,
                     self.stats.rate_changes)
            self._rate_logged = rate_hz

    def _note_pwm(self, frame: ServoFrame, usable: bool) -> None:
        """Count frames with unusable PWM; log the first of each run of them, and its end."""
        if usable:
            if self._unsafe_run and self._unsafe_runs <= self.MAX_LOGGED_BAD:
                log.info("ArduPilot JSON bridge: PWM usable again from frame %d, after %d frame(s) flown with "
                         "throttle 0 and neutral surfaces", frame.frame_count, self._unsafe_run)
            self._unsafe_run = 0
            return
        self.stats.unsafe_frames += 1
        self._unsafe_run += 1
        if self._unsafe_run == 1:
            self._unsafe_runs += 1
            if self._unsafe_runs <= self.MAX_LOGGED_BAD:
                log.warning("ArduPilot JSON bridge: frame %d has unusable PWM on the mapped channels %s "
                            "(0 = output not driven yet, as after boot); throttle 0, surfaces neutral until it "
                            "is usable", frame.frame_count, list(frame.pwm_us[:self.mapping.max_channel]))

    def serve(self, duration_s: float | None = None, idle_timeout_s: float = 10.0, max_frames: int | None = None,
              on_frame=None, connect_timeout_s: float | None = None) -> JsonBridgeStats:
        """Answer frames until `duration_s` of physics time, `max_frames`, or a silent peer.

        connect_timeout_s (wall clock, I/O only; default idle_timeout_s): no servo frame at
        all for that long from the start -> BridgeError naming what SITL may be waiting for.
        idle_timeout_s: once frames flow, no datagram for that long -> BridgeError.
        on_frame(world) is called after each answer.
        """
        self.sock.setblocking(False)
        connect_s = idle_timeout_s if connect_timeout_s is None else connect_timeout_s
        connect_deadline = time.monotonic() + connect_s
        while True:
            if duration_s is not None and self.world.t_s >= duration_s:
                break
            if max_frames is not None and self.stats.frames >= max_frames:
                break
            connecting = self.last_frame_count is None
            wait_s = connect_deadline - time.monotonic() if connecting else idle_timeout_s
            if not wait_readable(self.sock, wait_s, self.busy_poll_s):
                if connecting:
                    raise BridgeError(
                        f"no servo packet from ArduPilot SITL on UDP port {self.port} within {connect_s:g} s "
                        f"(--connect-timeout); is SITL running with --model JSON:<this host> and the right "
                        f"--instance? SITL sends nothing until a MAVLink client connects to its SERIAL0 "
                        f"(tcp:0:wait by default): start it with --serial0 tcp:0, or connect MAVProxy or "
                        f"--mission to its TCP port 5760 + 10 * instance")
                who = f"ArduPilot at {self.peer[0]}:{self.peer[1]}" if self.peer else "ArduPilot SITL"
                raise BridgeError(
                    f"{who}: no servo packet on UDP port {self.port} for {idle_timeout_s:g} s "
                    f"(after {self.stats.frames} frames); is SITL still running with --model JSON:<this host> "
                    f"and the right --instance?")
            try:
                data, addr = self.sock.recvfrom(4096)
            except BlockingIOError:  # readable, then gone (a datagram failing its checksum)
                continue
            out = self.handle(data)
            if out is None:
                continue
            self.peer = addr
            self.pacer.pace(self.world.t_s)  # --speed: ArduPilot waits for this answer, so it waits too
            self.stats.paced_s = self.pacer.slept_s
            t0 = time.perf_counter_ns()
            self.sock.sendto(out, addr)
            self.stats.total_ns += time.perf_counter_ns() - t0  # the send is our cost too
            self.stats.answered += 1
            if on_frame is not None:
                on_frame(self.world)
        return self.stats
