import json

import pytest

from cosim.app.batch import aggregate, run_batch
from cosim.scenario import load_scenario
from tests.test_cosim import SMALL


def test_batch_runs_seeds_in_parallel_and_aggregates(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL.replace("position: [420, 180]", "position: random"))
    b = run_batch(str(p), tmp_path / "b", runs=3, jobs=2, overrides=("budget.search_s=240",), progress=False)
    on_disk = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert on_disk["runs"] == 3 and on_disk["seeds"] == [4, 5, 6]
    for key in ("t_s", "mean_error_m", "std_error_m", "median_final_error_m", "p90_final_error_m",
                "converged_fraction", "reserve_violations"):
        assert key in on_disk
    assert len(b["t_s"]) == len(b["mean_error_m"]) == len(b["std_error_m"])
    assert b["t_s"][-1] >= 240.0
    assert (tmp_path / "b" / "error_bar.png").stat().st_size > 0
    assert (tmp_path / "b" / "trajectories.png").stat().st_size > 0
    # Each run is the same run `cosim run` would make with that seed.
    run = json.loads((tmp_path / "b" / "run_00005" / "summary.json").read_text())
    assert run["seed"] == 5
    # A batch buffers its runs' CSV logs; when the run is over they are all there.
    packets = (tmp_path / "b" / "run_00005" / "packets.csv").read_text().splitlines()
    assert len(packets) - 1 == run["frames"]["kept"] > 0
    assert not (tmp_path / "b" / "run_00005" / "flight.tlog").exists()


def test_an_interrupted_batch_keeps_the_runs_it_finished(tmp_path, monkeypatch):
    """Ctrl-C after two runs: batch.json holds those two, marked interrupted, and the
    interrupt still reaches the caller (the CLI reports it and exits 130)."""
    import cosim.app.batch as batch_mod

    def interrupt_after_two(done, total, started, stream=None):
        if done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(batch_mod, "_progress", interrupt_after_two)
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    with pytest.raises(KeyboardInterrupt):
        run_batch(str(p), tmp_path / "b", runs=4, jobs=1, overrides=("budget.search_s=120",), progress=True)
    on_disk = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert on_disk["interrupted"] is True and on_disk["runs"] == 2 and on_disk["seeds"] == [4, 5]


def test_progress_redraws_on_a_terminal_and_writes_tenths_to_a_log():
    import io

    from cosim.app.batch import _progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    log, tty = io.StringIO(), Tty()
    for done in range(1, 21):
        _progress(done, 20, 0.0, log)
        _progress(done, 20, 0.0, tty)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("[" + "#" * 30 + "] 20/20 runs") and "\r" not in log.getvalue()
    assert tty.getvalue().count("\r") == 20 and tty.getvalue().endswith("\n")


def _summary(seed, evt, final, terminated="converged", kept=True):
    return {"seed": seed, "error_vs_time": evt, "terminated": terminated, "sim_time_s": evt[-1][0],
            "devices": [{"error_m": final, "time_to_fix_s": evt[-1][0], "n_frames": 10}],
            "energy": {"reserve_kept": kept}}


def test_aggregate_holds_the_final_estimate_after_a_run_ends(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    scenario = load_scenario(p, ["budget.search_s=60"])
    a = _summary(1, [[0, 300.0], [10, 100.0], [20, 10.0]], 10.0)
    b = _summary(2, [[0, 300.0], [10, 200.0], [20, 50.0], [30, 30.0]], 30.0, "budget", kept=False)
    agg = aggregate([a, b], scenario)
    assert agg["t_s"] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    assert agg["mean_error_m"] == [300.0, 150.0, 30.0, 20.0, 20.0, 20.0, 20.0]
    assert agg["std_error_m"][3] == pytest.approx(10.0)
    assert agg["converged_fraction"] == 0.5 and agg["reserve_violations"] == 1
    assert agg["median_final_error_m"] == 20.0
