"""The simulated world of a scenario: aircraft, phones, channel, and what the sniffer hears.

`World(scenario)` builds every simulation part from the scenario and one seed.
Each part draws from its own generator spawned from `SeedSequence(seed)`, in a
fixed order, so adding draws to one part never shifts another's.
"""

from __future__ import annotations

import numpy as np

from cosim.frames import Frame
from cosim.scenario import Scenario
from cosim.sim.radio.emitters import EmitterSpec, build_emitters
from cosim.sim.mavlink.endpoint import MavlinkVehicle
from cosim.sim.radio.channel import ChannelParams, EmpiricalChannel, LogDistanceChannel
from cosim.sim.radio.sniffer_sim import SimulatedSniffer
from cosim.sim.flight.vehicle import Vehicle


def emitter_specs(scenario: Scenario) -> list[EmitterSpec]:
    return [EmitterSpec(mac=d.mac, position_en=d.position_en, eirp_dbm=d.eirp_dbm, probe_model=d.probe.model,
                        dt_s=d.probe.dt_s, eps_s=d.probe.eps_s, mac_randomisation=d.probe.mac_randomisation,
                        walk_speed_mps=d.walk_speed_mps, channel=scenario.channel.wifi_channel, phone=d.probe.phone)
            for d in scenario.devices]


def build_channel(scenario: Scenario, rng: np.random.Generator):
    c = scenario.channel
    size = (scenario.area.width_m, scenario.area.height_m)
    if c.model == "empirical":
        return EmpiricalChannel(c.survey_csv, rng, n_devices=len(scenario.devices))
    params = ChannelParams(exponent=c.exponent, loss_1m_db=c.loss_1m_db, shadowing_sigma_db=c.shadowing_sigma_db,
                           decorrelation_m=c.decorrelation_m, fast_fading_sigma_db=c.fast_fading_sigma_db,
                           sensitivity_dbm=c.sensitivity_dbm, loss_curve_width_db=c.loss_curve_width_db)
    return LogDistanceChannel(params, size, len(scenario.devices), rng)


def build_vehicle(scenario: Scenario, seed: int) -> Vehicle:
    f, w = scenario.flight, scenario.wind
    gust = None if w.gust is None else (w.gust.start_s, w.gust.duration_s, w.gust.amplitude_mps, w.gust.from_deg)
    vehicle = Vehicle(scenario.area.origin, start=(f.start_en[0], f.start_en[1], f.alt_m, f.start_heading_deg),
                      airspeed_mps=f.airspeed_mps, wind_speed_mps=w.speed_mps, wind_from_deg=w.from_deg,
                      turbulence=w.turbulence, gust=gust, battery_capacity_wh=scenario.battery.capacity_wh,
                      seed=seed, home_en=f.home_en)
    vehicle.autopilot.params.set("WP_LOITER_RAD", f.loiter_radius_m)
    return vehicle


# Every random stream of a run, spawned from SeedSequence(seed) in this order.
SEED_STREAMS = ("turbulence", "emitters", "channel", "gps", "onboard", "hil_sensors")


def seed_streams(seed: int) -> dict[str, np.random.SeedSequence]:
    return dict(zip(SEED_STREAMS, np.random.SeedSequence(seed).spawn(len(SEED_STREAMS))))


def build_radio(scenario: Scenario) -> tuple[list, SimulatedSniffer]:
    """The scenario's phones and the sniffer that hears them through its channel.

    The same streams in every front end (co-simulation, `cosim search` with sim:,
    HIL), so one scenario and seed place the phones in the same spots."""
    streams = seed_streams(scenario.seed)
    size = (scenario.area.width_m, scenario.area.height_m)
    emitters = build_emitters(emitter_specs(scenario), np.random.default_rng(streams["emitters"]), size)
    channel = build_channel(scenario, np.random.default_rng(streams["channel"]))
    return emitters, SimulatedSniffer(emitters, channel, scenario.channel.wifi_channel)


class TrackBuffer:
    """The aircraft's true position at every co-simulation tick, for placing frames in time."""

    def __init__(self, capacity: int = 4096):
        self._data = np.empty((capacity, 4))
        self.n = 0

    def add(self, t_s: float, east_m: float, north_m: float, up_m: float) -> None:
        if self.n == self._data.shape[0]:
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self.n] = (t_s, east_m, north_m, up_m)
        self.n += 1

    def position_at(self, t_s: np.ndarray) -> np.ndarray:
        """(N,) s -> (N, 3) ENU m, linear between ticks (the ticks are 1/60 s apart)."""
        d = self._data[: self.n]
        t = np.asarray(t_s, float)
        return np.stack([np.interp(t, d[:, 0], d[:, k]) for k in (1, 2, 3)], axis=-1)

    def drop_before(self, t_s: float) -> None:
        """Forget what no frame can need any more, keeping one point before t_s."""
        k = int(np.searchsorted(self._data[: self.n, 0], t_s)) - 1
        if k > 0:
            self._data[: self.n - k] = self._data[k: self.n]
            self.n -= k


class World:
    """Everything on the simulation side of the MAVLink door, for one scenario and seed."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        streams = seed_streams(scenario.seed)
        self.onboard_seed = streams["onboard"]
        self.vehicle = build_vehicle(scenario, int(streams["turbulence"].generate_state(1)[0] % 2**31))
        self.emitters, self.sniffer = build_radio(scenario)
        self.mav = MavlinkVehicle(self.vehicle, gps_rng=np.random.default_rng(streams["gps"]),
                                  gps_rate_hz=scenario.gps.rate_hz)
        for name, value in scenario.vehicle_params:
            self.mav.failsafe_params.set(name, value)
        self.track = TrackBuffer()
        self._heard_until_s = 0.0
        self.frames_heard = 0
        self.record_position()

    def record_position(self) -> None:
        e, n, u = self.vehicle.position_enu()
        self.track.add(self.vehicle.t_s, e, n, u)

    def device_positions_en(self, t_s: float = 0.0) -> list[tuple[float, float, float]]:
        out = []
        for em in self.emitters:
            p = np.asarray(em.position_at(np.array([t_s]))).reshape(-1)
            out.append(tuple(float(v) for v in p[:3]))
        return out

    def hear(self, t_now_s: float) -> list[Frame]:
        """The frames heard since the last call, up to the aircraft's time t_now_s."""
        if t_now_s <= self._heard_until_s:
            return []
        frames = self.sniffer.frames(self._heard_until_s, t_now_s, self.track.position_at)
        self._heard_until_s = t_now_s
        self.track.drop_before(t_now_s - 1.0)
        self.frames_heard += len(frames)
        return frames
