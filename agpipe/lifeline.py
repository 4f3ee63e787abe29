"""Tie worker processes to the life of the process that started them (Linux).

A batch killed with SIGKILL cannot tell its workers to stop: the process pool's workers would
wait on their queue forever and the fork server keep listening, each holding a GiB. With
``prctl(PR_SET_PDEATHSIG, SIGKILL)`` the kernel kills a process as soon as its parent dies, so the
chain parent -> fork server -> workers goes down with the parent, whatever killed it.

The fork server is started by :mod:`multiprocessing` and runs only the modules it preloads, so
importing this module is what arms it there: the import arms the process when the environment
variable :data:`PARENT_ENV` names its parent's pid (set by :func:`mark_parent` just before the
pool starts), and never in any other process. Workers call :func:`die_with_parent` first thing.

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
from pathlib import Path

__all__ = ["PARENT_ENV", "clean_stale_mp_folders", "die_with_parent", "mark_parent"]

PARENT_ENV = "AGPIPE_POOL_PARENT"
_PR_SET_PDEATHSIG = 1
_STALE_AFTER_S = 60.0  # a folder this old with no live socket belongs to a dead process


def die_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; False where unsupported.
    If the parent is already gone (re-parented to init), exit at once."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() == 1:
        os._exit(1)
    return True


def mark_parent() -> None:
    """Let the fork server about to be started know which pid it must not outlive."""
    os.environ[PARENT_ENV] = str(os.getpid())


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


if os.environ.get(PARENT_ENV) == str(os.getppid()):
    die_with_parent()
