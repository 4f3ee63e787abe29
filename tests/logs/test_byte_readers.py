"""ROS1 and ROS2 (CDR) messages read from their bytes (agpipe.logs.byte_readers) give what
rosbags' deserialiser and the getter give, and fail where it fails; ingest is unchanged by it."""

from __future__ import annotations

import operator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agpipe.logs import byte_readers
from agpipe.logs.byte_readers import compile_byte_reader, same_row
from agpipe.logs.extract import CompiledRequest
from agpipe.logs.parallel import ingest_paths
from agpipe.logs.topics import TopicRequest

# Every kind of field a ROS1 definition has, around and between the fields a getter reads.
KITCHEN = """
std_msgs/Header header
bool flag
byte b
char c
int8 i8
uint8 u8
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64
string name
float64[3] fixed
int16[2] fixed_ints
string[2] fixed_names
geometry_msgs/Point[2] fixed_points
float32[] seq
uint8[] blob
string[] names
geometry_msgs/Point[] points
geometry_msgs/Pose pose
float64 last
"""
MSGTYPE = "agpipe_test/msg/Kitchen"
PATHS = (
    "header.stamp.sec",
    "header.stamp.nanosec",
    "header.frame_id",
    "flag",
    "b",
    "c",
    "i8",
    "u8",
    "i16",
    "u16",
    "i32",
    "u32",
    "i64",
    "u64",
    "f32",
    "f64",
    "name",
    "fixed",
    "fixed_ints",
    "seq",
    "blob",
    "pose.orientation.w",
    "last",
)


@pytest.fixture(scope="module", params=["ros1", "cdr"])
def store(request: pytest.FixtureRequest) -> Typestore:
    ts = get_typestore(Stores.ROS1_NOETIC if request.param == "ros1" else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(KITCHEN, MSGTYPE))
    return ts


def is_cdr(ts: Typestore) -> bool:
    return "seq" not in dict(ts.fielddefs["std_msgs/msg/Header"][1])


def serialize(ts: Typestore, msg: Any) -> bytes:
    return bytes(ts.serialize_cdr(msg, MSGTYPE) if is_cdr(ts) else ts.serialize_ros1(msg, MSGTYPE))


def compile_for(compiled: CompiledRequest, ts: Typestore) -> Any:
    return compile_byte_reader(compiled, ts, cdr=is_cdr(ts))


def kitchen(ts: Typestore, rng: np.random.Generator, n_seq: int) -> Any:
    t = ts.types
    point = t["geometry_msgs/msg/Point"]
    stamp = t["builtin_interfaces/msg/Time"](
        sec=int(rng.integers(2**31)), nanosec=int(rng.integers(10**9))
    )
    frame = "base_link" if n_seq % 2 else "ünï"
    if is_cdr(ts):
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    else:
        header = t["std_msgs/msg/Header"](seq=int(rng.integers(2**32)), stamp=stamp, frame_id=frame)
    pose = t["geometry_msgs/msg/Pose"](
        position=point(x=1.0, y=2.0, z=3.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8),
    )
    return t[MSGTYPE](
        header=header,
        flag=bool(n_seq % 2),
        b=-5,
        c=200,
        i8=int(rng.integers(-128, 128)),
        u8=int(rng.integers(256)),
        i16=int(rng.integers(-(2**15), 2**15)),
        u16=int(rng.integers(2**16)),
        i32=int(rng.integers(-(2**31), 2**31)),
        u32=int(rng.integers(2**32)),
        i64=int(rng.integers(-(2**62), 2**62)),
        u64=int(rng.integers(2**63)),
        f32=float(np.float32(rng.normal())),
        f64=float("nan") if n_seq == 3 else float(rng.normal()),
        name="x" * n_seq,
        fixed=rng.normal(size=3),
        fixed_ints=rng.integers(-100, 100, size=2).astype(np.int16),
        fixed_names=["a", "bc"],
        fixed_points=[point(x=0.5, y=0.0, z=-1.0), point(x=2.0, y=3.0, z=4.0)],
        seq=rng.normal(size=n_seq).astype(np.float32),
        blob=rng.integers(0, 256, size=2 * n_seq).astype(np.uint8),
        names=["n"] * n_seq,
        points=[point(x=float(i), y=0.0, z=0.0) for i in range(n_seq)],
        pose=pose,
        last=-1.5,
    )


