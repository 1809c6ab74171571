"""The onboard frame source: probe requests from a capture file or a live interface.

Whatever the source, the mission sees one iterator of `Frame(t_s, mac,
rssi_dbm, seq, channel)`:

- ``pcap:FILE``: a pcap or pcapng capture (cosim/onboard/radio/pcap.py) of link type
  127 (802.11 + radiotap, cosim/onboard/radio/radiotap.py);
- ``iface:NAME``: a Linux monitor-mode interface read through an AF_PACKET raw
  socket (ETH_P_ALL); the kernel hands each frame with its radiotap header, so
  it goes through exactly the parsing path of a capture file;
- ``sim:SCENARIO`` is built by the co-simulation, not here (this package never
  imports cosim.sim).

Only probe requests (type 0, subtype 4) become frames; every other packet is
counted in `stats.skipped` by reason. Each frame carries its information
elements (`Frame.ies`, cosim/probe_ies.py: what identifies the phone behind a
random address); a probe request whose elements are malformed or truncated is
skipped as "bad_ie". MAC allow / deny lists filter sources.
A damaged capture delivers every frame before the damage, then raises
UserError (iterating), or returns it in `.error` (read_capture).
"""

from __future__ import annotations

import mmap
import re
import select
import socket
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

from cosim.errors import UserError
from cosim.onboard.radio import pcap as pcapfile
from cosim.frames import Frame
from cosim.probe_ies import BadIEs, parse_ies
from cosim.onboard.radio.radiotap import FLAG_BAD_FCS, FLAG_FCS, RadiotapError, fcs_ok, layout_key, mhz_to_channel, walk

MAC_RE = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")
ETH_P_ALL = 0x0003
ARPHRD_IEEE80211_RADIOTAP = 803
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_OTHER_TYPE = {0: "other_management", 1: "control", 2: "data", 3: "extension"}
IE_CACHE_SIZE = 4096  # distinct element lists remembered (a phone repeats its own; directed SSIDs add a few)


@dataclass
class SnifferStats:
    """frames: packets seen; probe_requests: frames delivered; skipped: reason -> count.
    frames == probe_requests + sum(skipped.values())."""

    frames: int = 0
    probe_requests: int = 0
    skipped: Counter = field(default_factory=Counter)


def fcs_hint(stats: SnifferStats) -> str | None:
    """One line when most frames failed the FCS check, naming the option that keeps them; else None.

    Public datasets that rewrite addresses for anonymity (e.g. the Baccichet et al.
    probe-request captures) keep the old checksum: every frame then fails the check
    and the capture seems to hold no probe request at all."""
    bad = stats.skipped.get("bad_fcs", 0)
    if stats.frames == 0 or 2 * bad <= stats.frames:
        return None
    return (f"{bad} of {stats.frames} frames failed the FCS check: the capture's addresses may have been "
            "rewritten (anonymised) without a new checksum; --no-fcs-check keeps them")


def normalise_macs(macs: Iterable[str] | None, what: str) -> frozenset[str] | None:
    """MAC list from the user -> lower-case set; UserError naming the bad entry."""
    if macs is None:
        return None
    out = set()
    for m in macs:
        mm = str(m).strip().lower().replace("-", ":")
        if not MAC_RE.match(mm):
            raise UserError(f"{what}: {m!r} is not a MAC address like 02:00:00:00:00:01")
        out.add(mm)
    return frozenset(out)


