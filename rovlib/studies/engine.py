"""Where a campaign's tasks run: joblib's processes on this machine, or a Dask cluster.

``run(function, tasks, n_jobs=..., scheduler=...)`` calls ``function(*task)`` for every task and
yields the results as they finish, in any order, so that the caller keeps each one at once:

- ``scheduler=None``: joblib, ``n_jobs`` loky processes on this machine (``-1``: all cores), as
  rovlib has always run its campaigns;
- ``scheduler="local"``: a ``dask.distributed.LocalCluster`` of ``n_jobs`` worker processes of
  one thread each, on the loopback interface only (127.0.0.1; no dashboard, its HTTP endpoint on
  a free loopback port), started for the call and closed after it;
- ``scheduler="tcp://HOST:PORT"`` (any address ``distributed.Client`` takes): the scheduler of a
  running cluster, whose workers must run the same rovlib (the caller checks the code version
  that comes back with each result).

In a worker process (``n_jobs`` other than 1, or any Dask worker) OpenCV runs on one thread
(``in_one_thread``): the processes already keep the cores busy, and OpenCV's own threads on top
of them cost CPU time (measured: docs/design.md, § Campaigns). A run in this process
(``n_jobs=1``) leaves OpenCV as it is.

On Dask every task is one ``client.submit(..., pure=False)`` (two equal tasks are two runs, never
merged into one), retried ``RETRIES`` times if it raises, and gathered with ``as_completed``. A
worker that dies mid-task costs only the tasks it was running: the scheduler runs them again on
another worker, up to its ``allowed-failures`` (``ALLOWED_FAILURES`` on the local cluster; a
cluster of one's own keeps its own setting). Connecting waits at most ``CONNECT_TIMEOUT_S``; an
address that cannot be reached is one ``RovlibError``. Whatever way the call ends (the last
result, an error, an interrupt), the tasks not yet done are cancelled and what the call started
is closed (docs/design.md, § Campaigns).
"""

from __future__ import annotations

import contextlib
import socket
from typing import Callable, Iterable, Iterator

from rovlib.core.errors import RovlibError

LOCAL = "local"
RETRIES = 1  # a task that raises runs once more (a flight is deterministic: more would repeat it)
ALLOWED_FAILURES = 3  # a task is rerun after each of up to this many deaths of its worker
CONNECT_TIMEOUT_S = 10.0


def check_jobs(n_jobs) -> int:
    """``n_jobs`` as joblib counts them (``-1`` all cores, ``-2`` all but one), or an error."""
    try:
        jobs = int(n_jobs)
    except (TypeError, ValueError):
        raise RovlibError(f"jobs must be a whole number, got {n_jobs!r}") from None
    if jobs == 0 or jobs != n_jobs:
        raise RovlibError(f"jobs must be a positive number of processes, or -1 for all cores, "
                          f"got {n_jobs!r}")
    return jobs


def run(function: Callable, tasks: Iterable[tuple], n_jobs: int = 1,
        scheduler: str | None = None) -> Iterator:
    """``function(*task)`` for every task, the results yielded as they finish (module doc)."""
    tasks = list(tasks)
    jobs = check_jobs(n_jobs)
    if scheduler is None:
        return _joblib(function, tasks, jobs)
    return _dask(function, tasks, jobs, check_scheduler(scheduler))


def check_scheduler(scheduler) -> str:
    """``"local"`` or an address a Dask client can connect to, or a one-line error."""
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise RovlibError(f"scheduler must be 'local' or a Dask scheduler's address such as "
                          f"tcp://HOST:8786, got {scheduler!r}")
    scheduler = scheduler.strip()
    if scheduler == LOCAL:
        return scheduler
    comm = _distributed().comm
    try:
        scheme, location = comm.parse_address(scheduler)
        if scheme not in comm.registry.backends:
            raise ValueError(f"unknown scheme {scheme!r} (known: "
                             f"{', '.join(sorted(comm.registry.backends))})")
        if scheme in ("tcp", "tls"):
            comm.parse_host_port(location)
    except (ValueError, TypeError) as error:
        raise RovlibError(f"scheduler {scheduler!r} is not 'local' nor a Dask scheduler's "
                          f"address such as tcp://HOST:8786: {error}") from None
    return scheduler


def _joblib(function, tasks, jobs) -> Iterator:
    from joblib import Parallel, delayed

    if tasks:
        yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(
            delayed(function)(*task) if jobs == 1 else delayed(in_one_thread)(function, *task)
            for task in tasks)


def in_one_thread(function: Callable, *task):
    """``function(*task)`` with OpenCV on one thread (for a worker process: module docstring)."""
    import cv2

    cv2.setNumThreads(1)
    return function(*task)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise RovlibError("a Dask scheduler needs dask.distributed, which is not installed "
                          "(pip install 'dask[distributed]'; requirements.lock pins it)") from None
    return distributed


def _dask(function, tasks, jobs, scheduler) -> Iterator:
    if not tasks:
        return
    distributed = _distributed()
    with connect(scheduler, jobs) as client:
        futures = [client.submit(in_one_thread, function, *task, retries=RETRIES, pure=False)
                   for task in tasks]
        try:
            for future in distributed.as_completed(futures, loop=client.loop):
                result = future.result()
                future.release()
                yield result
        finally:
            with contextlib.suppress(Exception):  # a client already lost has nothing to cancel
                client.cancel([f for f in futures if not f.done()])


@contextlib.contextmanager
def connect(scheduler: str, jobs: int = 1):
    """A ``distributed.Client``: of a new loopback ``LocalCluster`` of ``jobs`` workers for
    ``"local"`` (closed afterwards), else of the running scheduler at ``scheduler``."""
    distributed = _distributed()
    if scheduler == LOCAL:
        import dask
        from joblib import effective_n_jobs

        # distributed's nannies start workers with MALLOC_TRIM_THRESHOLD_=65536 (to hand freed
        # memory back to the OS); a flight allocates and frees image-sized arrays every loop, and
        # with it set runs at half speed (docs/design.md § Campaigns). None unsets it
        # (distributed.nanny).
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
                distributed.LocalCluster(
                n_workers=effective_n_jobs(jobs), threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None,
                # no dashboard; the scheduler's HTTP endpoint on a free loopback port (its
                # default would be 8787, and ":0" would listen on every interface)
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0",
                                  "allowed_failures": ALLOWED_FAILURES}) as cluster, \
                distributed.Client(cluster, set_as_default=False) as client:
            yield client
        return
    _probe(scheduler)
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, ValueError) as error:
        raise RovlibError(f"cannot connect to the Dask scheduler at {scheduler}: "
                          f"{_one_line(error)}") from None
    with client:
        yield client


def _probe(scheduler: str) -> None:
    """A TCP scheduler that refuses or does not answer is one line at once (within the
    timeout), before a client is made for it."""
    distributed = _distributed()
    scheme, location = distributed.comm.parse_address(scheduler)
    if scheme != "tcp":
        return
    host, port = distributed.comm.parse_host_port(location)
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as error:
        raise RovlibError(f"cannot connect to the Dask scheduler at {scheduler}: "
                          f"{_one_line(error) or type(error).__name__} (is it running? "
                          f"waited at most {CONNECT_TIMEOUT_S:g} s)") from None


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())
