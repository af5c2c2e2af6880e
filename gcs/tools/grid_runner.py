"""Where a Monte Carlo grid's runs are flown: this process, a local process pool, or a Dask
distributed cluster; and the journal that makes a grid resumable.

Every backend runs the same picklable function ``fly(mission, task, steps)`` once per task and
yields ``(task, result)`` as runs finish, in any order; the caller sorts by run index before
pooling, so the numbers never depend on the backend or the worker count.

* ``workers=1``: in this process (no pickling at all).
* ``workers=N``: a :class:`concurrent.futures.ProcessPoolExecutor` of N processes.
* ``scheduler="local"``: a :class:`distributed.LocalCluster` of ``workers`` single-threaded
  worker processes on this machine (ports chosen by the OS, no dashboard).
* ``scheduler="tcp://HOST:PORT"``: an existing Dask scheduler, e.g. the one of
  ``docker compose up --scale worker=N`` (``docker/compose.yaml``). The mission is scattered to
  every worker once; each task then sends only its few numbers.

:class:`RunJournal` keeps finished runs as JSON lines next to the grid's JSON output
(``OUT.runs.jsonl``): a re-run with ``resume=True`` flies only what is missing.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, TypeVar

from gcs.metrics import jsonable

log = logging.getLogger(__name__)

T = TypeVar("T", bound=Hashable)
FlyFn = Callable[[Any, Any, int | None], dict[str, Any]]

_WORKER_STATE: dict[str, Any] = {}


def _init_worker(fly: FlyFn, mission: Any) -> None:
    _WORKER_STATE["fly"] = fly
    _WORKER_STATE["mission"] = mission


def _pool_task(task: Any, steps: int | None) -> tuple[Any, dict[str, Any]]:
    return task, _WORKER_STATE["fly"](_WORKER_STATE["mission"], task, steps)


def _dask_task(fly: FlyFn, mission: Any, task: Any, steps: int | None) -> tuple[Any, Any]:
    return task, fly(mission, task, steps)


def run_tasks(
    fly: FlyFn,
    mission: Any,
    tasks: Sequence[T],
    steps: int | None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
) -> Iterator[tuple[T, dict[str, Any]]]:
    """Fly every task; yields (task, result) as each finishes (see the module docs)."""
    if not tasks:
        return
    if scheduler is not None:
        yield from _run_dask(fly, mission, tasks, steps, workers, scheduler)
    elif workers <= 1 or len(tasks) == 1:
        for t in tasks:
            yield t, fly(mission, t, steps)
    else:
        yield from _run_pool(fly, mission, tasks, steps, workers)


def _run_pool(
    fly: FlyFn, mission: Any, tasks: Sequence[T], steps: int | None, workers: int
) -> Iterator[tuple[T, dict[str, Any]]]:
    with ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), initializer=_init_worker, initargs=(fly, mission)
    ) as pool:
        pending: set[Future[tuple[T, dict[str, Any]]]] = {
            pool.submit(_pool_task, t, steps) for t in tasks
        }
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        except BaseException:
            for f in pending:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _run_dask(
    fly: FlyFn, mission: Any, tasks: Sequence[T], steps: int | None, workers: int, address: str
) -> Iterator[tuple[T, dict[str, Any]]]:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if address == "local":
        cluster = LocalCluster(
            n_workers=max(1, workers),
            threads_per_worker=1,  # the runs are numpy-bound and hold the GIL: one per process
            processes=True,
            scheduler_port=0,
            dashboard_address=None,
            worker_dashboard_address=None,
        )
        client = Client(cluster)
    else:
        client = Client(address, timeout="10s")  # a scheduler answers at once or is not there
    try:
        n = len(client.scheduler_info().get("workers", {}))
        log.info("dask: %d worker(s) at %s", n, client.scheduler.address)
        remote_mission = client.scatter(mission, broadcast=True)
        futures = [
            client.submit(_dask_task, fly, remote_mission, t, steps, pure=False) for t in tasks
        ]
        try:
            for f in as_completed(futures):
                task, one = f.result()
                yield task, one
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def task_key(task: Any) -> str:
    """A stable text key of a task (a frozen dataclass of plain values)."""
    fields = getattr(task, "__dataclass_fields__", None)
    if fields is None:
        raise TypeError(f"not a dataclass task: {task!r}")
    return json.dumps({k: getattr(task, k) for k in fields}, sort_keys=True)


def grid_fingerprint(*parts: Any) -> str:
    """A digest of what decides a run's numbers (mission, run length, options)."""
    text = json.dumps([repr(p) for p in parts], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class RunJournal:
    """Finished runs of one grid, one JSON line each, in ``path`` (see the module docs).

    Lines of another grid (another fingerprint) are ignored; a torn last line (the process was
    killed mid-write) is dropped. Each line is flushed and fsynced, so a finished run is never
    flown twice.
    """

    def __init__(self, path: str | os.PathLike[str], fingerprint: str, resume: bool) -> None:
        self.path = Path(path)
        self.fingerprint = fingerprint
        self.done: dict[str, dict[str, Any]] = {}
        if resume and self.path.is_file():
            for line in self.path.read_text(encoding="utf-8").splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(rec, Mapping) and rec.get("grid") == fingerprint:
                    self.done[str(rec["task"])] = dict(rec["result"])
            log.info("resuming: %d finished run(s) in %s", len(self.done), self.path)
        mode = "a" if resume else "w"
        self._fh = open(self.path, mode, encoding="utf-8")  # noqa: SIM115 - closed in close()

    def record(self, task: Any, result: dict[str, Any]) -> None:
        rec = {"grid": self.fingerprint, "task": task_key(task), "result": jsonable(result)}
        self._fh.write(json.dumps(rec, allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def journal_path(json_out: str | os.PathLike[str]) -> Path:
    """``out/eval.json`` -> ``out/eval.runs.jsonl``."""
    p = Path(json_out)
    return p.with_name(p.stem + ".runs.jsonl")
