"""Every rename agpipe does, the checks on output folders and their locks, in one place.

A file is written under a temporary name in the target's folder and renamed over the target
only once it is complete, so a crash or an exception never leaves a half-written file and
never damages the previous one. Files get the usual permissions (umask), not ``mkstemp``'s 0600.
A folder of results is built in a hidden staging folder beside its target and swapped in with
:func:`publish_dir`. Staging names carry the writer's process id
(``.NAME.partial-PID-TOKEN``), so the next run can remove the ones whose writer is dead
(:func:`clean_stale_staging`) and never touches those of a run still going.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import os
import re
import shutil
import sys
import tempfile
import traceback
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

from agpipe.errors import OutputError

__all__ = [
    "atomic_path",
    "clean_stale_staging",
    "ensure_output_dir",
    "ensure_output_file",
    "exclusive_lock",
    "folder_lock",
    "publish_dir",
    "replace_file",
    "save_traceback",
    "staging_path",
    "write_error",
]

_STAGING = re.compile(r"^\.(?P<name>.+)\.(?:partial|old|tmp)-(?P<pid>\d+)-[0-9a-f]+(?:\.tmp)?$")
# Folders that are views of the kernel, never a place for results.
_VIRTUAL_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))


def _token() -> str:
    return f"{os.getpid()}-{uuid.uuid4().hex[:12]}"


def staging_path(target: Path, kind: str = "partial") -> Path:
    """A hidden name beside ``target`` for a file or folder being built (``kind``: ``partial``
    for new content, ``old`` for the content being replaced, ``tmp`` for a single file)."""
    suffix = ".tmp" if kind == "tmp" else ""  # writers sweep ".*.tmp" files under their lock
    return target.with_name(f".{target.name}.{kind}-{_token()}{suffix}")


# What a write can meet that is the disk's or the path's fault, not agpipe's.
_WRITE_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.ENAMETOOLONG, errno.EROFS, errno.EIO}
)


def write_error(err: OSError, target: Path) -> OSError:
    """``err``, met writing ``target``, as the error to raise: an
    :class:`~agpipe.errors.OutputError` that names ``target`` and the reason (``No space left
    on device``) when the disk or the path is at fault, else ``err`` itself (a bug)."""
    if isinstance(err, OutputError):
        return err
    cause: BaseException | None = err
    while cause is not None:  # a writer's own OSError may wrap the system's (as its cause)
        code = getattr(cause, "errno", None)
        if isinstance(cause, OSError) and code in _WRITE_ERRNOS:
            return OutputError(f"could not write {target}: {os.strerror(code)}")
        cause = cause.__cause__ or cause.__context__
    return err


def replace_file(source: Path, target: Path) -> None:
    """Rename ``source`` over ``target`` atomically (both in one folder)."""
    os.replace(source, target)


@contextlib.contextmanager
def atomic_path(target: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on normal exit it replaces ``target``.

    The temporary file lives in the same folder (so ``os.replace`` is atomic) and is removed
    if the body raises, leaving any earlier ``target`` untouched. The folder is created if
    missing. A full disk, a name too long or a read-only file system is an
    :class:`~agpipe.errors.OutputError` naming ``target`` (:func:`write_error`).
    """
    tmp = staging_path(target, "tmp")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, target)
    except OSError as err:
        failure = write_error(err, target)
        if failure is err:
            raise
        raise failure from err
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def exclusive_lock(lock: Path, busy: Exception) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the file ``lock`` for the body (its
    folder is created if missing); raise ``busy`` at once when another process holds it. The
    kernel releases the lock when its process dies, so a crashed run never leaves it held."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with lock.open("a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise busy from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


FOLDER_LOCK = Path(".agpipe") / "lock"
"""The lock file of an output folder, relative to it (held by plan, plan-batch and ingest)."""


