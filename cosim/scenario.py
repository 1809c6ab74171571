"""Scenario files: the YAML a user writes, validated into frozen records.

Every error names the key path and the line (`wind.speed_mps (wind-12.yaml,
line 14): must be <= 25, got 30.0`). Unknown keys are errors, so a misspelt key
never silently falls back to a default. The records here are the schema only;
`cosim/world.py` turns them into the simulation's parts and the onboard
mission's configuration.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import UserError
from cosim.faults import FaultSpec, parse_faults
from cosim.geo import GeoOrigin
from cosim.onboard.locate.bayes_planner import ACQUISITIONS, BayesParams
from cosim.onboard.locate.radio_model import RadioModel
from cosim.sim.radio.phones import MODELS as PHONE_MODELS
from cosim.yamlpath import Doc, Section, load_yaml

MAC_RE = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")
TURBULENCE = ("none", "light", "moderate", "severe")
PROBE_MODELS = ("paper", "android", "ios")
MULTI = ("single", "sequential", "max")
METHODS = ("paper", "bayes")
IDENTITIES = ("device", "mac")


@dataclass(frozen=True)
class AreaSpec:
    origin: GeoOrigin  # south-west corner, on the ground
    width_m: float  # east extent
    height_m: float  # north extent


@dataclass(frozen=True)
class FlightSpec:
    alt_m: float  # above ground
    airspeed_mps: float
    loiter_radius_m: float
    start_en: tuple[float, float]
    start_heading_deg: float
    home_en: tuple[float, float]


@dataclass(frozen=True)
class GustSpec:
    start_s: float
    duration_s: float
    amplitude_mps: float
    from_deg: float


@dataclass(frozen=True)
class WindSpec:
    speed_mps: float = 0.0
    from_deg: float = 0.0  # direction the wind comes from, degrees clockwise from north
    turbulence: str = "none"
    gust: GustSpec | None = None


@dataclass(frozen=True)
class ProbeSpec:
    model: str = "paper"  # paper | android | ios
    dt_s: float = 20.0  # paper model: inter-transmission time uniform in [dt - eps, dt + eps]
    eps_s: float = 5.0
    mac_randomisation: bool = False
    phone: str = "random"  # a phone model (cosim/sim/radio/phones.py), or drawn from the seed


@dataclass(frozen=True)
class DeviceSpec:
    mac: str
    position_en: tuple[float, float] | None  # None: drawn uniformly in the area from the seed
    eirp_dbm: float
    probe: ProbeSpec
    walk_speed_mps: float = 0.0


@dataclass(frozen=True)
class ChannelSpec:
    model: str = "log_distance"  # log_distance | empirical
    exponent: float = 2.2
    loss_1m_db: float = 40.0
    shadowing_sigma_db: float = 5.0
    decorrelation_m: float = 50.0
    fast_fading_sigma_db: float = 2.0
    sensitivity_dbm: float = -90.0
    loss_curve_width_db: float = 3.0
    survey_csv: Path | None = None  # empirical model: (distance_m, rssi_dbm) rows of a real survey
    wifi_channel: int = 6


@dataclass(frozen=True)
class GpsSpec:
    rate_hz: float = 5.0
    sigma_m: float = 2.5


@dataclass(frozen=True)
class PlannerSpec:
    n_init: int = 2  # the paper's ~3-minute scan of 1000 m x 1000 m: three legs
    n_candidates: int = 350
    lengthscale: float | None = 0.2  # on the area scaled to the unit square (the paper's l)
    sigma_noise: float | None = 4.47
    sigma_f: float | None = 3.32
    fit_hyperparams: bool = False
    delta_m: float = 25.0
    k_stable: int = 10
    min_measurements_to_stop: int = 60
    silence_dbm: float | None = -90.0  # silence as a censored reading (planner.py); null = the paper's
    silence_s: float = 20.0
    multi: str = "single"
    method: str = "paper"  # paper: the GP-EI of the paper; bayes: the Bayesian locator
    bayes: BayesParams = field(default_factory=BayesParams)
    # device: frames grouped into devices (onboard/radio/associate.py); mac: one device per address.
    # Default: device when a device randomises its address, else mac.
    identity: str = "mac"


@dataclass(frozen=True)
class BatterySpec:
    capacity_wh: float = 24.0
    reserve_pct: float = 20.0


@dataclass(frozen=True)
class BudgetSpec:
    search_s: float = 900.0  # time from the start of the mission to the end of the search


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path | None
    seed: int
    area: AreaSpec
    flight: FlightSpec
    wind: WindSpec
    devices: tuple[DeviceSpec, ...]
    channel: ChannelSpec
    gps: GpsSpec
    planner: PlannerSpec
    battery: BatterySpec
    budget: BudgetSpec
    overrides: tuple[str, ...] = field(default=())
    faults: tuple[FaultSpec, ...] = field(default=())  # cosim/faults.py; () in a clean run
    # The simulated ArduPlane's failsafe and fence parameters, by ArduPlane name (docs/failsafes.md);
    # what is not named keeps ArduPlane's default (every failsafe action off).
    vehicle_params: tuple[tuple[str, float], ...] = field(default=())
    target: int = 0  # the device whose error is the run's headline (index into devices)

    def with_seed(self, seed: int) -> "Scenario":
        from dataclasses import replace

        return replace(self, seed=int(seed))


def _pair(sec: Section, key: str, default=None) -> tuple[float, float]:
    value = sec.raw(key, default)
    path = sec.path + (key,)
    if value is None:
        # `start_en: ~` or `position: ~` written out (found by tools/bench_fuzz.py): not a position
        raise sec.doc.error(path, "must be [east_m, north_m], got null")
    if isinstance(value, dict):
        sub = sec.sub(key)
        pair = (sub.number("east_m"), sub.number("north_m"))
        sub.done()
        return pair
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise sec.doc.error(path, f"must be [east_m, north_m], got {value!r}")
    return float(value[0]), float(value[1])


def _area(doc: Doc) -> AreaSpec:
    sec = Section(doc, ("area",), required=True)
    o = sec.sub("origin", required=True)
    try:
        origin = GeoOrigin(o.number("lat_deg", lo=-89.9, hi=89.9), o.number("lon_deg", lo=-180, hi=180),
                           o.number("alt_m", 0.0, lo=-500, hi=9000))
    except ValueError as exc:
        raise doc.error(("area", "origin"), str(exc)) from None
    o.done()
    area = AreaSpec(origin, sec.number("width_m", lo=50, hi=20000), sec.number("height_m", lo=50, hi=20000))
    sec.done()
    return area


def _inside(doc: Doc, path: tuple, en: tuple[float, float], area: AreaSpec, margin_m: float = 0.0) -> None:
    e, n = en
    if not (-margin_m <= e <= area.width_m + margin_m and -margin_m <= n <= area.height_m + margin_m):
        raise doc.error(path, f"({e:g}, {n:g}) is outside the area 0..{area.width_m:g} x 0..{area.height_m:g} m")


def _flight(doc: Doc, area: AreaSpec) -> FlightSpec:
    sec = Section(doc, ("flight",))
    alt = sec.number("alt_m", 80.0, lo=20, hi=500)
    airspeed = sec.number("airspeed_mps", 15.8, lo=11.0, hi=25.0)
    radius = sec.number("loiter_radius_m", 60.0, lo=30, hi=500)
    # The paper's scan starts at the upper-left (north-west) corner.
    start = _pair(sec, "start_en", [0.0, area.height_m])
    _inside(doc, ("flight", "start_en"), start, area, margin_m=500)
    heading = sec.number("start_heading_deg", 90.0, lo=0, hi=360)
    home = _pair(sec, "home_en", list(start))
    _inside(doc, ("flight", "home_en"), home, area, margin_m=2000)
    sec.done()
    return FlightSpec(alt, airspeed, radius, start, heading, home)


def _wind(doc: Doc) -> WindSpec:
    sec = Section(doc, ("wind",))
    speed = sec.number("speed_mps", 0.0, lo=0, hi=25)
    from_deg = sec.number("from_deg", 0.0, lo=0, hi=360)
    turbulence = sec.choice("turbulence", TURBULENCE, "none")
    gust = None
    if sec.raw("gust", None) is not None:
        g = sec.sub("gust")
        gust = GustSpec(g.number("start_s", lo=0), g.number("duration_s", lo=0.1, hi=600),
                        g.number("amplitude_mps", lo=0, hi=15), g.number("from_deg", from_deg, lo=0, hi=360))
        g.done()
        if speed + gust.amplitude_mps > 25:
            raise doc.error(("wind", "gust", "amplitude_mps"), f"wind plus gust is {speed + gust.amplitude_mps:g} m/s, above 25 m/s")
    sec.done()
    return WindSpec(speed, from_deg, turbulence, gust)


def _devices(doc: Doc, area: AreaSpec) -> tuple[DeviceSpec, ...]:
    items = doc.data.get("devices")
    if not isinstance(items, list) or not items:
        raise doc.error(("devices",), "must be a non-empty list of devices (mac, position, eirp_dbm, probe)")
    devices, seen = [], set()
    for i, _ in enumerate(items):
        sec = Section(doc, ("devices", i))
        mac = sec.text("mac", f"02:00:00:00:00:{i + 1:02x}").lower()
        if not MAC_RE.match(mac):
            raise doc.error(("devices", i, "mac"), f"{mac!r} is not a MAC address like 02:00:00:00:00:01")
        if mac in seen:
            raise doc.error(("devices", i, "mac"), f"{mac} is used by two devices")
        seen.add(mac)
        raw_pos = sec.raw("position", "random")
        if raw_pos == "random":
            pos = None
        else:
            pos = _pair(sec, "position")
            _inside(doc, ("devices", i, "position"), pos, area)
        eirp = sec.number("eirp_dbm", 15.0, lo=-10, hi=30)
        p = sec.sub("probe")
        model = p.choice("model", PROBE_MODELS, "paper")
        dt = p.number("dt_s", 20.0, lo=0.05, hi=600)
        eps = p.number("eps_s", min(5.0, dt), lo=0, hi=dt)
        phone = p.choice("phone", ("random", *PHONE_MODELS), "random")
        if phone != "random" and model in ("ios", "android") and PHONE_MODELS[phone].os != model:
            raise doc.error(("devices", i, "probe", "phone"), f"{phone} is an {PHONE_MODELS[phone].os} phone, "
                                                               f"but the probe model is {model}")
        probe = ProbeSpec(model, dt, eps, p.flag("mac_randomisation", False), phone)
        p.done()
        walk = sec.number("walk_speed_mps", 0.0, lo=0, hi=3)
        sec.done()
        devices.append(DeviceSpec(mac, pos, eirp, probe, walk))
    return tuple(devices)


def _channel(doc: Doc, base: Path | None) -> ChannelSpec:
    sec = Section(doc, ("channel",))
    model = sec.choice("model", ("log_distance", "empirical"), "log_distance")
    d = ChannelSpec()
    survey = None
    if model == "empirical":
        text = sec.text("survey_csv")
        survey = (base / text) if base and not Path(text).is_absolute() else Path(text)
        if not survey.is_file():
            raise doc.error(("channel", "survey_csv"), f"file {survey} not found")
    spec = ChannelSpec(
        model=model,
        exponent=sec.number("exponent", d.exponent, lo=1.5, hi=5),
        loss_1m_db=sec.number("loss_1m_db", d.loss_1m_db, lo=20, hi=80),
        shadowing_sigma_db=sec.number("shadowing_sigma_db", d.shadowing_sigma_db, lo=0, hi=15),
        decorrelation_m=sec.number("decorrelation_m", d.decorrelation_m, lo=1, hi=2000),
        fast_fading_sigma_db=sec.number("fast_fading_sigma_db", d.fast_fading_sigma_db, lo=0, hi=15),
        sensitivity_dbm=sec.number("sensitivity_dbm", d.sensitivity_dbm, lo=-110, hi=-50),
        loss_curve_width_db=sec.number("loss_curve_width_db", d.loss_curve_width_db, lo=0.1, hi=20),
        survey_csv=survey,
        wifi_channel=sec.number("wifi_channel", d.wifi_channel, lo=1, hi=14, integer=True),
    )
    sec.done()
    return spec


def _planner(doc: Doc, randomising: bool) -> PlannerSpec:
    sec = Section(doc, ("planner",))
    d = PlannerSpec()
    hp = sec.raw("hyperparams", None)
    fit = hp == "fit"
    ls, sn, sf = d.lengthscale, d.sigma_noise, d.sigma_f
    if isinstance(hp, dict):
        h = sec.sub("hyperparams")
        ls = h.number("lengthscale", ls, lo=0.001, hi=10, lo_open=True)
        sn = h.number("sigma_noise", sn, lo=0.01, hi=50)
        sf = h.number("sigma_f", sf, lo=0.01, hi=100)
        h.done()
    elif hp is not None and not fit:
        raise doc.error(("planner", "hyperparams"), f"must be a mapping (lengthscale, sigma_noise, sigma_f) or 'fit', got {hp!r}")
    spec = PlannerSpec(
        n_init=sec.number("n_init", d.n_init, lo=1, hi=50, integer=True),
        n_candidates=sec.number("n_candidates", d.n_candidates, lo=10, hi=100000, integer=True),
        lengthscale=ls, sigma_noise=sn, sigma_f=sf, fit_hyperparams=fit,
        delta_m=sec.number("delta_m", d.delta_m, lo=1, hi=1000),
        k_stable=sec.number("k_stable", d.k_stable, lo=2, hi=50, integer=True),
        min_measurements_to_stop=sec.number("min_measurements_to_stop", d.min_measurements_to_stop, lo=1, hi=10000,
                                            integer=True),
        silence_dbm=None if sec.raw("silence_dbm", d.silence_dbm) is None else sec.number(
            "silence_dbm", d.silence_dbm, lo=-130, hi=0),
        silence_s=sec.number("silence_s", d.silence_s, lo=1, hi=3600),
        multi=sec.choice("multi", MULTI, d.multi),
        method=sec.choice("method", METHODS, d.method),
        bayes=_bayes(sec.sub("bayes")),
        identity=sec.choice("identity", IDENTITIES, "device" if randomising else "mac"),
    )
    sec.done()
    return spec


def _target(doc: Doc, devices: tuple[DeviceSpec, ...]) -> int:
    """target: {device: INDEX} or {phone: MODEL} (the first device with that phone); default device 0."""
    if doc.data.get("target") is None:
        return 0
    sec = Section(doc, ("target",))
    if sec.raw("phone", None) is not None:
        phone = sec.choice("phone", tuple(PHONE_MODELS))
        sec.done()
        for i, d in enumerate(devices):
            if d.probe.phone == phone:
                return i
        raise doc.error(("target", "phone"), f"no device has probe.phone: {phone}")
    index = sec.number("device", 0, lo=0, hi=len(devices) - 1, integer=True)
    sec.done()
    return index


def _bayes(sec: Section) -> BayesParams:
    """planner.bayes: the Bayesian locator's settings and, under radio, the onboard radio beliefs."""
    d, r = BayesParams(), sec.sub("radio")
    dr = d.radio
    radio = RadioModel(
        p0_mean_db=r.number("p0_mean_db", dr.p0_mean_db, lo=-120, hi=40),
        p0_sd_db=r.number("p0_sd_db", dr.p0_sd_db, lo=0.1, hi=40),
        exponent_mean=r.number("exponent_mean", dr.exponent_mean, lo=1, hi=6),
        exponent_sd=r.number("exponent_sd", dr.exponent_sd, lo=0.01, hi=3),
        shadowing_sigma_db=r.number("shadowing_sigma_db", dr.shadowing_sigma_db, lo=0, hi=20),
        decorrelation_m=r.number("decorrelation_m", dr.decorrelation_m, lo=0.01, hi=10000),
        fading_sigma_db=r.number("fading_sigma_db", dr.fading_sigma_db, lo=0, hi=20),
        sensitivity_dbm=r.number("sensitivity_dbm", dr.sensitivity_dbm, lo=-130, hi=-30),
        detect_width_db=r.number("detect_width_db", dr.detect_width_db, lo=0.1, hi=20),
        phone_height_m=r.number("phone_height_m", dr.phone_height_m, lo=0, hi=50),
    )
    r.done()
    factors = sec.raw("radius_factors", list(d.radius_factors))
    if (not isinstance(factors, list) or not factors
            or not all(isinstance(f, (int, float)) and not isinstance(f, bool) and 1 <= f <= 10 for f in factors)):
        raise sec.doc.error(sec.path + ("radius_factors",), f"must be a list of factors in [1, 10], got {factors!r}")
    block = sec.raw("block_m", d.block_m)
    params = BayesParams(
        radio=radio,
        region_m2=sec.number("region_m2", d.region_m2, lo=0, hi=1e9, lo_open=True),
        min_frames=sec.number("min_frames", d.min_frames, lo=1, hi=10000, integer=True),
        margin_m=sec.number("margin_m", d.margin_m, lo=0, hi=5000, lo_open=True),
        radius_factors=tuple(float(f) for f in factors),
        acquisition=sec.choice("acquisition", ACQUISITIONS, d.acquisition),
        stage_m2=sec.number("stage_m2", d.stage_m2, lo=0, hi=1e9, lo_open=True),
        ring_centres=sec.number("ring_centres", d.ring_centres, lo=0, hi=64, integer=True),
        rhythm_prior_s=sec.number("rhythm_prior_s", d.rhythm_prior_s, lo=0.1, hi=3600),
        block_m=None if block is None else sec.number("block_m", lo=1, hi=5000),
    )
    sec.done()
    return params