class _Parser:
    """The per-packet path shared by every source: radiotap -> 802.11 -> Frame.

    Layouts are cached by (it_len, present words), so a capture whose frames
    share a radiotap layout (the usual case) walks the header once."""

    def __init__(self, allow_macs=None, deny_macs=None, verify_fcs: bool = True):
        self.allow = normalise_macs(allow_macs, "allow list")
        self.deny = normalise_macs(deny_macs, "deny list") or frozenset()
        self.verify_fcs = verify_fcs
        self.stats = SnifferStats()
        self._layouts: dict = {}
        self._macs: dict = {}
        self._chan: dict = {}
        self._ies: dict = {}
        self.radiotap_seen = False

    def frames(self, recs) -> Iterator[Frame]:
        """recs: iterable of (t_s, linktype, buf, start, end) -> probe-request Frames."""
        stats = self.stats
        skipped = stats.skipped
        layouts, macs, chans, ies_cache = self._layouts, self._macs, self._chan, self._ies
        allow, deny, verify = self.allow, self.deny, self.verify_fcs
        u16, u32 = _U16.unpack_from, _U32.unpack_from
        for t_s, lt, buf, s, e in recs:
            stats.frames += 1
            if lt != 127:
                skipped["not_radiotap"] += 1
                continue
            self.radiotap_seen = True
            try:
                if e - s < 8:
                    raise RadiotapError("short_radiotap")
                key = buf[s + 2 : s + 8] if not u32(buf, s + 4)[0] >> 31 else layout_key(buf, s)
                lay = layouts.get(key)
                if lay is None:
                    lay = walk(buf, s, e)
                    if lay.cacheable:
                        layouts[key] = lay
                elif s + lay.length > e:
                    raise RadiotapError("bad_radiotap_length")
            except RadiotapError as exc:
                skipped[exc.args[0]] += 1
                continue
            except struct.error:
                skipped["bad_radiotap_length"] += 1
                continue
            h = s + lay.length
            flags = buf[s + lay.flags] if lay.flags >= 0 else 0
            end = e - 4 if flags & FLAG_FCS else e
            if end - h < 1:
                skipped["short_frame"] += 1
                continue
            fc0 = buf[h]
            if fc0 != 0x40:  # version 0, type 0 (management), subtype 4 (probe request)
                skipped[_OTHER_TYPE[(fc0 >> 2) & 3] if fc0 & 3 == 0 else "bad_80211_version"] += 1
                continue
            if end - h < 24:
                skipped["short_frame"] += 1
                continue
            if flags & FLAG_BAD_FCS or (verify and flags & FLAG_FCS and not fcs_ok(buf, h, e)):
                skipped["bad_fcs"] += 1
                continue
            if lay.signal < 0:
                skipped["no_antenna_signal"] += 1
                continue
            mb = buf[h + 10 : h + 16]
            mac = macs.get(mb)
            if mac is None:
                mac = macs[mb] = bytes(mb).hex(":")
            if mac in deny:
                skipped["denied_mac"] += 1
                continue
            if allow is not None and mac not in allow:
                skipped["not_in_allow_list"] += 1
                continue
            body = bytes(buf[h + 24 : end])
            ies = ies_cache.get(body)
            if ies is None:
                try:
                    ies = parse_ies(body, 0, len(body))
                except BadIEs as exc:
                    skipped[exc.args[0]] += 1
                    continue
                if len(ies_cache) >= IE_CACHE_SIZE:
                    ies_cache.clear()
                ies_cache[body] = ies
            rssi = buf[s + lay.signal]
            if lay.channel >= 0:
                mhz = u16(buf, s + lay.channel)[0]
                ch = chans.get(mhz)
                if ch is None:
                    ch = chans[mhz] = mhz_to_channel(mhz)
            elif lay.xchannel >= 0:
                ch = buf[s + lay.xchannel + 6]
            else:
                ch = 0
            stats.probe_requests += 1
            yield Frame(t_s, mac, rssi - 256 if rssi > 127 else rssi, u16(buf, h + 22)[0] >> 4, ch, ies)


class CaptureSource:
    """Probe requests of a pcap / pcapng file. Iterate for Frames; `.stats` and
    `.error` (the damage message, once iteration met it) are filled as it goes.

    Opening checks the file: missing, not a capture, or a pcap whose link type
    is not radiotap -> UserError at once."""

    def __init__(self, path: str | Path, allow_macs=None, deny_macs=None, verify_fcs: bool = True):
        self.path = Path(path)
        self.name = str(path)
        self._parser = _Parser(allow_macs, deny_macs, verify_fcs)
        self.error: str | None = None
        try:
            with self.path.open("rb") as fh:
                size = self.path.stat().st_size
                self._buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        except IsADirectoryError:
            raise UserError(f"{self.name}: is a directory, not a capture file") from None
        except OSError as exc:
            raise UserError(f"{self.name}: cannot open capture: {exc.strerror}") from None
        self.kind = pcapfile.capture_kind(self._buf, self.name)
        if self.kind == "pcap":
            lt = pcapfile.pcap_linktype(self._buf, self.name)
            if lt != pcapfile.LINKTYPE_RADIOTAP:
                raise UserError(_no_radiotap(self.name, lt))

    @property
    def stats(self) -> SnifferStats:
        return self._parser.stats

    def __iter__(self) -> Iterator[Frame]:
        p = self._parser
        p.stats, p.radiotap_seen, self.error = SnifferStats(), False, None  # each pass reads the file afresh
        try:
            yield from p.frames(pcapfile.records(self._buf, self.name))
        except UserError as exc:
            self.error = f"{exc} ({p.stats.probe_requests} probe requests before it were delivered)"
            raise UserError(self.error) from None
        if p.stats.frames and not p.radiotap_seen:
            self.error = _no_radiotap(self.name, None)
            raise UserError(self.error)

    def close(self) -> None:
        if isinstance(self._buf, mmap.mmap):
            self._buf.close()


def _no_radiotap(name: str, lt: int | None) -> str:
    what = f"link type {lt} ({pcapfile.linktype_name(lt)})" if lt is not None else "no interface of link type 127"
    return (f"{name}: {what}, not 127 (802.11 + radiotap): it carries no signal strength; "
            "capture in monitor mode with radiotap headers (e.g. tcpdump -i wlan1mon -y IEEE802_11_RADIO)")


@dataclass
class CaptureResult:
    """frames: every probe request read (also those before any damage);
    stats; error: None, or the one clear message of what went wrong."""

    frames: list[Frame]
    stats: SnifferStats
    error: str | None