def compiled_for(paths: tuple[str, ...]) -> CompiledRequest:
    request = TopicRequest("slot", "/topic", MSGTYPE, {})
    getter = operator.attrgetter(*paths)
    return CompiledRequest(request, getter, (), (), None, {}, paths)  # type: ignore[arg-type]


def full_row(ts: Typestore, compiled: CompiledRequest, raw: bytes) -> tuple[Any, ...]:
    deserialize = ts.deserialize_cdr if is_cdr(ts) else ts.deserialize_ros1
    row = compiled.getter(deserialize(raw, MSGTYPE))
    return row if isinstance(row, tuple) else (row,)


@pytest.mark.parametrize("n_seq", [0, 1, 3, 7])
def test_reads_what_rosbags_deserialises(store: Typestore, n_seq: int) -> None:
    rng = np.random.default_rng(n_seq)
    raw = serialize(store, kitchen(store, rng, n_seq))
    for paths in (PATHS, PATHS[::-1], ("last",), ("fixed", "header.frame_id"), ("i16", "f64")):
        compiled = compiled_for(paths)
        read = compile_for(compiled, store)
        assert read is not None
        ours, theirs = read(raw), full_row(store, compiled, raw)
        assert same_row(ours, theirs), (paths, ours, theirs)


def test_a_path_the_definition_lacks_is_left_to_rosbags(store: Typestore) -> None:
    assert compile_for(compiled_for(("no_such_field",)), store) is None
    assert compile_for(compiled_for(("points",)), store) is None  # inside a sequence


def test_fails_where_rosbags_fails(store: Typestore) -> None:
    raw = serialize(store, kitchen(store, np.random.default_rng(9), 3))
    compiled = compiled_for(PATHS)
    read = compile_for(compiled, store)
    assert read is not None

    def fails(fn: Any, data: bytes) -> bool:
        try:
            fn(data)
        except Exception:
            return True
        return False

    damaged = [raw[:cut] for cut in range(len(raw))]  # every truncation
    for pos in range(0, len(raw), 3):  # and byte flips: string/sequence lengths, UTF-8
        flipped = bytearray(raw)
        flipped[pos] ^= 0xFF
        damaged.append(bytes(flipped))
    for data in damaged:
        theirs = fails(lambda d: full_row(store, compiled, d), data)
        assert fails(read, data) == theirs, data.hex()
        if not theirs:
            assert same_row(read(data), full_row(store, compiled, data))


def test_big_endian_cdr_is_left_to_rosbags() -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(KITCHEN, MSGTYPE))
    msg = kitchen(ts, np.random.default_rng(4), 3)
    compiled = compiled_for(PATHS)
    read = compile_byte_reader(compiled, ts, cdr=True)
    assert read is not None
    big = bytes(ts.serialize_cdr(msg, MSGTYPE, little_endian=False))
    assert big[1] == 0
    assert same_row(read(big), full_row(ts, compiled, big))


def test_same_row_compares_values_not_identity() -> None:
    a = (1, 2.5, "x", np.array([1.0, np.nan]))
    assert same_row(a, (1, 2.5, "x", np.array([1.0, np.nan])))
    assert not same_row(a, (1, 2.5, "y", np.array([1.0, np.nan])))
    assert not same_row(a, (1.0, 2.5, "x", np.array([1.0, np.nan])))  # int vs float
    assert not same_row(a, (1, 2.5, "x", np.array([1.0, 2.0])))
    assert not same_row(a, (1, 2.5, "x", np.array([1.0, np.nan], dtype=np.float32)))


def _tables(out: Path) -> dict[str, Any]:
    runs = [p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")]
    assert len(runs) == 1
    return {p.name: pq.read_table(p) for p in sorted(runs[0].glob("*.parquet"))}


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_ingest_of_the_husky_bag_equals_full_deserialisation(
    husky_formats: dict[str, Path], fmt: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bag = husky_formats[fmt]
    ingest_paths([bag], tmp_path / "fast")
    monkeypatch.setattr(byte_readers, "compile_byte_reader", lambda *args, **kwargs: None)
    ingest_paths([bag], tmp_path / "full")
    fast, full = _tables(tmp_path / "fast"), _tables(tmp_path / "full")
    assert list(fast) == list(full) and fast
    for name in fast:
        assert fast[name].equals(full[name]), name
