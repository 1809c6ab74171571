"""Byte transports: the lock-step memory pipe and URL links (UDP on localhost, refused TCP)."""

from __future__ import annotations

import socket
import time

import pytest

from cosim.errors import UserError
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.transport import memory_pipe, open_url, parse_url


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_memory_pipe_delivers_in_order_at_the_next_read_only():
    a, b = memory_pipe(lambda: 12.5)
    assert b.read() == b""
    a.write(b"abc")
    a.write(b"de")
    assert b.read() == b"abcde"
    assert b.read() == b""           # read drains
    b.write(b"xy")
    assert a.read() == b"xy" and a.clock() == 12.5
    b.close()
    a.write(b"lost")                 # a closed peer hears nothing
    assert b.read() == b""


def test_memory_pipe_without_clock_says_so():
    a, _ = memory_pipe()
    with pytest.raises(ValueError, match="without a clock"):
        a.clock()


@pytest.mark.parametrize("url, parsed", [
    ("udpin:0.0.0.0:14550", ("udpin", "0.0.0.0:14550", None)),
    ("udpout:127.0.0.1:14551", ("udpout", "127.0.0.1:14551", None)),
    ("tcp:localhost:5760", ("tcp", "localhost:5760", None)),
    ("tcpin:0.0.0.0:5760", ("tcpin", "0.0.0.0:5760", None)),
    ("/dev/ttyUSB0:57600", ("serial", "/dev/ttyUSB0", 57600)),
])
def test_parse_url_accepts_the_usual_forms(url, parsed):
    assert parse_url(url) == parsed


@pytest.mark.parametrize("url", ["udp://1.2.3.4:5", "tcp:localhost", "udpin:host:99999", "banana", "/dev/ttyUSB0"])
def test_parse_url_rejects_with_a_user_error_naming_the_url(url):
    with pytest.raises(UserError, match="MAVLink URL"):
        parse_url(url)


def test_refused_tcp_is_a_user_error():
    port = free_port(socket.SOCK_STREAM)   # nobody listens there now
    with pytest.raises(UserError, match=f"cannot open MAVLink link tcp:127.0.0.1:{port}"):
        open_url(f"tcp:127.0.0.1:{port}")


def test_tcp_keeps_trying_a_port_nobody_listens_on_yet_and_says_so():
    """SITL started after us: each try is on a fresh socket (mavutil's own retry reuses the
    failed one, which Linux answers with ECONNABORTED), and the first failure is reported."""
    port = free_port(socket.SOCK_STREAM)
    said, sleeps, listener = [], [], []

    def sleep(seconds):   # two failed tries, then the autopilot comes up
        sleeps.append(seconds)
        if len(sleeps) == 2:
            listener.append(socket.create_server(("127.0.0.1", port)))

    link = open_url(f"tcp:127.0.0.1:{port}", connect_timeout_s=30.0, report=said.append, sleep=sleep)
    try:
        assert sleeps == [1.0, 1.0]      # the third try connected
        assert len(said) == 1 and f"tcp:127.0.0.1:{port}: nobody is listening yet" in said[0]
        assert "start the autopilot" in said[0] and "5760" in said[0]
    finally:
        link.close()
        listener[0].close()


def test_tcp_that_never_listens_ends_after_the_connect_timeout_naming_the_port():
    port = free_port(socket.SOCK_STREAM)
    said = []
    with pytest.raises(UserError, match=rf"tcp:127.0.0.1:{port}: nobody listened within 1.5 s .* TCP port {port}\?"):
        open_url(f"tcp:127.0.0.1:{port}", connect_timeout_s=1.5, report=said.append)
    assert len(said) == 1


def test_udp_bytes_round_trip_on_localhost():
    port = free_port()
    server = open_url(f"udpin:127.0.0.1:{port}")
    client = open_url(f"udpout:127.0.0.1:{port}")
    try:
        client.write(b"\xfdhello")
        got = b""
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = server.read()
            time.sleep(0.01)
        assert got == b"\xfdhello"
        server.write(b"back")            # udpin answers whoever spoke last
        got = b""
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = client.read()
            time.sleep(0.01)
        assert got == b"back"
    finally:
        server.close()
        client.close()


def test_a_vehicle_that_never_answers_is_a_user_error_after_the_timeout():
    port = free_port()
    link = Link(open_url(f"udpout:127.0.0.1:{port}"))
    with pytest.raises(UserError, match=f"no MAVLink vehicle answered on udpout:127.0.0.1:{port} within 0.3 s"):
        link.wait_vehicle(timeout_s=0.3)
    link.close()


def test_serial_device_url_reads_and_writes_bytes():
    import os

    pytest.importorskip("serial")
    master, slave = os.openpty()
    try:
        link = open_url(f"{os.ttyname(slave)}:57600")
        os.write(master, b"\xfdfrom-autopilot")
        got = b""
        deadline = time.monotonic() + 2.0
        while len(got) < 15 and time.monotonic() < deadline:
            got += link.read()
            time.sleep(0.01)
        assert got == b"\xfdfrom-autopilot"
        link.write(b"to-autopilot")
        assert os.read(master, 64) == b"to-autopilot"
        link.close()
    finally:
        os.close(master)
        os.close(slave)


def test_missing_serial_device_is_a_user_error():
    pytest.importorskip("serial")
    with pytest.raises(UserError, match="cannot open MAVLink link /dev/ttyNOPE0:57600"):
        open_url("/dev/ttyNOPE0:57600")


def test_tcpin_server_and_tcp_client_exchange_bytes():
    port = free_port(socket.SOCK_STREAM)
    server = open_url(f"tcpin:127.0.0.1:{port}")
    client = open_url(f"tcp:127.0.0.1:{port}")
    try:
        client.write(b"\xfdup")
        got = b""
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = server.read()           # accepts the client, then reads
            time.sleep(0.01)
        assert got == b"\xfdup"
        server.write(b"down")
        got = b""
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = client.read()
            time.sleep(0.01)
        assert got == b"down"
    finally:
        client.close()
        server.close()
