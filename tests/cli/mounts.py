"""Real file systems for fault tests: a small tmpfs (a full disk), a read-only one, and an
immutable folder. Each needs root with CAP_SYS_ADMIN / CAP_LINUX_IMMUTABLE (as CI runs); without
it the test is skipped with the reason."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

__all__ = ["fill", "immutable_folder", "tmpfs"]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)


@contextlib.contextmanager
def tmpfs(path: Path, *, size: str = "64k", read_only: bool = False) -> Iterator[Path]:
    """A tmpfs of ``size`` mounted at ``path`` (read-only when ``read_only``) for the body."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    path.mkdir(parents=True, exist_ok=True)
    options = f"size={size}" + (",ro" if read_only else "")
    done = _run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)])
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}): needs CAP_SYS_ADMIN")
    try:
        yield path
    finally:
        _run(["umount", "-l", str(path)])


@contextlib.contextmanager
def immutable_folder(path: Path) -> Iterator[Path]:
    """``path`` made a folder with the immutable attribute (``chattr +i``) for the body: not
    even root can create a file in it."""
    if os.geteuid() != 0 or shutil.which("chattr") is None:
        pytest.skip("chattr +i needs root and chattr(1)")
    path.mkdir(parents=True, exist_ok=True)
    done = _run(["chattr", "+i", str(path)])
    if done.returncode != 0:
        pytest.skip(f"chattr +i is refused here ({done.stderr.strip()})")
    try:
        yield path
    finally:
        _run(["chattr", "-i", str(path)])


def fill(folder: Path) -> None:
    """Fill the file system of ``folder`` up to the last byte (a full disk)."""
    block = b"\0" * 4096
    with (folder / "filler").open("wb", buffering=0) as fh:
        with contextlib.suppress(OSError):
            while True:
                fh.write(block)
        with contextlib.suppress(OSError):
            while True:
                fh.write(b"\0")
