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
latency only ever makes it larger) - since the last world reset: after an
autopilot restart the world's clock starts from 0 again while the link's
vehicle clock runs on.

The mission's own loop mirrors `cosim.app.search.run_search` (same Mission, logs,
tlog and summary fields); only the frame source differs. (If run_search grows a
`frames=` argument, this module shrinks to that call.)

The thread never holds the bridge up: it keeps trying to open the autopilot's
MAVLink port for `open_timeout_s` (SITL may start after us, and the bridge must
already be serving it), then waits for its HEARTBEAT, then the Mission waits for
a ready vehicle. Everything it waits for, each failure and the ending are
printed to stderr as they happen (`report`), not only kept for summary.json.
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

    def __init__(self, scenario, link=None):
        from cosim.world import TrackBuffer, build_radio

        self.emitters, self.sniffer = build_radio(scenario)  # the phones of cosim run / cosim search
        self.link = link  # set once the mission's link is open; nothing is heard before
        self.track = TrackBuffer()
        self.lock = threading.Lock()
        self.world_t_s = 0.0
        self.offset_s = math.inf  # vehicle time - world time
        self._next_track_t = 0.0
        self._heard_until_w: float | None = None

    def record(self, world) -> None:
        """Called by the bridge thread after each frame."""
        reset = self.track.n and world.t_s <= self.track._data[self.track.n - 1, 0]
        if world.t_s + 1e-9 < self._next_track_t and not reset:
            return
        self._next_track_t = world.t_s + TRACK_PERIOD_S
        st = world.state
        with self.lock:
            if reset:  # the world was reset (SITL restarted): a new track, from its first frame
                self.track.n = 0
                self._heard_until_w = None
                self.offset_s = math.inf  # the link's vehicle clock runs on, the world's starts again
            self.track.add(world.t_s, st.east_m, st.north_m, st.up_m)
            self.world_t_s = world.t_s
            if self._heard_until_w is None and self.track.n >= 4096:
                self.track.drop_before(world.t_s - 5.0)  # nothing heard yet (waiting for the link): keep it short

    def frames_until(self, t_s: float):
        from cosim.frames import Frame

        with self.lock:
            if self.track.n < 2 or self.link is None or not self.link.connected:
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
        return [Frame(f.t_s + off, f.mac, f.rssi_dbm, f.seq, f.channel, f.ies) for f in frames]


class HilMission:
    """The running mission thread; `stop()` ends it and returns its summary."""

    def __init__(self, world, connect_url: str, out_dir: Path, scenario, connect_timeout_s: float = 120.0,
                 open_timeout_s: float = 60.0, report=None, link_timeout_s: float | None = None):
        from cosim.app.search import stderr_report

        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.scenario = scenario
        self.url = connect_url
        self.connect_timeout_s = connect_timeout_s  # for the first HEARTBEAT, once the port is open
        self.open_timeout_s = open_timeout_s        # for the port to open (TCP: until SITL listens)
        self.link_timeout_s = link_timeout_s        # the Mission's link_lost silence (None: its default)
        self.report = report if report is not None else stderr_report("cosim hil: mission")
        self._stop = threading.Event()
        self.error: str | None = None
        self.mission = None
        self.frames = TrueTrackFrames(scenario)  # records the true track from the first frame on
        self.link = None
        self.thread = threading.Thread(target=self._run, name="hil-mission", daemon=True)
        self.thread.start()

    def record(self, world) -> None:
        if self.thread.is_alive():  # an ended mission hears no more
            self.frames.record(world)

    def _run(self) -> None:
        from cosim.app.search import search_config
        from cosim.errors import UserError
        from cosim.onboard.mavlink.link import Link
        from cosim.onboard.mission import Mission
        from cosim.onboard.mission_logs import MissionLogs
        from cosim.onboard.mavlink.tlog import TlogWriter
        from cosim.onboard.mavlink.transport import open_url

        from cosim.world import seed_streams

        say = self.report
        transport = tlog = logs = None
        try:
            say(f"connecting to {self.url}")
            transport = open_url(self.url, connect_timeout_s=self.open_timeout_s, report=say)
            self.link = link = Link(transport)
            tlog = TlogWriter(self.out_dir / "flight.tlog")
            link.add_hook(tlog.record)
            logs = MissionLogs(self.out_dir, device_column=self.scenario.planner.identity == "device")
            self.frames.link = link
            link.wait_vehicle(self.connect_timeout_s)
            rng = np.random.default_rng(seed_streams(self.scenario.seed)["onboard"])
            extra = {} if self.link_timeout_s is None else {"link_timeout_s": self.link_timeout_s}
            self.mission = Mission(link, self.frames, search_config(self.scenario), logs, rng, report=say, **extra)
            while not self.mission.finished and not self._stop.is_set():
                self.mission.tick()
                time.sleep(POLL_PERIOD_S)
            if self.mission.finished:
                say(f"ended: {self.mission.terminated}; the bridge flies on without the mission (Ctrl-C to stop)")
        except (UserError, OSError) as exc:
            self.error = str(exc)
            say(f"stopped: {exc}")
        finally:
            for closer in (logs, tlog, transport):
                if closer is not None:
                    closer.close()

    def stop(self) -> dict:
        from cosim.app.search import device_summaries, mission_status

        self._stop.set()
        self.thread.join(timeout=10.0)
        m = self.mission
        summary = {"connect": self.url, "error": self.error}
        if m is None:
            return summary
        truth = [tuple(float(v) for v in np.asarray(em.position_at(np.array([0.0]))).reshape(-1)[:3])
                 for em in self.frames.emitters]
        devices, _ = device_summaries(m, self.scenario, truth, self.frames.sniffer.owner_of_mac)
        summary.update({
            "terminated": m.terminated or "stopped",  # stopped: the bridge's run ended first (see phase)
            "phase": m.phase,
            "vehicle_time_s": round(self.link.vehicle_time_s, 3) if self.link is not None else None,
            "clock_offset_s": None if self.frames is None or not math.isfinite(self.frames.offset_s)
            else round(self.frames.offset_s, 3),
            "devices": devices,  # with the truth: error_m, time_to_fix_s (mission time), error_vs_time
            **mission_status(m),
            "telemetry_impossible": dict(sorted(self.link.impossible.items())) if self.link is not None else {},
            "failures": m.failures,
        })
        return summary


def start_mission(world, connect_url: str, out_dir, scenario, open_timeout_s: float = 60.0,
                  link_timeout_s: float | None = None) -> HilMission:
    """Start the onboard mission against `connect_url` (the autopilot's MAVLink port), in a thread.

    open_timeout_s: how long to keep trying to open that port (TCP: until the SITL listens).
    link_timeout_s: the mission's link_lost silence (None: Mission's 5 s). PX4 SITL's UDP link
    outlives a PX4 restart, which silences it for as long as the restart takes: `cosim hil px4`
    gives the bridge's own wait for the restarted PX4 (--connect-timeout)."""
    return HilMission(world, connect_url, Path(out_dir), scenario, open_timeout_s=open_timeout_s,
                      link_timeout_s=link_timeout_s)
