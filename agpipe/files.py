"""Atomic file replacement, shared by every writer of agpipe.

A file is written under a temporary name in the target's folder and renamed over the target
only once it is complete, so a crash or an exception never leaves a half-written file and
never damages the previous one. Files get the usual permissions (umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path"]


@contextlib.contextmanager
def atomic_path(target: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on normal exit it replaces ``target``.

    The temporary file lives in the same folder (so ``os.replace`` is atomic) and is removed
    if the body raises, leaving any earlier ``target`` untouched. The folder is created if
    missing.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
