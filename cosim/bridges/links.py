"""Byte links for the PX4 bridge: a TCP server (PX4 SITL connects to us), a serial port (HITL),
and a UDP sender (our battery to one of PX4 SITL's MAVLink ports).

PX4 SITL's simulator_mavlink module is the TCP *client* (`simulator_mavlink start -c
4560+i`, retrying every 0.5 ms), so the simulator listens. On a real board with
SYS_HITL=1 the same MAVLink goes over the board's USB serial port.
Timeouts here are wall-clock I/O deadlines only; they never change a result,
they only decide when to give up on a silent peer.
"""

from __future__ import annotations

import os
import select
import socket
import time

from cosim.bridges.errors import BridgeError, PeerClosed

PX4_BASE_PORT = 4560
# PX4 SITL's "onboard link to camera" MAVLink instance listens on UDP 14280 + instance
# (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink); nothing of ours uses it otherwise.
PX4_BATTERY_BASE_PORT = 14280
DEFAULT_BUSY_POLL_US = 1000


def wait_readable(fileobj, timeout_s: float, busy_poll_s: float = 0.0) -> bool:
    """True once fileobj has data to read, False after timeout_s (wall clock).

    The first busy_poll_s of the wait polls (yielding the core to anything runnable)
    instead of sleeping. In lock-step the answer usually comes within a fraction of a
    millisecond, and a process that sleeps for it pays on waking: a scheduler wake-up
    and, on a virtual machine, a halted vCPU whose caches come back cold, which more
    than doubled our per-frame work (docs/benchmarks.md, issue 6). The price is that
    our core stays busy while the peer computes; 0 turns polling off.
    """
    timeout_s = max(timeout_s, 0.0)
    if busy_poll_s > 0.0:
        start = time.perf_counter()
        end = start + min(busy_poll_s, timeout_s)
        while True:
            if select.select([fileobj], [], [], 0.0)[0]:
                return True
            now = time.perf_counter()
            if now >= end:
                break
            os.sched_yield()
        timeout_s = max(timeout_s - (now - start), 0.0)
    return bool(select.select([fileobj], [], [], timeout_s)[0])


class TcpServerLink:
    """Listen on host:port (0 = ephemeral), accept one peer, exchange bytes with it."""

    def __init__(self, host: str = "127.0.0.1", port: int = PX4_BASE_PORT,
                 busy_poll_us: float = DEFAULT_BUSY_POLL_US):
        self.busy_poll_s = max(float(busy_poll_us), 0.0) * 1e-6
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as exc:
            self.server.close()
            raise BridgeError(f"cannot listen on TCP {host}:{port} for PX4: {exc}") from None
        self.server.listen(1)
        self.host, self.port = self.server.getsockname()[:2]
        self.conn: socket.socket | None = None
        self.peer = None

    def describe(self) -> str:
        return f"TCP {self.host}:{self.port}"

    def accept(self, timeout_s: float) -> None:
        if self.conn is not None:  # a new PX4 after the last one left
            self.conn.close()
            self.conn = None
        self.server.settimeout(timeout_s)
        try:
            conn, addr = self.server.accept()
        except socket.timeout:
            raise BridgeError(f"no PX4 connected to TCP {self.host}:{self.port} within {timeout_s:g} s; "
                              f"start PX4 SITL (simulator_mavlink connects to 4560 + instance)") from None
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # lock-step: one small frame at a time
        self.conn, self.peer = conn, addr

    def send(self, data: bytes) -> None:
        try:
            self.conn.sendall(data)
        except OSError as exc:
            raise PeerClosed(f"PX4 at {self.peer} went away while we were sending: {exc}") from None

    def recv(self, timeout_s: float) -> bytes:
        """Bytes available within timeout_s (b'' if none). Raises BridgeError when the peer closed."""
        if not wait_readable(self.conn, timeout_s, self.busy_poll_s):
            return b""
        try:
            data = self.conn.recv(65536)
        except OSError as exc:
            raise PeerClosed(f"PX4 at {self.peer}: connection error {exc}") from None
        if not data:
            raise PeerClosed(f"PX4 at {self.peer} closed the connection")
        return data

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


DEFAULT_BAUD = 921600  # PX4's USB MAVLink instance; the USB CDC link ignores it anyway


def parse_serial_spec(spec: str) -> tuple[str, int]:
    """'/dev/ttyACM0:921600' -> ('/dev/ttyACM0', 921600); '/dev/ttyACM0' -> (..., DEFAULT_BAUD).

    Only an all-digit tail is a baud rate (by-path device names contain colons too).
    Raises BridgeError for an empty device or a baud rate out of range.
    """
    device, sep, baud = spec.rpartition(":")
    if sep and device and baud.isdigit():
        rate = int(baud)
        if not 1200 <= rate <= 12_000_000:
            raise BridgeError(f"--serial {spec!r}: baud rate {rate} is out of range (1200..12000000)")
        return device, rate
    if not spec.strip():
        raise BridgeError("--serial: empty device name (DEVICE[:BAUD], e.g. /dev/ttyACM0:921600)")
    return spec, DEFAULT_BAUD


class SerialLink:
    """A serial device (PX4 HITL over USB): DEVICE or DEVICE:BAUD, default 921600 baud."""

    def __init__(self, spec: str):
        try:
            import serial  # pyserial, a pymavlink dependency
        except ImportError:  # pragma: no cover - depends on the install
            raise BridgeError("--serial needs pyserial (pip install pyserial)") from None
        self.device, self.baud = parse_serial_spec(spec)
        try:
            self.port = serial.Serial(self.device, self.baud, timeout=0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise BridgeError(f"cannot open serial port {self.device} at {self.baud} baud: {exc}") from None
        self.peer = self.device

    def describe(self) -> str:
        return f"serial {self.device} @ {self.baud}"

    def accept(self, timeout_s: float) -> None:
        return None  # a serial line is there or not; the first HEARTBEAT tells

    def send(self, data: bytes) -> None:
        self.port.write(data)

    def recv(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.port.fileno()], [], [], max(timeout_s, 0.0))
        if not r:
            return b""
        return self.port.read(self.port.in_waiting or 1)

    def close(self) -> None:
        self.port.close()


class UdpSender:
    """Datagrams to one UDP address; whatever comes back is read and dropped.

    Our BATTERY_STATUS goes this way to a MAVLink instance of PX4 SITL. That instance
    takes the first local sender as its partner and streams to it, so the replies are
    drained on every send (non-blocking) rather than left to fill the socket buffer.
    """

    def __init__(self, host: str, port: int):
        self.host, self.port = host, int(port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.dropped = 0  # datagrams PX4 sent back

    def describe(self) -> str:
        return f"UDP {self.host}:{self.port}"

    def aim(self, host: str) -> None:
        """Send to `host` from now on (the address PX4 connected from)."""
        self.host = host

    def send(self, data: bytes) -> None:
        """One datagram; raises OSError if the kernel refuses it (the caller counts it)."""
        while True:
            try:
                self.sock.recv(65536)
                self.dropped += 1
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # an ICMP error reported on the socket: nothing to read
                break
        self.sock.sendto(data, (self.host, self.port))

    def close(self) -> None:
        self.sock.close()