def _vehicle_params(doc: Doc) -> tuple[tuple[str, float], ...]:
    """vehicle_params: {FS_GCS_ENABL: 1, FS_LONG_ACTN: 1, ...}, each checked as the vehicle checks a PARAM_SET."""
    from cosim.sim.mavlink.failsafe_params import FAILSAFE_PARAMS, FailsafeParams

    items = doc.data.get("vehicle_params")
    if items is None:
        return ()
    if not isinstance(items, dict):
        raise doc.error(("vehicle_params",), f"must be a mapping of ArduPlane parameter names to values, "
                                             f"got {type(items).__name__}")
    params, out = FailsafeParams(), []
    for name, value in items.items():
        if name not in FAILSAFE_PARAMS:
            raise doc.error(("vehicle_params", name), f"not a parameter of the simulated ArduPlane (known: "
                                                      f"{', '.join(FAILSAFE_PARAMS)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise doc.error(("vehicle_params", name), f"must be a number, got {value!r}")
        try:
            out.append((name, params.set(name, value)))
        except UserError as exc:
            raise doc.error(("vehicle_params", name), str(exc)) from None
    return tuple(out)


def parse_scenario(doc: Doc, path: Path | None = None, overrides: tuple[str, ...] = ()) -> Scenario:
    top = Section(doc, ())
    name = top.text("name", path.stem if path else "scenario")
    seed = top.number("seed", 0, lo=0, hi=2**32 - 1, integer=True)
    area = _area(doc)
    top.used |= {"area", "flight", "wind", "devices", "channel", "gps", "planner", "battery", "budget", "faults",
                 "vehicle_params", "target"}
    gps_sec = Section(doc, ("gps",))
    gps = GpsSpec(gps_sec.number("rate_hz", 5.0, lo=1, hi=20), gps_sec.number("sigma_m", 2.5, lo=0, hi=20))
    gps_sec.done()
    bat = Section(doc, ("battery",))
    battery = BatterySpec(bat.number("capacity_wh", 24.0, lo=1, hi=500), bat.number("reserve_pct", 20.0, lo=0, hi=90))
    bat.done()
    bud = Section(doc, ("budget",))
    budget = BudgetSpec(bud.number("search_s", 900.0, lo=60, hi=6 * 3600))
    bud.done()
    devices = _devices(doc, area)
    scenario = Scenario(
        name=name, path=path, seed=seed, area=area, flight=_flight(doc, area), wind=_wind(doc),
        devices=devices, channel=_channel(doc, path.parent if path else None), gps=gps,
        planner=_planner(doc, any(d.probe.mac_randomisation for d in devices)), battery=battery, budget=budget,
        overrides=tuple(overrides), faults=parse_faults(doc), vehicle_params=_vehicle_params(doc),
        target=_target(doc, devices),
    )
    top.done()
    if scenario.planner.multi == "single" and len(scenario.devices) > 1:
        raise doc.error(("planner", "multi"), f"'single' locates one device but {len(scenario.devices)} are listed; use sequential or max")
    return scenario


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read and validate a scenario file; `overrides` are 'key.path=value' strings."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"scenario file {path} not found") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read scenario file {path}: {exc}") from None
    return scenario_from_text(text, path, overrides)


def scenario_from_text(text: str, path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """load_scenario on a file's text already read (a batch's workers get the text, not the file);
    `path` names it in errors and anchors its relative paths."""
    path = Path(path)
    doc = load_yaml(text, path.name)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set {item!r}: expected key.path=value")
        doc.set(key.strip(), value.strip())
    return parse_scenario(doc, path, tuple(overrides))
