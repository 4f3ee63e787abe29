"""Arrow columns built without pandas equal pyarrow's own conversion; `agpipe plan` never
imports pandas."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from agpipe.outputs.columns import arrow_column
from tests.cli.test_plan_cli import X0, Y0, write_plateau_tif


@pytest.mark.parametrize(
    ("values", "dtype"),
    [
        ([1, None, -3], pa.int64()),
        ([1, 2], pa.int32()),
        ([1.5, None, float("nan"), -0.0], pa.float64()),
        (np.array([0.25, np.nan, 3.0]), pa.float64()),
        (np.arange(5, dtype=np.int64), pa.int64()),
        ([True, None, False, True, True, False, True, False, True], pa.bool_()),
        (["ok", None, "", "héllo"], pa.string()),
        (np.array(["a", "bc"]), pa.string()),
        ([], pa.string()),
    ],
)
def test_column_equals_pyarrow_conversion(values: object, dtype: pa.DataType) -> None:
    ours = arrow_column(values, dtype)  # type: ignore[arg-type]
    ours.validate(full=True)
    expected = pa.array(values, type=dtype)
    assert ours.type == expected.type and ours.null_count == expected.null_count
    assert repr(ours.to_pylist()) == repr(expected.to_pylist())  # NaN-aware, -0.0 kept


def test_plan_imports_neither_pandas_nor_matplotlib(tmp_path: Path) -> None:
    dem = write_plateau_tif(tmp_path / "dem.tif")
    code = (
        "import sys\n"
        "from agpipe.cli.main import app\n"
        "try:\n"
        f"    app(['plan', '--dem', {str(dem)!r}, '--out', {str(tmp_path / 'out')!r},\n"
        f"         '--start', '{X0 + 55},{Y0 - 55}', '--goal', '{X0 + 150},{Y0 - 100}'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in ('pandas', 'matplotlib') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert (tmp_path / "out" / "summary.parquet").exists(), out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
