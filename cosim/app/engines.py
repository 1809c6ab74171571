"""Where a batch's runs execute: a process pool on this machine, or a Dask cluster.

Both take the same picklable jobs and one function, and yield each (job,
result) as it completes, in whatever order the workers finish; the batch puts
the results back in seed order, so the figures do not depend on the engine,
the number of workers or their speed.

- PoolEngine: today's spawn pool, embedded. It starts in ~0.3 s against ~2 s
  for a local Dask cluster, so it is the default without a scheduler
  (tools/bench_cosim.py --engines measures both; docs/benchmarks.md).
- DaskEngine: `dask.distributed`. With an address (tcp://HOST:8786) it sends the
  runs to an existing cluster; with "local" it starts a LocalCluster of `jobs`
  single-threaded worker processes. A worker that dies mid-run has its run
  given to another by the scheduler (its allowed-failures); `retries` counts
  those reassignments, read from the scheduler's `suspicious` count of each task.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import uuid
from typing import Callable, Iterable, Iterator



class PoolEngine:
    """`jobs` spawned processes on this machine (spawn: each has its own JSBSim and generators)."""

    name = "pool"

    def __init__(self, jobs: int):
        self.jobs = max(1, jobs)
        self.retries = 0  # a pool has none: a dead worker ends the batch (the finished runs are kept)
        self.retried: list = []

    def run(self, fn: Callable, jobs: Iterable) -> Iterator[tuple[object, object]]:
        jobs = list(jobs)
        if not jobs:
            return
        # One BLAS thread per worker: the GP's small matrices gain nothing from more, and
        # jobs x threads would oversubscribe the cores. Spawned workers read this at import.
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        with mp.get_context("spawn").Pool(processes=min(self.jobs, len(jobs))) as pool:
            yield from pool.imap_unordered(_call, [(fn, job) for job in jobs], chunksize=1)

    def close(self) -> None:
        pass


def _call(fn_job):
    fn, job = fn_job
    return job, fn(job)


# Finished runs are counted and released in groups of this many (one scheduler call each).
SETTLE_EVERY = 32


class DaskEngine:
    """Runs on a dask.distributed cluster: an existing one at `address`, or address="local"."""

    name = "dask"

    def __init__(self, address: str, jobs: int = 2):
        from cosim.errors import UserError

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of the package
            raise UserError("--scheduler needs dask.distributed: pip install 'distributed'") from None
        self._cluster = None
        if address == "local":
            self._cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True,
                                         dashboard_address=None, scheduler_port=0)
            address = self._cluster.scheduler_address
        elif not address.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            raise UserError(f"--scheduler {address!r}: expected tcp://HOST:PORT (or 'local')")
        self.address = address
        try:
            self._client = Client(address, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise UserError(f"--scheduler {address}: no Dask scheduler answers there ({exc})") from None
        self.jobs = max(1, sum(self._client.nthreads().values()))
        self.retries = 0
        self.retried: list[tuple[object, int]] = []  # (job, reassignments), taken by the batch

    def run(self, fn: Callable, jobs: Iterable) -> Iterator[tuple[object, object]]:
        jobs = list(jobs)
        if not jobs:
            return
        tag = uuid.uuid4().hex[:8]  # two batches on one cluster must not share task keys
        futures = {}
        finished: queue.Queue = queue.Queue()

        def submit(i: int) -> None:
            # pure=False: a run is not cached; no `retries`: a run that raises has a bug that a
            # retry repeats. A *killed* worker's run is rescheduled by the scheduler itself.
            f = self._client.submit(fn, jobs[i], key=f"cosim-run-{tag}-{i}", pure=False)
            futures[f.key] = (f, jobs[i])
            # Completion order through callbacks (dask's as_completed wants a process-wide default client).
            f.add_done_callback(finished.put)

        # As many runs in flight as the cluster has threads (read again as runs finish, so workers
        # that join are used): each run handed to a worker starts at once, so a worker that dies
        # takes only the runs it was flying, and those are what `retries` counts.
        nxt = done = 0
        settled: list[str] = []  # finished runs whose reassignments are still to be read
        try:
            while done < len(jobs):
                window = max(1, sum(self._client.nthreads().values()))
                while nxt < len(jobs) and nxt - done < window:
                    submit(nxt)
                    nxt += 1
                while True:
                    try:
                        f = finished.get(timeout=0.5)  # a timeout keeps Ctrl-C deliverable
                        break
                    except queue.Empty:
                        continue
                done += 1
                job, result = futures[f.key][1], f.result()
                settled.append(f.key)
                if len(settled) >= SETTLE_EVERY:
                    self._settle(settled, futures)
                yield job, result
        finally:
            self._settle(settled, futures)
            self._client.cancel([f for f, _ in futures.values()])

    def _settle(self, keys: list[str], futures: dict) -> None:
        """Count the reassignments of these finished runs, then let the cluster forget them
        (a sweep of tens of thousands of runs would otherwise hold every summary on the workers)."""
        for key, n in self._reassigned(list(keys)).items():
            self.retried.append((futures[key][1], n))
            self.retries += n
        for key in keys:
            futures.pop(key)[0].release()
        keys.clear()

    def _reassigned(self, keys: list[str]) -> dict[str, int]:
        """{task key: times the scheduler gave it to another worker after its worker died}."""
        def suspicious(dask_scheduler=None, keys=keys):  # a closure: pickled by value, runs on the scheduler
            tasks = dask_scheduler.tasks
            return {k: int(tasks[k].suspicious) for k in keys if k in tasks and tasks[k].suspicious}

        try:
            return self._client.run_on_scheduler(suspicious)
        except Exception:  # noqa: BLE001 - a count is not worth failing a finished batch for
            return {}

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_engine(scheduler: str | None, jobs: int):
    """The engine for a `--scheduler` value: None, the embedded pool; else a Dask cluster."""
    return PoolEngine(jobs) if scheduler is None else DaskEngine(scheduler, jobs)
