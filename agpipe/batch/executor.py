"""Where batch tasks run: a local process pool or a dask.distributed cluster, behind one protocol.

Both back-ends hand out :class:`concurrent.futures.Future` objects for the same task function
(:func:`~agpipe.batch.tasks.run_scenario_task`), so the batch loop in :mod:`agpipe.batch.loop`
is one code path: submit, ``concurrent.futures.wait``, record. What differs is only how a dead
worker shows up (``BrokenProcessPool`` for every task of a broken pool, which this pool replaces
with a fresh one on the next submit; ``KilledWorker`` from Dask after its own retries) and how
many tasks to keep in flight, and how the back-end itself can be lost (:meth:`WorkerPool.lost`:
never for the local pool, the scheduler's connection for Dask).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import logging
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from agpipe.batch.errors import SchedulerError, SchedulerLostError
from agpipe.batch.tasks import init_worker, run_scenario_task
from agpipe.lifeline import clean_stale_mp_folders, die_with_parent, start_fork_server

__all__ = ["DaskPool", "ProcessPool", "TaskFunction", "WorkerPool", "local_cores"]

# One task function per kind of work (plan a scenario, ingest a log): it takes one picklable
# task and returns one picklable outcome.
TaskFunction = Callable[[Any], Any]


def _start_worker(initializer: Callable[[], None]) -> None:
    die_with_parent()  # no orphan when the batch is killed, even with SIGKILL
    initializer()


def local_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class WorkerPool(Protocol):
    """Something that runs tasks on workers and returns concurrent futures."""

    @property
    def description(self) -> str:
        """Where tasks run, for the progress display (``4 local worker processes``)."""
        ...

    @property
    def capacity(self) -> int:
        """How many tasks to keep in flight: enough to keep every worker busy."""
        ...

    def submit(self, task: Any) -> cf.Future[Any]:
        """Start ``task`` on some worker."""
        ...

    def worker_lost(self, err: BaseException) -> bool:
        """True when ``err`` (a future's exception) means a worker died while holding the task,
        as opposed to the task itself raising."""
        ...

    def lost(self) -> str | None:
        """Why no task can run any more (the back-end itself is gone), or None while they can."""
        ...

    def close(self, *, cancel: bool) -> None:
        """Release the workers; with ``cancel`` do not wait for running tasks, and stop workers
        that are still running one (a hung or stopped worker does not hold up the exit)."""
        ...


class ProcessPool:
    """``workers`` local processes (:class:`~concurrent.futures.ProcessPoolExecutor`).

    Workers start from a fork server that has already imported agpipe (``start_method``
    ``"forkserver"``, the default on Linux), so a fresh pool after a crash is ready in
    milliseconds, without forking the batch process and its threads. Each worker runs
    ``initializer`` (default :func:`~agpipe.batch.tasks.init_worker`) once; ``preload`` names
    the modules the fork server imports for them (default: :mod:`agpipe.batch.preload`, the
    planning stack with numba's compiler loaded) besides the task's own module.
    The fork server starts here, not on the first submit: without the working folder on its
    ``sys.path``, immune to Ctrl-C, and tied to this process, so that it and the workers die with
    it (:mod:`agpipe.lifeline`). The ``pymp-*`` folders of killed runs are removed when a pool
    starts.
    """

    def __init__(
        self,
        workers: int,
        *,
        task: TaskFunction = run_scenario_task,
        start_method: str | None = None,
        initializer: Callable[[], None] = init_worker,
        preload: Sequence[str] | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        methods = multiprocessing.get_all_start_methods()
        method = start_method or ("forkserver" if "forkserver" in methods else "spawn")
        self._ctx = multiprocessing.get_context(method)
        clean_stale_mp_folders()
        if method == "forkserver":
            # Loaded once here instead of on every worker's first task (agpipe.batch.preload).
            modules = list(preload) if preload is not None else ["agpipe.batch.preload"]
            start_fork_server([*modules, task.__module__])
        self._workers = workers
        self._task = task
        self._initializer = functools.partial(_start_worker, initializer)
        self._pool = self._new_pool()
        self.restarts = 0

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self._workers, mp_context=self._ctx, initializer=self._initializer
        )

    @property
    def description(self) -> str:
        return f"{self._workers} local worker process{'es' if self._workers > 1 else ''}"

    @property
    def capacity(self) -> int:
        # One queued task per worker hides the submit latency; more would only delay Ctrl-C.
        return 2 * self._workers

    def submit(self, task: Any) -> cf.Future[Any]:
        try:
            return self._pool.submit(self._task, task)
        except BrokenProcessPool:
            # A worker died; every task the old pool held has already failed with this error.
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            self.restarts += 1
            return self._pool.submit(self._task, task)

    def worker_lost(self, err: BaseException) -> bool:
        return isinstance(err, BrokenProcessPool)

    def lost(self) -> str | None:
        return None  # a dead local worker is replaced on the next submit

    def close(self, *, cancel: bool) -> None:
        if cancel:
            # A worker still running a task (hung, or stopped with SIGSTOP) would keep the
            # executor's threads, and so this process's exit, waiting forever.
            processes = list(getattr(self._pool, "_processes", {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                with contextlib.suppress(OSError, ValueError):
                    process.kill()
            return
        self._pool.shutdown(wait=True)


class DaskPool:
    """The workers of a running dask.distributed cluster, reached at ``address``
    (``tcp://HOST:PORT``) or through an existing ``client``.

    Tasks are submitted with ``pure=False``, so a retried scenario is a new task. Each Dask
    worker process keeps its own :class:`~agpipe.batch.tasks.WorkerState` across tasks.

    A lost scheduler (killed, or the network down) cancels every task the client had
    submitted; :meth:`lost` says so at once (the client is no longer ``running``), and
    :meth:`submit` turns the client's refusal into :class:`SchedulerLostError`, so the batch
    stops with one line naming the scheduler instead of waiting for a reconnection. While a
    pool that made its own client is open, distributed's own log lines (the reconnection
    attempts and their tracebacks) are silenced: the batch reports the loss itself.
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        client: Any = None,
        task: TaskFunction = run_scenario_task,
        timeout_s: float = 10.0,
    ) -> None:
        from distributed import Client

        if client is None:
            if not address:
                raise ValueError("DaskPool needs a scheduler address or a client")
            try:
                client = Client(  # type: ignore[no-untyped-call]
                    address, timeout=timeout_s, set_as_default=False
                )
            except (OSError, TimeoutError) as err:
                raise SchedulerError(
                    f"Could not connect to the Dask scheduler at {address}: {err}."
                ) from err
            self._own_client = True
            self._log_levels = _quiet_distributed_logs()
        else:
            self._own_client = False
            self._log_levels = {}
        self._client = client
        self._address = str(client.scheduler.address if address is None else address)
        self._executor = client.get_executor(pure=False)
        self._task = task
        self._threads = max(1, int(sum(client.nthreads().values())))

    @property
    def description(self) -> str:
        return f"Dask cluster at {self._client.scheduler.address} ({self._threads} threads)"

    @property
    def capacity(self) -> int:
        return 2 * self._threads

    def submit(self, task: Any) -> cf.Future[Any]:
        why = self.lost()
        if why is not None:
            raise SchedulerLostError(why)
        try:
            future: cf.Future[Any] = self._executor.submit(self._task, task)
        except Exception as err:  # the client refuses work once its scheduler is gone
            raise SchedulerLostError(
                self.lost() or f"the Dask scheduler at {self._address} refused a task: {err}"
            ) from err
        return future

    def worker_lost(self, err: BaseException) -> bool:
        from distributed.scheduler import KilledWorker

        return isinstance(err, KilledWorker)

    def lost(self) -> str | None:
        status = str(getattr(self._client, "status", "running"))
        if status in ("running", "newly-created"):
            return None
        return f"lost the connection to the Dask scheduler at {self._address} (client {status})"

    def close(self, *, cancel: bool) -> None:
        lost = self.lost() is not None
        if not lost:
            with contextlib.suppress(Exception):
                self._executor.shutdown(wait=not cancel)
        if self._own_client:
            with contextlib.suppress(Exception):  # closing a client whose scheduler is gone
                self._client.close(timeout=5)
            if lost:
                # The dead client's tasks are collected later with their errors unretrieved
                # (asyncio logs each with a traceback): those lines stay silenced.
                return
            for name, level in self._log_levels.items():
                logging.getLogger(name).setLevel(level)


def _quiet_distributed_logs() -> dict[str, int]:
    """Raise every ``distributed`` and ``tornado`` logger, and ``asyncio`` (the client's event
    loop), to CRITICAL; return their levels to restore."""
    names = ["distributed", "tornado", "asyncio"]
    names += [
        n for n in logging.root.manager.loggerDict if n.startswith(("distributed.", "tornado."))
    ]
    levels = {name: logging.getLogger(name).level for name in names}
    for name in names:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    return levels
