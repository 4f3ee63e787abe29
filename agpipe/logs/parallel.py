"""Ingest many logs (:func:`ingest_paths`): one after the other, or one log per task on the
executors of ``plan-batch``.

``ingest_paths([Path("logs/")], Path("ingested"))`` finds every log under the paths, reads each
with the profile that fits it (or the one given), writes ``ingested/<run_id>/<stream>.parquet``
and updates ``ingested/runs.parquet`` after each run, so an interrupted ingest keeps the runs it
finished. Read the results back with :func:`~agpipe.logs.ingested.read_runs` and
:func:`~agpipe.logs.ingested.read_run`.

Workers read a log and write its tables into a hidden staging folder of the output folder
(:func:`~agpipe.logs.ingest.stage_log`); this process alone gives each staged run its run id,
moves it into place and updates ``runs.parquet`` (:func:`~agpipe.logs.ingest.publish_run`), in
the order the logs were found, so the output is the same on one worker or twenty. Every run is
in ``runs.parquet`` as soon as it is published, so an interrupted ingest keeps what it finished,
and ``resume`` skips a log whose source and content hash are already indexed.

An ingest owns its output folder (:func:`~agpipe.files.folder_lock`, the lock ``plan-batch``
takes): a second writer is refused at once, so two ingests never overwrite each other's index.
Under the lock it first removes the staging folders of dead ingests and adopts the runs a killed
ingest published but did not index (:func:`~agpipe.logs.ingested.reconcile_index`), so run ids
and tables after a kill and ``resume`` are those of an uninterrupted ingest.

With a Dask cluster the logs and the output folder must be reachable by the workers at the
same paths as here.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import signal
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from agpipe.errors import AgpipeError, LogError, OutputError
from agpipe.files import clean_stale_staging, folder_lock, save_traceback
from agpipe.logs.formats import LogPath, content_hash, discover_logs
from agpipe.logs.ingest import (
    IngestFailure,
    RunRecord,
    StagedRun,
    publish_run,
    resolve_profile,
    stage_log,
    without_facts_tables,
)
from agpipe.logs.ingested import read_runs, reconcile_index
from agpipe.logs.modes import ModeInference
from agpipe.logs.profiles import Profile

__all__ = [
    "IngestOutcome",
    "IngestTask",
    "LogPool",
    "ingest_on_pool",
    "ingest_pool",
    "init_ingest_worker",
    "run_ingest_task",
]

# What the fork server imports once so that each worker starts with the readers loaded.
_READER_MODULES = ("pandas", "pyarrow.parquet", "rosbags.highlevel", "pyulog", "agpipe.logs")


class LogPool(Protocol):
    """The part of :class:`agpipe.batch.WorkerPool` an ingest needs."""

    @property
    def capacity(self) -> int: ...

    def submit(self, task: Any) -> cf.Future[Any]: ...

    def close(self, *, cancel: bool) -> None: ...


@dataclass(frozen=True)
class IngestTask:
    """One log to read into a staging folder of ``out_dir`` (an absolute path).
    ``known_digest``: the content hash ``runs.parquet`` holds for this source (resume)."""

    log: LogPath
    out_dir: Path
    profile: Profile | None
    inference: ModeInference
    known_digest: str | None = None


@dataclass(frozen=True)
class IngestOutcome:
    """What a worker did with one log: ``staged`` (to publish), ``unchanged`` (already
    ingested, resume) or ``error`` (one line naming the file; ``internal`` when it is a bug)."""

    log: LogPath
    staged: StagedRun | None = None
    unchanged: bool = False
    error: str = ""
    internal: bool = False


def known_digests(out_dir: Path) -> dict[str, str]:
    """Source path -> content hash of every run already in ``out_dir/runs.parquet``."""
    index = read_runs(out_dir)
    return {str(k): str(v) for k, v in zip(index["source"], index["content_sha256"], strict=True)}


def init_ingest_worker() -> None:
    """Process-pool initializer: Ctrl-C is for the ingest's own process, which stops
    submitting and lets running logs finish."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_ingest_task(task: IngestTask) -> IngestOutcome:
    """Read ``task.log`` into a staging folder (the function every executor runs)."""
    try:
        digest = content_hash(task.log)
        if task.known_digest is not None and task.known_digest == digest:
            return IngestOutcome(task.log, unchanged=True)
        staged = stage_log(
            task.log, task.out_dir, task.profile, inference=task.inference, digest=digest
        )
        return IngestOutcome(task.log, staged=staged)
    except AgpipeError as err:
        text = str(err)
        message = text if str(task.log.path) in text else f"{task.log.path}: {text}"
        return IngestOutcome(task.log, error=message)
    except Exception as err:  # a bug: say so, keep the traceback, go on with the other logs
        saved = save_traceback(err, ["ingest", str(task.log.path)])
        where = f"traceback saved to {saved}" if saved else "".join(traceback.format_exception(err))
        return IngestOutcome(
            task.log,
            error=f"{task.log.path}: internal error, a bug ({type(err).__name__}: {err}; {where})",
            internal=True,
        )


