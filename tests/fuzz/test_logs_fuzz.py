"""Damaged logs of every format (cut at any offset, bytes flipped anywhere) end in a result or
in an error of agpipe's tree that names the file, never in another exception.

Bounded for ``make test``; ``AGPIPE_FUZZ_EXAMPLES=10000`` runs the long version (docs/ingest.md).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agpipe.errors import AgpipeError
from agpipe.logs import discover_logs, ingest_log, read_runs
from tests.logs.conftest import write_run
from tests.logs.mavlink_logs import write_tlog
from tests.logs.synthetic import ground_truth

EXAMPLES = int(os.environ.get("AGPIPE_FUZZ_EXAMPLES", "5"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=EXAMPLES <= 50,  # make test: the same examples every run
)
SHARED_LOGS = Path(__file__).resolve().parents[2].parent / "shared/data/logs"
SHARED_ULOG = SHARED_LOGS / "px4_quad_flight_9s.ulg"
SHARED_DATAFLASH = SHARED_LOGS / "arducopter_4s_flight_243s.bin"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 1 s synthetic run in each bag format, a 10 s MAVLink tlog, and the smallest real ULog
    and the real ArduCopter DataFlash log when present."""
    folder = tmp_path_factory.mktemp("fuzz-logs")
    truth = ground_truth(seconds=1.0)
    made = {f: write_run(folder, f, truth) for f in ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")}
    write_tlog(folder / "flight.tlog", seconds=10.0)
    made["tlog"] = folder / "flight.tlog"
    if SHARED_ULOG.exists():
        made["ulog"] = SHARED_ULOG
    if SHARED_DATAFLASH.exists():
        made["dataflash"] = SHARED_DATAFLASH
    return made


def _storage(log: Path) -> Path:
    if log.is_dir():
        return next(p for p in log.iterdir() if p.suffix in (".db3", ".mcap"))
    return log


def _damaged_copy(src: Path, work: Path, damage: object) -> Path:
    dst = work / src.name
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copyfile(src, dst)
    data = _storage(dst)
    raw = bytearray(data.read_bytes())
    if isinstance(damage, float):
        raw = raw[: int(len(raw) * damage)]
    else:
        assert isinstance(damage, list)
        for where, value in damage:
            raw[int(where * (len(raw) - 1))] = value
    data.write_bytes(bytes(raw))
    return dst


def _ingest_damaged(src: Path, damage: object) -> None:
    with tempfile.TemporaryDirectory(prefix="agpipe-fuzz-") as tmp:
        work = Path(tmp)
        log = _damaged_copy(src, work, damage)
        out = work / "out"
        try:
            for found in discover_logs([log]).logs:
                record = ingest_log(found, out)
                # What was read is written, indexed, and says what it lost.
                assert record.run_id in set(read_runs(out)["run_id"])
        except AgpipeError as err:
            assert str(log) in str(err) or log.name in str(err), err


CUTS = st.floats(min_value=0.0, max_value=0.999, allow_nan=False)
FLIPS = st.lists(
    st.tuples(st.floats(0.0, 1.0, allow_nan=False), st.integers(0, 255)), min_size=1, max_size=8
)
FORMATS = ["ros1", "ros2-sqlite3", "ros2-mcap", "mcap", "ulog", "dataflash", "tlog"]


@pytest.mark.parametrize("fmt", FORMATS)
@FUZZ
@given(cut=CUTS)
def test_cut_logs_never_escape_the_error_tree(logs: dict[str, Path], fmt: str, cut: float) -> None:
    if fmt not in logs:
        pytest.skip(f"../shared/data/logs is absent: no real {fmt} log to damage")
    _ingest_damaged(logs[fmt], cut)


@pytest.mark.parametrize("fmt", FORMATS)
@FUZZ
@given(flips=FLIPS)
def test_flipped_bytes_never_escape_the_error_tree(
    logs: dict[str, Path], fmt: str, flips: list[tuple[float, int]]
) -> None:
    if fmt not in logs:
        pytest.skip(f"../shared/data/logs is absent: no real {fmt} log to damage")
    _ingest_damaged(logs[fmt], flips)
