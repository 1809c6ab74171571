"""MAVLink 2 message signing for both sides of the link: the key file, and pymavlink's signing set up.

The key file holds a passphrase (one word of printable ASCII, surrounding whitespace ignored); the
32-byte secret key is its SHA-256, exactly as MAVProxy's `signing setup PASSPHRASE` makes it
(MAVProxy/modules/mavproxy_signing.py: `passphrase_to_key`), so the same file keys MAVProxy,
ArduPilot (sent to it by SETUP_SIGNING) and us. See docs/security.md.

    key = read_key_file("secret.key")
    checker = enable_signing(mav, key, unix_clock=time.time)   # mav: a pymavlink dialect MAVLink
    ... each tick: checker.advance() ...; checker.refused -> {'unsigned': n, 'bad_signature': n, 'replayed': n}

What the MAVLink signing spec (mavlink.io/en/guide/message_signing.html) and ArduPilot
(GCS_Signing.cpp, mavlink_helpers.h `mavlink_signature_check`) do, and so do we:
- every packet we send is signed; its 48-bit timestamp counts 10 us since 2015-01-01 UTC and
  never goes back (pymavlink adds one per packet; `advance()` moves it on with the clock);
- a packet is accepted if its signature is right *and* its timestamp is newer than the last
  one from the same (link id, system, component); a stream we have not heard yet is accepted
  if it is at most one minute behind our own timestamp - an old capture replayed is refused;
- unsigned packets are refused, except RADIO_STATUS (a radio modem cannot sign; ArduPilot and
  MAVProxy take it unsigned).

One repair of pymavlink 2.4's `check_signature`: it records a stream's timestamp *before*
checking the signature, so one wrongly signed packet with a far-future timestamp would make
every later genuine packet of that stream look like a replay (a denial of service). Ours
checks the signature first, as the C library does.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import UserError

SIGNING_EPOCH_UNIX_S = 1_420_070_400          # 2015-01-01 00:00:00 UTC
NEW_STREAM_MAX_BEHIND_10US = 6000 * 1000      # one minute, in the timestamp's 10 us units
RADIO_STATUS_ID = 109                         # MAVLINK_MSG_ID_RADIO_STATUS: taken unsigned
UNSIGNED_ALLOWED = frozenset({RADIO_STATUS_ID})
_STAMP = struct.Struct("<IH")


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256 of its ASCII bytes (MAVProxy's rule)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def read_key_file(path: str | Path) -> bytes:
    """A passphrase file -> the signing key. UserError naming the file when it cannot be one."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"signing key file {path} not found (create it: see docs/security.md)") from None
    except OSError as exc:
        raise UserError(f"signing key file {path}: {exc.strerror}") from None
    try:
        passphrase = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise UserError(f"signing key file {path}: the passphrase must be ASCII (as MAVProxy reads it)") from None
    if not passphrase:
        raise UserError(f"signing key file {path} is empty: it holds the passphrase, e.g. the output of "
                        "`openssl rand -hex 16`")
    if any(c.isspace() or not c.isprintable() for c in passphrase):
        raise UserError(f"signing key file {path}: the passphrase must be one word of printable characters "
                        "(`signing setup PASSPHRASE` in MAVProxy takes one word)")
    return passphrase_to_key(passphrase)


def timestamp_10us(unix_s: float) -> int:
    """UNIX seconds -> the signing timestamp (10 us units since 2015-01-01 UTC)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass
class SignatureCheck:
    """The signing state of one pymavlink MAVLink object; made by `enable_signing`.

    refused: packets refused, by reason ('unsigned', 'bad_signature', 'replayed', and
    'unknown_message': pymavlink hands on a message id it has no definition for *before* it
    checks the signature, so the endpoints drop those themselves - see `unverifiable`).
    """

    mav: object
    key: bytes
    unix_clock: Callable[[], float]

    def __post_init__(self):
        self.refused = {"unsigned": 0, "bad_signature": 0, "replayed": 0, "unknown_message": 0}
        self._failed = False   # the packet being decoded failed its signature (see allow_unsigned)

    def unverifiable(self, msg) -> bool:
        """True (and counted) for a message pymavlink could not check: an unknown id."""
        if msg.get_type().startswith("UNKNOWN_"):
            self.refused["unknown_message"] += 1
            return True
        return False

    def advance(self) -> None:
        """Move our timestamp on with the clock (it never goes back)."""
        s = self.mav.signing
        s.timestamp = max(s.timestamp, timestamp_10us(self.unix_clock()))

    def check_signature(self, msgbuf, src_system: int, src_component: int) -> bool:
        """pymavlink's check, in the C library's order: signature first, then the timestamp rule."""
        s = self.mav.signing
        link_id = msgbuf[-13]
        lo, hi = _STAMP.unpack(bytes(msgbuf[-12:-6]))
        timestamp = lo + (hi << 32)
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        self._failed = True
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self.refused["bad_signature"] += 1
            return False
        stream = (link_id, src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if (last is not None and timestamp <= last) or (
                last is None and timestamp + NEW_STREAM_MAX_BEHIND_10US < s.timestamp):
            self.refused["replayed"] += 1
            return False
        self._failed = False
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        return True

    def allow_unsigned(self, _mav, msg_id: int) -> bool:
        """pymavlink asks this for every packet without a good signature."""
        failed, self._failed = self._failed, False
        if msg_id in UNSIGNED_ALLOWED:
            return True
        if not failed:
            self.refused["unsigned"] += 1
        return False


def enable_signing(mav, key: bytes, *, unix_clock: Callable[[], float], link_id: int = 0) -> SignatureCheck:
    """Sign everything `mav` sends and refuse what is not signed with `key` (see the module docstring).

    unix_clock: UNIX seconds for the timestamps - the wall clock on a real link, a deterministic
    one (a fixed epoch + simulated time) in a lock-stepped co-simulation.
    """
    if len(key) != 32:
        raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id {link_id} must be in 0..255")
    if not math.isfinite(unix_clock()):
        raise ValueError("unix_clock must give finite seconds")
    check = SignatureCheck(mav, key, unix_clock)
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = True
    s.link_id = link_id
    s.allow_unsigned_callback = check.allow_unsigned
    s.timestamp = timestamp_10us(unix_clock())
    mav.check_signature = check.check_signature   # the instance's, replacing pymavlink's (see above)
    return check
