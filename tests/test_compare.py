"""`cosim compare`: the paired table on hand-built summaries, bad flags exit 2, one small run end to end."""

from __future__ import annotations

import json

import pytest

from cosim.app.cli import main
from cosim.app.compare import paired_table
from tests.test_cosim import SMALL


def dev(evt, error_m, n_frames=10, fix=None, region=None):
    return {"error_vs_time": [list(p) for p in evt], "error_m": error_m, "n_frames": n_frames,
            "time_to_fix_s": fix, "in_region90": region, "region90_m2": None if region is None else 5000.0,
            "crb_rms_m": 12.0}


def run(seed, devices, used_wh=2.0, reserve_kept=True):
    return {"scenario": "hand", "seed": seed, "terminated": "budget", "search_time_s": 600.0,
            "energy": {"used_wh": used_wh, "reserve_kept": reserve_kept}, "devices": devices}


# Per run (mean over devices), at 300 / 600 / 900 s and final:
#   paper  seed 1: 100  60  60  60     bayes  seed 1: 50  30  30  30
#          seed 2: 200 120 120 120            seed 2: 100 150 150 150
#          seed 3:  60  30  25  25            seed 3: 30  15  15  15
# (seed 3 has two devices; curves end at 600 s or 900 s and hold their last value;
# paper seed 3's second device is never located: its final error is its curve's last value.)
PAPER = [
    run(2, [dev([(0, 200), (300, 200), (600, 120)], 120.0, 20)], used_wh=2.2, reserve_kept=False),
    run(9, [dev([(0, 200), (300, 5000), (600, 5000)], 5000.0, 99, fix=1.0)], used_wh=99.0),  # no bayes twin
    run(1, [dev([(0, 200), (300, 100), (600, 60)], 60.0, 10, fix=100.0)], used_wh=2.0),
    run(3, [dev([(0, 200), (300, 40), (600, 20), (900, 10)], 10.0, 30, fix=250.0),
            dev([(0, 200), (300, 80), (600, 40)], None, 0)], used_wh=2.4),
]
BAYES = [
    run(1, [dev([(0, 200), (300, 50), (600, 30)], 30.0, 12, fix=80.0, region=True)], used_wh=2.1),
    run(3, [dev([(0, 200), (300, 20), (600, 10)], 10.0, 30, fix=120.0, region=True),
            dev([(0, 200), (300, 40), (600, 20)], 20.0, 8, fix=160.0, region=True)], used_wh=2.4),
    run(7, [dev([(0, 200), (300, 1), (600, 1)], 1.0, 99, fix=1.0, region=True)], used_wh=0.1),  # no paper twin
    run(2, [dev([(0, 200), (300, 100), (600, 150)], 150.0, 18, fix=200.0, region=False)], used_wh=2.1),
]


def test_paired_table_on_hand_built_runs():
    t = paired_table({"paper": PAPER, "bayes": BAYES})
    assert t["scenario"] == "hand"
    assert t["runs"] == 3 and t["seeds"] == [1, 2, 3]  # seeds 7 and 9 have no twin: dropped
    p, b = t["methods"]["paper"], t["methods"]["bayes"]
    approx = pytest.approx
    assert p["mean_error_m"] == approx({"300": 120.0, "600": 70.0, "900": 68.33, "final": 68.33})
    assert p["median_error_m"] == {"300": 100.0, "600": 60.0, "900": 60.0, "final": 60.0}
    assert p["p90_error_m"] == approx({"300": 180.0, "600": 108.0, "900": 108.0, "final": 108.0})
    assert b["mean_error_m"] == approx({"300": 60.0, "600": 65.0, "900": 65.0, "final": 65.0})
    assert b["median_error_m"] == {"300": 50.0, "600": 30.0, "900": 30.0, "final": 30.0}
    assert b["p90_error_m"] == approx({"300": 90.0, "600": 126.0, "900": 126.0, "final": 126.0})
    # The paper method gives no credible region; bayes: 3 of its 4 devices' regions hold the truth.
    assert p["coverage90"] is None and b["coverage90"] == 0.75
    assert p["located_fraction"] == 0.5 and p["mean_time_to_fix_s"] == 175.0
    assert b["located_fraction"] == 1.0 and b["mean_time_to_fix_s"] == 140.0
    assert p["all_located_fraction"] == approx(1 / 3, abs=1e-4) and b["all_located_fraction"] == 1.0
    # RMSE at 15 min: sqrt((60^2 + 120^2 + 25^2) / 3); every device's bound is 12 m
    assert p["rmse_m"]["900"] == approx(78.79, abs=0.01) and p["mean_crb_rms_m"] == 12.0
    assert p["rmse_900s_over_mean_crb"] == approx(78.79 / 12.0, abs=1e-3)
    assert p["mean_frames"] == 15.0 and b["mean_frames"] == 17.0
    assert p["mean_energy_wh"] == approx(2.2) and b["mean_energy_wh"] == approx(2.2)
    assert p["reserve_violations"] == 1 and b["reserve_violations"] == 0
    pair = t["paired"]["bayes"]
    assert list(t["paired"]) == ["bayes"] and pair["against"] == "paper"
    assert pair["mean_error_m"] == approx({"300": -0.5, "600": -0.0714, "900": -0.0488, "final": -0.0488})
    assert pair["median_error_m"] == approx({"300": -0.5, "600": -0.5, "900": -0.5, "final": -0.5})
    assert pair["better_at_900s"] == 2 and pair["worse_at_900s"] == 1  # seeds 1 and 3 better, seed 2 worse


