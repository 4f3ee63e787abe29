"""Fixtures of the ingest tests: generated runs in every format, and the shared Husky bag in
ROS2 storage (converted with rosbags inside a temporary folder)."""

from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.convert import convert

from tests.logs.synthetic import (
    Truth,
    ground_truth,
    ros1_store,
    ros2_store,
    ros_messages,
    write_log,
)

FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")
NAMES = {"ros1": "run.bag", "ros2-sqlite3": "run_db3", "ros2-mcap": "run_mcap", "mcap": "run.mcap"}


@pytest.fixture(scope="session")
def truth() -> Truth:
    return ground_truth()


def write_run(folder: Path, fmt: str, truth: Truth, **kwargs: object) -> Path:
    """The generated run written as ``fmt`` in ``folder`` (see tests.logs.synthetic)."""
    store = ros1_store() if fmt == "ros1" else ros2_store()
    simulated = bool(kwargs.pop("simulated", False))
    chunk_bytes = int(kwargs.pop("chunk_bytes", 1 << 20))  # type: ignore[call-overload]
    messages = ros_messages(truth, store, **kwargs)  # type: ignore[arg-type]
    path = folder / NAMES[fmt]
    return write_log(path, fmt, messages, store, simulated=simulated, chunk_bytes=chunk_bytes)


@pytest.fixture(scope="session")
def synthetic_logs(tmp_path_factory: pytest.TempPathFactory, truth: Truth) -> dict[str, Path]:
    """The generated run in all four formats, marked simulated."""
    folder = tmp_path_factory.mktemp("synthetic")
    return {fmt: write_run(folder, fmt, truth, simulated=True) for fmt in FORMATS}


@pytest.fixture(scope="session")
def husky_bag(shared_data: Path) -> Path:
    return shared_data / "logs" / "husky_outdoor_drive.bag"


@pytest.fixture(scope="session")
def husky_formats(tmp_path_factory: pytest.TempPathFactory, husky_bag: Path) -> dict[str, Path]:
    """The Husky bag as ROS1 (the shared file) and converted to ROS2 sqlite3 and mcap."""
    folder = tmp_path_factory.mktemp("husky")
    out = {"ros1": husky_bag}
    for storage in ("sqlite3", "mcap"):
        dst = folder / f"husky_{storage}"
        convert([husky_bag], dst, storage, 9, None, "file", None, None, [], [], [], [])
        out[f"ros2-{storage}"] = dst
    return out
