"""Cold and warm start of the planner: numba compile time per kernel, the first `agpipe plan`
with an empty cache and the second, and a cold `agpipe plan-batch` of the 9 sample scenarios
(issue 21 item 2).

    .venv/bin/python benchmarks/bench_compile.py [--out FILE.json]

Every measurement runs in a fresh process with ``NUMBA_CACHE_DIR`` pointing at a new empty
folder (named in the output), so nothing compiled earlier is reused:

* per kernel: the seconds numba spends compiling each cached kernel the default planner runs
  (numba's own ``numba:compile`` events, inclusive of what it inlines), in a process that runs
  agpipe's warm-up plan;
* ``agpipe plan`` on ``sample_data/dem.tif``: wall time of the first run (cold: compiles) and of
  the second (warm: loads the cache), with the "planned in" each prints;
* ``agpipe plan-batch sample_data/scenarios.csv --workers 2``: cold (it compiles once before
  starting its workers) and warm.

The load average is printed beside each row: the machine is shared, and compile time is CPU
time.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
AGPIPE = str(Path(sys.executable).with_name("agpipe"))
PLAN = [
    "plan", "--dem", str(REPO / "sample_data" / "dem.tif"), "--start", "396032.5,3796697.5",
    "--goal", "396202.5,3796797.5", "--robot", str(REPO / "sample_data" / "robots" / "paper.toml"),
]  # fmt: skip

PER_KERNEL = r"""
import json, sys, time
from numba.core import event
from agpipe import warmup
names = {id(d): n for n, d in warmup._kernels()}
spans, stack = {}, {}
class L(event.Listener):
    def on_start(self, ev):
        stack[id(ev)] = time.perf_counter()
    def on_end(self, ev):
        d = ev.data["dispatcher"]
        t = time.perf_counter() - stack.pop(id(ev), time.perf_counter())
        if id(d) in names:
            spans[names[id(d)]] = spans.get(names[id(d)], 0.0) + t
event.register("numba:compile", L())
c0 = time.process_time()
warmup.ensure_compiled(["hybrid-energy"])
print(json.dumps({"kernels": spans, "cpu_s": time.process_time() - c0}))
"""


def run(cmd: list[str], cache: Path) -> tuple[float, str, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - t0, done.stdout, done.stderr


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="agpipe-compile-") as tmp:
        work = Path(tmp)
        load = os.getloadavg()[0]
        _, stdout, _ = run([sys.executable, "-c", PER_KERNEL], work / "cache_kernels")
        per = json.loads(stdout.strip().splitlines()[-1])
        result["per_kernel_s"] = per["kernels"]
        result["warm_up_cpu_s"] = per["cpu_s"]
        print(f"compile per kernel (load {load:.1f}), warm-up CPU {per['cpu_s']:.1f} s:")
        for name, secs in sorted(per["kernels"].items(), key=lambda kv: -kv[1]):
            print(f"  {secs:7.2f} s  {name}")
        cache = work / "cache_plan"
        for label in ("cold", "warm"):
            load = os.getloadavg()[0]
            wall, stdout, stderr = run([AGPIPE, *PLAN, "--out", str(work / label)], cache)
            planned = re.search(r"planned in ([0-9.]+) s", stdout)
            result[f"plan_{label}_wall_s"] = wall
            result[f"plan_{label}_planned_in_s"] = float(planned.group(1)) if planned else None
            said = "compile line" if "compiling" in stderr else "no compile line"
            print(
                f"agpipe plan, {label}: {wall:.1f} s wall, planned in "
                f"{result[f'plan_{label}_planned_in_s']} s, {said} (load {load:.1f}; cache {cache})"
            )
        cache = work / "cache_batch"
        for label in ("cold", "warm"):
            load = os.getloadavg()[0]
            cmd = [
                AGPIPE, "plan-batch", str(REPO / "sample_data" / "scenarios.csv"),
                "--out", str(work / f"batch_{label}"), "--workers", "2",
            ]  # fmt: skip
            wall, _, stderr = run(cmd, cache)
            result[f"batch_{label}_wall_s"] = wall
            said = "compile line" if "compiling" in stderr else "no compile line"
            print(f"agpipe plan-batch of 9 on 2 workers, {label}: {wall:.1f} s wall, {said} "
                  f"(load {load:.1f}; cache {cache})")  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
