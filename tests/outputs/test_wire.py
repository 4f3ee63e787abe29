"""The bulk message encoder (agpipe.outputs._wire, agpipe.outputs._mcap): every timeline message
decodes to what the Foxglove SDK's own message classes and ``json.dumps`` (the writer before
the bulk encoder) produce for the same sample, and JSON numbers parse back to their doubles."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rasterio.warp
from foxglove import messages as fm

from agpipe.outputs import _scene, _wire
from agpipe.outputs import foxglove as fx
from agpipe.outputs._mcap import ChunkCompression
from agpipe.outputs.timeline import plan_track
from tests.outputs.mcap_files import ProtoDecoder, read_mcap, varint, with_defaults
from tests.outputs.scenes import drive_fly_plan, hill_terrain


def test_json_numbers_parse_back_to_their_doubles() -> None:
    rng = np.random.default_rng(3)
    exponents = rng.integers(-320, 308, 20_000).astype(np.float64)
    values = rng.standard_normal(20_000) * 10.0**exponents
    special = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1.0]
    special += [9.999999999999999e22, 1e23, 123456789012345678.0, 1 - 2**-53, 2**53 + 2.0]
    values = np.concatenate([values, special, np.nextafter(np.array(special), 0.0)])
    rows = _wire.json_numbers(values)
    assert rows.shape == (len(values), _wire.NUMBER_WIDTH)
    back = np.array([float(bytes(r)) for r in rows])
    assert np.array_equal(back, values)
    assert np.array_equal(np.signbit(back), np.signbit(values))


def test_json_number_messages_read_as_json_dumps_writes() -> None:
    values = np.array([0.1, 1.0, 1e-17, 123456789.123, np.nan, np.inf, -np.inf, -0.0, 5e300, 3])
    rows = _wire.rows(len(values), _wire.json_number_layout("soc", values))
    for row, v in zip(rows, values.tolist(), strict=True):
        expected = json.dumps({"soc": v if np.isfinite(v) else None})
        assert json.loads(bytes(row)) == json.loads(expected)


@pytest.mark.parametrize("width", [1, 3, 5, 9])
def test_padded_varints_read_as_their_values(width: int) -> None:
    top = min(2 ** (7 * width), 2**63) - 1
    values = np.array([v for v in (0, 1, 127, 128, 300, top) if v <= top], np.int64)
    rows = _wire.padded_varints(values, width)
    assert rows.shape == (len(values), width)
    assert [varint(bytes(r), 0) for r in rows] == [(int(v), width) for v in values]
    with pytest.raises(ValueError, match="varints of width"):
        _wire.padded_varints([-1], width)


def _sdk_message(topic: str, i: int, sample: dict[str, Any]) -> bytes:
    """Message ``i`` of ``topic`` as the writer before the bulk encoder built it: the SDK's
    message classes, ``json.dumps`` for the JSON channels."""
    ns = sample["log_ns"][i]
    stamp = fm.Timestamp(sec=ns // 10**9, nsec=ns % 10**9)
    x, y, z = sample["points"][i]
    qx, qy, qz, qw = sample["quats"][i]
    fly = bool(sample["fly"][i])
    if topic == "/robot/pose":
        pose = fm.Pose(
            position=fm.Vector3(x=x, y=y, z=z),
            orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
        )
        return fm.PoseInFrame(timestamp=stamp, frame_id="map", pose=pose).encode()
    if topic == "/tf":
        return fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id="map",
            child_frame_id="base_link",
            translation=fm.Vector3(x=x, y=y, z=z),
            rotation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
        ).encode()
    if topic == "/location":
        r, g, b, a = _scene.FLY_RGBA if fly else _scene.DRIVE_RGBA
        return fm.LocationFix(
            timestamp=stamp,
            frame_id="base_link",
            latitude=sample["lat"][i],
            longitude=sample["lon"][i],
            altitude=z,
            color=fm.Color(r=r, g=g, b=b, a=a),
        ).encode()
    if topic == "/mode":
        return json.dumps({"mode": "fly" if fly else "drive", "fly": int(fly)}).encode()
    key = {"/soc": "soc", "/energy": "energy_j", "/power": "power_w"}[topic]
    v = float(sample[key][i])
    return json.dumps({key: v if np.isfinite(v) else None}).encode()


@pytest.mark.parametrize("compression", list(ChunkCompression))
def test_timeline_messages_decode_to_the_sdk_encoding(
    tmp_path: Path, compression: ChunkCompression
) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    assert plan.waypoints is not None
    path = fx.write_plan_mcap(
        tmp_path / "p.mcap",
        scenario_id="p",
        plan=plan,
        terrain=terrain,
        compression=compression,
    )
    track = plan_track(plan.waypoints)
    frame = _scene.MapFrame.of_grid(terrain.grid)
    x, y = frame.to_map(track.x, track.y)
    lon, lat = rasterio.warp.transform(terrain.grid.crs, "EPSG:4326", track.x, track.y)
    sample = {
        "log_ns": [fx.PLAN_EPOCH_NS + round(t * 1e9) for t in track.t_s.tolist()],
        "points": np.column_stack([x, y, track.z]).tolist(),
        "quats": _scene.yaw_quaternions(_scene.headings_rad(x, y)).tolist(),
        "fly": track.fly.tolist(),
        "lat": lat,
        "lon": lon,
        "soc": track.soc,
        "energy_j": track.energy_j,
        "power_w": track.power_w,
    }
    data = read_mcap(path)
    for topic in ("/robot/pose", "/tf", "/location", "/soc", "/energy", "/power", "/mode"):
        messages = data["messages"][topic]
        assert [ns for ns, _ in messages] == sample["log_ns"], topic
        schema = data["schemas"][topic]
        for i, (_, got) in enumerate(messages):
            expected = _sdk_message(topic, i, sample)
            if schema.encoding == "jsonschema":
                assert json.loads(got) == json.loads(expected), (topic, i)
                continue
            decoder = ProtoDecoder(schema.data)
            assert with_defaults(decoder, schema.name, decoder.decode(schema.name, got)) == (
                with_defaults(decoder, schema.name, decoder.decode(schema.name, expected))
            ), (topic, i)
    chunks = {c.compression for c in _chunk_compressions(path)}
    assert chunks == {compression.value}


def _chunk_compressions(path: Path) -> list[Any]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return list(summary.chunk_indexes)


def test_null_power_is_written_as_null(tmp_path: Path) -> None:
    values = np.array([1.5, np.nan, -2.0])
    with fx.open_mcap_atomic(tmp_path / "n.mcap") as target:
        fx.add_number_channel(
            target,
            "/power",
            fx.POWER_SCHEMA,
            np.array([0.2, 0.0, 0.1]),
            values,
            start_ns=10**9,
        )
    got = read_mcap(tmp_path / "n.mcap")["messages"]["/power"]
    assert [ns for ns, _ in got] == [10**9, 10**9 + 10**8, 10**9 + 2 * 10**8]
    assert [json.loads(d)["power_w"] for _, d in got] == [None, -2.0, 1.5]
