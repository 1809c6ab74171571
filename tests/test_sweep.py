"""`cosim sweep`: a grid of scenario values, a paired batch per cell, a table and a figure."""

import csv
import json

import pytest

from cosim.app.cli import main as cli_main
from cosim.app.sweep import split_values
from tests.test_cosim import SMALL


@pytest.fixture(scope="module")
def scenario_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("scen") / "small.yaml"
    p.write_text(SMALL.replace("position: [420, 180]", "position: random"))
    return p


def test_a_3x2_sweep_writes_its_table_and_figure_on_paired_seeds(scenario_path, tmp_path, capsys):
    out = tmp_path / "s"
    code = cli_main(["sweep", str(scenario_path), "--grid", "flight.alt_m=70,80,90",
                     "--grid", "flight.loiter_radius_m=50,70", "--set", "budget.search_s=60", "--runs", "2",
                     "--jobs", "2", "--out", str(out), "--quiet"])
    assert code == 0
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["grid"] == {"flight.alt_m": ["70", "80", "90"], "flight.loiter_radius_m": ["50", "70"]}
    assert [(c["flight.alt_m"], c["flight.loiter_radius_m"]) for c in sweep["cells"]] == [
        ("70", "50"), ("70", "70"), ("80", "50"), ("80", "70"), ("90", "50"), ("90", "70")]
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert len(rows) == 6 and {"mean_error_5min_m", "median_error_10min_m", "mean_error_15min_m"} <= set(rows[0])
    assert (out / "sweep.png").stat().st_size > 10_000
    for i, cell in enumerate(sweep["cells"]):
        batch = json.loads((out / f"cell_{i:02d}" / "batch.json").read_text())
        assert batch["seeds"] == sweep["seeds"] == [4, 5]  # paired: every cell flies the same seeds
        assert cell["mean_error_5min_m"] == batch["mean_error_m"][-1]  # 60 s budget: the final estimate stands
        run = json.loads((out / f"cell_{i:02d}" / "summaries" / "run_00004.json").read_text())
        assert f"flight.alt_m={cell['flight.alt_m']}" in run["overrides"]
    # The cells really differ: the altitude reached the aircraft.
    tracks = [(out / f"cell_{i:02d}" / "run_00004" / "track.csv").read_text() for i in (0, 4)]
    assert tracks[0] != tracks[1]
    assert "cell | flight.alt_m | flight.loiter_radius_m" in capsys.readouterr().out


@pytest.mark.parametrize("grid, message", [
    ("flight.altt_m=60,80", "--grid flight.altt_m=60: flight.altt_m (from --set): unknown key"),
    ("flight.alt_m=60,-5", "--grid flight.alt_m=-5: flight.alt_m"),
    ("flight.alt_m", "--grid 'flight.alt_m': expected KEY.PATH=V1,V2"),
    ("flight.alt_m=60,,80", "an empty value"),
])
def test_a_bad_grid_is_one_clear_error_naming_the_key(scenario_path, tmp_path, capsys, grid, message):
    code = cli_main(["sweep", str(scenario_path), "--grid", grid, "--runs", "1", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "s").exists()  # nothing flown, nothing written


def test_grid_values_keep_commas_inside_brackets():
    assert split_values("60, 80,[0, 1000],{a: 1, b: 2}") == ["60", "80", "[0, 1000]", "{a: 1, b: 2}"]