def test_the_first_method_is_the_reference():
    t = paired_table({"bayes": BAYES, "paper": PAPER})
    pair = t["paired"]["paper"]
    assert pair["against"] == "bayes"
    assert pair["mean_error_m"]["300"] == pytest.approx(1.0)  # 120 against 60: twice the error
    assert pair["better_at_900s"] == 1


@pytest.mark.parametrize("flags, named", [
    (["--methods", "paper,magic"], "--methods paper,magic: unknown method 'magic'; the methods are paper, bayes"),
    (["--methods", ","], "--methods ','"),
    (["--methods", "bayes,bayes"], "--methods bayes,bayes"),
    (["--runs", "0"], "--runs 0"),
    (["--jobs", "0"], "--jobs 0"),
])
def test_bad_flags_exit_2_naming_the_flag(tmp_path, capsys, flags, named):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    assert main(["compare", str(p), "--out", str(tmp_path / "c"), "--quiet", *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cosim compare: error: ") and named in err
    assert not (tmp_path / "c").exists()  # nothing flew


def test_an_interrupted_compare_keeps_the_pairs_it_finished(tmp_path, monkeypatch, capsys):
    """Ctrl-C during the second method: compare.json pairs the seeds both finished, marked interrupted."""
    import cosim.app.batch as batch_mod

    def fake_batch(scenario_path, out_dir, runs, jobs, overrides, seed0, progress=True, scheduler=None):
        method = overrides[-1].split("=")[1]
        done = PAPER if method == "paper" else [s for s in BAYES if s["seed"] != 3]  # bayes stops before seed 3
        for s in done:
            folder = out_dir / f"run_{s['seed']:05d}"
            folder.mkdir(parents=True)
            (folder / "summary.json").write_text(json.dumps({**s, "overrides": list(overrides)}))
        if method == "bayes":  # a run of an older compare with other settings is left in the folder
            (out_dir / "run_00003").mkdir()
            stale = {**BAYES[1], "overrides": ["wind.speed_mps=9", "planner.method=bayes"]}
            (out_dir / "run_00003" / "summary.json").write_text(json.dumps(stale))
        if method == "bayes":
            raise KeyboardInterrupt

    monkeypatch.setattr(batch_mod, "run_batch", fake_batch)
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    out = tmp_path / "c"
    assert main(["compare", str(p), "--runs", "10", "--seed0", "1", "--out", str(out), "--quiet"]) == 130
    t = json.loads((out / "compare.json").read_text())
    assert t["interrupted"] is True and t["seeds"] == [1, 2]  # 3: bayes did not fly it; 7, 9: no twin
    assert "interrupted" in (out / "compare.md").read_text()


def test_compare_end_to_end(tmp_path, capsys):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    out = tmp_path / "cmp"
    assert main(["compare", str(p), "--methods", "paper,bayes", "--runs", "2", "--jobs", "1", "--out", str(out),
                 "--quiet", "--set", "budget.search_s=200"]) == 0
    for name in ("compare.json", "compare.md", "compare.png"):
        assert (out / name).stat().st_size > 0, name
    t = json.loads((out / "compare.json").read_text())
    assert t["scenario"] == "small" and t["runs"] == 2 and t["seeds"] == [4, 5]
    assert list(t["methods"]) == ["paper", "bayes"] and list(t["paired"]) == ["bayes"]
    assert t["methods"]["paper"]["coverage90"] is None and t["methods"]["bayes"]["coverage90"] is not None
    # The same seeds flew under each method, with the user's override and the method's own.
    for method in ("paper", "bayes"):
        for seed in (4, 5):
            s = json.loads((out / method / f"run_{seed:05d}" / "summary.json").read_text())
            assert s["seed"] == seed
            assert s["overrides"] == ["budget.search_s=200", f"planner.method={method}"]
    md = (out / "compare.md").read_text()
    assert "| paper |" in md and "| bayes |" in md and "| bayes vs paper |" in md and "seeds 4-5" in md
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["method"] for line in lines] == ["paper", "bayes"]
    assert lines[1]["paired"]["against"] == "paper"
