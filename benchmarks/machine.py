"""What the shared machine gives a second process, measured beside each scaling benchmark.

A pure-Python loop runs in one process, then in two at once; the ratio of their throughputs is
2.0 on two idle cores and falls as other work takes the cores. ``bench_batch.py`` and
``bench_ingest_fleet.py`` report it beside their 1-vs-2-worker speed-ups, so a speed-up can be
read against what the machine allowed in the same minute.
"""

from __future__ import annotations

import multiprocessing
import time

__all__ = ["machine_scaling"]


def _spin(queue: multiprocessing.Queue[float]) -> None:
    s = 0
    for i in range(3_000_000):
        s += i * i % 7
    queue.put(float(s))


def machine_scaling() -> float:
    """Throughput of two processes running the same pure-Python loop at once over one alone:
    what this machine's load leaves for a second worker (2.0 on two idle cores)."""
    ctx = multiprocessing.get_context("fork")
    rates = []
    for n in (1, 2):
        queue: multiprocessing.Queue[float] = ctx.Queue()
        procs = [ctx.Process(target=_spin, args=(queue,)) for _ in range(n)]
        t0 = time.perf_counter()
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        rates.append(n / (time.perf_counter() - t0))
    return rates[1] / rates[0]
