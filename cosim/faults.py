"""The `faults:` section of a scenario: what goes wrong, when, and for how long.

    faults:
      - {kind: link_loss, start_s: 600, duration_s: 30}            # both ways
      - {kind: packet_loss, start_s: 200, duration_s: 300, percent: 20, direction: to_vehicle}
      - {kind: gps_glitch, start_s: 400, duration_s: 20, offset_m: 40, bearing_deg: 45}

Every fault has `kind`, `start_s` (simulation time, s) and `duration_s`; the other
keys belong to its kind (`FAULT_KINDS`), each range-checked, unknown keys refused,
every error naming its key path and line like the rest of the scenario. These are
the records only: `cosim/sim/faults/` injects them into the co-simulation, and
`cosim/fault_run.py` drives the restart of the onboard process.

Link faults act on the in-memory link, which carries real MAVLink 2 bytes;
`direction` is `both`, `to_vehicle` (the onboard computer's uplink) or
`from_vehicle` (telemetry). A gust may go past what the aircraft can fly into
(its airspeed), up to GUST_MAX_MPS; a battery capacity loss is for good (a failing
cell: the charge is lost at start_s, `duration_s` is how long it takes to go).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cosim.yamlpath import Doc, Section

DIRECTIONS = ("both", "to_vehicle", "from_vehicle")
LINK_KINDS = ("link_loss", "packet_loss", "latency", "reorder", "corrupt")
GUST_MAX_MPS = 25.0  # the airframe's discrete gust takes no more (atmosphere.GustProfile)
MAX_DURATION_S = 6 * 3600.0

# kind -> {key: (default, lo, hi)}; a default of None makes the key required. Text keys: (default, choices).
FAULT_KINDS: dict[str, dict[str, tuple]] = {
    "link_loss": {"direction": ("both", DIRECTIONS)},
    "packet_loss": {"direction": ("both", DIRECTIONS), "percent": (20.0, 0.0, 100.0)},
    "latency": {"direction": ("both", DIRECTIONS), "latency_s": (0.5, 0.0, 10.0), "jitter_s": (0.2, 0.0, 10.0)},
    "reorder": {"direction": ("both", DIRECTIONS), "percent": (20.0, 0.0, 100.0)},
    "corrupt": {"direction": ("both", DIRECTIONS), "percent": (5.0, 0.0, 100.0)},
    "gps_loss": {},
    "gps_glitch": {"offset_m": (40.0, 1.0, 1000.0), "bearing_deg": (45.0, 0.0, 360.0)},
    "sniffer_stall": {},
    "sniffer_garbage": {"rate_hz": (5.0, 0.01, 100.0)},
    "battery_capacity_loss": {"percent": (30.0, 0.0, 95.0)},
    "voltage_sag": {"sag_v": (1.0, 0.05, 6.0)},
    "gust": {"amplitude_mps": (18.0, 0.0, GUST_MAX_MPS), "from_deg": (250.0, 0.0, 360.0)},
    "onboard_restart": {},
}


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    start_s: float
    duration_s: float
    params: dict = field(default_factory=dict, compare=False)  # the kind's keys, defaults filled in

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def __getattr__(self, name: str):
        params = self.__dict__.get("params", {})
        if name in params:
            return params[name]
        raise AttributeError(name)

    def describe(self) -> str:
        extra = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in self.params.items())
        return f"{self.kind} at {self.start_s:g} s for {self.duration_s:g} s" + (f" ({extra})" if extra else "")


def parse_faults(doc: Doc) -> tuple[FaultSpec, ...]:
    """The scenario's `faults:` list (absent or empty: no faults)."""
    items = doc.data.get("faults")
    if items is None:
        return ()
    if not isinstance(items, list):
        raise doc.error(("faults",), f"must be a list of faults ({{kind, start_s, duration_s, ...}}), "
                                     f"got {type(items).__name__}")
    out = []
    for i, _ in enumerate(items):
        sec = Section(doc, ("faults", i))
        kind = sec.choice("kind", tuple(FAULT_KINDS))
        start = sec.number("start_s", lo=0, hi=MAX_DURATION_S)
        duration = sec.number("duration_s", lo=0, hi=MAX_DURATION_S, lo_open=True)
        params = {}
        for key, rule in FAULT_KINDS[kind].items():
            if isinstance(rule[1], tuple):
                params[key] = sec.choice(key, rule[1], rule[0])
            else:
                params[key] = sec.number(key, rule[0], lo=rule[1], hi=rule[2])
        sec.done()
        out.append(FaultSpec(kind, start, duration, params))
    restarts = sorted((f for f in out if f.kind == "onboard_restart"), key=lambda f: f.start_s)
    for a, b in zip(restarts, restarts[1:]):
        if b.start_s < a.end_s:
            k = out.index(b)
            raise doc.error(("faults", k, "start_s"), f"{b.start_s:g} s: the onboard process is still down "
                                                      f"(restarted at {a.end_s:g} s by the fault before)")
    return tuple(out)


def summary_of(faults: tuple[FaultSpec, ...]) -> list[dict]:
    """The scenario's faults as summary.json lists them."""
    return [{"kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s, **f.params} for f in faults]
