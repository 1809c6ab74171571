"""The catapult launch of the HIL world: a stroke the IMU feels, a GPS velocity that ramps,
and a hand-over to the JSBSim airframe without a jump. No firmware: the world is stepped
directly, and the PX4 and ArduPilot bridges are asked what they would send."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.bridges.ardupilot_json import ArduPilotJsonBridge, encode_servo_packet
from cosim.bridges.mapping import SAFE, Demand, default_mapping
from cosim.bridges.px4_hil import Px4HilBridge
from cosim.bridges.sensors import SensorConfig, SensorSuite
from cosim.bridges.world import LAUNCH_ACCEL_MPS2, LAUNCH_RAIL_UP_M, world_from_scenario
from cosim.scenario import load_scenario
from cosim.sim.flight.atmosphere import G0_MPS2

REPO = Path(__file__).resolve().parents[1]
SCENARIO = str(REPO / "scenarios" / "paper-single.yaml")
CALM = ["wind.speed_mps=0", "wind.turbulence=none"]
WAIT_S = 0.2  # on the rail, throttle 0, before the autopilot opens it


def _world(overrides=CALM, launch_up_m=LAUNCH_RAIL_UP_M):
    sc = load_scenario(SCENARIO, list(overrides))
    world = world_from_scenario(sc, launch_up_m=launch_up_m)
    trim = world.airframe.trim_point(sc.flight.airspeed_mps, sc.area.origin.alt_m + launch_up_m)
    # trimmed elevons, full throttle: what a take-off mode commands off the rail
    climb = Demand(trim.pitch - trim.roll, trim.pitch + trim.roll, 1.0)
    return sc, world, climb


def _fly(world, rate_hz, demand_of_t, duration_s):
    """Frames of (t_s, on_rail, airborne, state, position NED) at rate_hz for duration_s."""
    frames = []
    for _ in range(int(round(duration_s * rate_hz))):
        world.advance(rate_hz, demand_of_t(world.t_s))
        frames.append((world.t_s, world.on_rail, world.airborne, world.state, world.position_ned_m()))
    return frames


def _launch_at(t0_s, climb):
    return lambda t_s: SAFE if t_s < t0_s - 1e-9 else climb


@pytest.mark.parametrize("rate_hz", [250, 400])  # PX4's HIL_SENSOR rate, ArduPilot's SIM_RATE_HZ
def test_stroke_pushes_the_imu_at_4g_along_body_x_from_rest_to_release_speed(rate_hz):
    sc, world, climb = _world()
    frames = _fly(world, rate_hz, _launch_at(WAIT_S, climb), WAIT_S + 1.0)
    waiting = [f for f in frames if not f[1] and not f[2]]
    rail = [f for f in frames if f[1]]
    assert waiting and rail and frames[-1][2]
    for _, _, _, st, pos in waiting:  # at rest on the rail: -g on body z, no motion, rail height
        assert st.accel_body_mps2 == pytest.approx((0.0, 0.0, -G0_MPS2), abs=1e-9)
        assert st.vel_ned_mps == (0.0, 0.0, 0.0) and pos[2] == pytest.approx(-LAUNCH_RAIL_UP_M)
    a = LAUNCH_ACCEL_MPS2
    assert 3.5 * G0_MPS2 < a < 4.5 * G0_MPS2
    for _, _, _, st, pos in rail:  # the stroke's specific force: (a, 0, -g), level on the rail
        assert st.accel_body_mps2 == pytest.approx((a, 0.0, -G0_MPS2), abs=1e-9)
        assert pos[2] == pytest.approx(-LAUNCH_RAIL_UP_M) and st.vel_ned_mps[2] == 0.0
    speed = np.array([math.hypot(*f[3].vel_ned_mps[:2]) for f in rail])
    v_release = sc.flight.airspeed_mps  # calm air: ground speed = airspeed
    assert speed[0] == 0.0 and np.all(np.diff(speed) == pytest.approx(a / rate_hz, rel=1e-6))
    assert v_release - a / rate_hz < speed[-1] < v_release
    # v = a t: ceil(v / a * rate) frames on the rail, over s = v^2 / (2 a) = 3.2 m
    assert len(rail) == math.ceil(v_release / a * rate_hz)
    assert world.stroke.length_m == pytest.approx(v_release ** 2 / (2 * a)) and 3.0 < world.stroke.length_m < 3.4
    east0 = world.start.east_m
    assert rail[-1][4][1] - east0 == pytest.approx(0.5 * speed[-1] ** 2 / a, abs=1e-6)  # heading 90: east
    first_air = next(f for f in frames if f[2])
    assert first_air[3].t_s == pytest.approx(world.stroke.release_t_s)
    assert first_air[3].east_m == pytest.approx(east0 + world.stroke.length_m, abs=1e-3)


@pytest.mark.parametrize("rate_hz", [250, 400])
def test_velocity_is_continuous_at_release_and_the_wing_climbs_from_the_rail(rate_hz):
    sc, world, climb = _world()
    frames = _fly(world, rate_hz, _launch_at(WAIT_S, climb), WAIT_S + 4.0)
    i = next(k for k, f in enumerate(frames) if f[2])  # the first frame the airframe flies
    last_rail, first_air = frames[i - 1], frames[i]
    assert last_rail[1]
    jump = np.subtract(first_air[3].vel_ned_mps, last_rail[3].vel_ned_mps)
    # no larger than one frame of the stroke's own ramp, a / rate: the velocity never steps
    assert np.linalg.norm(jump) <= LAUNCH_ACCEL_MPS2 / rate_hz + 1e-6
    gap_m = np.linalg.norm(np.subtract(first_air[4], last_rail[4]))
    assert gap_m <= sc.flight.airspeed_mps / rate_hz + 1e-3  # the position is continuous too
    up = np.array([-f[4][2] for f in frames[i:]])
    t = np.array([f[0] for f in frames[i:]]) - first_air[0]
    assert up[0] == pytest.approx(LAUNCH_RAIL_UP_M, abs=1e-6)
    assert up.min() > LAUNCH_RAIL_UP_M - 0.05  # leaves the rail flying, not sinking into the ground
    assert up[t > 3.0].min() > LAUNCH_RAIL_UP_M + 4.0
    assert min(f[3].airspeed_mps for f in frames[i:]) > 15.0


def test_launch_alt_sets_the_rail_the_aircraft_waits_on_and_leaves_from():
    _, world, climb = _world(launch_up_m=5.0)
    assert world.position_ned_m()[2] == pytest.approx(-5.0) and world.state.up_m == 5.0
    frames = _fly(world, 250, _launch_at(WAIT_S, climb), WAIT_S + 0.6)
    assert all(f[4][2] == pytest.approx(-5.0) for f in frames if not f[2])
    assert next(f for f in frames if f[2])[3].up_m == pytest.approx(5.0, abs=1e-6)


def test_once_fired_the_stroke_runs_to_release_whatever_the_throttle():
    _, world, climb = _world()
    fired = {"t": None}

    def blip(t_s):  # the throttle opens for a single frame
        if fired["t"] is None and t_s >= WAIT_S:
            fired["t"] = t_s
            return climb
        return SAFE
    frames = _fly(world, 250, blip, WAIT_S + 0.6)
    assert world.airborne and world.launches == 1
    assert sum(f[1] for f in frames) == math.ceil(15.8 / LAUNCH_ACCEL_MPS2 * 250)


def test_in_wind_the_rail_runs_to_airspeed_plus_tailwind_and_the_crosswind_does_not_step():
    sc, world, climb = _world(overrides=["wind.turbulence=none"])  # paper-single: 4 m/s from 250, heading 90
    wn, we, _ = world.airframe.mean_wind_ned_mps
    tailwind, crosswind = we, wn  # heading east
    assert tailwind > 3.0 and abs(crosswind) > 1.0
    rate = 400
    frames = _fly(world, rate, _launch_at(WAIT_S, climb), WAIT_S + 1.0)
    i = next(k for k, f in enumerate(frames) if f[2])
    last_rail, first_air = frames[i - 1], frames[i]
    # released when the air flows along the rail at the scenario airspeed (the trim speed)
    assert world.stroke.release_speed_mps == pytest.approx(sc.flight.airspeed_mps + tailwind)
    assert last_rail[3].airspeed_mps == pytest.approx(sc.flight.airspeed_mps, abs=LAUNCH_ACCEL_MPS2 / rate)
    # the airframe leaves with the rail's ground velocity, crosswind and all: no step in any axis
    jump = np.subtract(first_air[3].vel_ned_mps, last_rail[3].vel_ned_mps)
    assert np.abs(jump).max() <= LAUNCH_ACCEL_MPS2 / rate + 1e-6
    assert first_air[3].vel_ned_mps[0] == pytest.approx(0.0, abs=1e-6)  # no northward drift yet
    # the airspeed the autopilot reads carries on from the rail's (sideslip adds a little)
    assert first_air[3].airspeed_mps == pytest.approx(math.hypot(sc.flight.airspeed_mps, crosswind), abs=1e-3)


def test_px4_bridge_sends_the_stroke_on_hil_sensor_and_a_gps_velocity_the_imu_explains():
    sc, world, climb = _world()
    rate = 250
    sensors = SensorSuite(sc.area.origin, SensorConfig(gps_rate_hz=sc.gps.rate_hz, gps_sigma_m=sc.gps.sigma_m),
                          np.random.default_rng(sc.seed))
    bridge = Px4HilBridge(world, default_mapping("px4"), sensors, link=None, rate_hz=rate)
    imu, gps = [], []
    demand = _launch_at(WAIT_S, climb)
    for _ in range(int((WAIT_S + 1.5) * rate)):
        world.advance(rate, demand(world.t_s))
        for m in bridge.sensor_messages(world.t_s):
            if m.get_type() == "HIL_SENSOR":
                imu.append((m.time_usec * 1e-6, m.xacc, m.yacc, m.zacc))
            elif m.get_type() == "HIL_GPS":
                gps.append((m.time_usec * 1e-6, m.vn / 100.0, m.ve / 100.0))
    imu, gps = np.array(imu), np.array(gps)
    rail = (imu[:, 0] >= world.stroke.t0_s - 1e-9) & (imu[:, 0] < world.stroke.release_t_s)
    a = LAUNCH_ACCEL_MPS2
    assert imu[rail, 1].mean() == pytest.approx(a, abs=0.1) and imu[rail, 1].min() > a - 0.5
    assert imu[rail, 3].mean() == pytest.approx(-G0_MPS2, abs=0.1) and np.abs(imu[rail, 2]).max() < 0.5
    # GPS velocity ramps through the stroke (a fix between rest and release) ...
    ve = gps[:, 2]
    assert ((ve > 2.0) & (ve < 13.0)).any()
    # ... and each fix-to-fix change is what the accelerometer integrates to over the interval:
    # the consistency an EKF tests before it fuses GPS (heading east, level: body x = east).
    checked = 0
    for (t_a, _, ve_a), (t_b, _, ve_b) in zip(gps[:-1], gps[1:]):
        if t_b < world.stroke.release_t_s:  # the rail holds the weight: body x is all the motion
            k = (imu[:, 0] > t_a + 1e-9) & (imu[:, 0] <= t_b + 1e-9)
            assert ve_b - ve_a == pytest.approx(imu[k, 1].sum() / rate, abs=a / rate + 0.5)
            checked += 1
    assert checked >= 2  # at rest, and across the start of the stroke
    step = np.abs(np.diff(ve)).max()
    assert step <= a / sc.gps.rate_hz + 0.5  # never more than the stroke's ramp between two fixes


def test_ardupilot_bridge_sends_the_stroke_in_imu_accel_body_and_velocity():
    sc, world, _ = _world()
    rate = 400
    bridge = ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0)
    try:
        out = []
        for k in range(int((WAIT_S + 0.8) * rate)):
            pwm = [1500, 1500, 1000 if k < WAIT_S * rate else 2000] + [0] * 13  # then full throttle
            reply = json.loads(bridge.handle(encode_servo_packet(rate, k, pwm)))
            out.append((reply["timestamp"], reply["imu"]["accel_body"], reply["velocity"], reply["position"]))
    finally:
        bridge.close()
    rail = [o for o in out if world.stroke.t0_s - 1e-9 <= o[0] < world.stroke.release_t_s]
    assert len(rail) == math.ceil(sc.flight.airspeed_mps / LAUNCH_ACCEL_MPS2 * rate)
    for _, acc, _, pos in rail:
        assert acc == pytest.approx([LAUNCH_ACCEL_MPS2, 0.0, -G0_MPS2], abs=1e-6)
        assert pos[2] == pytest.approx(-LAUNCH_RAIL_UP_M)
    ve = np.array([o[2][1] for o in out])  # heading east
    i0, i = out.index(rail[0]), out.index(rail[-1])
    assert np.all(ve[:i0 + 1] == 0.0)  # at rest until the stroke begins ...
    # ... then v = a t, frame by frame, up to the release speed, and on without a step
    assert np.diff(ve[i0:i + 1]) == pytest.approx(LAUNCH_ACCEL_MPS2 / rate, rel=1e-6) and ve[i] > 15.0
    assert abs(ve[i + 1] - ve[i]) <= LAUNCH_ACCEL_MPS2 / rate + 1e-6  # the hand-over frame


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_cosim_hil_bad_launch_alt_is_one_clear_error(value, tmp_path, capsys):
    from cosim.app.cli import main as cosim_main

    for fw in ("ardupilot", "px4"):
        rc = cosim_main(["hil", fw, SCENARIO, f"--launch-alt={value}", "--out", str(tmp_path / "run")])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "--launch-alt" in err and "positive" in err
    assert not (tmp_path / "run").exists()  # rejected before anything is built or written


def test_cosim_hil_launch_alt_defaults_to_a_2_m_rail():
    from cosim.app.cli import build_parser

    args = build_parser().parse_args(["hil", "px4", SCENARIO])
    assert args.launch_alt == LAUNCH_RAIL_UP_M == 2.0
