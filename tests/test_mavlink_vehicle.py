"""The simulated ArduPlane endpoint, driven by a bare pymavlink 'ground station' over the memory pipe."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.sim.flight.gps import GaussMarkov3, GpsModel, NormalStream
from cosim.sim.mavlink.endpoint import DEFAULT_RATES_HZ, MavlinkVehicle
from cosim.sim.flight.vehicle import Vehicle

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)


class Gcs:
    """Vehicle + endpoint + a raw MAVLink peer (sysid 255) on the other end of a memory pipe."""

    def __init__(self, seed=1, **vehicle_kw):
        self.vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=seed, **vehicle_kw)
        mine, theirs = memory_pipe(lambda: self.vehicle.t_s)
        self.end = mine
        self.mv = MavlinkVehicle(self.vehicle, theirs, np.random.default_rng(seed))
        self.mav = mavlink2.MAVLink(mine, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.log: list = []          # (vehicle time s, message)
        self.truth: list = []        # (t_s, east, north, up) at each tick

    def run(self, seconds, until=None):
        t_end = self.vehicle.t_s + seconds
        new = []
        while self.vehicle.t_s < t_end - 1e-9:
            self.vehicle.step(2)
            self.mv.tick()
            s = self.vehicle.state
            self.truth.append((self.vehicle.t_s, s.east_m, s.north_m, s.up_m))
            for m in self.mav.parse_buffer(self.end.read()) or []:
                new.append((self.vehicle.t_s, m))
            if until is not None and any(until(m) for _, m in new):
                break
        self.log += new
        return [m for _, m in new]

    def of(self, kind, msgs=None):
        return [m for m in (msgs if msgs is not None else [m for _, m in self.log]) if m.get_type() == kind]

    def command(self, cmd, *p, timeout=3.0):
        p = list(p) + [0.0] * (7 - len(p))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        msgs = self.run(timeout, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)
        acks = [m for m in self.of("COMMAND_ACK", msgs) if m.command == cmd]
        assert acks, f"no ACK for {cmd}"
        return acks[0]


def test_heartbeat_says_armed_fixed_wing_ardupilot_in_its_mode():
    g = Gcs()
    g.run(0.5)
    msgs = g.run(3.0)
    hbs = g.of("HEARTBEAT", msgs)
    assert len(hbs) == 3                                     # 1 Hz
    hb = hbs[-1]
    assert hb.type == mavlink2.MAV_TYPE_FIXED_WING and hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == 12 and hb.system_status == mavlink2.MAV_STATE_ACTIVE
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)


def test_default_streams_come_at_their_rates():
    g = Gcs()
    g.run(1.0)
    msgs = g.run(20.0)
    for name, hz in DEFAULT_RATES_HZ.items():
        n = len(g.of(name, msgs))
        assert abs(n - 20.0 * hz) <= 1, (name, n)
    assert g.of("HOME_POSITION")                             # once at start, as a vehicle with home set


def test_set_message_interval_and_request_data_stream_change_rates():
    g = Gcs()
    g.run(1.0)
    ack = g.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert ack.target_system == 255 and ack.target_component == 190
    gpi = g.of("GLOBAL_POSITION_INT", g.run(10.0))
    assert abs(len(gpi) - 100) <= 1
    assert all(m.time_boot_ms % 100 == 0 for m in gpi)                       # on the 10 Hz grid from boot
    g.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE, -1)
    g.mav.request_data_stream_send(1, 1, mavlink2.MAV_DATA_STREAM_EXTRA2, 0, 0)        # stop VFR_HUD
    msgs = g.run(5.0)
    assert not g.of("ATTITUDE", msgs[5:]) and not g.of("VFR_HUD", msgs[5:])
    g.mav.request_data_stream_send(1, 1, mavlink2.MAV_DATA_STREAM_ALL, 2, 1)
    msgs = g.run(10.0)
    assert abs(len(g.of("VFR_HUD", msgs)) - 20) <= 1 and abs(len(g.of("WIND", msgs)) - 20) <= 1
    unknown = g.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1e5)
    assert unknown.result == mavlink2.MAV_RESULT_DENIED


def test_request_message_and_capabilities():
    g = Gcs()
    g.run(1.0)
    ack = g.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    home = g.of("HOME_POSITION")[-1]
    lat, lon, alt = ORIGIN.to_geodetic(200.0, 200.0, 0.0)
    assert home.latitude == pytest.approx(lat * 1e7, abs=2) and home.altitude == round(alt * 1000)
    ack = g.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert g.of("AUTOPILOT_VERSION")[-1].capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT


def test_unsupported_and_refused_commands_get_arduplanes_answers():
    g = Gcs()
    g.run(1.0)
    assert g.command(mavlink2.MAV_CMD_DO_ORBIT, 50).result == mavlink2.MAV_RESULT_UNSUPPORTED
    assert g.command(mavlink2.MAV_CMD_NAV_TAKEOFF).result == mavlink2.MAV_RESULT_UNSUPPORTED
    assert g.command(mavlink2.MAV_CMD_DO_SET_MODE, 0, 15).result == mavlink2.MAV_RESULT_UNSUPPORTED  # no custom flag
    assert g.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink2.MAV_RESULT_FAILED  # in flight
    assert g.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 10).result == mavlink2.MAV_RESULT_FAILED       # AUTO, no mission
    assert g.command(mavlink2.MAV_CMD_NAV_LOITER_UNLIM).result == mavlink2.MAV_RESULT_ACCEPTED


def test_legacy_set_mode_message():
    g = Gcs()
    g.run(1.0)
    g.mav.set_mode_send(1, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11)
    msgs = g.run(2.0)
    ack = g.of("COMMAND_ACK", msgs)[0]
    assert ack.command == mavlink2.MAVLINK_MSG_ID_SET_MODE and ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert g.of("HEARTBEAT", msgs)[-1].custom_mode == 11


def upload(g, items_en, alt=80.0):
    """Upload home + NAV_WAYPOINTs (east, north) as a GCS does; returns the MISSION_ACK."""
    items = [(0.0, 0.0)] + list(items_en)
    g.mav.mission_count_send(1, 1, len(items))
    for _ in range(len(items) + 2):
        msgs = g.run(2.0, until=lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
        reqs = g.of("MISSION_REQUEST_INT", msgs)
        acks = g.of("MISSION_ACK", msgs)
        if acks:
            return acks[0]
        seq = reqs[-1].seq
        e, n = items[seq]
        lat, lon, _ = ORIGIN.to_geodetic(e, n, 0.0)
        frame = mavlink2.MAV_FRAME_GLOBAL_INT if seq == 0 else mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        z = 400.0 if seq == 0 else alt
        g.mav.mission_item_int_send(1, 1, seq, frame, mavlink2.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), z)
    raise AssertionError("upload did not finish")


def test_mission_upload_and_download_round_trip():
    g = Gcs()
    g.run(1.0)
    legs = [(400.0, 200.0), (400.0, 500.0)]
    ack = upload(g, legs, alt=85.0)
    assert ack.type == mavlink2.MAV_MISSION_ACCEPTED
    wps = g.vehicle.autopilot.mission
    assert np.allclose(np.array(wps)[:, :2], legs, atol=0.05) and np.allclose(np.array(wps)[:, 2], 85.0)
    g.mav.mission_request_list_send(1, 1)
    count = g.of("MISSION_COUNT", g.run(1.0, until=lambda m: m.get_type() == "MISSION_COUNT"))[0]
    assert count.count == 3
    g.mav.mission_request_int_send(1, 1, 2)
    item = g.of("MISSION_ITEM_INT", g.run(1.0, until=lambda m: m.get_type() == "MISSION_ITEM_INT"))[0]
    lat, lon, _ = ORIGIN.to_geodetic(400.0, 500.0, 0.0)
    assert item.seq == 2 and item.x == int(round(lat * 1e7)) and item.z == pytest.approx(85.0)
    assert g.command(mavlink2.MAV_CMD_MISSION_START).result == mavlink2.MAV_RESULT_ACCEPTED
    msgs = g.run(60.0)
    assert g.of("MISSION_CURRENT", msgs)[-1].seq == 2                      # on to the 2nd waypoint
    assert [m.seq for m in g.of("MISSION_ITEM_REACHED", msgs)][:1] == [1]


def test_a_stalled_upload_is_re_requested_then_cancelled():
    g = Gcs()
    g.run(1.0)
    g.mav.mission_count_send(1, 1, 3)
    msgs = g.run(8.0)
    reqs = g.of("MISSION_REQUEST_INT", msgs)
    assert len(reqs) == 6 and all(r.seq == 0 for r in reqs)                  # first + 5 retries
    assert g.of("MISSION_ACK", msgs)[0].type == mavlink2.MAV_MISSION_OPERATION_CANCELLED


def test_non_waypoint_items_and_rally_uploads_are_refused():
    g = Gcs()
    g.run(1.0)
    g.mav.mission_count_send(1, 1, 2, mavlink2.MAV_MISSION_TYPE_RALLY)   # fences: tests/test_failsafe.py
    assert g.of("MISSION_ACK", g.run(1.0))[0].type == mavlink2.MAV_MISSION_UNSUPPORTED
    g.mav.mission_count_send(1, 1, 2)
    g.run(0.5)
    g.mav.mission_item_int_send(1, 1, 0, 5, mavlink2.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 465000000, 66000000, 400)
    g.run(0.5)
    g.mav.mission_item_int_send(1, 1, 1, 6, mavlink2.MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, 0, 465000000, 66000000, 0)
    assert g.of("MISSION_ACK", g.run(1.0))[0].type == mavlink2.MAV_MISSION_UNSUPPORTED


def test_guided_mission_item_current_2_only_in_guided():
    g = Gcs()
    g.run(1.0)
    lat, lon, _ = ORIGIN.to_geodetic(500.0, 500.0, 0.0)
    args = (1, 1, 0, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT, 2, 1,
            0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 95.0)
    g.mav.mission_item_int_send(*args)
    assert g.of("MISSION_ACK", g.run(1.0))[0].type == mavlink2.MAV_MISSION_ERROR
    g.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 15)
    g.mav.mission_item_int_send(*args)
    assert g.of("MISSION_ACK", g.run(1.0))[0].type == mavlink2.MAV_MISSION_ACCEPTED
    g.run(1.0)
    ap = g.vehicle.autopilot
    assert ap.target_en == pytest.approx((500.0, 500.0), abs=0.05) and ap.loiter_radius_m == pytest.approx(60.0)


def test_param_protocol_lists_reads_and_sets_by_arduplane_name():
    g = Gcs()
    g.run(1.0)
    g.mav.param_request_list_send(1, 1)
    values = g.of("PARAM_VALUE", g.run(1.0))
    names = g.vehicle.autopilot.params.names() + g.mv.failsafe_params.names()
    assert len(values) == len(names) and values[0].param_count == len(names)
    assert sorted(v.param_index for v in values) == list(range(len(names)))
    g.mav.param_request_read_send(1, 1, b"TRIM_ARSPD_CM", -1)
    (v,) = g.of("PARAM_VALUE", g.run(0.5))
    assert v.param_id == "TRIM_ARSPD_CM" and v.param_value == pytest.approx(1580.0)
    g.mav.param_set_send(1, 1, b"WP_LOITER_RAD", -80.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    (v,) = g.of("PARAM_VALUE", g.run(0.5))
    assert v.param_value == pytest.approx(-80.0) and g.vehicle.autopilot.params["WP_LOITER_RAD"] == -80.0
    g.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    assert not g.of("PARAM_VALUE", g.run(0.5))                              # ArduPilot ignores unknown names


def test_gps_and_ekf_positions_are_noisy_like_the_real_thing():
    g = Gcs(seed=11)
    g.run(120.0)
    truth = np.array(g.truth)
    def error(msgs, t_of, alt_of):
        errs = []
        for m in msgs:
            t = t_of(m)
            k = np.argmin(np.abs(truth[:, 0] - t))
            e, n, u = ORIGIN.to_enu(m.lat * 1e-7, m.lon * 1e-7, alt_of(m))
            errs.append((e - truth[k, 1], n - truth[k, 2], u - truth[k, 3]))
        return np.array(errs)
    gps = error(g.of("GPS_RAW_INT"), lambda m: m.time_usec * 1e-6, lambda m: m.alt * 1e-3)
    ekf = error(g.of("GLOBAL_POSITION_INT"), lambda m: m.time_boot_ms * 1e-3, lambda m: m.alt * 1e-3)
    assert len(gps) == pytest.approx(600, abs=2)                            # 5 Hz
    h_gps = np.hypot(gps[:, 0], gps[:, 1])
    h_ekf = np.hypot(ekf[:, 0], ekf[:, 1])
    assert 0.2 < np.sqrt(np.mean(h_gps ** 2)) < 5.0                         # metre-level
    assert np.sqrt(np.mean(h_ekf ** 2)) < 1.0 and h_ekf.mean() < h_gps.mean()
    # Successive GPS errors are correlated (random-walk bias), not white.
    ex = gps[:, 0] - gps[:, 0].mean()
    assert np.corrcoef(ex[:-1], ex[1:])[0, 1] > 0.5


def test_gauss_markov_error_has_its_stationary_spread():
    rng = np.random.default_rng(0)
    gm = GaussMarkov3(rng, sigma_h_m=1.5, sigma_v_m=3.0, tau_s=10.0)
    samples = np.array([gm.at(t) for t in np.arange(0.0, 20000.0, 5.0)])
    assert samples[:, 0].std() == pytest.approx(1.5, rel=0.1)
    assert samples[:, 2].std() == pytest.approx(3.0, rel=0.1)
    lag1 = np.corrcoef(samples[:-1, 0], samples[1:, 0])[0, 1]
    assert lag1 == pytest.approx(math.exp(-0.5), abs=0.05)                  # exp(-dt / tau)
    model = GpsModel(np.random.default_rng(0), rate_hz=5.0)
    assert model.due(0.0) and (model.fix(0.0, 0, 0, 50, (0, 0, 0)) is not None) and not model.due(0.1)


def test_gps_fixes_draw_what_direct_draws_of_their_generator_give():
    # NormalStream fetches the generator's normals in blocks: each fix must still carry the
    # draws a direct standard_normal(3) for the bias and (6) for the noise give, in that order.
    model = GpsModel(np.random.default_rng(4), rate_hz=5.0, sigma_h_m=1.2, sigma_v_m=2.0, tau_s=60.0,
                     white_m=0.3, vel_noise_mps=0.1)
    rng = np.random.default_rng(4)
    bias = [s * float(x) for s, x in zip((1.2, 1.2, 2.0), rng.standard_normal(3))]
    for k in range(300):  # past several of its blocks
        t = 0.2 * k
        f = model.fix(t, 10.0, 20.0, 80.0, (1.0, 2.0, 0.0))
        if k:
            phi = math.exp(-(t - 0.2 * (k - 1)) / 60.0)
            c = math.sqrt(1.0 - phi * phi)
            w = rng.standard_normal(3).tolist()
            bias = [phi * b + s * c * x for b, s, x in zip(bias, (1.2, 1.2, 2.0), w)]
        z = rng.standard_normal(6).tolist()
        assert (f.east_m, f.north_m, f.up_m) == (10.0 + bias[0] + 0.3 * z[0], 20.0 + bias[1] + 0.3 * z[1],
                                                 80.0 + bias[2] + 0.3 * z[2]), k
        assert f.vel_ned_mps == (1.0 + 0.1 * z[3], 2.0 + 0.1 * z[4], 0.1 * z[5]), k
    stream, direct = NormalStream(np.random.default_rng(9)), np.random.default_rng(9)
    assert stream.take(700) == direct.standard_normal(700).tolist()  # longer than a block


def test_wind_reports_where_it_comes_from():
    g = Gcs(wind_speed_mps=6.0, wind_from_deg=250.0)
    msgs = g.run(30.0)
    wind = g.of("WIND", msgs)[-1]
    assert wind.direction == pytest.approx(250.0, abs=5.0) and wind.speed == pytest.approx(6.0, abs=0.6)
    sys_status = g.of("SYS_STATUS", msgs)[-1]
    assert 9000 < sys_status.voltage_battery < 12700 and 0 < sys_status.battery_remaining <= 100
    bat = g.of("BATTERY_STATUS", msgs)[-1]
    assert bat.current_consumed > 0 and bat.voltages[0] < 4300 and bat.voltages[3] == 65535


def test_same_seed_same_bytes():
    def bytes_of(seed):
        g = Gcs(seed=seed)
        out = bytearray()
        g.mv.add_hook(lambda d, raw, t: out.extend(raw) if d == "out" else None)
        g.run(10.0)
        return bytes(out)
    assert bytes_of(7) == bytes_of(7)
    assert bytes_of(7) != bytes_of(8)


def test_garbage_and_malformed_commands_do_not_crash_it():
    g = Gcs()
    g.run(1.0)
    g.end.write(b"\x00\xfd\xff garbage \xfe\x05\x01\x02" * 20)               # line noise...
    g.end.write(bytes(300))                                                  # ...then an idle line
    g.run(0.2)
    nan = float("nan")
    assert g.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, nan).result == mavlink2.MAV_RESULT_DENIED
    assert g.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, nan, 1e5).result == mavlink2.MAV_RESULT_DENIED
    g.mav.command_int_send(1, 1, 99, mavlink2.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 60, 0, 465000000, 66000000, 80)
    ack = g.of("COMMAND_ACK", g.run(1.0))[0]
    assert ack.result == mavlink2.MAV_RESULT_DENIED                          # unknown frame
    g.mav.param_set_send(1, 1, b"WP_LOITER_RAD", nan, mavlink2.MAV_PARAM_TYPE_REAL32)
    (v,) = g.of("PARAM_VALUE", g.run(0.5))
    assert v.param_value == pytest.approx(60.0)                              # refused, old value kept
    g.mav.command_long_send(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
    g.run(0.5)
    g.mav.mission_item_int_send(1, 1, 0, 99, mavlink2.MAV_CMD_NAV_WAYPOINT, 2, 1, 0, 0, 0, 0, 465000000, 66000000, 80)
    assert g.of("MISSION_ACK", g.run(0.5))[0].type == mavlink2.MAV_MISSION_INVALID
    assert len(g.of("HEARTBEAT", g.run(2.0))) == 2                           # still alive


def test_altitude_changes_by_command_and_by_position_target():
    g = Gcs()
    g.run(1.0)
    g.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 15)
    ack = g.command(mavlink2.MAV_CMD_DO_CHANGE_ALTITUDE, 110.0, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED and g.vehicle.autopilot.up_dem_m == pytest.approx(110.0)
    assert g.command(mavlink2.MAV_CMD_DO_CHANGE_ALTITUDE, 100.0, 99).result == mavlink2.MAV_RESULT_DENIED
    mask = 0b0000_1101_1111_1000 & ~mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE   # only z used
    g.mav.set_position_target_global_int_send(0, 1, 1, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                              0, 0, 95.0, 0, 0, 0, 0, 0, 0, 0, 0)
    g.run(0.5)
    assert g.vehicle.autopilot.up_dem_m == pytest.approx(95.0)
    g.run(60.0)
    assert g.vehicle.state.up_m == pytest.approx(95.0, abs=4.0)


def test_ftp_requests_get_an_immediate_no_file_answer():
    import struct

    g = Gcs()
    g.run(1.0)
    path = b"@PARAM/param.pck"
    body = struct.pack("<HBBBBBBI", 41, 0, 4, len(path), 0, 0, 0, 0) + path       # OpenFileRO
    g.mav.file_transfer_protocol_send(0, 1, 1, list(body.ljust(251, b"\0")))
    (reply,) = g.of("FILE_TRANSFER_PROTOCOL", g.run(0.2))
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req_opcode, reply.payload[12]) == (42, 129, 1, 4, 10)   # NAK, FileNotFound
    assert (reply.target_system, reply.target_component) == (255, 190)
