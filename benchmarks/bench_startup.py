"""Where ``agpipe plan``'s start-up goes, in fresh processes (issue 12 item 3).

    .venv/bin/python benchmarks/bench_startup.py [--repeat 5] [--out FILE.json]

Measured with ``os.wait4`` (wall and CPU time of each child process), the best of ``--repeat``
warm runs (the numba cache and the OS file cache already filled by a first run):

* ``agpipe plan`` on two DEMs: bench_search.py's case (south_glacier_20m, ``--planner ground``,
  a goal the checks refuse before any search) and sample_data's DEM with the default planner (a
  plan that searches, on a DEM with nodata holes). Beside each: ``plan_time_s`` from its
  ``summary.parquet`` (the planner's own clock, which includes loading numba and the cached
  kernels when the plan searches) and the overhead beyond it (wall and CPU);
* the CPU time of importing each library a plan needs, in a fresh interpreter, less that of
  what it imports anyway (numpy for the libraries built on it, else a bare interpreter);
* the CPU time of loading numba and the first cached kernel (what a plan that searches pays
  inside ``plan_time_s``).

The load average is printed with each row: on a busy machine CPU times grow too (shared
caches), so compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "dem"
PY = sys.executable
AGPIPE = str(Path(sys.executable).with_name("agpipe"))

# Library -> (its import, what it already pays for): the CPU of the first less the second's.
IMPORTS = {
    "bare interpreter": ("pass", ""),
    "numpy": ("import numpy", "pass"),
    "typer (+ pydantic, its parameters)": ("import typer, typer._adapters", "pass"),
    "rasterio": ("import numpy, rasterio", "import numpy"),
    "pyarrow.parquet": ("import numpy, pyarrow.parquet", "import numpy"),
    "numba": ("import numpy, numba", "import numpy"),
    "scipy.ndimage (DEMs with holes only)": ("import numpy, scipy.ndimage", "import numpy"),
    "agpipe.cli.plan (all that plan imports before it runs)": ("import agpipe.cli.plan", "pass"),
}

NUMBA_LOAD = (
    "import time, numpy as np\n"
    "t0 = time.process_time()\n"
    "from agpipe.planning.search import ground\n"
    "t1 = time.process_time()\n"
    "ground.reconstruct_path(np.full(4, -1, dtype=np.int32), 0)\n"
    "t2 = time.process_time()\n"
    "print(t1 - t0, t2 - t1)\n"
)


def child(cmd: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of running ``cmd``, and its stdout."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read() if proc.stdout else ""
    _, _, usage = os.wait4(proc.pid, 0)
    return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime, out


def best(cmd: list[str], repeat: int) -> tuple[float, float, str]:
    child(cmd)  # warm: numba cache, OS file cache
    runs = [child(cmd) for _ in range(repeat)]
    return min(r[0] for r in runs), min(r[1] for r in runs), runs[-1][2]


def plan_case(name: str, args: list[str], repeat: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu, _ = best([AGPIPE, "plan", *args, "--out", tmp], repeat)
        plan_s = float(pq.read_table(Path(tmp) / "timings.parquet")["plan_time_s"][0].as_py())
    return {
        "case": name,
        "load": os.getloadavg()[0],
        "wall_s": wall,
        "cpu_s": cpu,
        "plan_time_s": plan_s,
        "overhead_wall_s": wall - plan_s,
        "overhead_cpu_s": cpu - plan_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    results: dict[str, Any] = {"plans": [], "imports": {}}
    glacier = SHARED / "south_glacier_20m.tif"
    if glacier.exists():
        import rasterio

        with rasterio.open(glacier) as ds:
            cx = (ds.bounds.left + ds.bounds.right) / 2
            cy = (ds.bounds.bottom + ds.bounds.top) / 2
        case = ["--dem", str(glacier), "--planner", "ground"]
        case += ["--start", f"{cx - 300},{cy}", "--goal", f"{cx - 200},{cy + 100}"]
        results["plans"].append(plan_case("south_glacier ground (bench_search)", case, args.repeat))
    sample = ["--dem", str(REPO / "sample_data" / "dem.tif")]
    sample += ["--start", "396042.5,3796497.5", "--goal", "396352.5,3796497.5"]
    results["plans"].append(plan_case("sample_data hybrid-energy", sample, args.repeat))
    for row in results["plans"]:
        print(
            f"{row['case']}: wall {row['wall_s']:.2f} s, CPU {row['cpu_s']:.2f} s, "
            f"plan_time_s {row['plan_time_s']:.3f}, overhead {row['overhead_wall_s']:.2f} s wall "
            f"/ {row['overhead_cpu_s']:.2f} s CPU (load {row['load']:.1f})"
        )
    cpu_of = {c: best([PY, "-c", c], args.repeat)[1] for c in ("pass", "import numpy")}
    for name, (code, base) in IMPORTS.items():
        cpu = cpu_of.get(code) or best([PY, "-c", code], args.repeat)[1]
        results["imports"][name] = cpu - cpu_of[base] if base else cpu
        print(f"import {name}: {results['imports'][name]:.3f} s CPU")
    _, _, out = best([PY, "-c", NUMBA_LOAD], args.repeat)
    imp, first = (float(x) for x in out.split())
    results["numba_kernels_import_s"] = imp
    results["numba_first_kernel_load_s"] = first
    print(f"numba + kernel modules import {imp:.3f} s CPU, first cached kernel load {first:.3f} s")
    results["load_after"] = os.getloadavg()[0]
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
