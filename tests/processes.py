"""Running the installed ``agpipe`` console script as a user would, and checking that nothing it
started outlives it (Linux ``/proc``).

Each command starts in a session of its own (``start_new_session``), so every process it
starts, the fork server, the workers and multiprocessing's resource tracker, carries that
session id even after it has been re-parented to init: an empty session is "no process left".
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

AGPIPE = Path(sys.executable).with_name("agpipe")
DASK = Path(sys.executable).with_name("dask")

needs_console_script = pytest.mark.skipif(
    not AGPIPE.is_file() or not Path("/proc").is_dir(),
    reason=f"needs the agpipe console script beside {sys.executable} and Linux /proc",
)


@dataclass
class Command:
    """A started command: its process and the files its output goes to."""

    proc: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path

    @property
    def pid(self) -> int:
        return self.proc.pid

    def wait(self, timeout: float) -> int:
        """The exit status (a shell's: 128 + N for a signal N)."""
        code = self.proc.wait(timeout)
        return 128 - code if code < 0 else code

    def err(self) -> str:
        return self.stderr.read_text(encoding="utf-8", errors="replace")

    def out(self) -> str:
        return self.stdout.read_text(encoding="utf-8", errors="replace")


def start(
    args: Sequence[str | Path],
    logs: Path,
    *,
    cwd: Path | None = None,
    program: Path = AGPIPE,
) -> Command:
    """Start ``program args`` in a new session, its stdout and stderr in files under ``logs``."""
    logs.mkdir(parents=True, exist_ok=True)
    n = len(list(logs.glob("*.err")))
    stdout, stderr = logs / f"{n}.out", logs / f"{n}.err"
    with stdout.open("wb") as out, stderr.open("wb") as err:
        proc = subprocess.Popen(
            [str(program), *map(str, args)],
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
            cwd=cwd,
            start_new_session=True,
        )
    return Command(proc, stdout, stderr)


def run(args: Sequence[str | Path], logs: Path, *, timeout: float = 300.0, **kw: object) -> Command:
    """Run ``agpipe args`` to the end (see :func:`start`) and check it left no process."""
    cmd = start(args, logs, **kw)  # type: ignore[arg-type]
    try:
        cmd.wait(timeout)
    finally:
        assert_session_ends(cmd.pid)
    return cmd


def session_members(sid: int) -> list[int]:
    """Live (not zombie) processes of session ``sid``."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            members.append(int(entry.name))
    return members


def assert_session_ends(sid: int, within_s: float = 30.0) -> None:
    """Every process of session ``sid`` is gone within ``within_s``; else kill them and fail."""
    deadline = time.monotonic() + within_s
    while (left := session_members(sid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    if left:
        names = {p: _cmdline(p) for p in left}
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        pytest.fail(f"processes left {within_s:.0f} s after the command ended: {names}")


def kill_session(sid: int) -> None:
    """SIGKILL what is left of session ``sid`` (clean-up after a failed test)."""
    for pid in session_members(sid):
        try:
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "?"
    return raw.replace(b"\0", b" ").decode(errors="replace")[:160]


def wait_for(
    predicate: object, what: str, cmd: Command | None = None, timeout: float = 120.0
) -> None:
    """Poll ``predicate()`` every 10 ms until true; fail naming ``what`` after ``timeout`` s, or
    at once when ``cmd`` ended first."""
    deadline = time.monotonic() + timeout
    while not predicate():  # type: ignore[operator]
        if cmd is not None and cmd.proc.poll() is not None:
            pytest.fail(f"the command ended before {what}: {cmd.err()[-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} after {timeout:.0f} s")
        time.sleep(0.01)


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("error: ")]


def tree_bytes(folder: Path, patterns: Sequence[str]) -> dict[str, bytes]:
    """Relative path -> bytes of the files under ``folder`` matching ``patterns``."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for pattern in patterns
        for p in sorted(folder.glob(pattern))
        if p.is_file()
    }
