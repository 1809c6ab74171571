"""Phone models: the information elements a phone's probe requests carry, and how it randomises.

Each model is a real phone family as public captures show it (Baccichet et al.,
"Probe Request Open Dataset", github.com/GiovanniBaccichet/ProbingPatternsDataset,
captures of single known phones, 2023; Martin et al., PoPETs 2017, for the
Android 10 generation with WPS):

- the element list: element ids in order and the capability bytes (HT, HE,
  extended capabilities), vendor elements (OUI, type), the WPS UUID-E of
  phones that still send WPS (one per device: Vanhoef et al., AsiaCCS 2016);
- when it takes a new address: every scan (what all the 2023 captures show:
  an address lives for one visit of the channel), or every few minutes (older
  Android: one address for a scan period);
- what the sequence counter does at an address change: iOS 16 and Android 13
  start it afresh at a random value (the counter jumps by ~2000 on average
  across an address change in the captures), iOS 15 and Android 10 keep
  counting (jump of 1);
- directed probes: some phones ask for their saved networks by name (the Oppo
  of the captures asks for five); a device of such a model gets 1-3 saved
  SSIDs from the seed with probability `directed_p`.

`ProbeIEs` (cosim/probe_ies.py) is the record: a frame carries its phone's, and
the pcap writer turns it into element bytes (`ies_bytes`) that read back to the
same record.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cosim.probe_ies import (EID_EXT_CAP, EID_EXT_RATES, EID_EXTENSION, EID_HT_CAP, EID_RATES, EID_SSID,
                             EID_VENDOR, EID_VHT_CAP, EXT_HE_CAP, WPS_OUI_TYPE, ProbeIEs, element)

RATES_11B = bytes.fromhex("82848b96")  # 1, 2, 5.5, 11 Mb/s (basic)
RATES_OFDM = bytes.fromhex("0c1218243048606c")  # 6-54 Mb/s
EID_DS = 3
EID_INTERWORKING = 107
EXT_ELEMENT = lambda ext: EID_EXTENSION * 256 + ext  # noqa: E731


@dataclass(frozen=True)
class PhoneModel:
    name: str
    os: str  # "ios" | "android": which probe schedule model it belongs to
    ies: ProbeIEs  # the wildcard probe's elements (no SSID)
    new_address: str  # "scan": a fresh address every scan; "minutes": every ADDRESS_PERIOD_S
    seq_at_new_address: str  # "reset": the counter restarts at a random value; "continue"
    directed_p: float  # probability a device of this model has saved networks it probes for by name
    wps: bool = False  # sends a WPS element with a per-device UUID-E


ADDRESS_PERIOD_S = (120.0, 600.0)  # "minutes" models: an address lives this long (uniform)

_HT_IPHONE = bytes.fromhex("2d401bff00000000000000000000000000000000000000000000")
_HE_IPHONE = bytes.fromhex("010808180080203002000d009f08000000fdfffdff391cc7711c07")
_HT_ANDROID = bytes.fromhex("ef0117ffff0000000000000000000000000000000000000000")[:26].ljust(26, b"\0")
_HE_ANDROID = bytes.fromhex("01780c1a0000200e90fd0980200c00fdfffdff")

MODELS = {
    m.name: m for m in (
        PhoneModel("iphone-11", "ios", ProbeIEs(
            ids=(EID_SSID, EID_RATES, EID_EXT_RATES, EID_DS, EID_HT_CAP, EID_EXT_CAP, EXT_ELEMENT(EXT_HE_CAP)),
            rates=RATES_11B, ext_rates=RATES_OFDM, ht_cap=_HT_IPHONE, he_cap=_HE_IPHONE,
            ext_cap=bytes.fromhex("0000080400000040")), "scan", "reset", 0.0),
        PhoneModel("iphone-7", "ios", ProbeIEs(
            ids=(EID_SSID, EID_RATES, EID_EXT_RATES, EID_DS, EID_HT_CAP, EID_EXT_CAP, EID_INTERWORKING),
            rates=RATES_11B, ext_rates=RATES_OFDM, ht_cap=_HT_IPHONE, ext_cap=bytes.fromhex("0000088400000040")),
            "scan", "continue", 0.0),
        PhoneModel("galaxy-s21", "android", ProbeIEs(
            ids=(EID_SSID, EID_RATES, EID_EXT_RATES, EID_DS, EID_HT_CAP, EID_EXT_CAP, EXT_ELEMENT(2),
                 EXT_ELEMENT(EXT_HE_CAP), EID_VENDOR, EID_VENDOR, EID_VENDOR, EID_VENDOR),
            rates=RATES_11B, ext_rates=RATES_OFDM, ht_cap=_HT_ANDROID, he_cap=_HE_ANDROID,
            ext_cap=bytes.fromhex("04004880014000400021"),
            vendors=((0x00904C, 4), (0x0050F2, 8), (0x001018, 2), (0x506F9A, 22))), "scan", "reset", 0.2),
        PhoneModel("find-x3", "android", ProbeIEs(
            ids=(EID_SSID, EID_RATES, EID_EXT_RATES, EID_DS, EID_HT_CAP, EID_EXT_CAP, EID_VHT_CAP, EID_VENDOR,
                 EXT_ELEMENT(EXT_HE_CAP), EXT_ELEMENT(2), EID_VENDOR),
            rates=RATES_11B, ext_rates=RATES_OFDM, ht_cap=_HT_ANDROID, vht_cap=bytes.fromhex("b279c333faff0c03faff0c03"),
            he_cap=_HE_ANDROID[:-2] + b"\x3f\x00", ext_cap=bytes.fromhex("04000a8200400040800120"),
            vendors=((0x0050F2, 8), (0x506F9A, 22))), "scan", "reset", 0.6),
        PhoneModel("galaxy-s9", "android", ProbeIEs(
            ids=(EID_SSID, EID_RATES, EID_EXT_RATES, EID_DS, EID_HT_CAP, EID_EXT_CAP, EID_VENDOR, EID_VENDOR),
            rates=RATES_11B, ext_rates=RATES_OFDM, ht_cap=_HT_ANDROID, ext_cap=bytes.fromhex("0000088001400040"),
            vendors=(WPS_OUI_TYPE, (0x0050F2, 8))), "minutes", "continue", 0.3, wps=True),
    )
}
PHONES_OF_OS = {os: tuple(n for n, m in MODELS.items() if m.os == os) for os in ("ios", "android")}


@dataclass(frozen=True)
class Phone:
    """One device's phone: its model, and the element lists it sends (index 0: the wildcard probe,
    then one directed probe per saved network)."""

    model: PhoneModel
    ies: tuple[ProbeIEs, ...]

    @property
    def directed(self) -> bool:
        return len(self.ies) > 1


def make_phone(name: str, rng: np.random.Generator) -> Phone:
    """The device's own variant of model `name`: its WPS UUID-E and saved networks, drawn from rng."""
    m = MODELS[name]
    base = m.ies
    if m.wps:
        base = replace(base, wps_uuid=bytes(rng.integers(0, 256, 16, dtype=np.uint8)))
    variants = [base]
    if rng.random() < m.directed_p:
        for _ in range(int(rng.integers(1, 4))):
            n = int(rng.integers(4, 13))
            ssid = bytes(rng.choice(np.frombuffer(b"abcdefghijklmnopqrstuvwxyz0123456789-_", np.uint8), n))
            variants.append(replace(base, ssids=(ssid,)))
    return Phone(m, tuple(variants))


