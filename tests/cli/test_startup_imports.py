"""What ``agpipe plan`` and the batch's own process import (start-up, issue 12 item 3).

Each check runs a fresh interpreter and reads its ``sys.modules``: a module imported there is
start-up time every user pays, whether or not the command needs it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.cli.test_plan_cli import X0, Y0, write_plateau_tif

# Libraries `agpipe plan` never needs: other commands' readers and viewers, and pandas,
# which pyarrow would import on its first conversion of Python lists.
NOT_FOR_PLAN = (
    "dask",
    "distributed",
    "matplotlib",
    "mcap",
    "pandas",
    "pyulog",
    "rerun",
    "rich",
    "rosbags",
    "scipy.ndimage",  # only for DEMs with nodata holes (nearest-cell fill)
)


def loaded_after(code: str, names: tuple[str, ...]) -> tuple[list[str], str]:
    """Run ``code`` in a fresh interpreter; which of ``names`` it imported, and its stderr."""
    probe = f"\nimport json, sys\nprint(json.dumps([m for m in {names!r} if m in sys.modules]))\n"
    out = subprocess.run(
        [sys.executable, "-c", code + probe], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_plan_imports_only_what_a_plan_uses(tmp_path: Path) -> None:
    dem = write_plateau_tif(tmp_path / "dem.tif", nodata_corner=False)  # no hole: no ndimage
    out = tmp_path / "out"
    code = (
        "from agpipe.cli.main import main\n"
        f"status = main(['plan', '--dem', {str(dem)!r}, '--out', {str(out)!r},\n"
        f"    '--start', '{X0 + 55},{Y0 - 55}', '--goal', '{X0 + 550},{Y0 - 500}'])\n"
        "assert status == 0, status\n"
    )
    loaded, stderr = loaded_after(code, (*NOT_FOR_PLAN, "numba"))
    assert (out / "summary.parquet").exists(), stderr
    # The plan searched, so its kernels (numba) were loaded; nothing else on the list was.
    assert loaded == ["numba"], stderr


def test_cli_and_batch_process_do_not_import_numba() -> None:
    # The kernels are imported by their first search (agpipe.lazy): the CLI's start-up, a
    # command's module and a batch's own process (which only hands scenarios to workers) do
    # not pay for numba or the planning kernels.
    code = "import agpipe.cli.main, agpipe.cli.plan, agpipe.batch.loop, agpipe.scenario\n"
    kernels = (
        "numba",
        "agpipe.planning.search.layered",
        "agpipe.planning.search.edges",
        "agpipe.planning.search.fields",
        "agpipe.planning.window",
    )
    loaded, _ = loaded_after(code, (*NOT_FOR_PLAN, *kernels))
    assert loaded == []
