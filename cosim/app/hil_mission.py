"""`cosim hil ... --mission`: the onboard mission against the real autopilot's MAVLink port.

The hook is `start_mission(world, connect_url, out_dir, scenario)`. It runs the
onboard `Mission` (cosim.onboard, unchanged) in a thread, talking MAVLink to the
autopilot (ArduPilot SITL tcp:...:5760, PX4 udp 14540), exactly as in the air.
Its sniffer hears the scenario's phones through the scenario's channel at the
aircraft's *true* simulated position - the HIL world records it - so the
search is judged on the physics, not on the autopilot's own estimate.

Clocks: frames must carry the vehicle's time (the mission's position filter is
on it). In lock-step the autopilot's clock is the bridge clock (PX4 takes
HIL_SENSOR.time_usec; ArduPilot SITL advances by our JSON timestamps), but
their zero points can differ, so the offset vehicle_time - world_time is
measured on every call and the smallest value seen is kept (the link's
latency only ever makes it larger).

The mission's own loop mirrors `cosim.app.search.run_search` (same Mission, logs,
tlog and summary fields); only the frame source differs. (If run_search grows a
`frames=` argument, this module shrinks to that call.)
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

POLL_PERIOD_S = 0.01
TRACK_PERIOD_S = 1.0 / 60.0


class TrueTrackFrames:
    """Scenario phones heard from the world's true positions, stamped with vehicle time."""

    def __init__(self, scenario, link):
        from cosim.world import TrackBuffer, build_radio

        self.emitters, self.sniffer = build_radio(scenario)  # the phones of cosim run / cosim search
        self.link = link
        self.track = TrackBuffer()
        self.lock = threading.Lock()
        self.world_t_s = 0.0
        self.offset_s = math.inf  # vehicle time - world time
        self._next_track_t = 0.0
        self._heard_until_w: float | None = None

    def record(self, world) -> None:
        """Called by the bridge thread after each frame."""
        if world.t_s + 1e-9 < self._next_track_t:
            return
        self._next_track_t = world.t_s + TRACK_PERIOD_S
        st = world.state
        with self.lock:
            if self.track.n and world.t_s <= self.track._data[self.track.n - 1, 0]:
                self.track.n = 0  # the world was reset (SITL restarted): a new track
                self._heard_until_w = None
            self.track.add(world.t_s, st.east_m, st.north_m, st.up_m)
            self.world_t_s = world.t_s

    def frames_until(self, t_s: float):
        from cosim.frames import Frame

        with self.lock:
            if self.track.n < 2 or not self.link.connected:
                return []
            w_now = self.world_t_s
            self.offset_s = min(self.offset_s, self.link.vehicle_time_s - w_now)
            w1 = min(w_now, t_s - self.offset_s)
            if self._heard_until_w is None:
                self._heard_until_w = w1
                return []
            if w1 <= self._heard_until_w:
                return []
            frames = self.sniffer.frames(self._heard_until_w, w1, self.track.position_at)
            self._heard_until_w = w1
            self.track.drop_before(w1 - 5.0)
        off = self.offset_s
        return [Frame(f.t_s + off, f.mac, f.rssi_dbm, f.seq, f.channel) for f in frames]


class HilMission:
    """The running mission thread; `stop()` ends it and returns its summary."""

    def __init__(self, world, connect_url: str, out_dir: Path, scenario, connect_timeout_s: float = 120.0):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.scenario = scenario
        self.url = connect_url
        self.connect_timeout_s = connect_timeout_s
        self._stop = threading.Event()
        self.error: str | None = None
        self.mission = None
        self.frames: TrueTrackFrames | None = None
        self.link = None
        self._ready = threading.Event()
        self.thread = threading.Thread(target=self._run, name="hil-mission", daemon=True)
        self.thread.start()
        self._ready.wait(timeout=30.0)

    def record(self, world) -> None:
        if self.frames is not None:
            self.frames.record(world)

    def _run(self) -> None:
        from cosim.cosim import mission_config
        from cosim.errors import UserError
        from cosim.onboard.mavlink.link import Link
        from cosim.onboard.mission import Mission
        from cosim.onboard.mission_logs import MissionLogs
        from cosim.onboard.mavlink.tlog import TlogWriter
        from cosim.onboard.mavlink.transport import open_url

        transport = tlog = logs = None
        try:
            transport = open_url(self.url)
            self.link = link = Link(transport)
            tlog = TlogWriter(self.out_dir / "flight.tlog")
            link.add_hook(tlog.record)
            logs = MissionLogs(self.out_dir)
            self.frames = TrueTrackFrames(self.scenario, link)
            self._ready.set()
            link.wait_vehicle(self.connect_timeout_s)
            from cosim.world import seed_streams

            rng = np.random.default_rng(seed_streams(self.scenario.seed)["onboard"])
            self.mission = Mission(link, self.frames, mission_config(self.scenario), logs, rng)
            while not self.mission.finished and not self._stop.is_set():
                self.mission.tick()
                time.sleep(POLL_PERIOD_S)
        except (UserError, OSError) as exc:
            self.error = str(exc)
        finally:
            self._ready.set()
            for closer in (logs, tlog, transport):
                if closer is not None:
                    closer.close()

    def stop(self) -> dict:
        self._stop.set()
        self.thread.join(timeout=10.0)
        m = self.mission
        summary = {"connect": self.url, "error": self.error}
        if m is None:
            return summary
        summary.update({
            "terminated": m.terminated or ("running" if not m.finished else "budget"),
            "phase": m.phase,
            "vehicle_time_s": round(self.link.vehicle_time_s, 3) if self.link is not None else None,
            "clock_offset_s": None if self.frames is None or not math.isfinite(self.frames.offset_s)
            else round(self.frames.offset_s, 3),
            "devices": [{"mac": mac, "estimate_enu_m": [round(e.east_m, 2), round(e.north_m, 2), 0.0],
                         "n_measurements": e.n_measurements, "converged": e.converged,
                         "n_frames": m.frames_kept.get(mac, 0)} for mac, e in m.planner.estimates.items()],
            "true_devices": [{"mac": d.mac, "true_enu_m": [round(float(v), 2) for v in
                                                           np.asarray(em.position_at(np.array([0.0]))).reshape(-1)[:3]]}
                             for d, em in zip(self.scenario.devices, self.frames.emitters)],
            "telemetry_impossible": dict(sorted(self.link.impossible.items())) if self.link is not None else {},
            "failures": m.failures,
        })
        return summary


def start_mission(world, connect_url: str, out_dir, scenario) -> HilMission:
    """Start the onboard mission against `connect_url` (the autopilot's MAVLink port)."""
    return HilMission(world, connect_url, Path(out_dir), scenario)
