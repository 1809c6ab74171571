"""What a probe request says about the phone that sent it: its information elements.

A probe request's body (IEEE 802.11-2020 clause 9.3.3.9) is a list of elements
(id u8, length u8, bytes). A phone's driver and OS build that list the same way
every time, whatever random address it sends from, so the elements are a
fingerprint of the device model and often of the device (Vanhoef et al., "Why
MAC address randomization is not enough", AsiaCCS 2016, section 4: the element
ids and their order, HT / extended capabilities, vendor elements and the WPS
UUID-E identify a device across address changes; Martin et al., "A study of MAC
address randomization in mobile devices and when it fails", PoPETs 2017).

`ProbeIEs` keeps, in a compact hashable form, what identifies a phone:

- ids: the element ids in the order sent (an Extension element, id 255, is
  written 255 * 256 + its extension id, e.g. 65315 for HE Capabilities);
- rates, ext_rates: Supported Rates (1) and Extended Supported Rates (50);
- ht_cap (45), vht_cap (191), he_cap (255 / 35), ext_cap (127): the bytes;
- vendors: (OUI, type) of each Vendor Specific element (221), in order;
- wps_uuid: the WPS UUID-E (attribute 0x1047 of the WPS vendor element
  00:50:f2 / 4) when present - unique per device;
- ssids: the SSIDs asked for (directed probes; empty for a wildcard probe).

`fingerprint` is everything but the SSIDs: those of a directed probe differ
between the bursts of one phone (one saved network after the other).

`parse_ies(buf, start, end)` reads the body; a malformed or truncated element
raises `BadIEs` (the readers count the frame as skipped, reason "bad_ie").
This module is a shared record, like `Frame`: the onboard readers parse with it
and the simulated phones describe their frames with it, so a frame written to a
capture reads back with the same fingerprint.
"""

from __future__ import annotations

from dataclasses import dataclass

EID_SSID = 0
EID_RATES = 1
EID_HT_CAP = 45
EID_EXT_RATES = 50
EID_SSID_LIST = 84
EID_EXT_CAP = 127
EID_VHT_CAP = 191
EID_VENDOR = 221
EID_EXTENSION = 255
EXT_HE_CAP = 35
WPS_OUI_TYPE = (0x0050F2, 4)
WPS_UUID_E = 0x1047


class BadIEs(ValueError):
    """The element list of a probe request is malformed (the reason is args[0])."""


@dataclass(frozen=True, slots=True)
class ProbeIEs:
    """The information elements of one probe request (see the module docstring)."""

    ids: tuple[int, ...] = ()
    rates: bytes = b""
    ext_rates: bytes = b""
    ht_cap: bytes = b""
    vht_cap: bytes = b""
    he_cap: bytes = b""
    ext_cap: bytes = b""
    vendors: tuple[tuple[int, int], ...] = ()
    wps_uuid: bytes = b""
    ssids: tuple[bytes, ...] = ()

    @property
    def fingerprint(self) -> tuple:
        """Everything that identifies the phone (the SSIDs asked for excluded)."""
        return (self.ids, self.rates, self.ext_rates, self.ht_cap, self.vht_cap, self.he_cap, self.ext_cap,
                self.vendors, self.wps_uuid)

    @property
    def directed(self) -> bool:
        return bool(self.ssids)


def is_randomised(mac: str) -> bool:
    """A locally administered address (bit 1 of the first octet): randomised, not the maker's."""
    return bool(int(mac[:2], 16) & 0x02)


def _wps_uuid(buf, p: int, end: int) -> bytes:
    """UUID-E among the WPS attributes (type u16 BE, length u16 BE, value) in buf[p:end]; b"" if none."""
    while p + 4 <= end:
        kind = (buf[p] << 8) | buf[p + 1]
        n = (buf[p + 2] << 8) | buf[p + 3]
        if p + 4 + n > end:
            raise BadIEs("bad_ie")
        if kind == WPS_UUID_E:
            return bytes(buf[p + 4 : p + 4 + n])
        p += 4 + n
    return b""


def parse_ies(buf, start: int, end: int) -> ProbeIEs:
    """The elements of buf[start:end] (a probe request body) -> ProbeIEs; BadIEs if malformed."""
    ids: list[int] = []
    rates = ext_rates = ht = vht = he = ext_cap = wps = b""
    vendors: list[tuple[int, int]] = []
    ssids: list[bytes] = []
    p = start
    while p < end:
        if p + 2 > end:
            raise BadIEs("bad_ie")
        eid, n = buf[p], buf[p + 1]
        v0, v1 = p + 2, p + 2 + n
        if v1 > end:
            raise BadIEs("bad_ie")
        if eid == EID_EXTENSION:
            if n < 1:
                raise BadIEs("bad_ie")
            ext = buf[v0]
            ids.append(EID_EXTENSION * 256 + ext)
            if ext == EXT_HE_CAP:
                he = bytes(buf[v0 + 1 : v1])
        else:
            ids.append(eid)
            if eid == EID_SSID:
                if n > 32:
                    raise BadIEs("bad_ie")
                if n:
                    ssids.append(bytes(buf[v0:v1]))
            elif eid == EID_RATES:
                rates = bytes(buf[v0:v1])
            elif eid == EID_EXT_RATES:
                ext_rates = bytes(buf[v0:v1])
            elif eid == EID_HT_CAP:
                ht = bytes(buf[v0:v1])
            elif eid == EID_VHT_CAP:
                vht = bytes(buf[v0:v1])
            elif eid == EID_EXT_CAP:
                ext_cap = bytes(buf[v0:v1])
            elif eid == EID_VENDOR:
                if n < 4:
                    raise BadIEs("bad_ie")
                oui_type = ((buf[v0] << 16) | (buf[v0 + 1] << 8) | buf[v0 + 2], buf[v0 + 3])
                vendors.append(oui_type)
                if oui_type == WPS_OUI_TYPE:
                    wps = _wps_uuid(buf, v0 + 4, v1) or wps
            elif eid == EID_SSID_LIST:
                q = v0
                while q < v1:
                    if q + 2 > v1 or q + 2 + buf[q + 1] > v1:
                        raise BadIEs("bad_ie")
                    if buf[q + 1]:
                        ssids.append(bytes(buf[q + 2 : q + 2 + buf[q + 1]]))
                    q += 2 + buf[q + 1]
        p = v1
    return ProbeIEs(tuple(ids), rates, ext_rates, ht, vht, he, ext_cap, tuple(vendors), wps, tuple(ssids))


def element(eid: int, value: bytes) -> bytes:
    """One element's bytes (id, length, value); an Extension element is element(255, bytes([ext]) + value)."""
    if len(value) > 255:
        raise ValueError(f"element {eid}: {len(value)} bytes, at most 255")
    return bytes((eid, len(value))) + value
