"""How ``agpipe plan --planner optimal`` grows with the DEM: time and peak RSS, 1 M to 30 M cells.

    .venv/bin/python benchmarks/bench_scale.py [--res 26,15,10,7,5,4.8] [--out FILE.json]

bigtujunga_30m.tif (643 x 1197 cells, from ../shared/data) is resampled bilinearly to each
resolution into a temporary folder; the same 8 km mission (start and goal fixed in UTM metres)
is planned on each with ``agpipe plan --planner optimal`` in a fresh process, and the child's
wall time and peak RSS (``os.wait4``) are recorded with the plan's own planning time, energy and
window (``planning/window.py``: the exact optimum inside a proven window from 2 M cells).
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

import numpy as np
import pyarrow.parquet as pq
import rasterio
from rasterio.enums import Resampling

REPO = Path(__file__).resolve().parents[1]
DEM = REPO.parent / "shared" / "data" / "dem" / "bigtujunga_30m.tif"
START = "399758.7,3797222.8"  # 8.0 km apart, both on landable ground
GOAL = "407468.7,3799352.8"


def resample(src: Path, res_m: float, out: Path) -> tuple[int, int]:
    """Write ``src`` resampled to ``res_m`` metre cells (bilinear) as a float32 GeoTIFF."""
    with rasterio.open(src) as ds:
        f = ds.res[0] / res_m
        h, w = round(ds.height * f), round(ds.width * f)
        data = ds.read(1, out_shape=(h, w), resampling=Resampling.bilinear, masked=True)
        prof = ds.profile.copy()
        prof.update(
            height=h,
            width=w,
            transform=ds.transform * ds.transform.scale(ds.width / w, ds.height / h),
            dtype="float32",
            nodata=-9999.0,
            tiled=True,
        )
        with rasterio.open(out, "w", **prof) as dst:
            dst.write(np.ma.filled(data.astype(np.float32), -9999.0), 1)
    return h, w


def run_plan(dem: Path, out: Path) -> dict[str, Any]:
    exe = str(Path(sys.executable).with_name("agpipe"))
    args = [exe, "plan", "--dem", str(dem), "--planner", "optimal", "--out", str(out)]
    args += ["--start", START, "--goal", GOAL]
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    stdout = proc.stdout.read().decode() if proc.stdout else ""
    stderr = proc.stderr.read().decode() if proc.stderr else ""
    row: dict[str, Any] = {
        "exit": os.waitstatus_to_exitcode(status),
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_gb": usage.ru_maxrss * 1024 / 1e9,
        "terminal": (stdout + stderr).strip().splitlines()[-1:],
    }
    summary = out / "summary.parquet"
    if summary.exists():
        t = pq.read_table(summary).to_pylist()[0]
        plan_s = pq.read_table(out / "timings.parquet")["plan_time_s"][0].as_py()
        row.update(plan_time_s=plan_s, energy_j=t["energy_j"], status=t["status"])
        row["expansions"] = t.get("expansions")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--res", default="26,15,10,7,5,4.8", help="cell sizes in metres")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if not DEM.exists():
        print(json.dumps({"skipped": f"{DEM} absent"}))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for res in (float(r) for r in args.res.split(",")):
            dem = Path(tmp) / f"bigtujunga_{res:g}m.tif"
            h, w = resample(DEM, res, dem)
            row = {"cell_m": res, "rows": h, "cols": w, "mcells": h * w / 1e6}
            row.update(run_plan(dem, Path(tmp) / f"out_{res:g}"))
            rows.append(row)
            print(json.dumps(row), flush=True)
            dem.unlink()
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
