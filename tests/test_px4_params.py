"""The PX4 parameter files of the eBee: well-formed, typed as PX4 declares them, and what each target needs.

aircraft/ebee/px4_sitl.params goes on top of SITL airframe 1030 (PX4_SYS_AUTOSTART=1030);
aircraft/ebee/px4_hitl.params on a board (SYS_AUTOSTART 3000, SYS_HITL 1). Facts about PX4 below
were read in PX4 main 02e73e3b6f4826a376d0805ee12e30b7538ada99 (2026-03-02); each names its file.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from cosim.bridges.mapping import load_mapping

REPO = Path(__file__).resolve().parents[1]
EBEE = REPO / "aircraft" / "ebee"
SITL = EBEE / "px4_sitl.params"
HITL = EBEE / "px4_hitl.params"
MAPPING = EBEE / "hil" / "px4_mapping.yaml"

# MAVLink MAV_PARAM_TYPE as PX4 speaks it: an int32 parameter only as INT32 (6), a float only as
# REAL32 (9); any other PARAM_SET is refused (src/modules/mavlink/mavlink_parameters.cpp,
# "param types mismatch"). QGroundControl's files carry the same number in the Type column.
MAV_PARAM_TYPE = {"int32": 6, "float": 9}

# The type of every parameter the files set, as PX4 declares it. A name missing here has not been
# checked against the PX4 source: look it up (PARAM_DEFINE_INT32/FLOAT in *_params.c, or `type:` in
# module.yaml: enum, boolean, bitmask and int32 are int32) and add it.
PX4_TYPES = {
    # src/lib/systemlib/system_params.c
    "SYS_AUTOSTART": "int32", "SYS_HITL": "int32",
    # src/modules/control_allocator/module.yaml (CA_SV_CS${i}_*)
    "CA_AIRFRAME": "int32", "CA_ROTOR_COUNT": "int32", "CA_SV_CS_COUNT": "int32",
    **{f"CA_SV_CS{i}_TYPE": "int32" for i in range(8)},
    **{f"CA_SV_CS{i}_TRQ_{a}": "float" for i in range(8) for a in "RPY"},
    # output functions: ${param_prefix}_FUNC${i}, an enum (Tools/module_config/generate_params.py);
    # PWM_MAIN in px4_sitl, HIL_ACT on boards (src/modules/simulation/pwm_out_sim/module_*.yaml)
    **{f"PWM_MAIN_FUNC{i}": "int32" for i in range(1, 17)},
    **{f"HIL_ACT_FUNC{i}": "int32" for i in range(1, 17)},
    # src/lib/fw_performance_model/performance_model_params.c
    "FW_AIRSPD_TRIM": "float", "FW_AIRSPD_MIN": "float", "FW_AIRSPD_MAX": "float", "FW_AIRSPD_STALL": "float",
    "FW_THR_TRIM": "float", "FW_T_CLMB_MAX": "float", "FW_T_SINK_MIN": "float",
    # src/modules/fw_mode_manager/fw_mode_manager_params.c
    "FW_THR_MAX": "float", "FW_THR_MIN": "float", "FW_R_LIM": "float", "FW_P_LIM_MAX": "float",
    "FW_P_LIM_MIN": "float", "FW_LAUN_DETCN_ON": "int32",
    # src/modules/fw_lateral_longitudinal_control/fw_lat_long_params.c
    "FW_T_SINK_MAX": "float",
    # src/modules/fw_mode_manager/runway_takeoff/runway_takeoff_params.c
    "RWTO_TKOFF": "int32",
    # src/modules/navigator/navigator_params.c, rtl_params.c, mission_params.c
    "NAV_LOITER_RAD": "float", "NAV_ACC_RAD": "float", "RTL_RETURN_ALT": "float", "MIS_TKO_LAND_REQ": "int32",
    "RTL_LOITER_RAD": "float",
    # src/modules/commander/commander_params.c
    "NAV_DLL_ACT": "int32", "COM_ARM_WO_GPS": "int32",
    # src/modules/simulation/battery_simulator/battery_simulator_params.c (SITL builds only)
    "SIM_BAT_ENABLE": "int32",
    # src/modules/ekf2/module.yaml
    "EKF2_HGT_REF": "int32",
    # src/lib/battery/module.yaml (BAT${i}_*)
    "BAT1_SOURCE": "int32", "BAT1_N_CELLS": "int32", "BAT1_CAPACITY": "float",
    "BAT1_V_CHARGED": "float", "BAT1_V_EMPTY": "float",
}

# What airframe 1030 leaves in SITL before our file is loaded (ROMFS/px4fmu_common/init.d/rc.fw_defaults
# and init.d-posix/airframes/1030_gazebo-classic_plane, `param set-default`), where it matters here.
AIRFRAME_1030 = {
    "MIS_TKO_LAND_REQ": 2, "NAV_DLL_ACT": 2, "RWTO_TKOFF": 1, "CA_SV_CS_COUNT": 6,
    "CA_SV_CS0_TYPE": 1, "CA_SV_CS1_TYPE": 2, "CA_SV_CS2_TYPE": 3, "CA_SV_CS3_TYPE": 4,
    "PWM_MAIN_FUNC3": 204, "PWM_MAIN_FUNC4": 205, "PWM_MAIN_FUNC5": 101, "PWM_MAIN_FUNC6": 201,
    "PWM_MAIN_FUNC7": 202, "PWM_MAIN_FUNC8": 203, "PWM_MAIN_FUNC9": 206,
}
# Airframe 3000 (init.d/airframes/3000_generic_wing) on a board: rc.fw_defaults plus its own elevons.
AIRFRAME_3000 = {"MIS_TKO_LAND_REQ": 2, "CA_SV_CS_COUNT": 2, "CA_SV_CS0_TYPE": 5, "CA_SV_CS1_TYPE": 6}

# Undo 1030's own plane on channels 4-9; our BATTERY_STATUS replaces SITL's simulated battery.
SITL_ONLY = {f"PWM_MAIN_FUNC{i}" for i in range(4, 10)} | {"SIM_BAT_ENABLE"}
HITL_ONLY = {"SYS_AUTOSTART", "SYS_HITL", "HIL_ACT_FUNC1", "HIL_ACT_FUNC2", "HIL_ACT_FUNC3"}

# Output function numbers (src/lib/mixer_module/output_functions.yaml) and CA_SV_CS${i}_TYPE values.
MOTOR1, SERVO1 = 101, 201
LEFT_ELEVON, RIGHT_ELEVON = 5, 6

INT_RE = re.compile(r"-?\d+")
FLOAT_RE = re.compile(r"-?\d+\.\d*(e[-+]?\d+)?|-?\d+e[-+]?\d+", re.IGNORECASE)


@dataclass(frozen=True)
class Row:
    line: int
    name: str
    text: str  # the value as written
    mav_type: int

    @property
    def value(self) -> int | float:
        return int(self.text) if self.mav_type == MAV_PARAM_TYPE["int32"] else float(self.text)


def read_rows(path: Path) -> list[Row]:
    """The parameter rows of a QGroundControl file: '#' lines and blank lines skipped, every other
    line exactly `vehicle-id <TAB> component-id <TAB> name <TAB> value <TAB> type`."""
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split("\t")
        assert len(fields) == 5, f"{path.name}:{n}: expected 5 tab-separated fields, got {line!r}"
        vid, cid, name, text, kind = fields
        assert (vid, cid) == ("1", "1"), f"{path.name}:{n}: vehicle/component id {vid}/{cid}, expected 1/1"
        assert kind in ("6", "9"), f"{path.name}:{n}: type {kind!r} is neither 6 (INT32) nor 9 (REAL32)"
        rows.append(Row(n, name, text, int(kind)))
    return rows


def params(path: Path) -> dict[str, int | float]:
    return {r.name: r.value for r in read_rows(path)}


def effective(defaults: dict, path: Path) -> dict:
    """What PX4 runs with: the airframe's defaults, overridden by every value the file sets."""
    return {**defaults, **params(path)}


