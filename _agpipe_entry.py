"""The ``agpipe`` console script's entry point: Ctrl-C is exit 130 from its first line.

A module of its own outside the ``agpipe`` package, so that importing it runs no agpipe code
(the package's ``__init__`` imports ``typing`` and ``pathlib``) and nothing beyond the standard
library's ``contextlib``, ``os``, ``signal`` and ``sys``. The package and the command line
(typer, rich and the command's module: half a second on a loaded machine) are imported inside
:func:`run`, so a Ctrl-C during those imports is the one line ``error: interrupted`` and exit
status 130, as it is once :func:`agpipe.cli.main.main` runs, instead of a traceback. After the
command returned, a Ctrl-C during the interpreter's exit (joining threads, removing temporary
folders) ends the process at once with 130, without a traceback.

What runs before this module, the interpreter's own start-up (``site`` and the ``.pth`` files of
the environment) and the console script's first lines, is out of agpipe's reach: a Ctrl-C in
those first tenths of a second (on a loaded machine; milliseconds on an idle one) ends the process
as Python decides.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from types import FrameType

__all__ = ["run"]

_INTERRUPTED = 130  # agpipe.errors.ExitStatus.INTERRUPTED, without importing it


def _exit_now(signum: int, frame: FrameType | None) -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(_INTERRUPTED)


def run() -> None:
    """Run :func:`agpipe.cli.main.main` on ``sys.argv`` and exit with its status."""
    try:
        from agpipe.cli.main import main

        status = main()
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        status = _INTERRUPTED
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _exit_now)
    sys.exit(status)
