"""The lock-step co-simulation: the world and the onboard mission joined by MAVLink bytes.

One tick: the vehicle (JSBSim airframe at 120 Hz, autopilot at 60 Hz, battery)
advances 1/10 s, the simulated ArduPlane endpoint sends what is due and
handles what arrived, then the onboard mission polls its link. The bytes go
through an in-memory pipe whose clock is the simulation's, so a run is
deterministic and far faster than real time. The MAVLink exchange runs at
10 Hz, twice the fastest stream the mission asks for (GLOBAL_POSITION_INT at
5 Hz), so no message waits more than 0.1 s; the physics rate is not lowered.

`run_mission(scenario, out_dir)` flies a whole mission and writes the run
folder; its summary is the same for the same scenario and seed, byte for byte,
apart from the wall time and the real-time factor.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from cosim.errors import UserError
from cosim.exports import write_exports, write_site
from cosim.frames import Frame
from cosim.onboard.ground_report import GroundReport
from cosim.onboard.live_maps import PosteriorMaps
from cosim.onboard.mavlink.link import ONBOARD_COMPID, ONBOARD_SYSID, Link
from cosim.onboard.mission import Mission, MissionConfig
from cosim.onboard.mission_logs import MissionLogs
from cosim.onboard.locate.bayes_planner import BayesPlanner
from cosim.onboard.locate.crb import crb_rms_m
from cosim.onboard.locate.planner import Area, PlannerParams
from cosim.onboard.mavlink.tlog import TlogWriter
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.scenario import Scenario
from cosim.sim.mavlink.endpoint import LOG_EPOCH_S
from cosim.world import World

AIRFRAME_STEPS_PER_TICK = 12  # 12 / 120 Hz = one 10 Hz MAVLink tick
HEAR_PERIOD_S = 0.5  # the simulated sniffer hands over what it heard at this pace
ERROR_STEP_S = 10.0
GCS_REPORTS = ("off", "text", "marker")  # marker: the text lines and an ADSB_VEHICLE marker per device


class WorldFrames:
    """The onboard FrameSource of a co-simulation: what the simulated sniffer heard."""

    def __init__(self, world: World):
        self.world = world
        self._next_s = 0.0

    def frames_until(self, t_s: float) -> list[Frame]:
        if t_s < self._next_s:
            return []
        self._next_s = t_s + HEAR_PERIOD_S
        return self.world.hear(t_s)


def one_blas_thread():
    """A context in which numpy's and scipy's BLAS run on one thread: a mission's matrices are
    small (the GP's are at most a few hundred wide), and a pool thread costs more than it gives:
    OpenBLAS's helpers spin between calls, so a mission takes two cores, and on a busy machine
    the loop waits for a helper to be scheduled (paper-single: 3.1 s against 5.5-6.1 s with a
    neighbour on the other core, docs/benchmarks.md). The numbers are the same."""
    return threadpool_limits(limits=1, user_api="blas")


def planner_params(scenario: Scenario) -> PlannerParams:
    p = scenario.planner
    kwargs = dict(n_init=p.n_init, n_candidates=p.n_candidates, delta_m=p.delta_m, k_stable=p.k_stable,
                  loiter_radius_m=scenario.flight.loiter_radius_m, budget_s=scenario.budget.search_s,
                  multi=p.multi, fit_hyperparams=p.fit_hyperparams,
                  min_measurements_to_stop=p.min_measurements_to_stop, silence_dbm=p.silence_dbm,
                  silence_s=p.silence_s)
    if p.lengthscale is not None:
        kwargs.update(lengthscale=p.lengthscale, lengthscale_scaled=True, sigma_noise=p.sigma_noise,
                      sigma_f=p.sigma_f)
    return PlannerParams(**kwargs)


def mission_config(scenario: Scenario) -> MissionConfig:
    f = scenario.flight
    return MissionConfig(origin=scenario.area.origin, area=Area(scenario.area.width_m, scenario.area.height_m),
                         alt_m=f.alt_m, airspeed_mps=f.airspeed_mps, loiter_radius_m=f.loiter_radius_m,
                         planner=planner_params(scenario), capacity_wh=scenario.battery.capacity_wh,
                         reserve_pct=scenario.battery.reserve_pct, home_en=f.home_en,
                         focus_mac=scenario.devices[scenario.target].mac if scenario.planner.identity == "mac" else None,
                         bayes=scenario.planner.bayes if scenario.planner.method == "bayes" else None,
                         identity=scenario.planner.identity)


def time_limit_s(scenario: Scenario) -> float:
    """Simulated time after which a run is cut short: the budget, the scan and the way home."""
    a = scenario.area
    return scenario.budget.search_s + 2.0 * (a.width_m + a.height_m) / 8.0 + 900.0


def error_vs_time(history, mac: str, true_en, area_m, t_end_s: float, step_s: float = ERROR_STEP_S):
    """[t_s, error_m] every step_s for one device. Before its first estimate the
    best guess is the centre of the area, and that is the error reported."""
    est = [(t, e, n) for t, m, e, n in history if m == mac]
    out, k = [], -1
    guess = (area_m[0] / 2.0, area_m[1] / 2.0)
    for t in np.arange(0.0, t_end_s + 1e-9, step_s):
        while k + 1 < len(est) and est[k + 1][0] <= t:
            k += 1
        e, n = (est[k][1], est[k][2]) if k >= 0 else guess
        out.append([round(float(t), 1), round(math.hypot(e - true_en[0], n - true_en[1]), 2)])
    return out


def run_mission(scenario: Scenario, out_dir: Path, full_logs: bool = True, plots: bool = True,
                signing_key: bytes | None = None, *, gcs_report: str = "off", heatmaps: bool = False,
                pace: float | None = None) -> dict:
    """Fly one closed-loop mission; write the run folder; return summary.json's content.

    full_logs=False (a batch's runs): no flight.tlog, and the CSV logs are buffered.
    signing_key: sign the link both ways (cosim.signing; the vehicle then takes commands only
    from the onboard computer); None (default): unsigned, the run byte for byte as before.
    gcs_report: "text" | "marker" sends the estimates to the ground station over the link
    (cosim.onboard.ground_report; they are in flight.tlog); "off" (default) keeps the run as before.
    heatmaps: write heatmaps.jsonl for the live page (cosim.onboard.live_maps). pace: at most this
    many simulated seconds per wall second (someone watches the live page); None: flat out."""
    wall0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_site(out_dir, scenario.area.origin, (scenario.area.width_m, scenario.area.height_m),
               scenario.planner.method)
    world = World(scenario)
    vehicle = world.vehicle
    faulted = None
    frames = WorldFrames(world)
    if scenario.faults:
        from cosim.fault_run import FaultedRun

        faulted = FaultedRun(scenario, world, frames)
        frames = faulted.frames
    tlog = TlogWriter(out_dir / "flight.tlog") if full_logs else None
    # A batch keeps its per-run logs buffered (written out when the run ends, or fails):
    # the summary is what it needs, and a write per row costs a batch ~3 % of its time.
    # A run whose onboard process is killed flushes them row by row, as `cosim search` does.
    flush_rows = full_logs or (faulted is not None and faulted.restarting)
    config = mission_config(scenario)
    observers: list = []

    def onboard(rng, resume: bool):
        """The onboard process: its link on a fresh memory pipe, its logs, its observers, its mission."""
        vehicle_end, onboard_end = memory_pipe(clock=lambda: vehicle.t_s) if faulted is None else faulted.pipe()
        world.mav.attach(vehicle_end)
        link = Link(onboard_end)
        if signing_key is not None:
            # Both timestamps from the simulation's clock on SYSTEM_TIME's epoch: deterministic.
            world.mav.require_signing(signing_key)
            world.mav.accept_commands_from([(ONBOARD_SYSID, ONBOARD_COMPID)])
            link.require_signing(signing_key, unix_clock=lambda: LOG_EPOCH_S + vehicle.t_s)
        if tlog is not None:
            link.add_hook(tlog.record)
        logs = MissionLogs(out_dir, flush_rows=flush_rows, regions=scenario.planner.method == "bayes", append=resume,
                           device_column=scenario.planner.identity == "device")
        observers[:] = ground_observers(link, config, out_dir, gcs_report, heatmaps)
        mission = Mission(link, frames, config, logs, rng, observers=observers)
        if resume:
            mission.resume_from(out_dir)
        return link, logs, mission

    link, logs, mission = onboard(np.random.default_rng(world.onboard_seed), False)
    limit_s = time_limit_s(scenario)
    mav = world.mav
    try:
        with one_blas_thread():
            while not mission.finished and vehicle.t_s < limit_s:
                vehicle.step(AIRFRAME_STEPS_PER_TICK)
                world.record_position()
                event = None if faulted is None else faulted.tick(vehicle.t_s)
                if event == "kill":  # as kill -9: what the process held in memory is gone, its logs are on disk
                    faulted.retire(link, mission)
                    logs.close()
                    for o in observers:
                        getattr(o, "close", lambda: None)()
                    mav.attach(None)
                elif event == "start":
                    link, logs, mission = onboard(faulted.onboard_rng(), True)
                mav.tick()
                if faulted is None or faulted.onboard_up:
                    mission.tick()
                if pace is not None and (ahead_s := vehicle.t_s / pace - (time.perf_counter() - wall0)) > 0:
                    time.sleep(ahead_s)
    finally:
        logs.close()
        if tlog is not None:
            tlog.close()
        for o in observers:
            getattr(o, "close", lambda: None)()
    wall_s = time.perf_counter() - wall0
    summary = summarise(scenario, world, mission, link, wall_s)
    if any(mission.geofence_counts.values()) or mission.fence.vehicle_fence_items:
        # Only then (a clean run's summary stays as it was): what the command-layer geofence did.
        summary["geofence"] = {**mission.geofence_counts, "margin_m": mission.config.fence_margin_m,
                               "vehicle_fence_items": mission.fence.vehicle_fence_items}
    if faulted is not None:  # only then: a clean run's summary stays as it was
        summary["faults"] = faulted.summary(mission, link, out_dir)
    if signing_key is not None:  # only then: an unsigned run's summary stays as it was
        summary["signing"] = {"vehicle_refused": world.mav.refused, "onboard_refused": link.refused,
                              "onboard_other_sources": link.other_sources}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    _write_snapshots(out_dir, mission)
    write_exports(out_dir)
    if plots:
        from cosim.report import plot_run

        plot_run(out_dir)
    return summary


def ground_observers(link: Link, config: MissionConfig, out_dir: Path, gcs_report: str, heatmaps: bool) -> list:
    """The mission's observers: the ground station's estimate messages, the live page's heat maps."""
    observers = []
    if gcs_report not in GCS_REPORTS:
        raise UserError(f"--gcs-report {gcs_report!r}: expected one of {', '.join(GCS_REPORTS)}")
    if gcs_report != "off":
        observers.append(GroundReport(link.send, config.origin, markers=gcs_report == "marker"))
    if heatmaps:
        observers.append(PosteriorMaps(Path(out_dir) / "heatmaps.jsonl", config.area))
    return observers


def summarise(scenario: Scenario, world: World, mission: Mission, link: Link, wall_s: float) -> dict:
    vehicle = world.vehicle
    t_end = vehicle.t_s
    t_search = mission.t_end_search_s if mission.t_end_search_s is not None else t_end
    area_m = (scenario.area.width_m, scenario.area.height_m)
    truth = world.device_positions_en(t_end)
    keys = device_keys(scenario, mission, world.sniffer.owner_of_mac)
    identity = scenario.planner.identity == "device" or any(d.probe.mac_randomisation for d in scenario.devices)
    devices = []
    for spec, true_enu, key in zip(scenario.devices, truth, keys):
        est = mission.planner.estimates.get(key)
        est_enu = None if est is None else [round(est.east_m, 2), round(est.north_m, 2), 0.0]
        devices.append({
            "mac": spec.mac,
            **({"device_key": key} if identity else {}),
            "true_enu_m": [round(v, 2) for v in true_enu],
            "estimate_enu_m": est_enu,
            "error_m": None if est is None else round(math.hypot(est.east_m - true_enu[0], est.north_m - true_enu[1]), 2),
            "time_to_fix_s": None if key not in mission.first_fix_t_s else round(mission.first_fix_t_s[key], 2),
            "n_frames": mission.frames_kept.get(key, 0),
            "n_measurements": mission.planner.n_measurements(key) if key in mission.planner.device_macs() else 0,
            "error_vs_time": error_vs_time(mission.estimate_history, key, true_enu, area_m, t_search),
            "crb_rms_m": _crb(scenario, mission, key, true_enu, t_search),
            **_region(scenario, mission, key, true_enu),
        })
    battery = vehicle.battery
    capacity = scenario.battery.capacity_wh
    remaining_pct = 100.0 * max(0.0, capacity - battery.consumed_wh) / capacity
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "overrides": list(scenario.overrides),
        "area_m": list(area_m),
        "sim_time_s": round(t_end, 3),
        "search_time_s": round(t_search, 3),
        "wall_time_s": round(wall_s, 3),
        "realtime_factor": round(t_end / wall_s, 1) if wall_s > 0 else None,
        "terminated": mission.terminated or "budget",
        "home_reached": mission.t_home_s is not None,
        "devices": devices,
        **({"target": scenario.target} if scenario.target else {}),
        "error_vs_time": error_vs_time(mission.estimate_history, keys[scenario.target], truth[scenario.target], area_m,
                                       t_search),
        "energy": {
            "capacity_wh": capacity,
            "used_wh": round(battery.consumed_wh, 4),
            "remaining_pct": round(remaining_pct, 2),
            "reserve_pct": scenario.battery.reserve_pct,
            "reserve_kept": bool(remaining_pct >= scenario.battery.reserve_pct),
        },
        "mavlink": {"sent": link.sent, "received": link.received, "vehicle_sent": world.mav.sent,
                    "vehicle_received": world.mav.received},
        "frames": {"heard": world.frames_heard, "kept": sum(mission.frames_kept.values()),
                   "dropped": dict(sorted(mission.frames_dropped.items()))},
        **({"association": association_summary(scenario, mission, world.sniffer.owner_of_mac)} if identity else {}),
        "decisions": mission.decisions,
        "planner_rejected": dict(sorted(mission.planner.rejected.items())),
        "failures": list(mission.failures),
    }


def device_keys(scenario: Scenario, mission: Mission, owner_of_mac: dict[str, int]) -> list[str]:
    """The onboard key of each scenario device: the one most of its frames went to (its address, when
    nothing randomises and identity is mac - as before association existed)."""
    per_device: list[dict[str, int]] = [{} for _ in scenario.devices]
    for (mac, key), n in mission.frames_by_address.items():
        i = owner_of_mac.get(mac)
        if i is not None:
            per_device[i][key] = per_device[i].get(key, 0) + n
    out = []
    for spec, counts in zip(scenario.devices, per_device):
        out.append(max(counts, key=lambda k: (counts[k], k)) if counts else spec.mac)
    return out


def association_summary(scenario: Scenario, mission: Mission, owner_of_mac: dict[str, int]) -> dict:
    """How the frames the mission kept were grouped, against the truth of who sent them."""
    from cosim.onboard.radio.associate import grouping_scores

    true, found = [], []
    for (mac, key), n in sorted(mission.frames_by_address.items()):
        i = owner_of_mac.get(mac)
        if i is not None:
            true += [i] * n
            found += [key] * n
    g = grouping_scores(true, found)
    return {"identity": scenario.planner.identity, "addresses": len({m for m, _ in mission.frames_by_address}),
            "devices_found": len(mission.frames_kept), "pairwise_precision": round(g["precision"], 4),
            "pairwise_recall": round(g["recall"], 4), "mixed_groups": g["mixed_groups"],
            "largest_group_share": [round(g["largest_group_share"].get(i, 0.0), 4) for i in range(len(scenario.devices))]}


def _crb(scenario: Scenario, mission: Mission, mac: str, true_enu, t_end_s: float) -> float | None:
    """The Cramér-Rao bound (m RMS) of the frames heard from `mac` until t_end_s, on the true channel."""
    c = scenario.channel
    frames = [f for f in mission.placed_frames.get(mac, ()) if f[0] <= t_end_s]
    if c.model != "log_distance" or not frames:
        return None
    b = crb_rms_m(true_enu[:2], np.asarray(frames)[:, 1:], c.exponent, c.shadowing_sigma_db, c.decorrelation_m,
                  c.fast_fading_sigma_db**2 + 1.0 / 12.0)
    return round(b, 2) if math.isfinite(b) else None


def _region(scenario: Scenario, mission: Mission, mac: str, true_enu) -> dict:
    """The final 90 % credible region of `mac` and whether it holds the truth (a locator that gives one)."""
    planner = mission.planner
    est = planner.estimates.get(mac)
    if not isinstance(planner, BayesPlanner) or est is None:
        return {"region90_m2": None, "in_region90": None, "t_region_below_s": None, "region90_polygon_enu": None}
    t_below = planner.region_history(mac)
    return {"region90_m2": round(est.region_m2, 1),
            "in_region90": planner.estimate_posterior(mac).contains(np.asarray(true_enu[:2])),
            "t_region_below_s": None if t_below is None else round(t_below, 2),
            "region90_polygon_enu": [[round(e, 1), round(n, 1), 0.0] for e, n in est.region_polygon_en]}


def _write_snapshots(out_dir: Path, mission: Mission) -> None:
    snaps = mission.snapshots[:2] + mission.snapshots[-1:] if len(mission.snapshots) > 3 else mission.snapshots
    if not snaps:
        return
    np.savez_compressed(out_dir / "posterior.npz", t_s=np.array([s.t_s for s in snaps]),
                        n=np.array([s.n for s in snaps]), mean=np.stack([s.mean for s in snaps]),
                        std=np.stack([s.std for s in snaps]), estimate=np.array([s.estimate for s in snaps]),
                        kind=np.array(snaps[0].kind))