def read_capture(path: str | Path, allow_macs=None, deny_macs=None, verify_fcs: bool = True) -> CaptureResult:
    """Read a whole capture; never raises for the file's content (see .error)."""
    frames: list[Frame] = []
    try:
        src = CaptureSource(path, allow_macs, deny_macs, verify_fcs)
    except UserError as exc:
        return CaptureResult(frames, SnifferStats(), str(exc))
    try:
        frames.extend(src)
    except UserError as exc:
        return CaptureResult(frames, src.stats, str(exc))
    finally:
        src.close()
    return CaptureResult(frames, src.stats, None)


def open_monitor_socket(iface: str) -> socket.socket:
    """AF_PACKET raw socket on a monitor-mode interface (radiotap link layer)."""
    try:
        sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    except PermissionError:
        raise UserError(f"iface:{iface}: opening a raw socket needs root or CAP_NET_RAW") from None
    except (AttributeError, OSError) as exc:
        raise UserError(f"iface:{iface}: raw packet sockets are not available here ({exc})") from None
    try:
        sock.bind((iface, 0))
    except OSError as exc:
        sock.close()
        raise UserError(f"iface:{iface}: no such network interface ({exc.strerror})") from None
    hatype = sock.getsockname()[3]
    if hatype != ARPHRD_IEEE80211_RADIOTAP:
        sock.close()
        raise UserError(f"iface:{iface}: not a monitor-mode interface with radiotap headers (ARPHRD {hatype}, "
                        f"want {ARPHRD_IEEE80211_RADIOTAP}); e.g. iw dev {iface} set type monitor")
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    return sock


class LiveSource:
    """Probe requests from a live monitor-mode interface.

    sock: an already open socket (tests pass one end of a socketpair into which
    a pcap is replayed); else iface is opened with open_monitor_socket.
    clock: () -> t_s stamping each frame (the mission passes the vehicle's
    clock); without one, the kernel's receive time stamp (SO_TIMESTAMPNS) is
    used, as a capture file would record it."""

    BUF_SIZE = 65536

    def __init__(self, iface: str, allow_macs=None, deny_macs=None, clock: Callable[[], float] | None = None,
                 sock: socket.socket | None = None, verify_fcs: bool = True):
        self.iface = iface
        self._parser = _Parser(allow_macs, deny_macs, verify_fcs)
        self._sock = sock if sock is not None else open_monitor_socket(iface)
        self._clock = clock
        self.closed = False

    @property
    def stats(self) -> SnifferStats:
        return self._parser.stats

    def _stamp(self, anc) -> float:
        if self._clock is not None:
            return float(self._clock())
        for level, kind, data in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
                sec, nsec = struct.unpack("qq", data[:16])
                return (sec * 1_000_000_000 + nsec) / 1_000_000_000
        return 0.0

    def _packets(self, timeout_s: float | None) -> Iterator[tuple[float, int, bytes, int, int]]:
        """Packets available now (waiting at most timeout_s for the first; None = block)."""
        wait = timeout_s
        while not self.closed:
            r, _, _ = select.select([self._sock], [], [], wait)
            if not r:
                return
            data, anc, _flags, _addr = self._sock.recvmsg(self.BUF_SIZE, socket.CMSG_SPACE(16))
            if not data:  # the peer closed (replay) or the interface went away
                self.closed = True
                return
            yield self._stamp(anc), pcapfile.LINKTYPE_RADIOTAP, data, 0, len(data)
            wait = 0.0

    def poll(self, timeout_s: float = 0.0) -> list[Frame]:
        """Frames received so far, waiting at most timeout_s for the first packet."""
        return list(self._parser.frames(self._packets(timeout_s)))

    def __iter__(self) -> Iterator[Frame]:
        while not self.closed:
            yield from self._parser.frames(self._packets(None))

    def close(self) -> None:
        self.closed = True
        self._sock.close()


def open_source(spec: str, allow_macs=None, deny_macs=None, clock: Callable[[], float] | None = None,
                verify_fcs: bool = True):
    """'pcap:FILE' -> CaptureSource; 'iface:NAME' -> LiveSource. UserError otherwise.
    verify_fcs=False trusts every frame's FCS (--no-fcs-check), for either kind."""
    kind, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise UserError(f"sniffer source {spec!r}: expected pcap:FILE or iface:NAME")
    if kind == "pcap":
        return CaptureSource(rest, allow_macs, deny_macs, verify_fcs)
    if kind == "iface":
        return LiveSource(rest, allow_macs, deny_macs, clock=clock, verify_fcs=verify_fcs)
    if kind == "sim":
        raise UserError(f"sniffer source {spec!r}: sim: sources are made by the co-simulation, not by the onboard sniffer")
    raise UserError(f"sniffer source {spec!r}: unknown kind {kind!r}; expected pcap:FILE or iface:NAME")
