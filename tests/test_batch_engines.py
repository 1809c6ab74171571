"""A batch gives the same batch.json on any engine, survives a killed worker, and resumes.

The Dask tests start a real dask.distributed cluster here: a scheduler in this
process and two single-threaded worker processes, joined over TCP as a
cluster on several machines would be.
"""

import json
import os
import signal
import sys

import pytest

import cosim.app.batch as batch_mod
from cosim.app.batch import run_batch
from cosim.app.cli import main as cli_main
from cosim.errors import UserError
from tests.test_cosim import SMALL

distributed = pytest.importorskip("distributed")

RUNS = 4
SETS = ("budget.search_s=120",)


@pytest.fixture(scope="module")
def scenario_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("scen") / "small.yaml"
    p.write_text(SMALL.replace("position: [420, 180]", "position: random"))
    return p


def _without(batch: dict, *keys) -> dict:
    return {k: v for k, v in batch.items() if k not in ("wall_time_s", *keys)}


@pytest.fixture(scope="module")
def embedded(scenario_path, tmp_path_factory):
    """The embedded default (no scheduler): the reference every other way must give."""
    out = tmp_path_factory.mktemp("embedded")
    run_batch(str(scenario_path), out, RUNS, 2, SETS, progress=False)
    return json.loads((out / "batch.json").read_text())


@pytest.fixture
def cluster():
    import dask

    # One task per worker thread at a time: a killed worker then takes exactly its running run with it.
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                      scheduler_port=0) as c:
            yield c


def test_a_dask_cluster_gives_the_embedded_batch_json(scenario_path, embedded, cluster, tmp_path, monkeypatch):
    import cosim.app.engines as engines

    monkeypatch.setattr(engines, "SETTLE_EVERY", 2)  # finished runs counted and released as the batch goes
    run_batch(str(scenario_path), tmp_path / "b", RUNS, 1, SETS, progress=False, scheduler=cluster.scheduler_address)
    dask_batch = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert dask_batch["jobs"] == 2 and dask_batch["retries"] == 0  # the cluster's two worker threads
    assert _without(dask_batch) == _without(embedded)
    assert embedded["runs"] == RUNS and embedded["seeds"] == [4, 5, 6, 7]
    assert len({tuple(json.loads((tmp_path / "b" / "summaries" / f"run_{s:05d}.json").read_text())
                      ["devices"][0]["true_enu_m"]) for s in embedded["seeds"]}) == RUNS  # really 4 different runs


def test_a_worker_killed_mid_batch_has_its_run_retried(scenario_path, embedded, cluster, tmp_path, monkeypatch):
    with distributed.Client(cluster.scheduler_address) as client:
        pids = client.run(os.getpid)
    killed = []
    progress = batch_mod._progress

    def kill_a_busy_worker(done, total, started, stream=sys.stderr):
        # Right after a run finishes (its worker idle until the next is sent), kill the worker
        # still flying one: the first time there is one, while runs remain.
        busy = [addr for addr, ws in cluster.scheduler.workers.items() if ws.processing]
        if busy and not killed and done < total:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])
        progress(done, total, started, stream)

    monkeypatch.setattr(batch_mod, "_progress", kill_a_busy_worker)
    run_batch(str(scenario_path), tmp_path / "b", RUNS, 1, SETS, progress=True, scheduler=cluster.scheduler_address)
    batch = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert killed and batch["runs"] == RUNS and batch["seeds"] == embedded["seeds"]
    assert batch["retries"] == 1
    assert _without(batch, "retries") == _without(embedded, "retries")  # the retried run is the same run


def test_an_interrupted_batch_resumed_equals_an_uninterrupted_one(scenario_path, embedded, tmp_path, monkeypatch):
    def interrupt_after_two(done, total, started, stream=None):
        if done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(batch_mod, "_progress", interrupt_after_two)
    with pytest.raises(KeyboardInterrupt):
        run_batch(str(scenario_path), tmp_path / "b", RUNS, 2, SETS, progress=True)
    first = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert first["interrupted"] is True and first["runs"] == 2
    done = {s: (tmp_path / "b" / f"run_{s:05d}" / "summary.json").stat().st_mtime_ns for s in first["seeds"]}
    monkeypatch.undo()
    # A resume asked with other overrides is refused: it would mix two batches in one figure.
    with pytest.raises(UserError, match="overrides differs"):
        run_batch(str(scenario_path), tmp_path / "b", RUNS, 2, ("budget.search_s=150",), progress=False, resume=True)
    run_batch(str(scenario_path), tmp_path / "b", RUNS, 2, SETS, progress=False, resume=True)
    resumed = json.loads((tmp_path / "b" / "batch.json").read_text())
    assert _without(resumed) == _without(embedded)
    # The runs done before the interrupt were not flown again.
    assert {s: (tmp_path / "b" / f"run_{s:05d}" / "summary.json").stat().st_mtime_ns for s in done} == done


def test_resume_of_a_folder_that_is_not_a_batch_is_one_clear_error(scenario_path, tmp_path, capsys, monkeypatch):
    code = cli_main(["batch", str(scenario_path), "--runs", "2", "--resume", str(tmp_path), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"--resume {tmp_path}: no batch_spec.json there" in err and "Traceback" not in err
    assert cli_main(["batch", str(scenario_path), "--scheduler", "127.0.0.1:1", "--quiet"]) == 2
    assert "expected tcp://HOST:PORT" in capsys.readouterr().err
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "nowhere:8786")  # read when --scheduler is not given
    assert cli_main(["batch", str(scenario_path), "--quiet"]) == 2
    assert "--scheduler 'nowhere:8786': expected tcp://HOST:PORT" in capsys.readouterr().err


def test_compare_on_a_dask_cluster_gives_the_pools_compare_json(scenario_path, cluster, tmp_path, monkeypatch):
    import cosim.app.engines as engines

    flown = []  # the runs the cluster was given, by method
    dask_run = engines.DaskEngine.run

    def counting(self, fn, jobs):
        jobs = list(jobs)
        flown.append([j.overrides[-1].split("=")[1] for j in jobs])
        return dask_run(self, fn, jobs)

    monkeypatch.setattr(engines.DaskEngine, "run", counting)

    def compare(out, *engine):
        assert cli_main(["compare", str(scenario_path), "--methods", "paper,bayes", "--runs", "2", "--out", str(out),
                         "--quiet", "--set", SETS[0], *engine]) == 0
        return json.loads((out / "compare.json").read_text())

    pool = compare(tmp_path / "pool", "--jobs", "2")
    assert flown == []
    dask = compare(tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    assert dask == pool and pool["runs"] == 2 and list(pool["methods"]) == ["paper", "bayes"]
    assert flown == [["paper"] * 2, ["bayes"] * 2]  # each method's two runs went to the cluster
