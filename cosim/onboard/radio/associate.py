"""Online association: which probe requests came from one device, whatever address it used.

Phones since about 2020 (iOS 14+, Android 10+) probe from random, locally
administered addresses that change every scan or every few minutes, so one
phone shows up as hundreds of "sources". `Associator.assign(frame)` gives each
frame, as it arrives, a stable device id:

1. One address is one device while it lives (an address is never shared).
   A global (maker-assigned) address is a device of its own, and its id is the
   address itself, so a phone that does not randomise keeps the id it had.
2. A new random address joins a known device when the frame's information
   elements match (Vanhoef et al., "Why MAC address randomization is not
   enough: an analysis of Wi-Fi network discovery mechanisms", AsiaCCS 2016:
   element ids and order, HT / VHT / HE and extended capabilities, vendor
   elements, WPS UUID-E), or when it asks for the same saved networks
   (directed probes: the SSIDs a phone looks for are nearly a fingerprint of
   their own, Freudiger, "How talkative is your mobile device?", WiSec 2015).
   The extended capabilities' bits are compared by length only: some phones
   flip bits between scans (seen in the iPhone 11 and XR captures of
   Baccichet et al., "Probe Request Open Dataset", 2023).
3. Among the candidates, what rules one out (Martin et al., "A study of MAC
   address randomization in mobile devices and when it fails", PoPETs 2017,
   section 5: sequence numbers and timing):
   - silence longer than `link_window_s` (None, the default: no limit);
   - RSSI impossible for where the drone was (given `rx_enu`): the distances
     the two readings imply on a nominal path-loss law must fit the drone's
     own movement between them, within `rssi_margin_db`;
   - a sequence number that does not continue the counter of a candidate whose
     counter went on at every address change so far (iOS 15, Android 10
     phones keep counting).
   What ranks the rest: a sequence number that continues the candidate's
   counter, then the most recently heard. (A rule "one phone, one address at
   a time" does not hold: iOS 16 moves to a new address for each channel of
   one scan, tens of ms apart, in the captures above.) Two phones of one model
   and OS whose counters restart at each address change look alike to all of
   this; they are told apart only by where the drone heard them.
4. An address seen with two element lists (some phones send two kinds of
   probe) makes the devices holding them one: the one known longer absorbs
   the other (`merged`, `resolve`); frames keep the id they were given.

Memory stays bounded over hours of capture: addresses not heard for
`address_ttl_s` are forgotten (random ones never come back), and at most
`max_devices` devices are kept (the longest silent dropped first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cosim.frames import Frame
from cosim.probe_ies import ProbeIEs

SEQ_MOD = 4096
SEQ_CONTINUES = 64  # a jump this small (mod 4096) after an address change continues the counter
PROVEN_CONTINUES = 3  # address changes, all continued, before a counter jump rules a device out
PRUNE_EVERY = 4096  # frames between two sweeps of the address table
KEY_MEMO_SIZE = 4096  # element lists remembered with their key (directed SSIDs make a few per phone)
MAX_KEYS = 65536  # distinct fingerprints before they are all forgotten (only hostile input gets there)
# Nominal path loss for the RSSI rule (REFERENCE.md: phone EIRP 10-18 dBm, 40 dB at 1 m, exponent 2-2.5).
NOMINAL_P1M_DBM = 15.0 - 40.0
NOMINAL_EXPONENT = 2.2


_LOCAL_NIBBLES = frozenset("2367abefABEF")  # second hex digit of a locally administered first octet


def association_key(ies: ProbeIEs | None) -> tuple | None:
    """What must match for two addresses to be one device: the fingerprint, extended capabilities by length."""
    if ies is None:
        return None
    fp = ies.fingerprint
    return fp[:6] + (len(ies.ext_cap),) + fp[7:]


@dataclass
class Device:
    """What association remembers of one device (counts and the last frame, never the frames)."""

    id: str
    randomised: bool
    first_t_s: float
    last_t_s: float
    mac: str  # the address heard last
    mac_t_s: float  # when the device moved to that address
    seq: int
    rssi_dbm: int
    rx_enu: tuple | None
    range_m: tuple  # (farthest, nearest) distance the last reading allows, margin included
    frames: int = 0
    addresses: int = 1
    keys: set = field(default_factory=set)
    ssids: set = field(default_factory=set)
    seq_continued: int = 0  # address changes at which the counter went on


class Associator:
    """See the module docstring. assign(frame, rx_enu) -> device id; `devices` by id."""

    def __init__(self, link_window_s: float | None = None, address_ttl_s: float = 900.0,
                 max_devices: int = 4096, trust_global: bool = True, rssi_margin_db: float = 15.0):
        self.link_window_s = link_window_s
        self.address_ttl_s = address_ttl_s
        self.max_devices = max_devices
        # False: every address may be random (captures whose addresses were rewritten, e.g. anonymised:
        # their local bit means nothing).
        self.trust_global = trust_global
        self.rssi_margin_db = rssi_margin_db
        # (farthest, nearest) nominal distance of each whole-dBm reading -128..127, margin included
        self._ranges = {r: (_nominal_distance_m(r - rssi_margin_db), _nominal_distance_m(r + rssi_margin_db))
                        for r in range(-128, 128)}
        self.devices: dict[str, Device] = {}
        self._by_mac: dict[str, tuple[Device, float]] = {}
        self._by_key: dict[int, list[Device]] = {}
        self._key_id: dict[ProbeIEs, int] = {}  # element list -> the small int naming its association key
        self._key_ids: dict[tuple, int] = {}
        self._by_ssid: dict[bytes, list[Device]] = {}
        self._n_new = 0
        self._since_prune = 0
        self.frames = 0
        self.forgotten_devices = 0
        self.keys_forgotten = 0
        self.merged: dict[str, str] = {}  # id of a device found to be another -> that one's id

    # ------------------------------------------------------------------ the hot path
    def assign(self, f: Frame, rx_enu=None) -> str:
        """The device id of frame f; rx_enu: where the drone was (east, north, up) m, or None."""
        self.frames += 1
        self._since_prune += 1
        if self._since_prune >= PRUNE_EVERY:
            self._prune(f.t_s)
        hit = self._by_mac.get(f.mac)
        if hit is not None:
            d = hit[0]
            self._by_mac[f.mac] = (d, f.t_s)
            return self._update(d, f, rx_enu, bridge=True).id
        randomised = f.mac[1] in _LOCAL_NIBBLES or not self.trust_global
        d = self._link(f, rx_enu) if randomised else None
        if d is None:
            d = self._new_device(f, rx_enu, randomised)
        else:
            d.addresses += 1
            d.mac_t_s = f.t_s
        self._by_mac[f.mac] = (d, f.t_s)
        return self._update(d, f, rx_enu).id

    def _update(self, d: Device, f: Frame, rx_enu, bridge: bool = False) -> Device:
        """Count f into d; -> the device f belongs to (d, or the one d was merged into). bridge: f's
        address is already d's, so elements another device holds make the two one phone."""
        d.frames += 1
        if f.t_s > d.last_t_s:
            d.last_t_s = f.t_s
        if f.rssi_dbm != d.rssi_dbm:
            d.range_m = self._range(f.rssi_dbm)
        d.mac, d.seq, d.rssi_dbm = f.mac, f.seq, f.rssi_dbm
        if rx_enu is not None:
            d.rx_enu = rx_enu
        ies = f.ies
        if ies is not None and d.randomised:
            key = self._key(ies)
            if key not in d.keys:
                others = self._by_key.get(key) if bridge else None
                if others:
                    # One address, two fingerprints: both devices are this phone (it sends two element
                    # lists); the one known longer absorbs the other.
                    keep = min(others, key=lambda x: x.first_t_s)
                    if keep.first_t_s <= d.first_t_s:
                        self._merge(d, keep)
                        return keep
                    self._merge(keep, d)
                d.keys.add(key)
                self._by_key.setdefault(key, []).append(d)
            for s in ies.ssids:
                if s not in d.ssids:
                    d.ssids.add(s)
                    self._by_ssid.setdefault(s, []).append(d)
        return d

    def _key(self, ies: ProbeIEs) -> int:
        k = self._key_id.get(ies)
        if k is None:
            if len(self._key_id) >= KEY_MEMO_SIZE:
                self._key_id.clear()
            if len(self._key_ids) >= MAX_KEYS:
                self._forget_keys()
            k = self._key_id[ies] = self._key_ids.setdefault(association_key(ies), len(self._key_ids))
        return k

    def _forget_keys(self) -> None:
        """Hostile input (a new element list every frame): drop every fingerprint learnt; the devices,
        their addresses and their saved networks stay."""
        self._key_ids.clear()
        self._key_id.clear()
        self._by_key.clear()
        for d in self.devices.values():
            d.keys.clear()
        self.keys_forgotten += 1

    def _merge(self, gone: Device, into: Device) -> None:
        """Device `gone` is `into`: its counts, fingerprints, SSIDs and addresses move over."""
        into.frames += gone.frames
        into.addresses += gone.addresses
        into.first_t_s = min(into.first_t_s, gone.first_t_s)
        if gone.last_t_s > into.last_t_s:
            into.last_t_s, into.mac, into.mac_t_s = gone.last_t_s, gone.mac, gone.mac_t_s
            into.seq, into.rssi_dbm, into.rx_enu = gone.seq, gone.rssi_dbm, gone.rx_enu or into.rx_enu
            into.range_m = gone.range_m
        for mac, (dd, t) in list(self._by_mac.items()):
            if dd is gone:
                self._by_mac[mac] = (into, t)
        self._forget(gone, counted=False)
        for key in gone.keys - into.keys:
            into.keys.add(key)
            self._by_key.setdefault(key, []).append(into)
        for s in gone.ssids - into.ssids:
            into.ssids.add(s)
            self._by_ssid.setdefault(s, []).append(into)
        self.merged[gone.id] = into.id

    def resolve(self, dev_id: str) -> str:
        """The id a device has now (after merges)."""
        while dev_id in self.merged:
            dev_id = self.merged[dev_id]
        return dev_id

    # ------------------------------------------------------------------ linking
    def _candidates(self, f: Frame) -> list[Device]:
        if f.ies is None:
            return []
        found = list(self._by_key.get(self._key(f.ies), ()))
        for s in f.ies.ssids:
            found.extend(d for d in self._by_ssid.get(s, ()) if d not in found)
        return found

    def _link(self, f: Frame, rx_enu) -> Device | None:
        best, best_rank = None, None
        window = self.link_window_s
        if rx_enu is not None:
            f_far, f_near = self._range(f.rssi_dbm)
        for d in self._candidates(f):
            if window is not None and f.t_s - d.last_t_s > window:
                continue
            if rx_enu is not None and d.rx_enu is not None:
                # Could one phone give both readings, the drone having moved from d.rx_enu to rx_enu?
                # Each reading's distance range must reach the other's once widened by the drone's
                # movement (triangle inequality).
                moved = math.dist(d.rx_enu, rx_enu)
                d_far, d_near = d.range_m
                if f_near > d_far + moved or d_near > f_far + moved:
                    continue
            continues = (f.seq - d.seq) % SEQ_MOD <= SEQ_CONTINUES
            if not continues and d.seq_continued >= PROVEN_CONTINUES and d.seq_continued == d.addresses - 1:
                continue  # its counter went on at every change so far: a jump is another phone
            rank = (continues, d.last_t_s)
            if best_rank is None or rank > best_rank:
                best, best_rank = d, rank
        if best is not None and best_rank[0]:
            best.seq_continued += 1
        return best

    def _range(self, rssi_dbm: int) -> tuple[float, float]:
        """(farthest, nearest) distance of a phone heard at rssi_dbm, on the nominal law widened by
        rssi_margin_db both ways."""
        r = self._ranges.get(rssi_dbm)
        return r if r is not None else self._ranges[min(127, max(-128, int(rssi_dbm)))]

    # ------------------------------------------------------------------ bookkeeping
    def _new_device(self, f: Frame, rx_enu, randomised: bool) -> Device:
        if randomised:
            self._n_new += 1
            dev_id = f"dev{self._n_new:04d}"
        else:
            dev_id = f.mac
        d = Device(dev_id, randomised, f.t_s, f.t_s, f.mac, f.t_s, f.seq, f.rssi_dbm, rx_enu,
                   self._range(f.rssi_dbm), frames=0)
        self.devices[dev_id] = d
        if len(self.devices) > self.max_devices:
            self._forget(min(self.devices.values(), key=lambda x: x.last_t_s))
        return d

    def _forget(self, d: Device, counted: bool = True) -> None:
        del self.devices[d.id]
        self.forgotten_devices += counted
        for key in d.keys:
            lst = self._by_key.get(key)
            if lst is not None:
                lst.remove(d)
                if not lst:
                    del self._by_key[key]
        for s in d.ssids:
            lst = self._by_ssid.get(s)
            if lst is not None:
                lst.remove(d)
                if not lst:
                    del self._by_ssid[s]
        for mac in [m for m, (dd, _) in self._by_mac.items() if dd is d]:
            del self._by_mac[mac]

    def _prune(self, t_s: float) -> None:
        self._since_prune = 0
        old = t_s - self.address_ttl_s
        stale = [m for m, (_, t) in self._by_mac.items() if t < old]
        for m in stale:
            del self._by_mac[m]

    @property
    def addresses_remembered(self) -> int:
        return len(self._by_mac)


