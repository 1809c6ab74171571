"""A co-simulation with the scenario's faults: the injectors in place, the onboard
process killed and restarted, and what happened, for the summary.

`cosim.run_mission` builds one `FaultedRun` when the scenario has faults (a clean
run never builds it, and stays byte for byte as it was). It wraps the memory link
(`sim/faults/link.py`) and the frame source (`sim/faults/sniffer.py`), applies the
vehicle faults on the vehicle's clock (`sim/faults/vehicle.py`), and for an
`onboard_restart` drops the onboard process at start_s - its Link and Mission
objects with whatever they held in memory, as `kill -9` would; its logs are
flushed row by row - and starts a new one duration_s later that resumes from the
run folder (`Mission.resume_from`). While the process is down the vehicle's
telemetry goes nowhere, and frames heard then are not delivered.
"""

from __future__ import annotations

import math

import numpy as np

from cosim.faults import summary_of
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.sim.faults.link import faulty_pipe
from cosim.sim.faults.log import FaultLog, Windows
from cosim.sim.faults.sniffer import FaultyFrames
from cosim.sim.faults.vehicle import SimVehicleHooks, VehicleFaults

# Separate generators per injector, spawned from the scenario seed after the world's streams.
_FAULT_STREAMS = ("link", "sniffer")


class FaultedRun:
    def __init__(self, scenario, world, frames):
        self.scenario = scenario
        self.world = world
        self.log = FaultLog()
        seeds = np.random.SeedSequence([scenario.seed, 13]).spawn(len(_FAULT_STREAMS) + 1)
        self._link_rng = np.random.default_rng(seeds[0])
        self.frames = FaultyFrames(frames, scenario.faults, np.random.default_rng(seeds[1]), self.log)
        self._onboard_seeds = seeds[2]
        self.vehicle_faults = VehicleFaults(scenario.faults, SimVehicleHooks(world.mav), self.log)
        self._restarts = Windows([f for f in scenario.faults if f.kind == "onboard_restart"])
        self._all = Windows(scenario.faults, self.log)  # says when each fault begins and ends
        self.onboard_up = True
        self.restarts = 0
        self.modes: list[tuple[float, str]] = []
        self.link_stats = {"sent": 0, "received": 0}
        self.outages: list = []
        self.failsafes: list = []
        self.flagged: dict[str, int] = {}  # of the processes that are gone
        self.invalid: dict[str, int] = {}

    @property
    def restarting(self) -> bool:
        return any(f.kind == "onboard_restart" for f in self.scenario.faults)

    def pipe(self):
        """A fresh memory link (vehicle end, onboard end) with the link faults on it."""
        v = self.world.vehicle
        vehicle_end, onboard_end = memory_pipe(clock=lambda: v.t_s)
        return faulty_pipe(vehicle_end, onboard_end, self.scenario.faults, self._link_rng, self.log)

    def onboard_rng(self) -> np.random.Generator:
        return np.random.default_rng(self._onboard_seeds.spawn(1)[0])

    def tick(self, t_s: float) -> str | None:
        """Apply what is due at t_s. Returns 'kill' or 'start' when the onboard process goes or comes."""
        self._all.active(t_s)
        self.vehicle_faults.tick(t_s)
        mode = self.world.vehicle.autopilot.mode.name
        if not self.modes or self.modes[-1][1] != mode:
            self.modes.append((round(t_s, 3), mode))
        down = bool(self._restarts.active(t_s))
        if down and self.onboard_up:
            self.onboard_up = False
            self.log.fired(t_s, "onboard_restart", "onboard process killed")
            return "kill"
        if not down and not self.onboard_up:
            self.onboard_up = True
            self.restarts += 1
            self.log.fired(t_s, "onboard_restart", "onboard process started again: --resume from the run folder")
            return "start"
        return None

    def retire(self, link, mission) -> None:
        """Keep the counters of an onboard process that is gone."""
        self.link_stats["sent"] += link.sent
        self.link_stats["received"] += link.received
        self.outages += mission.watch.outages
        self.failsafes += mission.failsafes
        for mine, theirs in ((self.flagged, mission.frames_flagged), (self.invalid, mission.frames_invalid)):
            for k, v in theirs.items():
                if k != "restored":  # the rows a resumed process found flagged: counted by the one that wrote them
                    mine[k] = mine.get(k, 0) + v

    def summary(self, mission, link, out_dir) -> dict:
        s = self.scenario
        vehicle = self.world.vehicle
        e, n, _ = vehicle.position_enu()
        home = s.flight.home_en
        rows = max(0, sum(1 for _ in open(out_dir / "packets.csv")) - 1) if (out_dir / "packets.csv").is_file() else 0
        delivered = self.frames.delivered
        return {
            "scenario": summary_of(s.faults),
            "fired": self.log.events,
            "counts": self.log.summary()["counts"],
            "vehicle": {"modes": [list(m) for m in self.modes], "final_mode": self.modes[-1][1] if self.modes else None,
                        "distance_from_home_m": round(math.hypot(e - home[0], n - home[1]), 1)},
            "onboard": {
                "restarts": self.restarts,
                "link_outages": [list(o) for o in self.outages + mission.watch.outages],
                "failsafes": self.failsafes + mission.failsafes,
                "frames_flagged": _merged(self.flagged, mission.frames_flagged),
                "frames_invalid": _merged(self.invalid, mission.frames_invalid),
                "mavlink_sent": self.link_stats["sent"] + link.sent,
                "mavlink_received": self.link_stats["received"] + link.received,
            },
            "frames": {"sniffer_delivered": delivered, "packets_csv_rows": rows,
                       "lost": max(0, delivered - rows)},
        }


def _merged(gone: dict, now: dict) -> dict:
    out = dict(gone)
    for k, v in now.items():
        if k != "restored":
            out[k] = out.get(k, 0) + v
    return dict(sorted(out.items()))
