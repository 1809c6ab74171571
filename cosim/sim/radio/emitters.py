"""WiFi devices on the ground: where they are and when they send probe requests.

A phone that is not associated scans for access points now and then; each scan
sends probe requests (802.11 management type 0, subtype 4) on every channel in
turn, so a sniffer parked on one channel hears a short burst of 1-3 frames per
scan. Two schedule models:

- ``paper``: one frame per transmission, inter-transmission time uniform in
  [dT - eps, dT + eps] (the paper's simulation section).
- ``android`` / ``ios``: realistic scans. Android (REFERENCE.md): about every
  15-20 s while the screen is on, exponential back-off 20 -> 40 -> 80 -> 160 s
  while it is off. iOS: most intervals under a minute with peaks at 30 s and
  45 s. Each scan puts 1-3 frames on the monitored channel a few ms to tens of
  ms apart; the 802.11 sequence counter also advances for the frames sent on
  the other channels, so it jumps between scans.

MAC randomisation (Android 10+, iOS 14+) gives the device fresh locally
administered unicast addresses: every scan, or every few minutes, as its phone
model does (cosim/sim/radio/phones.py); at each change the sequence counter
either goes on or restarts at a random value, again as the model does. A
device of the ios / android models (or one naming a `phone`) is one phone
model, drawn from the seed among its OS's unless named, and each of its frames
carries that phone's information elements (`Transmissions.ies_idx`: the
wildcard probe, or a directed one for a saved network).

Every device draws from its own generator (spawned from the scenario seed).
The schedule is generated in fixed blocks in draw order, so the transmissions
in [t0, t1) do not depend on how a caller slices time into queries.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass

import numpy as np

from cosim.errors import UserError
from cosim.sim.radio.phones import ADDRESS_PERIOD_S, MODELS, PHONES_OF_OS, Phone, make_phone

PROBE_MODELS = ("paper", "android", "ios")
MAC_RE = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")

_BLOCK = 256  # scans generated per block (fixed: keeps draws independent of query slicing)
_SEQ_MOD = 4096  # 802.11 sequence numbers are 12 bits
_OTHER_CHANNELS = 12  # a 2.4 GHz scan visits 13 channels; the other 12 also use sequence numbers

# Realistic-model constants, named once (REFERENCE.md "Probe requests").
ANDROID_ACTIVE_INTERVAL_S = (15.0, 20.0)  # screen on, not connected
ANDROID_BACKOFF_S = (20.0, 40.0, 80.0, 160.0)  # screen off: PNO-style back-off
ANDROID_SCREEN_ON_MEAN_S = 120.0
ANDROID_SCREEN_OFF_MEAN_S = 300.0
IOS_PEAKS_S = ((30.0, 3.0, 0.45), (45.0, 4.0, 0.30))  # (mean, std, weight) of the two peaks
IOS_BROAD_S = (5.0, 90.0)  # the rest: uniform
BURST_GAP_S = (0.005, 0.030)  # gap between the frames of one burst on one channel
MIN_INTERVAL_S = 1.0


@dataclass(frozen=True)
class EmitterSpec:
    """One device as a scenario describes it.

    mac: 'aa:bb:cc:dd:ee:ff' (lower case) - the real address, used when
    mac_randomisation is off. position_en: (east_m, north_m) or None (drawn
    uniformly in the area). eirp_dbm: transmit power incl. antenna gain.
    probe_model: 'paper' | 'android' | 'ios'. dt_s, eps_s: the paper model's
    dT and eps (s). walk_speed_mps: 0 = static, else a random-waypoint walk in
    the area. channel: the 2.4 GHz channel it is heard on (the sniffer's one).
    height_m: antenna height above ground (a phone in a hand or pocket).
    frames_per_scan: frames per transmission on the channel (0 = the model's).
    phone: a phone model of cosim/sim/radio/phones.py, "random" (drawn among those
    of the probe model's OS; the default of ios / android), or None (no elements).
    """

    mac: str
    position_en: tuple[float, float] | None = None
    eirp_dbm: float = 15.0
    probe_model: str = "paper"
    dt_s: float = 20.0
    eps_s: float = 5.0
    mac_randomisation: bool = False
    walk_speed_mps: float = 0.0
    channel: int = 6
    height_m: float = 1.5
    frames_per_scan: int = 0  # 0: the model's own (1 for 'paper', 1-3 for realistic); n: bursts of n frames
    phone: str | None = "random"

    def __post_init__(self):
        where = f"device {self.mac!r}"
        if not isinstance(self.mac, str) or not MAC_RE.match(self.mac):
            raise UserError(f"{where}: mac must look like 02:00:00:00:00:01 (lower case hex)")
        if self.probe_model not in PROBE_MODELS:
            raise UserError(f"{where}: probe_model must be one of {', '.join(PROBE_MODELS)}, got {self.probe_model!r}")
        if self.probe_model == "paper":
            if not self.dt_s > 0 or not (0 <= self.eps_s < self.dt_s):
                raise UserError(f"{where}: paper probe model needs dt_s > 0 and 0 <= eps_s < dt_s, got dt_s={self.dt_s}, eps_s={self.eps_s}")
        if not -10.0 <= self.eirp_dbm <= 36.0:
            raise UserError(f"{where}: eirp_dbm must be in [-10, 36], got {self.eirp_dbm}")
        if not 0.0 <= self.walk_speed_mps <= 3.0:
            raise UserError(f"{where}: walk_speed_mps must be in [0, 3] (a walk), got {self.walk_speed_mps}")
        if not 0 <= int(self.frames_per_scan) <= 8:
            raise UserError(f"{where}: frames_per_scan must be in [0, 8], got {self.frames_per_scan}")
        if self.phone not in (None, "random") and self.phone not in MODELS:
            raise UserError(f"{where}: phone must be one of {', '.join(MODELS)} or random, got {self.phone!r}")
        if not 1 <= int(self.channel) <= 14:
            raise UserError(f"{where}: channel must be a 2.4 GHz channel 1-14, got {self.channel}")


@dataclass(frozen=True)
class Transmissions:
    """Probe requests one device sent in a time window, in time order.

    t_s (N,) float s; seq (N,) int 0-4095; mac (N,) str; channel: int; ies_idx (N,) int:
    which of the phone's element lists each frame carries (`Emitter.phone.ies`).
    """

    t_s: np.ndarray
    seq: np.ndarray
    mac: np.ndarray
    channel: int
    ies_idx: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_s.size)


def random_local_macs(rng: np.random.Generator, n: int) -> np.ndarray:
    """n random locally administered unicast MACs (first octet: bit 1 set, bit 0 clear). -> (n,) str."""
    octets = rng.integers(0, 256, size=(n, 6), dtype=np.uint8)
    octets[:, 0] = (octets[:, 0] & 0xFC) | 0x02
    return np.array([":".join(f"{b:02x}" for b in row) for row in octets], dtype="<U17")


class Emitter:
    """A device built from its spec and its own generator.

    area_size_m: (width_m, height_m) of the area (random position and walk stay inside).
    """

    def __init__(self, spec: EmitterSpec, rng: np.random.Generator, area_size_m: tuple[float, float]):
        self.spec = spec
        self.area_size_m = (float(area_size_m[0]), float(area_size_m[1]))
        # Separate streams for place, schedule and walk: adding a walk does not change the schedule.
        # Identity (phone model, addresses, counter restarts) has its own as well, so a device
        # flies the same schedule with randomisation on or off.
        place_rng, sched_rng, walk_rng = rng.spawn(3)
        self._ident_rng = ident_rng = rng.spawn(1)[0]
        self.phone: Phone | None = self._pick_phone(spec, ident_rng)
        self._addr_mac = spec.mac
        self._addr_until_s = -np.inf
        if spec.position_en is None:
            self.home_en = (float(place_rng.uniform(0, self.area_size_m[0])), float(place_rng.uniform(0, self.area_size_m[1])))
        else:
            self.home_en = (float(spec.position_en[0]), float(spec.position_en[1]))
        self._sched_rng = sched_rng
        self._walk_rng = walk_rng
        self.mac = spec.mac
        self.eirp_dbm = float(spec.eirp_dbm)
        self.channel = int(spec.channel)
        # Generated schedule so far (concatenated blocks).
        self._t = np.empty(0)
        self._t_list: list[float] = []
        self._t_end_s = -np.inf
        self._seq = np.empty(0, dtype=np.int64)
        self._mac = np.empty(0, dtype="<U17")
        self._ies_idx = np.empty(0, dtype=np.int64)
        self._t_next_scan = float(sched_rng.uniform(0.0, self._first_phase_s()))
        self._seq_next = int(sched_rng.integers(0, _SEQ_MOD))
        self._android_on = bool(sched_rng.random() < 0.5)
        self._android_state_end_s = 0.0
        self._android_backoff_i = 0
        # Walk: waypoints (K,2) and the times (K,) they are reached.
        self._wp = np.array([self.home_en])
        self._wp_t = np.array([0.0])

    @staticmethod
    def _pick_phone(spec: EmitterSpec, rng: np.random.Generator) -> Phone | None:
        name = spec.phone
        if name == "random":
            choices = PHONES_OF_OS.get(spec.probe_model) or (tuple(MODELS) if spec.mac_randomisation else ())
            if not choices:
                return None  # the paper's abstract phone: no elements unless it randomises
            name = choices[int(rng.integers(len(choices)))]
        return None if name is None else make_phone(name, rng)

    # -- schedule ---------------------------------------------------------
    def _first_phase_s(self) -> float:
        s = self.spec
        return s.dt_s + s.eps_s if s.probe_model == "paper" else 20.0

    def _intervals(self, n: int) -> np.ndarray:
        """n successive scan-to-scan intervals (s), drawn in order."""
        s, rng = self.spec, self._sched_rng
        if s.probe_model == "paper":
            return rng.uniform(s.dt_s - s.eps_s, s.dt_s + s.eps_s, size=n)
        if s.probe_model == "ios":
            u = rng.random(n)
            peak = np.where(u < IOS_PEAKS_S[0][2], 0, np.where(u < IOS_PEAKS_S[0][2] + IOS_PEAKS_S[1][2], 1, 2))
            z = rng.standard_normal(n)
            broad = rng.uniform(*IOS_BROAD_S, size=n)
            means = np.array([IOS_PEAKS_S[0][0], IOS_PEAKS_S[1][0], 0.0])[peak]
            stds = np.array([IOS_PEAKS_S[0][1], IOS_PEAKS_S[1][1], 0.0])[peak]
            dt = np.where(peak == 2, broad, means + stds * z)
            return np.maximum(dt, MIN_INTERVAL_S)
        # android: a small state machine (screen on / off), scalar loop over one block only.
        out = np.empty(n)
        t = self._t_next_scan
        for i in range(n):
            if t >= self._android_state_end_s:
                self._android_on = not self._android_on
                mean = ANDROID_SCREEN_ON_MEAN_S if self._android_on else ANDROID_SCREEN_OFF_MEAN_S
                self._android_state_end_s = t + float(rng.exponential(mean))
                self._android_backoff_i = 0
            if self._android_on:
                dt = float(rng.uniform(*ANDROID_ACTIVE_INTERVAL_S))
            else:
                dt = ANDROID_BACKOFF_S[self._android_backoff_i] * float(rng.uniform(0.9, 1.1))
                self._android_backoff_i = min(self._android_backoff_i + 1, len(ANDROID_BACKOFF_S) - 1)
            out[i] = dt
            t += dt
        return out

    def _extend(self) -> None:
        """Generate the next block of scans (and their frames) in draw order."""
        s, rng = self.spec, self._sched_rng
        dts = self._intervals(_BLOCK)
        scan_t = self._t_next_scan + np.concatenate(([0.0], np.cumsum(dts[:-1])))
        self._t_next_scan = float(scan_t[-1] + dts[-1])
        if s.frames_per_scan > 0:
            n_burst = np.full(_BLOCK, int(s.frames_per_scan), dtype=np.int64)
        elif s.probe_model == "paper":
            n_burst = np.ones(_BLOCK, dtype=np.int64)
        else:
            n_burst = rng.integers(1, 4, size=_BLOCK)  # 1-3 frames on our channel per scan
        total = int(n_burst.sum())
        scan_of = np.repeat(np.arange(_BLOCK), n_burst)
        first = np.concatenate(([0], np.cumsum(n_burst)[:-1]))
        k_in_burst = np.arange(total) - first[scan_of]
        gaps = rng.uniform(*BURST_GAP_S, size=total)
        gaps[k_in_burst == 0] = 0.0
        # offset of each frame inside its burst: cumulative gap within the burst
        cum = np.cumsum(gaps)
        offset = cum - cum[first[scan_of]]
        t = scan_t[scan_of] + offset
        # Sequence numbers: +1 per frame on our channel; the other channels' probes in between.
        if s.probe_model == "paper":
            step = np.ones(total, dtype=np.int64)
        else:
            other = rng.integers(_OTHER_CHANNELS, 3 * _OTHER_CHANNELS + 1, size=_BLOCK)
            step = np.ones(total, dtype=np.int64)
            step[first] = other + 1  # the jump lands on the first frame of each scan
            step[0] = 1
        if s.mac_randomisation:
            scan_macs, new_addr = self._addresses(scan_t)
            macs = scan_macs[scan_of]
            if self.phone is not None and self.phone.model.seq_at_new_address == "reset":
                # the counter restarts at a random value with each new address (iOS 16, Android 13)
                step[first[new_addr]] = self._ident_rng.integers(0, _SEQ_MOD, size=int(new_addr.sum()))
        else:
            macs = np.full(total, s.mac, dtype="<U17")
        seq = (self._seq_next - 1 + np.cumsum(step)) % _SEQ_MOD
        self._seq_next = int((seq[-1] + 1 + (rng.integers(_OTHER_CHANNELS, 3 * _OTHER_CHANNELS + 1) if s.probe_model != "paper" else 0)) % _SEQ_MOD)
        if self.phone is not None and self.phone.directed:
            n_saved = len(self.phone.ies) - 1
            ies_idx = np.where(k_in_burst == 0, 0, 1 + (k_in_burst - 1) % n_saved)  # wildcard, then by name
        else:
            ies_idx = np.zeros(total, dtype=np.int64)
        self._t = np.concatenate((self._t, t))
        self._t_list.extend(t.tolist())  # plain floats: bisect on them is ~20x cheaper than numpy scalars
        self._t_end_s = float(t[-1])
        self._seq = np.concatenate((self._seq, seq))
        self._mac = np.concatenate((self._mac, macs))
        self._ies_idx = np.concatenate((self._ies_idx, ies_idx))

    def _addresses(self, scan_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The address of each scan of a block (n,) str, and whether it is new there (n,) bool."""
        rng = self._ident_rng
        n = scan_t.size
        fresh = random_local_macs(rng, n)
        if self.phone is None or self.phone.model.new_address == "scan":
            return fresh, np.ones(n, dtype=bool)
        out, new = np.empty(n, dtype="<U17"), np.zeros(n, dtype=bool)
        for i, t in enumerate(scan_t.tolist()):  # "minutes": an address lives for a drawn period
            if t >= self._addr_until_s:
                self._addr_mac, new[i] = fresh[i], True
                self._addr_until_s = t + float(rng.uniform(*ADDRESS_PERIOD_S))
            out[i] = self._addr_mac
        return out, new

    def count_in(self, t0_s: float, t1_s: float) -> int:
        """How many transmissions fall in [t0_s, t1_s) (cheap: for polling at a high rate)."""
        while self._t_end_s < t1_s:
            self._extend()
        return bisect.bisect_left(self._t_list, t1_s) - bisect.bisect_left(self._t_list, t0_s)

    def transmissions(self, t0_s: float, t1_s: float) -> Transmissions:
        """The probe requests sent in [t0_s, t1_s), in time order (t_s (N,), seq (N,), mac (N,))."""
        if t1_s < t0_s:
            raise ValueError(f"transmissions: t1_s={t1_s} < t0_s={t0_s}")
        while self._t_end_s < t1_s:
            self._extend()
        i0, i1 = np.searchsorted(self._t, [t0_s, t1_s], side="left")
        return Transmissions(self._t[i0:i1].copy(), self._seq[i0:i1].copy(), self._mac[i0:i1].copy(), self.channel,
                             self._ies_idx[i0:i1].copy())

    # -- position ---------------------------------------------------------
    def _extend_walk(self, t_s: float) -> None:
        w, h = self.area_size_m
        v = self.spec.walk_speed_mps
        wp, wp_t = list(self._wp), list(self._wp_t)
        while wp_t[-1] < t_s:
            nxt = np.array([self._walk_rng.uniform(0, w), self._walk_rng.uniform(0, h)])
            wp_t.append(wp_t[-1] + float(np.hypot(*(nxt - wp[-1]))) / v)
            wp.append(nxt)
        self._wp, self._wp_t = np.array(wp), np.array(wp_t)

    def position_at(self, t_s) -> np.ndarray:
        """ENU antenna position (m) at times t_s (N,) -> (N, 3); scalar t -> (3,)."""
        t = np.asarray(t_s, dtype=float)
        tt = np.atleast_1d(t)
        out = np.empty((tt.size, 3))
        if self.spec.walk_speed_mps == 0.0:
            out[:, 0], out[:, 1] = self.home_en
        else:
            if tt.size:
                self._extend_walk(float(tt.max()))
            out[:, 0] = np.interp(tt, self._wp_t, self._wp[:, 0])
            out[:, 1] = np.interp(tt, self._wp_t, self._wp[:, 1])
        out[:, 2] = self.spec.height_m
        return out[0] if t.ndim == 0 else out


def build_emitters(specs, rng: np.random.Generator, area_size_m: tuple[float, float]) -> list[Emitter]:
    """One Emitter per spec, each with its own generator spawned from rng."""
    return [Emitter(s, g, area_size_m) for s, g in zip(specs, rng.spawn(len(specs)))]