def _nominal_distance_m(rssi_dbm: float) -> float:
    return 10.0 ** ((NOMINAL_P1M_DBM - rssi_dbm) / (10.0 * NOMINAL_EXPONENT))


def grouping_scores(labels_true, labels_found) -> dict:
    """Pairwise precision / recall of a grouping against the truth, and each true device's share of
    frames in its largest group. labels_*: one label per frame, same order.

    precision: of the frame pairs put in one group, the share from one device; recall: of the frame
    pairs from one device, the share put in one group (counted from the contingency table)."""
    from collections import Counter

    pairs = lambda c: c * (c - 1) // 2  # noqa: E731
    joint = Counter(zip(labels_true, labels_found))
    same_both = sum(pairs(c) for c in joint.values())
    same_found = sum(pairs(c) for c in Counter(labels_found).values())
    same_true = sum(pairs(c) for c in Counter(labels_true).values())
    largest: dict = {}
    for (t, _g), c in joint.items():
        largest[t] = max(largest.get(t, 0), c)
    per_true = Counter(labels_true)
    owners: dict = {}
    for (t, g), _c in joint.items():
        owners.setdefault(g, set()).add(t)
    return {
        "precision": 1.0 if same_found == 0 else same_both / same_found,
        "recall": 1.0 if same_true == 0 else same_both / same_true,
        "largest_group_share": {t: largest[t] / per_true[t] for t in per_true},
        "groups": len(owners),
        "mixed_groups": sum(len(o) > 1 for o in owners.values()),
    }
