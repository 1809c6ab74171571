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
parser or their global dialect). Its clock is the monotonic wall clock: the one
place in the onboard code where wall time is allowed, because a real link's
timeouts are real.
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

    def __init__(self, clock: Callable[[], float] | None, loss_prob: float = 0.0, rng=None):
        self._inbox = bytearray()
        self.peer: MemoryEnd | None = None
        self._clock = clock
        self.closed = False
        self.bytes_written = 0
        self.writes_dropped = 0
        self._loss_prob = loss_prob
        self._rng = rng

    def write(self, data: bytes) -> None:
        if self.closed or self.peer is None or self.peer.closed:
            return  # a closed pipe swallows bytes, like a dead radio link
        if self._loss_prob > 0.0 and self._rng.random() < self._loss_prob:
            self.writes_dropped += 1  # one write = one MAVLink packet: lost whole, as on a radio link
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

    def __init__(self, url: str, connection):
        self.description = url
        self._conn = connection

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
        return b"".join(chunks)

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


def open_url(url: str, *, tcp_retries: int = 2, connect_timeout_s: float = 5.0) -> UrlTransport:
    """Open a real link. An address that cannot be opened raises UserError naming it.

    A TCP peer that refuses is retried `tcp_retries` times (1 s apart, mavutil's rule);
    one that does not answer at all gives up after `connect_timeout_s` per try.
    A peer that opens but never talks is detected by the link's heartbeat timeout.
    """
    kind, where, baud = parse_url(url)
    from pymavlink import mavutil  # imported here: mavutil does work at import time

    previous_timeout = socket.getdefaulttimeout()
    try:
        # mavutil prints its TCP retries on stdout; keep our output clean. Its TCP
        # connect has no timeout of its own: bound it through the socket default.
        with contextlib.redirect_stdout(io.StringIO()):
            if kind == "serial":
                conn = mavutil.mavserial(where, baud=baud, autoreconnect=False)
            else:
                socket.setdefaulttimeout(connect_timeout_s if kind == "tcp" else previous_timeout)
                conn = mavutil.mavlink_connection(f"{kind}:{where}", retries=tcp_retries, source_system=255)
    except Exception as exc:  # socket errors, serial errors: all mean "cannot open this"
        raise UserError(f"cannot open MAVLink link {url}: {exc or type(exc).__name__}") from None
    finally:
        socket.setdefaulttimeout(previous_timeout)
    if kind == "tcp" and getattr(conn, "port", None) is None:
        raise UserError(f"cannot open MAVLink link {url}: connection refused")
    return UrlTransport(url, conn)
