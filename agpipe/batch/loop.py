"""The batch loop: read the CSV, skip what is finished, run the rest on a worker pool, record.

:func:`run_batch` is what ``agpipe plan-batch`` calls. It keeps one entry per CSV row (a bad
row's entry is its error); each finished scenario's record is written as soon as its future
completes, and ``summary.parquet``/``switch_points.parquet`` are rebuilt from the entries at most
every ``summary_interval_s`` and at the end, so an interrupted batch keeps everything finished.

Worker deaths: a task whose worker died is *suspect* (a broken process pool fails every task it
held, the guilty one among them). Suspects are retried one at a time with nothing else in
flight; a suspect whose worker dies again, alone, is the culprit and becomes an ``error`` row.

Several culprits in a row stop the batch (``BatchOptions.max_worker_deaths``). A task with no
result after ``BatchOptions.task_timeout_s`` is retried once, then becomes an ``error`` row; a
lost Dask scheduler stops the batch with :class:`SchedulerLostError`, keeping what finished.

Ctrl-C (SIGINT) stops submitting and lets running scenarios finish and be recorded; a second
Ctrl-C stops at once. Either way the tables are rebuilt before :func:`run_batch` returns or
raises.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import Protocol

from agpipe.batch.errors import SchedulerLostError, WorkerCrashError
from agpipe.batch.executor import WorkerPool
from agpipe.batch.results import InputHasher, ResultStore, StoredResult
from agpipe.batch.scenarios import ScenarioRow, placeholder_scenario, read_scenarios
from agpipe.batch.tasks import ScenarioTask, TaskOutcome, TaskTiming
from agpipe.errors import OutputError
from agpipe.outputs.parquet import summary_row
from agpipe.outputs.timeline import DEFAULT_RATE_HZ
from agpipe.scenario import error_result

__all__ = ["BatchObserver", "BatchOptions", "BatchReport", "RowOutcome", "run_batch"]


@dataclass(frozen=True)
class BatchOptions:
    """How to run a batch. ``summary_interval_s``: least time between two rebuilds of the
    summary tables while scenarios finish (0 rebuilds after every scenario).
    ``max_worker_deaths``: stop the batch (:class:`WorkerCrashError`) when this many scenarios
    in a row each killed their worker while running alone: the workers themselves are broken
    (an import error, no memory), and retrying every scenario on a fresh pool would only be slow.
    ``task_timeout_s``: a scenario with no result this long after it was submitted (its worker
    hung, stopped, or lost on a machine that went away) is submitted again, once, while the
    first attempt keeps its worker busy so the retry runs on another; a retry that also times
    out becomes an ``error`` row that ``--resume`` tries again. Either way the batch ends.
    """

    resume: bool = False
    write_mcap: bool = True
    write_rrd: bool = False
    summary_interval_s: float = 1.0
    rate_hz: float = DEFAULT_RATE_HZ  # playback rate of the viewer files (Hz)
    max_worker_deaths: int = 3
    task_timeout_s: float = 600.0
    # Compile the planners' kernels in this process before the pool starts (a local pool:
    # its workers then load the cache instead of each compiling; agpipe.warmup).
    warm_up: bool = False
    risk: float | None = None  # --risk: the risk of rows with an empty risk cell


@dataclass(frozen=True)
class RowOutcome:
    """What became of one CSV row. ``source``: ``planned`` (run now), ``resumed`` (unchanged
    since an earlier run, skipped), ``invalid`` (a bad row) or ``crashed`` (its worker died or
    the task raised)."""

    line: int
    scenario_id: str
    status: str
    reason: str
    source: str
    timing: TaskTiming | None = None
    # The plan's reserve breach probability (NaN without a band: agpipe.energy.band).
    breach_probability: float = math.nan


@dataclass(frozen=True)
class BatchReport:
    """The rows of a batch in CSV order (only rows with an outcome when ``interrupted``)."""

    rows: tuple[RowOutcome, ...]
    total: int
    interrupted: bool
    pool_restarts: int = 0
    elapsed_s: float = 0.0

    def counts(self) -> dict[str, int]:
        """Rows per status (``ok``, ``infeasible``, ``error``), in that order."""
        c = Counter(r.status for r in self.rows)
        return {s: c[s] for s in ("ok", "infeasible", "error")}

    def sources(self) -> dict[str, int]:
        return dict(Counter(r.source for r in self.rows))

    @property
    def all_ok(self) -> bool:
        return not self.interrupted and all(r.status == "ok" for r in self.rows)


class BatchObserver(Protocol):
    """Receives progress: :meth:`started` once, :meth:`row_done` per row with an outcome."""

    def started(self, total: int, to_plan: int, where: str) -> None: ...

    def row_done(self, row: RowOutcome) -> None: ...

    def interrupted(self, running: int) -> None: ...


@dataclass
class _Entries:
    """Per CSV row: its stored result once it has one."""

    rows: list[ScenarioRow]
    results: dict[int, StoredResult] = field(default_factory=dict)
    outcomes: dict[int, RowOutcome] = field(default_factory=dict)

    def put(self, index: int, result: StoredResult, outcome: RowOutcome) -> None:
        self.results[index] = result
        self.outcomes[index] = outcome

    def done(self) -> list[StoredResult]:
        """The stored results so far, in CSV order (the tables sort them by scenario id)."""
        return [self.results[i] for i in range(len(self.rows)) if i in self.results]


def run_batch(
    csv_path: Path,
    out_dir: Path,
    pool_factory: Callable[[], WorkerPool],
    options: BatchOptions = BatchOptions(),
    observer: BatchObserver | None = None,
) -> BatchReport:
    """Plan every row of ``csv_path`` into ``out_dir``; the pool is created only if some
    scenario needs planning. Raises ScenarioError for a bad CSV file (nothing is written)."""
    t0 = time.perf_counter()
    out_dir = out_dir.absolute()
    rows = read_scenarios(csv_path, out_dir, risk=options.risk)
    store = ResultStore(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with store.locked():
        store.sweep_temporaries()
        entries = _Entries(rows)
        pending = _prepare(entries, store, out_dir, options)
        store.write_tables(entries.done())
        where = "nothing to plan"
        restarts = 0
        interrupted = False
        try:
            if pending:
                if options.warm_up:
                    _warm_up(pending, observer)
                pool = pool_factory()
                where = pool.description
                if observer:
                    observer.started(len(rows), len(pending), where)
                    _replay(entries, observer)
                run = _Run()
                finished = False
                try:
                    _execute(pool, pending, entries, store, options, observer, run)
                    interrupted, finished = run.interrupted, True
                finally:
                    # After a second Ctrl-C, or with tasks given up on, do not wait for them.
                    pool.close(cancel=not finished or run.abandoned > 0)
                    restarts = int(getattr(pool, "restarts", 0))
            elif observer:
                observer.started(len(rows), 0, where)
                _replay(entries, observer)
        finally:
            store.write_tables(entries.done())
        if not interrupted:
            keep = {row.scenario_id for row in rows if row.scenario is not None}
            store.prune(keep)
    outcomes = tuple(entries.outcomes[i] for i in sorted(entries.outcomes))
    return BatchReport(outcomes, len(rows), interrupted, restarts, time.perf_counter() - t0)


def _warm_up(pending: list[tuple[int, ScenarioTask]], observer: BatchObserver | None) -> None:
    """Compile the kernels of every planner the pending rows use, saying so if it compiles."""
    from agpipe.warmup import ensure_compiled

    say = getattr(observer, "note", None)
    took = ensure_compiled(sorted({task.scenario.planner for _, task in pending}), say)
    if took is not None and say is not None:
        say(f"compiled in {took:.1f} s; later runs load them from the cache")


def _prepare(
    entries: _Entries, store: ResultStore, out_dir: Path, options: BatchOptions
) -> list[tuple[int, ScenarioTask]]:
    """Record bad rows and unchanged results; return the tasks still to run, in CSV order."""
    hasher = InputHasher()
    pending: list[tuple[int, ScenarioTask]] = []
    for index, row in enumerate(entries.rows):
        if row.scenario is None:
            result = error_result(placeholder_scenario(row), row.error)
            stored = StoredResult(row.scenario_id, "", summary_row(result), (), False, False, False)
            entries.put(index, stored, _outcome(row, stored, "invalid"))
            continue
        input_hash = hasher(row.scenario)
        previous = store.load(row.scenario_id) if options.resume else None
        if previous is not None and store.is_current(
            previous, input_hash, mcap=options.write_mcap, rrd=options.write_rrd
        ):
            entries.put(index, previous, _outcome(row, previous, "resumed"))
            continue
        task = ScenarioTask(
            row.scenario, input_hash, out_dir, options.write_mcap, options.write_rrd,
            options.rate_hz,
        )  # fmt: skip
        pending.append((index, task))
    return pending


def _outcome(
    row: ScenarioRow, stored: StoredResult, source: str, timing: TaskTiming | None = None
) -> RowOutcome:
    s = stored.summary
    breach = s.get("reserve_breach_probability")
    return RowOutcome(
        row.line,
        row.scenario_id,
        str(s["status"]),
        str(s["reason"]),
        source,
        timing,
        breach_probability=float(breach) if isinstance(breach, int | float) else math.nan,
    )


def _replay(entries: _Entries, observer: BatchObserver) -> None:
    for index in sorted(entries.outcomes):
        observer.row_done(entries.outcomes[index])


@dataclass(frozen=True)
class _Flight:
    """A submitted task: its row, whether it runs alone (a suspect), when it was submitted
    (monotonic s) and whether it is the retry of a task that timed out."""

    index: int
    task: ScenarioTask
    alone: bool
    submitted: float
    retried: bool = False


@dataclass
class _Run:
    """What :func:`_execute` found: stopped by Ctrl-C before the end; tasks given up after the
    timeout (their workers may still hold them, so the pool must not be waited for)."""

    interrupted: bool = False
    abandoned: int = 0


def _execute(
    pool: WorkerPool,
    pending: list[tuple[int, ScenarioTask]],
    entries: _Entries,
    store: ResultStore,
    options: BatchOptions,
    observer: BatchObserver | None,
    run: _Run,
) -> None:
    """Run ``pending`` on ``pool``, filling ``run``. Raises SchedulerLostError when the pool's
    back-end is lost, WorkerCrashError when workers keep dying."""
    queue = deque(pending)
    retries: deque[tuple[int, ScenarioTask]] = deque()  # timed out once: submitted first
    suspects: deque[tuple[int, ScenarioTask]] = deque()
    inflight: dict[cf.Future[TaskOutcome], _Flight] = {}
    last_write = time.monotonic()
    deaths = 0  # culprits found in a row, without a scenario finishing in between

    def submit(index: int, task: ScenarioTask, *, alone: bool, retried: bool = False) -> None:
        flight = _Flight(index, task, alone, time.monotonic(), retried)
        inflight[pool.submit(task)] = flight

    with _sigint_flag() as stop:
        while inflight or ((queue or suspects or retries) and not stop.is_set()):
            if not stop.is_set():
                if suspects:
                    if not inflight:
                        submit(*suspects.popleft(), alone=True)
                else:
                    while retries and len(inflight) < pool.capacity:
                        submit(*retries.popleft(), alone=False, retried=True)
                    while queue and len(inflight) < pool.capacity:
                        submit(*queue.popleft(), alone=False)
            done, _ = cf.wait(inflight, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            for future in done:
                flight = inflight.pop(future)
                if future.cancelled():
                    if not stop.announced:  # not cancelled by us: the back-end dropped it
                        _check_back_end(pool)
                        queue.appendleft((flight.index, flight.task))
                    continue
                outcome = _record(pool, future, flight, entries, store)
                if outcome is None:
                    suspects.append((flight.index, flight.task))
                    continue
                if observer:
                    observer.row_done(outcome)
                deaths = deaths + 1 if outcome.source == "crashed" and flight.alone else 0
                if deaths >= options.max_worker_deaths:
                    raise WorkerCrashError(
                        f"{deaths} scenarios in a row killed the worker process that planned "
                        f"them (the last: {outcome.scenario_id}, line {outcome.line}); stopping. "
                        "Finished scenarios are kept: fix the cause and run again with --resume"
                    )
            _check_back_end(pool)
            for future, flight in _overdue(inflight, options.task_timeout_s):
                # Not cancelled: the hung task keeps its worker busy, so the retry goes elsewhere.
                del inflight[future]
                run.abandoned += 1
                if not flight.retried:
                    retries.append((flight.index, flight.task))
                    continue
                outcome = _fail(
                    flight.index,
                    flight.task,
                    f"no result after {options.task_timeout_s:g} s, twice (--task-timeout): "
                    "its worker may be hung or stopped",
                    entries,
                    store,
                )
                if observer:
                    observer.row_done(outcome)
            if stop.is_set() and not stop.announced:
                for future in [f for f in inflight if f.cancel()]:
                    del inflight[future]
                stop.announced = True
                if observer:
                    observer.interrupted(len(inflight))
            if done and time.monotonic() - last_write >= options.summary_interval_s:
                store.write_tables(entries.done())
                last_write = time.monotonic()
    run.interrupted = len(entries.results) < len(entries.rows)


def _check_back_end(pool: WorkerPool) -> None:
    why = pool.lost()
    if why is not None:
        raise SchedulerLostError(why)


def _overdue(
    inflight: dict[cf.Future[TaskOutcome], _Flight], timeout_s: float
) -> list[tuple[cf.Future[TaskOutcome], _Flight]]:
    now = time.monotonic()
    return [(f, fl) for f, fl in inflight.items() if now - fl.submitted > timeout_s]


def _record(
    pool: WorkerPool,
    future: cf.Future[TaskOutcome],
    flight: _Flight,
    entries: _Entries,
    store: ResultStore,
) -> RowOutcome | None:
    """Store a finished future's result; None when the task must be retried as a suspect."""
    index, task, alone = flight.index, flight.task, flight.alone
    row = entries.rows[index]
    err = future.exception()
    if isinstance(err, OutputError):  # a full disk fails every row after it: stop the batch
        raise err
    if err is None:
        outcome = future.result()
        store.save(outcome.result)
        rec = _outcome(row, outcome.result, "planned", outcome.timing)
        entries.put(index, outcome.result, rec)
        return rec
    if pool.worker_lost(err) and not alone:
        return None
    if pool.worker_lost(err):
        reason = f"the worker process died while planning this scenario ({err})"
    else:
        reason = f"planning raised {type(err).__name__}: {err}"
    return _fail(index, task, reason, entries, store)


def _fail(
    index: int, task: ScenarioTask, reason: str, entries: _Entries, store: ResultStore
) -> RowOutcome:
    """Record the task's row as a non-final ``error`` (``--resume`` plans it again)."""
    row = entries.rows[index]
    result = replace(error_result(task.scenario, reason), input_hash=task.input_hash)
    stored = StoredResult(
        row.scenario_id, task.input_hash, summary_row(result), (), False, False, False, final=False
    )
    # Files of an earlier run of this scenario would contradict its error row.
    store.remove_outputs(row.scenario_id)
    store.save(stored)
    rec = _outcome(row, stored, "crashed")
    entries.put(index, stored, rec)
    return rec


class _StopFlag(threading.Event):
    announced: bool = False


@contextlib.contextmanager
def _sigint_flag() -> Iterator[_StopFlag]:
    """While the body runs, the first SIGINT sets the flag and the second raises
    KeyboardInterrupt. Outside the main thread signals cannot be caught; the flag stays unset."""
    stop = _StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
