"""Byte transports for MAVLink: an in-memory lock-step pipe and real links by URL.

A transport moves raw bytes and nothing else; parsing and encoding live in the
command layer (`link.py`) and the vehicle endpoint. Both kinds offer:

    write(data: bytes) -> None     queue/send bytes to the other end
    read() -> bytes                everything that has arrived, never blocks ('' if none)
    close() -> None
    clock() -> float               seconds; the clock timeouts are measured on
    description: str               for error messages ('memory', 'udpin:0.0.0.0:14550')

`memory_pipe(clock)` returns two connected ends. What one end writes, the other
reads at its next `read()`: no threads, no buffering surprises, so a lock-stepped
co-simulation is deterministic. Its clock is the simulation's, handed in.
`memory_pipe(clock, loss_prob=0.2, rng=...)` loses whole packets at random (seeded),
to test the retry logic against a poor radio link.

`open_url(url)` opens `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT`,
`tcpin:HOST:PORT` or a serial device (`/dev/ttyUSB0:57600`, `COM3:57600`) through
pymavlink's `mavutil` connections, used only as byte pipes (we never use their
parser or their global dialect). `open_url(url, connect_timeout_s=60.0,
report=print_to_stderr)` keeps trying a TCP peer that is not listening yet (an
autopilot SITL started after us) and says so, instead of failing at once. Its
clock is the monotonic wall clock: the one place in the onboard code where wall
time is allowed, because a real link's timeouts are real.
"""

from __future__ import annotations

import contextlib
import io
import re
import socket
import time
from collections.abc import Callable

from cosim.errors import UserError

URL_SCHEMES = ("udpin:", "udpout:", "tcp:", "tcpin:")
_SERIAL_RE = re.compile(r"^(?P<dev>(/dev/[^:]+)|(COM\d+)):(?P<baud>\d+)$")
_HOSTPORT_RE = re.compile(r"^[A-Za-z0-9_.\-]+:\d{1,5}$")


class MemoryEnd:
    """One end of an in-memory byte pipe (see `memory_pipe`)."""

    description = "memory"
    # What may wait unread at an end. A lock-stepped peer reads every tick (a few hundred bytes);
    # a writer that floods a reader that stopped reading loses its writes past this, counted
    # in `writes_dropped_full`, as a radio's full buffer drops packets - memory stays bounded.
    MAX_INBOX_BYTES = 1 << 20

    def __init__(self, clock: Callable[[], float] | None, loss_prob: float = 0.0, rng=None):
        self._inbox = bytearray()
        self.peer: MemoryEnd | None = None
        self._clock = clock
        self.closed = False
        self.bytes_written = 0
        self.writes_dropped = 0
        self.writes_dropped_full = 0
        self._loss_prob = loss_prob
        self._rng = rng

    def write(self, data: bytes) -> None:
        if self.closed or self.peer is None or self.peer.closed:
            return  # a closed pipe swallows bytes, like a dead radio link
        if self._loss_prob > 0.0 and self._rng.random() < self._loss_prob:
            self.writes_dropped += 1  # one write = one MAVLink packet: lost whole, as on a radio link
            return
        if len(self.peer._inbox) + len(data) > self.MAX_INBOX_BYTES:
            self.writes_dropped_full += 1
            return
        self.peer._inbox += data
        self.bytes_written += len(data)

    def read(self) -> bytes:
        if not self._inbox:
            return b""
        data = bytes(self._inbox)
        self._inbox.clear()
        return data

    def close(self) -> None:
        self.closed = True

    def clock(self) -> float:
        if self._clock is None:
            raise ValueError("this memory pipe was made without a clock; pass memory_pipe(clock=...)")
        return self._clock()


def memory_pipe(clock: Callable[[], float] | None = None, *, loss_prob: float = 0.0,
                rng=None) -> tuple[MemoryEnd, MemoryEnd]:
    """Two connected in-memory ends (a, b). `clock` (simulation seconds) serves both.

    loss_prob: chance that a write (one packet) is lost, each direction, drawn from
    `rng` (a numpy Generator; required when loss_prob > 0) - a lossy radio link.
    """
    if not 0.0 <= loss_prob < 1.0:
        raise ValueError(f"loss_prob = {loss_prob!r} must be in [0, 1)")
    if loss_prob > 0.0 and rng is None:
        raise ValueError("a lossy memory pipe needs rng (a numpy Generator) for its draws")
    a, b = MemoryEnd(clock, loss_prob, rng), MemoryEnd(clock, loss_prob, rng)
    a.peer, b.peer = b, a
    return a, b


class UrlTransport:
    """A real MAVLink link (UDP, TCP, serial) as a non-blocking byte pipe.

    Wraps one `mavutil` connection object; only its raw `recv`/`write` are used.
    """

    _MAX_READS_PER_CALL = 256  # UDP gives one datagram per recv; bound the loop
    # A `udpin:` link (pymavlink's mavudp server) sends every packet to each address that ever
    # wrote to it, and remembers them all: one datagram from each of 10 000 source ports would
    # make it send everything 10 000 times, its memory growing with them. Keep the most
    # recently heard few (a ground station, a companion, MAVProxy); `peers_dropped` counts the rest.
    MAX_UDP_PEERS = 8

    def __init__(self, url: str, connection):
        self.description = url
        self._conn = connection
        self.peers_dropped = 0

    def write(self, data: bytes) -> None:
        try:
            self._conn.write(data)
        except OSError as exc:
            raise UserError(f"MAVLink link {self.description}: cannot send ({exc})") from None

    def read(self) -> bytes:
        chunks = []
        for _ in range(self._MAX_READS_PER_CALL):
            try:
                data = self._conn.recv(4096)
            except OSError as exc:
                raise UserError(f"MAVLink link {self.description}: cannot receive ({exc})") from None
            if not data:
                break
            chunks.append(data if isinstance(data, bytes) else bytes(data, "latin-1"))
        self._bound_udp_peers()
        return b"".join(chunks)

    def _bound_udp_peers(self) -> None:
        peers = getattr(self._conn, "clients", None)
        if peers is None or len(peers) <= self.MAX_UDP_PEERS:
            return
        alive = getattr(self._conn, "clients_last_alive", {})
        keep = sorted(peers, key=lambda a: alive.get(a, 0.0), reverse=True)[:self.MAX_UDP_PEERS]
        for address in peers - set(keep):
            alive.pop(address, None)
            self.peers_dropped += 1
        self._conn.clients = set(keep)

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass

    @staticmethod
    def clock() -> float:
        return time.monotonic()