@contextlib.contextmanager
def folder_lock(folder: Path, option: str = "--out") -> Iterator[None]:
    """Own the output folder ``folder`` for the body: one writer at a time. ``plan``,
    ``plan-batch`` and ``ingest`` all take this lock, so two of them never interleave their files
    or overwrite each other's index. A second writer is refused at once with an
    :class:`~agpipe.errors.OutputError` naming the folder and the lock file (exit 2), rather
    than left waiting on a batch that may take hours."""
    lock = folder / FOLDER_LOCK
    busy = OutputError(
        f"{option} {folder}: another agpipe process is writing this folder (it holds {lock}); "
        "wait for it to finish, or choose another folder"
    )
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        lock.touch()
    except OSError as err:
        raise OutputError(f"{option} {folder}: cannot create {lock} ({_describe(err)})") from err
    with exclusive_lock(lock, busy):
        yield


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def publish_dir(staged: Path, final: Path) -> None:
    """Move the folder ``staged`` to ``final``, replacing what was there.

    The old ``final`` is first renamed aside, so at every moment ``final`` is either the old or
    the new content, and it is put back if the second rename fails.
    """
    old = staging_path(final, "old")
    moved = False
    if final.exists() or final.is_symlink():
        os.replace(final, old)
        moved = True
    try:
        os.replace(staged, final)
    except OSError:
        if moved:
            os.replace(old, final)
        raise
    if moved:
        _remove(old)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def clean_stale_staging(folder: Path) -> list[Path]:
    """Remove the staging files and folders in ``folder`` left by runs that died (their
    writer's process id no longer exists); returns what was removed. Those of live processes,
    and everything that is not a staging name, are left alone."""
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = _STAGING.match(entry.name)
        if match is None or _alive(int(match["pid"])):
            continue
        _remove(entry)
        removed.append(entry)
    return removed


def _describe(err: OSError) -> str:
    return err.strerror or str(err)


def _stat_problem(path: Path) -> str:
    """Why ``path`` cannot be looked at ("" when it exists or simply does not): a name too long,
    a symlink loop, a component that is a file, no permission."""
    try:
        os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # the caller names the file in the way
        return ""
    except OSError as err:
        return _describe(err)
    return ""


def ensure_output_dir(path: Path, option: str = "--out", *, create: bool = False) -> Path:
    """Prove, before any work starts, that the output folder ``path`` can take files: it is a
    folder, or can be created as one, on a writable, real file system. Raises
    :class:`~agpipe.errors.OutputError` naming ``option`` and the path when it is empty, an
    existing file, lies under /proc, /sys or /dev, has a name too long or a symlink loop, or is
    not writable (a read-only mount, an immutable folder, no permission). Nothing is left
    behind unless ``create`` (then the folder is made, and stale staging folders of dead runs
    removed)."""
    return _ensure_dir(path, f"{option} {path}", create=create)


def ensure_output_file(path: Path, option: str = "--out") -> Path:
    """As :func:`ensure_output_dir` for a file to write at ``path`` (its folder must take a
    file; ``path`` must not be an existing folder)."""
    where = f"{option} {path}"
    if not str(path).strip():
        raise OutputError(f"{option}: an empty path is not an output")
    problem = _stat_problem(path)
    if problem:
        raise OutputError(f"{where}: {problem}")
    if path.is_dir():
        raise OutputError(f"{where}: is an existing folder, not a file")
    _ensure_dir(path.parent, where, create=False, named=False)
    return path


def _ensure_dir(path: Path, where: str, *, create: bool, named: bool = True) -> Path:
    """The checks of :func:`ensure_output_dir`; ``where`` names the option and the path the
    user gave, which is ``path`` itself when ``named``, a file in it otherwise."""
    if not str(path).strip():
        raise OutputError(f"{where.split()[0]}: an empty path is not an output")
    resolved = path.absolute()
    with contextlib.suppress(OSError, RuntimeError):
        resolved = path.resolve()
    if any(resolved == root or root in resolved.parents for root in _VIRTUAL_ROOTS):
        raise OutputError(f"{where}: is inside a kernel file system; choose a folder on disk")
    problem = _stat_problem(path)
    if problem:
        raise OutputError(f"{where}: {problem}")
    if path.exists() and not path.is_dir():
        what = "is an existing file" if named else f"{path} is a file"
        raise OutputError(f"{where}: {what}, not a folder")
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{where}: {existing} is a file, not a folder")
    if create:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"{where}: cannot create the folder ({_describe(err)})") from err
        existing = path
    probe = existing / f".agpipe-write-test-{_token()}"
    try:
        probe.write_bytes(b"")
    except OSError as err:
        what = "create the folder" if existing != path else "write into the folder"
        if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise OutputError(
                f"{where}: cannot {what}, {existing} is not writable ({_describe(err)})"
            ) from err
        raise OutputError(f"{where}: cannot {what} ({_describe(err)})") from err
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    if existing == path:
        clean_stale_staging(path)
    return path


def save_traceback(err: BaseException, argv: Sequence[str]) -> Path | None:
    """Write the traceback of ``err`` (a bug) to a new file in the temporary folder; its path,
    or ``None`` when even that folder takes no file."""
    from agpipe import __version__

    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    text = "".join(
        [
            f"agpipe {__version__}, python {sys.version.split()[0]}\n",
            f"command: agpipe {' '.join(argv)}\n\n",
            *traceback.format_exception(err),
        ]
    )
    try:
        fd, name = tempfile.mkstemp(prefix=f"agpipe-crash-{stamp}-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError:
        return None
    return Path(name)
