"""Worker pools: what they refuse and how they fail."""

from __future__ import annotations

import socket

import pytest

from agpipe.batch import DaskPool, ProcessPool, SchedulerError


def test_unreachable_scheduler_is_one_error_naming_it() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # bound, never listening: nothing answers there
        address = f"tcp://127.0.0.1:{port}"
        with pytest.raises(SchedulerError, match=f"Dask scheduler at {address}"):
            DaskPool(address, timeout_s=0.5)


def test_process_pool_needs_a_worker() -> None:
    with pytest.raises(ValueError, match="workers must be >= 1"):
        ProcessPool(0)
