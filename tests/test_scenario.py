from pathlib import Path

import pytest

from cosim.errors import UserError
from cosim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

MINIMAL = """\
name: tiny
seed: 3
area:
  origin: {lat_deg: 46.5, lon_deg: 6.5}
  width_m: 800
  height_m: 600
devices:
  - mac: "aa:bb:cc:dd:ee:01"
    position: [100, 200]
"""


def write(tmp_path, text):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_loads(path):
    s = load_scenario(path)
    assert s.name == path.stem
    assert s.devices


def test_minimal_scenario_takes_the_defaults(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL))
    assert (s.area.width_m, s.area.height_m) == (800.0, 600.0)
    assert s.flight.airspeed_mps == 15.8 and s.flight.start_en == (0.0, 600.0)
    assert s.devices[0].position_en == (100.0, 200.0)
    assert s.planner.lengthscale == 0.2 and s.planner.sigma_noise == 4.47 and s.planner.sigma_f == 3.32


@pytest.mark.parametrize("bad, message", [
    ("wind:\n  speed_mps: 30\n", r"wind.speed_mps \(s.yaml, line 11\): must be <= 25, got 30"),
    ("wind:\n  sped_mps: 3\n", r"wind.sped_mps \(s.yaml, line 11\): unknown key"),
    ("flight:\n  airspeed_mps: .nan\n", r"flight.airspeed_mps \(s.yaml, line 11\): must be finite"),
    ("flight:\n  airspeed_mps: -3\n", r"flight.airspeed_mps .*must be >= 11"),
    ("planner:\n  multi: maybe\n", r"planner.multi .*must be one of single, sequential, max"),
    ("planner:\n  hyperparams: 7\n", r"planner.hyperparams .*mapping"),
    ("channel:\n  model: empirical\n  survey_csv: nowhere.csv\n", r"channel.survey_csv .*not found"),
])
def test_errors_name_the_key_path_and_line(tmp_path, bad, message):
    with pytest.raises(UserError, match=message):
        load_scenario(write(tmp_path, MINIMAL + bad))


def test_device_outside_the_area_is_refused(tmp_path):
    text = MINIMAL.replace("[100, 200]", "[900, 200]")
    with pytest.raises(UserError, match=r"devices\[0\].position \(s.yaml, line 9\): \(900, 200\) is outside"):
        load_scenario(write(tmp_path, text))


def test_overrides_apply_and_are_reported_as_such(tmp_path):
    p = write(tmp_path, MINIMAL)
    s = load_scenario(p, ["wind.speed_mps=8", "devices.0.eirp_dbm=12", "seed=9"])
    assert s.wind.speed_mps == 8.0 and s.devices[0].eirp_dbm == 12.0 and s.seed == 9
    with pytest.raises(UserError, match=r"wind.speed_mps \(from --set\): must be <= 25"):
        load_scenario(p, ["wind.speed_mps=99"])
    with pytest.raises(UserError, match="expected key.path=value"):
        load_scenario(p, ["wind.speed_mps"])


def test_unreadable_inputs_give_one_clear_error(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(UserError, match=r"line \d+: not valid YAML"):
        load_scenario(write(tmp_path, "area: [1, 2\n"))
    with pytest.raises(UserError, match="empty"):
        load_scenario(write(tmp_path, ""))