def parse_url(url: str) -> tuple[str, str, int | None]:
    """'udpin:0.0.0.0:14550' -> ('udpin', '0.0.0.0:14550', None); serial -> ('serial', dev, baud).

    Raises UserError naming the URL when it is not one we can open.
    """
    for scheme in URL_SCHEMES:
        if url.startswith(scheme):
            rest = url[len(scheme):]
            if not _HOSTPORT_RE.match(rest) or not 0 < int(rest.rsplit(":", 1)[1]) < 65536:
                raise UserError(f"MAVLink URL {url!r}: expected {scheme}HOST:PORT, e.g. {scheme}127.0.0.1:14550")
            return scheme[:-1], rest, None
    m = _SERIAL_RE.match(url)
    if m:
        return "serial", m.group("dev"), int(m.group("baud"))
    raise UserError(f"MAVLink URL {url!r} is not understood: use udpin:HOST:PORT, udpout:HOST:PORT, "
                    "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device like /dev/ttyUSB0:57600")


TCP_RETRY_PERIOD_S = 1.0   # a TCP peer not listening yet is tried again this often
TCP_REPORT_PERIOD_S = 10.0  # and the wait is reported this often


def open_url(url: str, *, connect_timeout_s: float = 0.0, attempt_timeout_s: float = 5.0,
             report: Callable[[str], None] | None = None, sleep: Callable[[float], None] = time.sleep) -> UrlTransport:
    """Open a real link. An address that cannot be opened raises UserError naming it.

    A TCP peer that is not listening (refused, reset, unreachable) is tried again
    every TCP_RETRY_PERIOD_S, each time on a fresh socket, until `connect_timeout_s`
    has passed (0: one try only); `report(text)` hears when the waiting starts and
    every TCP_REPORT_PERIOD_S after. Each try gives up after `attempt_timeout_s`
    (a host that does not answer at all). A peer that opens but never talks is
    detected by the link's heartbeat timeout.
    """
    kind, where, baud = parse_url(url)
    t0 = time.monotonic()
    t_report = None
    while True:
        try:
            return UrlTransport(url, _connect(kind, where, baud, attempt_timeout_s))
        except OSError as exc:  # socket errors, serial errors: all mean "cannot open this"
            reason = str(exc) or type(exc).__name__
            waited_s = time.monotonic() - t0
            if kind != "tcp" or waited_s + TCP_RETRY_PERIOD_S > connect_timeout_s:
                if kind == "tcp" and connect_timeout_s > 0:
                    raise UserError(f"cannot open MAVLink link {url}: nobody listened within {connect_timeout_s:g} s "
                                    f"(last try: {reason}); is the autopilot running and serving MAVLink on TCP port "
                                    f"{where.rsplit(':', 1)[1]}? (ArduPilot SITL: 5760 + 10 x instance)") from None
                raise UserError(f"cannot open MAVLink link {url}: {reason}") from None
            if report is not None and (t_report is None or waited_s - t_report >= TCP_REPORT_PERIOD_S):
                if t_report is None:
                    report(f"MAVLink {url}: nobody is listening yet ({reason}); trying again every "
                           f"{TCP_RETRY_PERIOD_S:g} s for up to {connect_timeout_s:g} s - start the autopilot "
                           f"(ArduPilot SITL serves MAVLink on TCP 5760 + 10 x instance)")
                else:
                    report(f"MAVLink {url}: still nobody listening after {waited_s:.0f} s")
                t_report = waited_s
            sleep(TCP_RETRY_PERIOD_S)


def _connect(kind: str, where: str, baud: int | None, attempt_timeout_s: float):
    """One try at opening a mavutil connection; OSError when it cannot be opened."""
    from pymavlink import mavutil  # imported here: mavutil does work at import time

    previous_timeout = socket.getdefaulttimeout()
    try:
        # mavutil prints its TCP retries on stdout; keep our output clean. Its TCP
        # connect has no timeout of its own: bound it through the socket default.
        # retries=0 is one try: mavutil retries on the socket of the failed connect,
        # which Linux answers with ECONNABORTED, so open_url retries with a new one.
        with contextlib.redirect_stdout(io.StringIO()):
            if kind == "serial":
                conn = mavutil.mavserial(where, baud=baud, autoreconnect=False)
            else:
                socket.setdefaulttimeout(attempt_timeout_s if kind == "tcp" else previous_timeout)
                conn = mavutil.mavlink_connection(f"{kind}:{where}", retries=0, source_system=255)
    except OSError:
        raise
    except Exception as exc:  # serial errors and the like: "cannot open this" too
        raise OSError(str(exc) or type(exc).__name__) from None
    finally:
        socket.setdefaulttimeout(previous_timeout)
    if kind == "tcp" and getattr(conn, "port", None) is None:
        raise ConnectionRefusedError("connection refused")
    return conn