def check_outputs(p: dict, prefix: str, where: str) -> None:
    """Each channel the mapping reads carries the function of that surface / the motor, and no
    other channel <prefix>_FUNC1..16 carries the same function."""
    m = load_mapping(MAPPING)
    funcs = {i: p.get(f"{prefix}_FUNC{i}", 0) for i in range(1, 17)}
    for surface, want_type in (("left_elevon", LEFT_ELEVON), ("right_elevon", RIGHT_ELEVON)):
        ch = getattr(m, surface).channel
        f = funcs[ch]
        k = f - SERVO1  # servo k+1 is control surface CA_SV_CS<k>
        assert 0 <= k < p["CA_SV_CS_COUNT"], f"{where}: {prefix}_FUNC{ch} = {f} is not a configured servo"
        assert p[f"CA_SV_CS{k}_TYPE"] == want_type, f"{where}: {surface} on servo {k + 1}, CA_SV_CS{k}_TYPE"
    ch = m.throttle.channel
    assert MOTOR1 <= funcs[ch] < MOTOR1 + p["CA_ROTOR_COUNT"], f"{where}: {prefix}_FUNC{ch} is not a motor"
    for surface in ("left_elevon", "right_elevon", "throttle"):
        ch = getattr(m, surface).channel
        on = [i for i, f in funcs.items() if f == funcs[ch]]
        assert on == [ch], f"{where}: function {funcs[ch]} ({surface}) on channels {on}, expected only {ch}"


@pytest.mark.parametrize("path", [SITL, HITL], ids=lambda p: p.name)
def test_every_row_is_typed_as_px4_declares_the_parameter(path):
    for r in read_rows(path):
        assert r.name in PX4_TYPES, f"{path.name}:{r.line}: {r.name} was not checked against the PX4 source"
        want = MAV_PARAM_TYPE[PX4_TYPES[r.name]]
        assert r.mav_type == want, f"{path.name}:{r.line}: {r.name} type {r.mav_type}, PX4 declares {want}"
        pattern = INT_RE if r.mav_type == 6 else FLOAT_RE
        assert pattern.fullmatch(r.text), f"{path.name}:{r.line}: {r.name} value {r.text!r} is not a type-{r.mav_type} literal"
        assert math.isfinite(r.value)