def _element_value(ies: ProbeIEs, eid: int, channel: int, vendor_i: int) -> bytes:
    if eid == EID_SSID:
        return ies.ssids[0] if ies.ssids else b""
    if eid == EID_RATES:
        return ies.rates
    if eid == EID_EXT_RATES:
        return ies.ext_rates
    if eid == EID_DS:
        return bytes((channel & 0xFF,))
    if eid == EID_HT_CAP:
        return ies.ht_cap
    if eid == EID_VHT_CAP:
        return ies.vht_cap
    if eid == EID_EXT_CAP:
        return ies.ext_cap
    if eid == EID_INTERWORKING:
        return b"\x0f"  # access network type 15 (wildcard)
    if eid == EID_VENDOR:
        oui, kind = ies.vendors[vendor_i]
        value = oui.to_bytes(3, "big") + bytes((kind,))
        if (oui, kind) == WPS_OUI_TYPE:
            value += b"\x10\x4a\x00\x01\x10"  # WPS version 1.0
            if ies.wps_uuid:
                value += b"\x10\x47" + len(ies.wps_uuid).to_bytes(2, "big") + ies.wps_uuid
        return value
    if eid >= 256:
        ext = eid - EID_EXTENSION * 256
        return bytes((ext,)) + (ies.he_cap if ext == EXT_HE_CAP else b"")
    return b""


def ies_bytes(ies: ProbeIEs, channel: int) -> bytes:
    """The element bytes of a probe request with these elements, in their order (DS: `channel`).

    Elements the record keeps only by id (DS parameter, interworking, other extensions) get a
    minimal valid value; parse_ies of the result gives `ies` back."""
    out, vendor_i = [], 0
    for eid in ies.ids:
        value = _element_value(ies, eid, channel, vendor_i)
        if eid == EID_VENDOR:
            vendor_i += 1
        out.append(element(EID_EXTENSION if eid >= 256 else eid, value))
    return b"".join(out)