def publish_outcome(
    outcome: IngestOutcome, out_dir: Path, taken: set[str]
) -> tuple[IngestOutcome, Any]:
    """Publish a task's staged run (if it has one) into ``out_dir``, adding its run id to
    ``taken``: ``(outcome, record)``, ``record`` the :class:`~agpipe.logs.ingest.RunRecord`
    or ``None``; a run that cannot be published becomes a failed outcome naming it."""
    if outcome.staged is None:
        return outcome, None
    try:
        record = publish_run(outcome.staged, out_dir, taken)
    except AgpipeError as err:
        return IngestOutcome(outcome.log, error=str(err)), None
    taken.add(record.run_id)
    return outcome, record


def ingest_on_pool(
    logs: Sequence[LogPath],
    out_dir: Path,
    profile: Profile | None,
    pool: LogPool,
    *,
    inference: ModeInference | None = None,
    resume: bool = False,
    on_outcome: Callable[[IngestOutcome, Any], None] | None = None,
) -> list[tuple[IngestOutcome, Any]]:
    """Run one task per log on ``pool`` and publish the staged runs in the order of ``logs``.

    Returns ``(outcome, record)`` per log in that order, ``record`` the published
    :class:`~agpipe.logs.ingest.RunRecord` (``None`` for an unchanged or failed log);
    ``on_outcome`` is called with each as it is published. On KeyboardInterrupt the running
    logs are not waited for; what was published stays.
    """
    out_dir = out_dir.absolute()
    known = known_digests(out_dir) if resume else {}
    tasks = [
        IngestTask(
            log,
            out_dir,
            profile,
            inference or ModeInference(),
            known.get(str(log.path.resolve())),
        )
        for log in logs
    ]
    done: dict[int, IngestOutcome] = {}
    results: list[tuple[IngestOutcome, Any]] = []
    taken: set[str] = set()
    running: dict[cf.Future[Any], int] = {}
    next_task = 0
    cancel = True
    try:
        while next_task < len(tasks) or running:
            while next_task < len(tasks) and len(running) < pool.capacity:
                running[pool.submit(tasks[next_task])] = next_task
                next_task += 1
            finished, _ = cf.wait(running, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            _check_back_end(pool)
            for future in finished:
                position = running.pop(future)
                try:
                    done[position] = future.result()
                except Exception as err:  # the worker died (killed, out of memory)
                    log = tasks[position].log
                    done[position] = IngestOutcome(
                        log, error=f"{log.path}: the worker reading it died ({err!r})"
                    )
            while len(results) in done:
                outcome, record = publish_outcome(done.pop(len(results)), out_dir, taken)
                results.append((outcome, record))
                if on_outcome is not None:
                    on_outcome(outcome, record)
        cancel = False
    finally:
        pool.close(cancel=cancel)
    return results


def _check_back_end(pool: LogPool) -> None:
    """Raise SchedulerLostError when the pool's back-end is gone (a Dask scheduler lost): its
    tasks were cancelled, and waiting would only record each log as failed."""
    lost = getattr(pool, "lost", None)
    why = lost() if lost is not None else None
    if why is not None:
        from agpipe.batch.errors import SchedulerLostError

        raise SchedulerLostError(why)


def ingest_pool(workers: int | None = None, scheduler: str | None = None) -> Callable[[], Any]:
    """A factory of the pool ``plan-batch`` would use, running :func:`run_ingest_task`: a Dask
    cluster at ``scheduler`` (``tcp://HOST:PORT``), else ``workers`` local processes (default:
    every core this process may use). Pass it to :func:`ingest_paths`."""
    from agpipe.batch.executor import DaskPool, ProcessPool, local_cores

    if scheduler is not None:
        return functools.partial(DaskPool, scheduler, task=run_ingest_task)
    return functools.partial(
        ProcessPool,
        workers or local_cores(),
        task=run_ingest_task,
        initializer=init_ingest_worker,
        preload=_READER_MODULES,
    )


@dataclass(frozen=True)
class IngestResult:
    """The runs ingested, the logs that failed (the other logs were still ingested) and, with
    resume, the logs skipped because they were already ingested."""

    out_dir: Path
    runs: tuple[RunRecord, ...] = ()
    failures: tuple[IngestFailure, ...] = field(default_factory=tuple)
    unchanged: tuple[Path, ...] = ()  # skipped by resume: already ingested with this content

    def raise_for_failures(self) -> None:
        """Raise one :class:`LogError` listing every failed log, if any failed."""
        if self.failures:
            total = len(self.failures) + len(self.runs)
            lines = "; ".join(f.reason for f in self.failures)
            raise LogError(f"{len(self.failures)} of {total} logs failed: {lines}")


def ingest_paths(
    paths: Sequence[Path],
    out_dir: Path,
    profile: str | Path | Profile = "auto",
    *,
    inference: ModeInference | None = None,
    on_log: Callable[[LogPath, RunRecord | IngestFailure], None] | None = None,
    logs: Sequence[LogPath] | None = None,
    pool: Callable[[], Any] | None = None,
    resume: bool = False,
) -> IngestResult:
    """Ingest every log under ``paths`` into ``out_dir``; one bad log does not stop the others.

    ``profile``: ``"auto"``, a built-in name (``ros``, ``px4-ros2``, ``ulog``), a profile TOML
    path, or a :class:`Profile`. ``on_log`` is called after each log (for progress bars).
    ``logs`` skips discovery (the caller already ran :func:`discover_logs`). ``pool``: a
    factory of an :mod:`agpipe.batch` worker pool (``functools.partial(ProcessPool, 4,
    task=run_ingest_task, ...)``, see :func:`agpipe.logs.parallel.ingest_pool`) to read one log per
    task on it; ``None`` reads them here, one after the other. Same results either way.
    ``resume`` skips logs already in ``runs.parquet`` with the same content (listed in
    ``unchanged``). Raises :class:`LogError` when the paths hold no log at all or the profile
    file is bad (:class:`~agpipe.errors.ConfigError`).
    """
    chosen = profile if isinstance(profile, Profile) else resolve_profile(profile)
    rejected: list[IngestFailure] = []
    if logs is None:
        found = discover_logs(list(paths), tables=chosen is not None and chosen.table is not None)
        logs = found.logs
        rejected = [IngestFailure(p, str(err)) for p, err in found.rejected]
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"could not create {out_dir}: {err.strerror or err}") from err
    logs = without_facts_tables(logs, chosen)
    with folder_lock(out_dir):
        clean_stale_staging(out_dir)
        reconcile_index(out_dir)
        return _ingest_locked(logs, rejected, out_dir, chosen, inference, on_log, pool, resume)


