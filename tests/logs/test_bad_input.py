"""Bad input: truncated files, logs that are not logs, logs without the profile's topics,
broken time stamps, and failures that must not leave anything half-written."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from ruamel.yaml import YAML

import agpipe.logs.ingest as ingest_module
from agpipe.errors import LogError
from agpipe.logs import ingest_log, ingest_paths, profile_from_dict, read_run, read_runs
from agpipe.logs.formats import LogFormat, LogPath, discover_logs
from tests.logs.conftest import write_run
from tests.logs.synthetic import Truth, ground_truth, make_msg, ros2_store


@pytest.fixture(scope="module")
def long_truth() -> Truth:
    """30 s: about 2.5 MB of messages, so that every format holds several chunks."""
    return ground_truth(seconds=30.0)


def _truncate(src: Path, dst: Path, fraction: float) -> Path:
    """A copy of ``src`` (file or ROS2 bag folder) whose (storage) file is cut at ``fraction``."""
    if src.is_dir():
        shutil.copytree(src, dst)
        data = next(p for p in dst.iterdir() if p.suffix in (".db3", ".mcap"))
    else:
        shutil.copyfile(src, dst)
        data = dst
    raw = data.read_bytes()
    data.write_bytes(raw[: int(len(raw) * fraction)])
    return dst


def _ingest_one(path: Path, out: Path) -> tuple[ingest_module.RunRecord, dict[str, pd.DataFrame]]:
    fmt = {".bag": LogFormat.ROS1, ".mcap": LogFormat.MCAP}.get(path.suffix)
    if fmt is None:
        fmt = LogFormat.ROS2_MCAP if any(path.glob("*.mcap")) else LogFormat.ROS2_SQLITE3
    run = ingest_log(LogPath(path, fmt), out)
    return run, read_run(out, run.run_id)


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "ros2-mcap", "ros2-sqlite3"])
def test_truncated_log_yields_the_readable_part(
    tmp_path: Path, long_truth: Truth, fmt: str
) -> None:
    full_path = write_run(tmp_path, fmt, long_truth, chunk_bytes=256 * 1024)
    _, full = _ingest_one(full_path, tmp_path / "full")
    cut = _truncate(full_path, tmp_path / f"cut_{full_path.name}", 0.6)
    run, part = _ingest_one(cut, tmp_path / "out")
    total = sum(len(t) for t in full.values())
    got = sum(len(t) for t in part.values())
    assert 0.2 * total < got < 0.8 * total
    for stream in ("battery", "pose", "imu", "gnss"):
        n = len(part[stream])
        assert 0 < n < len(full[stream])
        pd.testing.assert_frame_equal(part[stream], full[stream].iloc[:n], obj=stream)
    [warning] = [w for w in run.warnings if "scanned it instead" in w]
    recovered = int(re.search(r"recovered (\d+) messages", warning).group(1))  # type: ignore[union-attr]
    assert recovered >= got - len(part["mode"])
    if fmt.startswith("ros2"):  # metadata.yaml says exactly how many were written
        lost = int(re.search(r"lost (\d+) of the (\d+)", warning).group(1))  # type: ignore[union-attr]
        assert lost + recovered == len(long_truth.battery_t) + len(long_truth.pose_t) + len(
            long_truth.imu_t
        ) + len(long_truth.fix_t) + len(long_truth.modes)
    elif fmt == "ros1":
        assert re.search(r"from \d+ of \d+ chunks, lost about \d+ messages", warning)
    else:
        assert re.search(r"lost at least about \d+ messages in the cut record", warning)


def test_ros1_bag_without_its_index_loses_nothing(tmp_path: Path, long_truth: Truth) -> None:
    full_path = write_run(tmp_path, "ros1", long_truth, chunk_bytes=256 * 1024)
    raw = full_path.read_bytes()
    cut = tmp_path / "noindex.bag"
    # cut inside the index that follows the last chunk
    cut.write_bytes(raw[: len(raw) - 40])
    run, _ = _ingest_one(cut, tmp_path / "out")
    assert run.counts["imu"] == long_truth.imu_t.size
    assert any("after all" in w and "chunks" in w for w in run.warnings)


def test_garbage_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"this is not a bag")
    with pytest.raises(LogError, match=r"broken\.bag: not a ROS1 bag"):
        ingest_paths([bad], tmp_path / "out").raise_for_failures()
    with pytest.raises(LogError, match=r"broken\.bag: not a ROS1 bag"):
        discover_logs([bad])
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match=r"empty\.mcap: the file is empty"):
        discover_logs([empty])


def test_unknown_format_and_empty_folder(tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    with pytest.raises(LogError, match=r"notes\.txt: unknown log format '\.txt'"):
        discover_logs([notes])
    folder = tmp_path / "nothing"
    folder.mkdir()
    (folder / "readme.md").write_text("no logs here")
    with pytest.raises(LogError, match=r"nothing: no robot logs found in this folder"):
        ingest_paths([folder], tmp_path / "out")
    with pytest.raises(LogError, match=r"missing: no such file or folder"):
        ingest_paths([tmp_path / "missing"], tmp_path / "out")


def test_bad_file_in_a_folder_does_not_stop_the_others(tmp_path: Path, truth: Truth) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    write_run(logs, "ros1", truth)
    (logs / "half_copied.bag").write_bytes(b"")
    result = ingest_paths([logs], tmp_path / "out")
    assert [r.run_id for r in result.runs] == ["run"]
    [failure] = result.failures
    assert "half_copied.bag" in failure.reason
    with pytest.raises(LogError, match=r"1 of 2 logs failed: .*half_copied\.bag"):
        result.raise_for_failures()


def _ros2_bag(path: Path, topics: dict[str, tuple[str, list[object]]]) -> Path:
    store = ros2_store()
    with Ros2Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        for topic, (msgtype, messages) in topics.items():
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for i, msg in enumerate(messages):
                data = msg if isinstance(msg, bytes) else store.serialize_cdr(msg, msgtype)
                writer.write(conn, 1_700_000_000_000_000_000 + i * 10_000_000, data)
    return path


def test_bag_without_profile_topics_names_file_and_topics(tmp_path: Path) -> None:
    store = ros2_store()
    chatter = [make_msg(store, "std_msgs/msg/String", data="hi")]
    temps = [make_msg(store, "sensor_msgs/msg/Temperature", temperature=20.0)]
    bag = _ros2_bag(
        tmp_path / "chatter",
        {
            "/chatter": ("std_msgs/msg/String", chatter),
            "/temp": ("sensor_msgs/msg/Temperature", temps),
        },
    )
    with pytest.raises(LogError) as caught:
        ingest_log(LogPath(bag, LogFormat.ROS2_SQLITE3), tmp_path / "out")
    message = str(caught.value)
    assert str(bag) in message and "none of the topics of profile ros" in message
    assert "/chatter (std_msgs/msg/String)" in message and "sensor_msgs/msg/BatteryState" in message
    assert not (tmp_path / "out").exists()


def test_undecodable_messages_are_dropped_and_counted(tmp_path: Path) -> None:
    store = ros2_store()
    good = make_msg(store, "sensor_msgs/msg/NavSatFix", latitude=47.0, longitude=8.0)
    bag = _ros2_bag(
        tmp_path / "bad_fix",
        {
            "/fix": ("sensor_msgs/msg/NavSatFix", [good, b"\x00\x01", good]),
            "/tf_like": (
                "geometry_msgs/msg/PointStamped",
                [make_msg(store, "geometry_msgs/msg/PointStamped")],
            ),
        },
    )
    run = ingest_log(LogPath(bag, LogFormat.ROS2_SQLITE3), tmp_path / "out")
    assert run.counts["gnss"] == 2
    assert "/fix: 1 messages could not be deserialised; dropped" in run.warnings
    assert any(
        "topics not used by profile ros: /tf_like (geometry_msgs/msg/PointStamped)" in n
        for n in run.notes
    )


def test_out_of_order_and_duplicate_stamps(tmp_path: Path, truth: Truth) -> None:
    def stamp(topic: str, i: int, t: int) -> int:
        if topic == "/imu/data" and i in (10, 11):  # swapped
            return int(truth.imu_t[21 - i])
        if topic == "/fix" and i == 5:  # repeats sample 4
            return int(truth.fix_t[4])
        return t

    log = write_run(tmp_path, "ros2-sqlite3", truth, stamp=stamp)
    run, tables = _ingest_one(log, tmp_path / "out")
    imu, gnss = tables["imu"], tables["gnss"]
    assert np.all(np.diff(imu["t_ns"]) > 0) and np.all(np.diff(gnss["t_ns"]) > 0)
    np.testing.assert_array_equal(imu["t_ns"], truth.imu_t)
    assert len(gnss) == truth.fix_t.size - 1
    assert "imu (/imu/data): 1 samples out of time order; sorted" in run.warnings
    assert "gnss (/fix): 1 samples with a duplicate time stamp dropped" in run.warnings


def test_missing_stamps_are_dropped_or_replaced(tmp_path: Path, truth: Truth) -> None:
    log = write_run(tmp_path, "ros1", truth, stamp=lambda topic, i, t: 0 if i < 3 else t)
    header_only = profile_from_dict({"time": "header"}, "header.toml")
    run = ingest_log(LogPath(log, LogFormat.ROS1), tmp_path / "strict", header_only)
    assert run.counts["battery"] == truth.battery_t.size - 3
    assert "battery (/battery): 3 samples without a time stamp dropped" in run.warnings
    run = ingest_log(LogPath(log, LogFormat.ROS1), tmp_path / "auto")
    assert run.counts["battery"] == truth.battery_t.size
    assert run.time_sources["battery"].startswith("header stamps (log time for 3 messages")


def test_failure_leaves_nothing_half_written(
    tmp_path: Path, truth: Truth, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = LogPath(write_run(tmp_path, "ros1", truth), LogFormat.ROS1)
    out = tmp_path / "out"
    first = ingest_log(log, out)
    before = {p.name: p.read_bytes() for p in (out / first.run_id).iterdir()}
    index_before = (out / "runs.parquet").read_bytes()
    real_write = ingest_module.write_table
    calls: list[str] = []

    def failing_write(path: Path, columns: object, schema_name: str) -> object:
        calls.append(schema_name)
        if len(calls) == 3:
            raise OSError("disk full")
        return real_write(path, columns, schema_name)  # type: ignore[arg-type]

    monkeypatch.setattr(ingest_module, "write_table", failing_write)
    with pytest.raises(OSError, match="disk full"):
        ingest_log(log, out)
    assert sorted(p.name for p in out.iterdir()) == [first.run_id, "runs.parquet"]
    assert {p.name: p.read_bytes() for p in (out / first.run_id).iterdir()} == before
    assert (out / "runs.parquet").read_bytes() == index_before


def test_run_ids_are_safe_stable_and_unique(tmp_path: Path, truth: Truth) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    first = write_run(a, "ros1", truth)
    odd = first.rename(a / "field test (1).bag")
    second = write_run(b, "mcap", truth, percent=True)
    twin = second.rename(b / "field test (1).mcap")
    out = tmp_path / "out"
    ids = [r.run_id for r in ingest_paths([odd, twin], out).runs]
    assert ids[0] == "field_test_1" and ids[1].startswith("field_test_1-") and len(set(ids)) == 2
    again = [r.run_id for r in ingest_paths([twin, odd], out).runs]
    assert again == ids[::-1]
    assert sorted(read_runs(out)["run_id"]) == sorted(ids)


def test_ros2_metadata_is_checked(tmp_path: Path, truth: Truth) -> None:
    bag = write_run(tmp_path, "ros2-sqlite3", truth)
    meta = bag / "metadata.yaml"
    yaml = YAML(typ="safe")
    data = yaml.load(meta.read_text())
    data["rosbag2_bagfile_information"]["storage_identifier"] = "fancydb"
    with meta.open("w") as fh:
        yaml.dump(data, fh)
    with pytest.raises(LogError, match=r"ROS2 storage 'fancydb' is not supported"):
        discover_logs([bag])


def test_non_ros2_mcap_is_refused_with_its_profile(tmp_path: Path) -> None:
    path = tmp_path / "viz.mcap"
    with path.open("wb") as fh:
        writer = McapWriter(fh)
        writer.start(profile="", library="json-tool")
        schema = writer.register_schema("Point", "jsonschema", b"{}")
        channel = writer.register_channel("/points", "json", schema)
        writer.add_message(channel, log_time=1, data=b'{"x": 1}', publish_time=1)
        writer.finish()
    with pytest.raises(LogError, match=r"viz\.mcap: an MCAP file of profile ''; only ROS 2 MCAP"):
        ingest_log(LogPath(path, LogFormat.MCAP), tmp_path / "out")
