"""Tie worker processes to the life of the process that started them (Linux).

A batch killed with SIGKILL cannot tell its workers to stop: the process pool's workers would
wait on their queue forever and the fork server keep listening, each holding a GiB. With
``prctl(PR_SET_PDEATHSIG, SIGKILL)`` the kernel kills a process as soon as its parent dies, so the
chain parent -> fork server -> workers goes down with the parent, whatever killed it.

The fork server is started by :mod:`multiprocessing` and runs only the modules it preloads, so
importing this module is what arms it there: the import arms the process when the environment
variable :data:`PARENT_ENV` names its parent's pid, and never in any other process.
:func:`start_fork_server` starts the fork server (and multiprocessing's resource tracker) at once,
in the caller's thread, with that variable set for them alone, and:

* with ``PYTHONSAFEPATH=1``, so neither puts the working folder on ``sys.path``: a folder named
  ``agpipe`` in the working folder is never imported in place of the installed package;
* with SIGINT blocked (a blocked signal mask survives ``exec``), so a Ctrl-C to the process group
  never reaches the fork server or a worker, at any moment of their start-up: it is the batch's
  to handle (it exits 130), and a pending one is delivered to the batch when unblocked.

The import arms the fork server as its first preloaded module; should the batch have died before
that (the kernel then has no parent to watch), the fork server exits there and then. Workers are
armed in the fork server's fork hook, before any of their own code runs, so none is left
waiting on its queue when the fork server dies. Workers also call :func:`die_with_parent` first
thing (the ``spawn`` start method has no fork server).

:func:`clean_stale_mp_folders` removes the ``pymp-*`` folders that :mod:`multiprocessing` leaves in
the temporary folder when its process is killed (the fork server's socket lives there).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = ["PARENT_ENV", "clean_stale_mp_folders", "die_with_parent", "start_fork_server"]

PARENT_ENV = "AGPIPE_POOL_PARENT"
_PR_SET_PDEATHSIG = 1
_STALE_AFTER_S = 60.0  # a folder this old with no live socket belongs to a dead process


def die_with_parent(parent: int | None = None) -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; False where unsupported.
    If the parent is already gone (this process re-parented to init or a subreaper, or not the
    child of ``parent`` when given), exit at once."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    # Checked after arming: a parent that dies from here on is caught by the kernel.
    if os.getppid() == 1 or (parent is not None and os.getppid() != parent):
        os._exit(1)
    return True


@contextlib.contextmanager
def _spawn_environment() -> Iterator[None]:
    """For the processes spawned in the body: this process as the parent to die with, and no
    working folder on ``sys.path``; the environment is restored afterwards."""
    env = {PARENT_ENV: str(os.getpid()), "PYTHONSAFEPATH": "1"}
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending Ctrl-C is raised here


def start_fork_server(preload: Sequence[str]) -> None:
    """Start multiprocessing's fork server (and its resource tracker) now, preloading
    ``"agpipe.lifeline"`` and then ``preload``, under the conditions the module docstring lists.
    A fork server already running in this process is kept as it is."""
    from multiprocessing import forkserver, resource_tracker

    forkserver.set_forkserver_preload([__name__, *preload])
    with _spawn_environment():
        # The tracker first: starting it unblocks SIGINT (it blocks and unblocks it itself).
        resource_tracker.ensure_running()
        with _sigint_blocked():
            forkserver.ensure_running()


def _live_unix_sockets() -> set[str]:
    try:
        lines = Path("/proc/net/unix").read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return set()
    return {line.split()[-1] for line in lines[1:] if len(line.split()) >= 8}


def clean_stale_mp_folders(tmp: Path | None = None) -> list[Path]:
    """Remove this user's ``pymp-*`` folders in the temporary folder that no live process uses:
    older than a minute and holding no socket that is still open. Returns what was removed."""
    folder = Path(tmp or tempfile.gettempdir())
    if not Path("/proc/net/unix").exists():
        return []  # no way to tell which sockets are live
    live = _live_unix_sockets()
    removed: list[Path] = []
    now = time.time()
    for entry in folder.glob("pymp-*"):
        with contextlib.suppress(OSError):
            info = entry.lstat()
            if not entry.is_dir() or info.st_uid != os.getuid():
                continue
            if now - info.st_mtime < _STALE_AFTER_S:
                continue
            if any(str(p) in live for p in entry.iterdir()):
                continue
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _arm_forked_child(parent: int) -> None:
    die_with_parent(parent)


def _arm_fork_server() -> None:
    """In the fork server (the process whose environment names its parent): die with the batch,
    or exit now if it is already gone; arm every child it forks the same way."""
    parent = os.environ.pop(PARENT_ENV, None)  # not for the workers, nor what they start
    if parent is None:
        return
    die_with_parent(int(parent) if parent.isdigit() else None)
    me = os.getpid()
    os.register_at_fork(after_in_child=lambda: _arm_forked_child(me))


_arm_fork_server()