def _ingest_locked(
    logs: Sequence[LogPath],
    rejected: list[IngestFailure],
    out_dir: Path,
    chosen: Profile | None,
    inference: ModeInference | None,
    on_log: Callable[[LogPath, RunRecord | IngestFailure], None] | None,
    pool: Callable[[], Any] | None,
    resume: bool,
) -> IngestResult:
    runs: list[RunRecord] = []
    failures = list(rejected)
    unchanged: list[Path] = []

    def record(log: LogPath, outcome: RunRecord | IngestFailure) -> None:
        if isinstance(outcome, RunRecord):
            runs.append(outcome)
        else:
            failures.append(outcome)
        if on_log is not None:
            on_log(log, outcome)

    def published(outcome: IngestOutcome, run: RunRecord | None) -> None:
        if outcome.unchanged:
            unchanged.append(outcome.log.path)
            return
        if run is not None:
            record(outcome.log, run)
        else:
            record(outcome.log, IngestFailure(outcome.log.path, outcome.error, outcome.internal))

    if pool is not None:
        ingest_on_pool(
            logs, out_dir, chosen, pool(), inference=inference, resume=resume, on_outcome=published
        )
        return IngestResult(out_dir, tuple(runs), tuple(failures), tuple(unchanged))
    known = known_digests(out_dir) if resume else {}
    taken: set[str] = set()
    for log in logs:
        task = IngestTask(
            log,
            out_dir.absolute(),
            chosen,
            inference or ModeInference(),
            known.get(str(log.path.resolve())),
        )
        published(*publish_outcome(run_ingest_task(task), out_dir, taken))
    return IngestResult(out_dir, tuple(runs), tuple(failures), tuple(unchanged))