@pytest.mark.parametrize("path", [SITL, HITL], ids=lambda p: p.name)
def test_no_parameter_is_set_twice(path):
    names = [r.name for r in read_rows(path)]
    assert len(names) > 30
    assert sorted(n for n in set(names) if names.count(n) > 1) == []


def test_sitl_file_survives_a_restart_and_holds_no_board_parameters():
    # init.d-posix/rcS: a stored SYS_AUTOSTART other than $PX4_SYS_AUTOSTART sets SYS_AUTOCONFIG 1,
    # and SYS_AUTOCONFIG 1 runs `param reset_all` at the next start. HIL_ACT_* exist only on boards.
    names = set(params(SITL))
    assert "SYS_AUTOSTART" not in names and "SYS_AUTOCONFIG" not in names
    assert not {n for n in names if n.startswith("HIL_ACT_")}
    assert "SYS_HITL" not in names


def test_hitl_file_selects_the_flying_wing_and_hitl_without_a_reset():
    p = params(HITL)
    assert p["SYS_AUTOSTART"] == 3000 and p["SYS_HITL"] == 1
    # init.d/rcS resets a board's parameters only when SYS_AUTOCONFIG > 0
    assert "SYS_AUTOCONFIG" not in p


@pytest.mark.parametrize("path, airframe", [(SITL, AIRFRAME_1030), (HITL, AIRFRAME_3000)], ids=["sitl", "hitl"])
def test_a_mission_without_landing_or_takeoff_is_accepted(path, airframe):
    # src/modules/navigator/MissionFeasibility/FeasibilityChecker.cpp checkTakeoffLandAvailable():
    # only 0 accepts both a mission started in the air (no takeoff) and a takeoff with no landing.
    assert airframe["MIS_TKO_LAND_REQ"] == 2
    assert effective(airframe, path)["MIS_TKO_LAND_REQ"] == 0


def test_sitl_bench_arms_without_a_ground_station_and_takes_off_as_the_ebee():
    p = effective(AIRFRAME_1030, SITL)
    # rcAndDataLinkCheck.cpp: NAV_DLL_ACT > 0 denies arming until a MAV_TYPE_GCS heartbeat
    assert p["NAV_DLL_ACT"] == 0
    # hand / catapult launch: no runway takeoff, no launch detector waiting for a throw
    assert p["RWTO_TKOFF"] == 0 and p["FW_LAUN_DETCN_ON"] == 0


@pytest.mark.parametrize("path", [SITL, HITL], ids=lambda p: p.name)
def test_height_reference_is_the_barometer(path):
    assert params(path)["EKF2_HGT_REF"] == 0  # src/modules/ekf2/module.yaml: 0 baro, 1 GPS (default)


def test_sitl_controls_carry_the_elevons_and_motor_where_the_mapping_reads_them():
    check_outputs(effective(AIRFRAME_1030, SITL), "PWM_MAIN", "px4_sitl.params over airframe 1030")


def test_hitl_controls_carry_the_elevons_and_motor_where_the_mapping_reads_them():
    p = effective(AIRFRAME_3000, HITL)
    check_outputs(p, "HIL_ACT", "px4_hitl.params (HIL_ACT)")
    check_outputs(p, "PWM_MAIN", "px4_hitl.params (PWM_MAIN, the board's own outputs)")


def test_hitl_file_is_the_sitl_file_plus_the_board_lines():
    sitl, hitl = params(SITL), params(HITL)
    assert set(hitl) - set(sitl) == HITL_ONLY
    assert set(sitl) - set(hitl) == SITL_ONLY
    assert {n: v for n, v in hitl.items() if n in sitl} == {n: v for n, v in sitl.items() if n not in SITL_ONLY}


def test_reader_rejects_a_row_with_spaces_or_a_wrong_type(tmp_path):
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tNAV_DLL_ACT\t0\t6\n1 1 NAV_ACC_RAD 30.0 9\n")
    with pytest.raises(AssertionError, match="bad.params:2: expected 5 tab-separated fields"):
        read_rows(bad)
    bad.write_text("1\t1\tNAV_DLL_ACT\t0\t4\n")
    with pytest.raises(AssertionError, match="neither 6"):
        read_rows(bad)


@pytest.mark.parametrize("path", [SITL, HITL], ids=lambda p: p.name)
def test_the_loiter_over_home_after_rtl_is_the_ebees_radius(path):
    # rtl_direct.cpp holds over home at land_approach.loiter_radius_m, which is RTL_LOITER_RAD
    # (rtl_params.c, default 80) unless a land approach sets it; NAV_LOITER_RAD is for other loiters.
    # Both are the scenario's loiter_radius_m (paper-single: 60), as ardupilot.parm's RTL_RADIUS.
    p = params(path)
    assert p["RTL_LOITER_RAD"] == p["NAV_LOITER_RAD"] == 60.0
